"""How fast ``pegtwin up`` names a service that cannot start, beside how fast a healthy one comes online.

Each round runs ``pegtwin up --only renderer`` twice on one mosquitto started here:
- forced failure: with ``PEGTWIN_GL=bogus`` the renderer exits during start-up; measured are the seconds
  from launching ``pegtwin up`` until it names the renderer with its stderr (``named_s``), and until it
  gives up and exits non-zero (``gave_up_s``, after the crash limit);
- baseline: with the GL backend chosen as usual; measured are the seconds from launching ``pegtwin up`` until
  the renderer's retained ``online`` status arrives on the bus (``online_s``): what a start that succeeds
  costs on the same machine in the same run.

Prints one JSON object with every round and the median of each figure.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time

from pegtwin.bus import Bus
from pegtwin.contracts import ServiceStatus, decode
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import CRASH_LIMIT, CRASH_WINDOW_S

NAMED = "pegtwin: renderer-0 exited"


def launch(broker_url: str, env: dict[str, str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "pegtwin", "up", "--broker", broker_url, "--only", "renderer"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)


def forced_failure(broker_url: str, timeout: float) -> dict[str, float | int | None]:
    began = time.monotonic()
    proc = launch(broker_url, dict(os.environ, PEGTWIN_GL="bogus"))
    assert proc.stdout is not None
    named: float | None = None
    for line in proc.stdout:
        if named is None and NAMED in line:
            named = time.monotonic() - began
        if time.monotonic() - began > timeout:
            proc.kill()
            break
    code = proc.wait()
    return {"named_s": round(named, 3) if named is not None else None,
            "gave_up_s": round(time.monotonic() - began, 3), "exit_code": code}


def baseline(broker_url: str, timeout: float) -> dict[str, float | None]:
    online = threading.Event()

    def on_status(topic: str, payload: bytes) -> None:
        if payload and decode(payload, ServiceStatus).state == "online":
            online.set()

    bus = Bus(broker_url, service="gateway", instance=f"bench-{os.getpid()}", announce=False)
    bus.subscribe_raw(t.service_status("renderer", "+"), on_status)
    bus.start()
    began = time.monotonic()
    proc = launch(broker_url, dict(os.environ))
    ok = online.wait(timeout)
    took = time.monotonic() - began
    os.killpg(proc.pid, signal.SIGINT)
    proc.communicate(timeout=30)
    bus.clear_retained(t.service_status("renderer", "renderer-0"))
    bus.close()
    return {"online_s": round(took, 3) if ok else None}


def median(rows: list[dict[str, float | int | None]], key: str) -> float | None:
    values = [float(v) for r in rows if (v := r.get(key)) is not None]
    return round(statistics.median(values), 3) if values else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=120.0, help="give up on one measurement after this long")
    args = ap.parse_args()
    broker = MosquittoBroker(persistence=False)
    url = broker.start()
    rows: list[dict[str, float | int | None]] = []
    try:
        for _ in range(args.rounds):
            rows.append({**forced_failure(url, args.timeout), **baseline(url, args.timeout)})
    finally:
        broker.close()
    print(json.dumps({
        "setup": {"rounds": args.rounds, "service": "renderer", "crash_limit": CRASH_LIMIT,
                  "crash_window_s": CRASH_WINDOW_S, "cpus": os.cpu_count()},
        "forced_failure": {"named_s": median(rows, "named_s"), "gave_up_s": median(rows, "gave_up_s")},
        "baseline": {"online_s": median(rows, "online_s")},
        "rounds": rows,
    }, indent=2))


if __name__ == "__main__":
    main()
