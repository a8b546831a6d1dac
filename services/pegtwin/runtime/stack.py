"""All services as separate processes on one broker, supervised (``pegtwin up``/``demo``).

A service that exits is named at once, with the last lines of its stderr, and
restarted after a short back-off. One that crashes :data:`CRASH_LIMIT` times
within :data:`CRASH_WINDOW_S` is not restarted again: :attr:`Stack.failure`
then says which and why, so the commands stop with that reason instead of
waiting for a service that will never come online. The decisions live in
:class:`Supervisor`, which takes the time as an argument and is tested with a
fake clock; :class:`Stack` feeds it the processes and the monotonic clock.
"""

from __future__ import annotations

import collections
import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING

if TYPE_CHECKING:  # asyncio only when a stack starts its broker: pegtwin's parser reads SERVICES here
    from .broker import AmqttBroker, MosquittoBroker

SERVICES = ("solver", "planner", "animator", "renderer", "gateway")
RESTART_BACKOFF_S = (0.2, 0.5, 1.0, 2.0, 5.0)
CRASH_LIMIT = 3  # exits within the window after which a service is given up on
CRASH_WINDOW_S = 60.0
STDERR_TAIL_LINES = 8  # of a crashed service's stderr, shown with its name
POLL_S = 0.05  # how often the monitor looks for exited processes

Clock = Callable[[], float]
Notify = Callable[[str], None]


@dataclass
class Supervisor:
    """Restart decisions for one service instance: back-off, and giving up after repeated crashes."""

    instance: str
    limit: int = CRASH_LIMIT
    window_s: float = CRASH_WINDOW_S
    backoff_s: Sequence[float] = RESTART_BACKOFF_S
    crashes: collections.deque[float] = field(default_factory=collections.deque)
    restarts: int = 0
    given_up: bool = False

    def exited(self, now: float) -> float | None:
        """Record a crash at ``now``; the delay before restarting, or None when it is given up on."""
        self.crashes.append(now)
        while self.crashes and now - self.crashes[0] > self.window_s:
            self.crashes.popleft()
        if len(self.crashes) >= self.limit:
            self.given_up = True
            return None
        return self.backoff_s[min(self.restarts, len(self.backoff_s) - 1)]


def describe_exit(instance: str, code: int | None, tail: Sequence[str]) -> str:
    how = f"was killed by signal {-code}" if code is not None and code < 0 else f"exited with code {code}"
    lines = [f"pegtwin: {instance} {how}"]
    if tail:
        lines.append("  last lines of its stderr:")
        lines += [f"    {line}" for line in tail]
    else:
        lines.append("  (it wrote nothing to stderr)")
    return "\n".join(lines)


class _Proc:
    """One service process: its stdout goes to its log; its stderr to the log and to a short tail kept here."""

    def __init__(self, service: str, instance: str, argv: list[str], env: dict[str, str], log: Path | None) -> None:
        self.service = service
        self.instance = instance
        self.argv = argv
        self.env = env
        self.log = log
        self.popen: subprocess.Popen[bytes] | None = None
        self.supervisor = Supervisor(instance)
        self.next_start = 0.0
        self.tail: collections.deque[str] = collections.deque(maxlen=STDERR_TAIL_LINES)
        self._reader: threading.Thread | None = None

    @property
    def restarts(self) -> int:
        return self.supervisor.restarts

    def start(self) -> None:
        self.tail.clear()
        out: IO[bytes] | int = open(self.log, "ab") if self.log else subprocess.DEVNULL  # noqa: SIM115
        self.popen = subprocess.Popen(self.argv, env=self.env, stdout=out, stderr=subprocess.PIPE,
                                      start_new_session=True)
        if not isinstance(out, int):
            out.close()  # the child holds its own descriptor
        self._reader = threading.Thread(target=self._read_stderr, args=(self.popen,), daemon=True,
                                        name=f"stderr-{self.instance}")
        self._reader.start()

    def _read_stderr(self, popen: subprocess.Popen[bytes]) -> None:
        assert popen.stderr is not None
        log = open(self.log, "ab") if self.log else None  # noqa: SIM115
        try:
            for raw in popen.stderr:
                if log is not None:
                    log.write(raw)
                    log.flush()
                line = raw.decode(errors="replace").rstrip()
                if line:
                    self.tail.append(line)
        finally:
            popen.stderr.close()
            if log is not None:
                log.close()

    def exit_report(self) -> str:
        """Why it stopped, once its stderr has been read to the end."""
        if self._reader is not None:
            self._reader.join(2)
        code = self.popen.returncode if self.popen is not None else None
        return describe_exit(self.instance, code, list(self.tail))


class Stack:
    """The broker (embedded unless one is given) plus one supervised process per service instance."""

    def __init__(
        self,
        broker_url: str | None = None,
        services: Sequence[str] = SERVICES,
        extra_args: dict[str, list[str]] | None = None,
        *,
        instances: dict[str, int] | None = None,
        restart: bool = True,
        log_dir: str | Path | None = None,
        prefer_broker: str | None = None,
        quiet: bool = False,
        notify: Notify | None = None,
        clock: Clock = time.monotonic,
    ) -> None:
        self._given_url = broker_url
        self.services = tuple(services)
        self.extra_args = extra_args or {}
        self.instances = instances or {}
        self.restart = restart
        self.log_dir = Path(log_dir) if log_dir else None
        self.prefer_broker = prefer_broker
        self.quiet = quiet
        self.notify: Notify = notify or _print_stderr
        self.clock = clock
        self.broker: MosquittoBroker | AmqttBroker | None = None
        self.broker_url = broker_url or ""
        self.procs: list[_Proc] = []
        self.failure: str | None = None  # set once a service is given up on: which, and its last error
        self.failed = threading.Event()
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None

    @property
    def broker_kind(self) -> str:
        return self.broker.kind if self.broker else "external"

    def start(self) -> Stack:
        env = dict(os.environ)
        if self._given_url is None:
            from .broker import embedded_broker

            self.broker = embedded_broker(self.prefer_broker)
            self.broker_url = self.broker.start()
            if self.broker.protocol != "auto":
                env["PEGTWIN_MQTT_PROTOCOL"] = self.broker.protocol
            if not self.quiet:
                detail = "MQTT 5 and 3.1.1" if self.broker.kind == "mosquitto" else "MQTT 3.1.1 only, in-process"
                print(f"pegtwin: embedded {self.broker.kind} broker on {self.broker_url} ({detail})", flush=True)
        elif not self.quiet:
            print(f"pegtwin: using broker {self.broker_url}", flush=True)
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for service in self.services:
            for i in range(self.instances.get(service, 1)):
                instance = f"{service}-{i}"
                argv = [sys.executable, "-m", "pegtwin", service, "--broker", self.broker_url,
                        "--instance", instance, *self.extra_args.get(service, [])]
                self.launch(service, instance, argv, env)
        if self.restart:
            self._monitor = threading.Thread(target=self._watch, name="stack-monitor", daemon=True)
            self._monitor.start()
        return self

    def launch(self, service: str, instance: str, argv: list[str], env: dict[str, str] | None = None) -> None:
        """Start one supervised process (its log in ``log_dir``, when there is one)."""
        log = self.log_dir / f"{instance}.log" if self.log_dir else None
        proc = _Proc(service, instance, argv, dict(os.environ) if env is None else env, log)
        proc.start()
        self.procs.append(proc)

    def _watch(self) -> None:
        while not self._stop.wait(POLL_S):
            self.check(self.clock())

    def check(self, now: float) -> None:
        """One supervision pass: report and schedule exited processes, restart those that are due."""
        for proc in self.procs:
            sup = proc.supervisor
            if sup.given_up or proc.popen is None or proc.popen.poll() is None:
                continue
            if proc.next_start == 0.0:
                self._exited(proc, sup, now)
            elif now >= proc.next_start and not self._stop.is_set():
                sup.restarts += 1
                proc.next_start = 0.0
                proc.start()

    def _exited(self, proc: _Proc, sup: Supervisor, now: float) -> None:
        report = proc.exit_report()
        delay = sup.exited(now)
        if delay is None:
            last = proc.tail[-1] if proc.tail else f"exit code {proc.popen.returncode if proc.popen else None}"
            self.failure = (f"{proc.instance} crashed {sup.limit} times within {sup.window_s:.0f} s and is not "
                            f"restarted again; its last error: {last}")
            self.notify(f"{report}\npegtwin: {self.failure}")
            self.failed.set()
            return
        proc.next_start = now + delay
        self.notify(f"{report}\n  restarting it in {delay:.1f} s")

    def pid(self, instance: str) -> int | None:
        for proc in self.procs:
            if proc.instance == instance and proc.popen is not None:
                return proc.popen.pid
        return None

    def close(self, timeout: float = 5.0) -> None:
        """SIGTERM every service (each says offline and disconnects), then stop the broker."""
        self._stop.set()
        if self._monitor is not None:
            self._monitor.join(2)
        for proc in self.procs:
            if proc.popen is not None and proc.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    proc.popen.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout
        for proc in self.procs:
            if proc.popen is None:
                continue
            try:
                proc.popen.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.popen.pid, signal.SIGKILL)
                proc.popen.wait()
        if self.broker is not None:
            self.broker.close()

    def __enter__(self) -> Stack:
        return self.start()

    def __exit__(self, et: type[BaseException] | None, ev: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


def _print_stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
