"""All services as separate processes on one broker, restarted when one dies (``pegtwin up``/``demo``)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from .broker import AmqttBroker, MosquittoBroker, embedded_broker

SERVICES = ("solver", "planner", "animator", "renderer", "gateway")
RESTART_BACKOFF_S = (0.2, 0.5, 1.0, 2.0, 5.0)


class _Proc:
    def __init__(self, service: str, instance: str, argv: list[str], env: dict[str, str], log: Path | None) -> None:
        self.service = service
        self.instance = instance
        self.argv = argv
        self.env = env
        self.log = log
        self.restarts = 0
        self.popen: subprocess.Popen[bytes] | None = None
        self.next_start = 0.0

    def start(self) -> None:
        out = open(self.log, "ab") if self.log else subprocess.DEVNULL  # noqa: SIM115
        self.popen = subprocess.Popen(self.argv, env=self.env, stdout=out, stderr=subprocess.STDOUT,
                                      start_new_session=True)


class Stack:
    """The broker (embedded unless one is given) plus one process per service instance."""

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
    ) -> None:
        self._given_url = broker_url
        self.services = tuple(services)
        self.extra_args = extra_args or {}
        self.instances = instances or {}
        self.restart = restart
        self.log_dir = Path(log_dir) if log_dir else None
        self.prefer_broker = prefer_broker
        self.quiet = quiet
        self.broker: MosquittoBroker | AmqttBroker | None = None
        self.broker_url = broker_url or ""
        self.procs: list[_Proc] = []
        self._stop = threading.Event()
        self._monitor: threading.Thread | None = None

    @property
    def broker_kind(self) -> str:
        return self.broker.kind if self.broker else "external"

    def start(self) -> Stack:
        env = dict(os.environ)
        if self._given_url is None:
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
                log = self.log_dir / f"{instance}.log" if self.log_dir else None
                proc = _Proc(service, instance, argv, env, log)
                proc.start()
                self.procs.append(proc)
        if self.restart:
            self._monitor = threading.Thread(target=self._watch, name="stack-monitor", daemon=True)
            self._monitor.start()
        return self

    def _watch(self) -> None:
        while not self._stop.wait(0.1):
            now = time.monotonic()
            for proc in self.procs:
                if proc.popen is None or proc.popen.poll() is None:
                    continue
                if proc.next_start == 0.0:
                    delay = RESTART_BACKOFF_S[min(proc.restarts, len(RESTART_BACKOFF_S) - 1)]
                    proc.next_start = now + delay
                    if not self.quiet:
                        print(f"pegtwin: {proc.instance} exited with {proc.popen.returncode}; "
                              f"restarting in {delay:.1f}s", file=sys.stderr, flush=True)
                elif now >= proc.next_start and not self._stop.is_set():
                    proc.restarts += 1
                    proc.next_start = 0.0
                    proc.start()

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
