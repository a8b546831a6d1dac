"""A service that cannot start is named at once by ``pegtwin up`` and ``pegtwin demo``, and they give up on it.

The renderer is forced to fail with a GL backend that does not exist; the bounds
are generous (the machines are shared), and the bench ``bench/supervision.py``
reports the real figures.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pegtwin.runtime.broker import free_port
from pegtwin.runtime.stack import CRASH_LIMIT

pytestmark = [pytest.mark.integration, pytest.mark.slow]
BOUND_S = 60.0
REASON = "unknown GL backend 'bogus' in $PEGTWIN_GL"


class Lines:
    """Every line a process writes (stdout and stderr together), with when it arrived."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[tuple[float, str]] = []
        self.changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self.changed:
                self.lines.append((time.monotonic(), line.rstrip("\n")))
                self.changed.notify_all()

    def wait_for(self, text: str, timeout: float) -> float | None:
        """When the first line containing ``text`` arrived, or None after ``timeout``."""
        deadline = time.monotonic() + timeout
        with self.changed:
            while True:
                hit = next((at for at, line in self.lines if text in line), None)
                left = deadline - time.monotonic()
                if hit is not None or left <= 0:
                    return hit
                self.changed.wait(left)

    @property
    def text(self) -> str:
        return "\n".join(line for _, line in self.lines)


def start(argv: list[str], tmp_path: Path) -> tuple[subprocess.Popen[str], Lines, float]:
    env = dict(os.environ, PEGTWIN_GL="bogus", PEGTWIN_GATEWAY_PORT="0")
    began = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "pegtwin", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env, cwd=tmp_path, start_new_session=True)
    return proc, Lines(proc), began


def test_up_names_the_failing_renderer_with_its_error_and_gives_up(tmp_path: Path) -> None:
    proc, out, began = start(["up", "--only", "renderer,planner"], tmp_path)
    try:
        named = out.wait_for("pegtwin: renderer-0 exited with code 1", BOUND_S)
        assert named is not None, out.text
        assert out.wait_for(REASON, 5) is not None, out.text  # its stderr comes with its name
        code = proc.wait(BOUND_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    gave_up = time.monotonic()
    assert code == 1, out.text
    last = out.text.splitlines()[-1]
    assert last == (f"pegtwin up: renderer-0 crashed {CRASH_LIMIT} times within 60 s and is not restarted again; "
                    f"its last error: pegtwin renderer: {REASON} (choose egl, osmesa or auto)"), out.text
    assert out.text.count("pegtwin: renderer-0 exited with code 1") == CRASH_LIMIT
    assert "planner-0 exited" not in out.text  # the healthy service is stopped, not reported as a crash
    print(f"\nrenderer named after {named - began:.1f} s, given up on after {gave_up - began:.1f} s")


def test_demo_stops_at_once_naming_the_renderer(tmp_path: Path) -> None:
    proc, out, began = start(["demo", "--score", "26", "--no-browser", "--fast", "--out", str(tmp_path / "demo"),
                              "--port", str(free_port())], tmp_path)
    try:
        code = proc.wait(BOUND_S * 2)  # five services start on a shared machine
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert code == 1, out.text
    assert "pegtwin: renderer-0 exited with code 1" in out.text and REASON in out.text
    assert f"renderer-0 crashed {CRASH_LIMIT} times within 60 s" in out.text.splitlines()[-1]
    assert "services not online" not in out.text
    print(f"\ndemo gave up after {time.monotonic() - began:.1f} s")
