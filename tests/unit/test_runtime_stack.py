"""The supervisor's decisions on a fake clock: back-off, naming a crash with its stderr, giving up."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from pegtwin.runtime.stack import CRASH_LIMIT, CRASH_WINDOW_S, RESTART_BACKOFF_S, Stack, Supervisor, describe_exit

CRASHER = [sys.executable, "-c", "import sys; print('starting', file=sys.stderr); "
           "print('GLError: unknown GL backend', file=sys.stderr); sys.exit(3)"]


def test_crashes_back_off_and_the_third_within_the_window_gives_up() -> None:
    sup = Supervisor("renderer-0")
    assert sup.exited(0.0) == RESTART_BACKOFF_S[0]
    sup.restarts += 1
    assert sup.exited(1.0) == RESTART_BACKOFF_S[1]
    sup.restarts += 1
    assert sup.exited(2.0) is None and sup.given_up


def test_crashes_further_apart_than_the_window_never_give_up() -> None:
    sup = Supervisor("planner-0")
    for k in range(10):
        assert sup.exited(k * (CRASH_WINDOW_S / (CRASH_LIMIT - 1) + 0.1)) is not None
        sup.restarts += 1
    assert not sup.given_up


def test_an_exit_report_names_the_instance_and_its_last_stderr_lines() -> None:
    text = describe_exit("renderer-0", 1, ["Traceback", "GLError: bad"])
    assert text.splitlines() == ["pegtwin: renderer-0 exited with code 1", "  last lines of its stderr:",
                                 "    Traceback", "    GLError: bad"]
    assert "killed by signal 9" in describe_exit("solver-0", -9, [])
    assert "wrote nothing to stderr" in describe_exit("solver-0", -9, [])


def wait_exited(stack: Stack) -> None:
    deadline = time.monotonic() + 30
    while any(p.popen is not None and p.popen.poll() is None for p in stack.procs):
        assert time.monotonic() < deadline, "the crashing process did not exit"
        time.sleep(0.01)


def test_a_crashing_process_is_named_restarted_then_given_up_on(tmp_path: Path) -> None:
    now = [100.0]
    said: list[str] = []
    stack = Stack("mqtt://127.0.0.1:1", (), log_dir=tmp_path, notify=said.append, clock=lambda: now[0])
    stack.launch("renderer", "renderer-0", CRASHER)
    for crash in range(CRASH_LIMIT):
        wait_exited(stack)
        stack.check(now[0])
        assert "pegtwin: renderer-0 exited with code 3" in said[-1]
        assert "    GLError: unknown GL backend" in said[-1]
        if crash < CRASH_LIMIT - 1:
            assert f"restarting it in {RESTART_BACKOFF_S[crash]:.1f} s" in said[-1]
            stack.check(now[0] + RESTART_BACKOFF_S[crash] / 2)  # not due yet: nothing restarts
            assert stack.procs[0].restarts == crash
            now[0] += RESTART_BACKOFF_S[crash]
            stack.check(now[0])
            assert stack.procs[0].restarts == crash + 1
    assert len(said) == CRASH_LIMIT
    assert stack.failed.is_set() and stack.failure is not None
    assert stack.failure.startswith(f"renderer-0 crashed {CRASH_LIMIT} times within {CRASH_WINDOW_S:.0f} s")
    assert stack.failure.endswith("its last error: GLError: unknown GL backend")
    now[0] += 60
    stack.check(now[0])  # given up: never started again
    assert stack.procs[0].restarts == CRASH_LIMIT - 1 and len(said) == CRASH_LIMIT
    log = (tmp_path / "renderer-0.log").read_text()
    assert log.count("GLError: unknown GL backend") == CRASH_LIMIT  # stderr still reaches the log
    stack.close()
