"""The code base stays ruff- and mypy-clean (strict), with py.typed shipped: type hints are part of the API."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_py_typed_is_shipped() -> None:
    assert (ROOT / "services" / "pegtwin" / "py.typed").is_file()


@pytest.mark.slow
def test_ruff_clean() -> None:
    if not shutil.which("ruff"):
        pytest.fail("ruff is not installed: run deploy/setup.sh (pip install -e '.[test]')")
    res = subprocess.run(["ruff", "check", "services", "tests", "bench"], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout[-4000:]


@pytest.mark.slow
def test_mypy_strict_clean() -> None:
    res = subprocess.run([sys.executable, "-m", "mypy"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-4000:]
