"""A git worktree of another ref, for a bench that runs the code before a change beside this code."""

from __future__ import annotations

import contextlib
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@contextlib.contextmanager
def checkout(ref: str, prefix: str = "pegtwin-base-") -> Iterator[Path]:
    """A worktree of ``ref`` (its root), removed afterwards."""
    path = Path(tempfile.mkdtemp(prefix=prefix))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(path), ref], check=True,
                   capture_output=True)
    try:
        yield path
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], capture_output=True)
