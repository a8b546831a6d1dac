"""The whole twin on one machine: how many realtime games it carries, whether rendering disturbs them, beside raw paho.

Prints one JSON object. Starts a mosquitto (``$SYS`` every second) and the five services, each its own process as
``pegtwin up`` starts them (``runtime.stack.Stack``), then ramps up concurrent realtime 60 FPS games requested at
the gateway (a game that ends is replaced by a new one, so every step streams its full count). Every game has one
WebSocket viewer at the gateway (the browser's default channels: poses, moves, plan, status). At each step the
bench measures windows of ``--seconds`` in turn, ``--rounds`` times each:

- ``no_render``: no frame client at all, so the renderer draws nothing (its last watch has run out);
- ``rendered``: the first game also has an MJPEG stream (a process of its own, like a browser), whose watch makes
  the renderer draw it, at no more than ``--watch-fps`` frames a second (the stream's ``?fps=``; default the
  gateway's 30, ``off`` for every pose; reported as ``watch_fps``, null for uncapped).

- ``idle_burn``: no frame client, but one thread of a process of its own spinning at ``SCHED_IDLE``, the priority
  the renderer draws at, and touching no pegtwin code: what any background CPU work costs the poses on this
  machine. Where it costs as much as rendering, the disturbance is the machine's (a VM's vCPUs, say), not the
  frames' path; ``--no-burn`` leaves it out.

With ``--realtime``, each of those modes is measured again as ``<mode>@realtime``: the threads of the pose path
(the animator's, the gateway's and the broker's, every thread of each) switched to ``SCHED_FIFO`` for the window
(``pegtwin.util.cpu_priority``, what ``PEGTWIN_CPU_PRIORITY=realtime`` gives them from the start), and back;
``--realtime-viewers`` switches the viewers' thread too, as a client on this machine may ask for (a viewer on
another machine does not share the renderer's cores).

``--no-render`` measures only the first. For each mode, pooled over its windows (and per window in ``windows``):

- ``spacing``: at the viewers, for each pair of consecutive poses, how far the gap between their arrivals strays
  from the gap between their timestamps ``t`` (1/60 s for consecutive frames): p50/p99/max in ms over all viewers,
  and the poses a viewer never got (frame numbers skipped). ``ok`` is p99 < 5 ms.
- ``hops``: where a pose's time goes on its way to the viewer, each figure the time since the animator stamped it
  (``Pose.ts``, sent as it is published; all on this machine's clock), p50/p99 in ms:
  ``animator_publish`` (the spacing of those stamps against ``t``: the animator's own pacing),
  ``broker`` (a plain paho subscriber in a process of its own, beside the gateway),
  ``gateway_received`` / ``gateway_loop`` / ``websocket_sent`` (the gateway's ``pegtwin_gateway_pose_latency_seconds``
  histogram in ``/metrics``, by ``stage``: its bus thread, its event loop, written to a viewer's socket; quantiles
  interpolated in the buckets) and ``viewer`` (arrival at the viewers).
- ``frames``: frames at the broker and at the MJPEG client per second, their mean size, and the frames the gateway
  dropped on the way (``pegtwin_gateway_frames_dropped`` by ``where``, and MJPEG frames replaced before they were
  sent).
- ``cpu_pct_of_core`` per service and for the broker (process CPU over the windows, every thread, from /proc),
  ``broker_msgs_per_s`` (PUBLISH messages received and sent by mosquitto, from its ``$SYS`` counters).

``verdict`` holds the targets: with one game rendered, the viewers' p99 at most 2 ms and at most 1.5x the
``no_render`` p99 of the same run; with more games, at most 1.5x. Beside them, ``idle_burn_p99_ms`` and
``rendered_over_idle_burn``; with ``--realtime`` the same for the ``@realtime`` windows under ``realtime``.

``memory``: PSS, RSS and USS per service and for the broker (``/proc/PID/smaps_rollup``) with one live, watched
game, and their sum (PSS counts a page shared by n processes as 1/n in each, so the sum is the stack's).

``raw_paho``: after the services stop, plain paho clients relay the same pose payloads (captured from the live
stream) through the same broker at 60 FPS for the same game counts, measured the same way at the subscriber: the
floor.

The services come from the ``pegtwin`` on ``PYTHONPATH`` (reported as ``code``): point it at an older checkout's
``services/`` to measure that code with this bench (a gateway without the stage histogram reports no gateway hops).
``PEGTWIN_RENDER_PRIORITY=normal`` runs the renderer's drawing at normal CPU priority (``render_priority``).

Bounded: at most ``--max-games`` games, loopback only; it stops itself. The machine may be shared: ``load`` is the
1-minute load average at the start and end of every window; rerun when it was high.

    python bench/capacity.py [--steps 1,4,8] [--seconds 8] [--rounds 2] [--no-render] [--no-burn] [--realtime]
                             [--watch-fps 30|off]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import http.client
import itertools
import json
import math
import os
import re
import statistics
import subprocess
import sys
import threading
import time
import urllib.request
from collections import defaultdict
from pathlib import Path
from typing import Any

import msgpack

from nodelay import nodelay

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {"spacing_p99_ms": 5.0, "stack_pss_mb_one_watched_game": 600.0, "rendered_1_game_p99_ms": 2.0,
           "rendered_over_no_render_p99": 1.5}
TICKS = os.sysconf("SC_CLK_TCK")
HOP_STAGES = {"gateway_received": "received", "gateway_loop": "loop", "websocket_sent": "sent"}
WATCH_TTL_S = 5.0  # how long a watch keeps a game rendered (set from the code under test in main)
Arrival = tuple[float, float, float, int, float]  # monotonic, wall, t, frame, ts


def cpu_s(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICKS


def memory_mb(pid: int) -> dict[str, float]:
    """PSS, RSS and USS (private clean + dirty) of one process, MB."""
    values: dict[str, int] = {}
    with open(f"/proc/{pid}/smaps_rollup") as fh:
        for line in fh:
            parts = line.split()
            if len(parts) >= 2 and parts[0].endswith(":") and parts[1].isdigit():
                values[parts[0][:-1]] = int(parts[1])
    uss = values.get("Private_Clean", 0) + values.get("Private_Dirty", 0)
    return {"pss": round(values.get("Pss", 0) / 1024, 1), "rss": round(values.get("Rss", 0) / 1024, 1),
            "uss": round(uss / 1024, 1)}


def load() -> float:
    return round(os.getloadavg()[0], 2)


def quantile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def spacing(arrivals: dict[str, list[Arrival]], windows: list[tuple[float, float]]) -> dict[str, Any]:
    """Deviation of arrival gaps from timestamp gaps, over every stream's poses that arrived in the windows."""
    devs: list[float] = []
    missed = poses = 0
    for items in list(arrivals.values()):
        for since, until in windows:
            window = [a for a in list(items) if since <= a[0] <= until]
            poses += len(window)
            for a0, a1 in itertools.pairwise(window):
                devs.append(abs((a1[0] - a0[0]) - (a1[2] - a0[2])) * 1000.0)
                missed += max(0, a1[3] - a0[3] - 1)
    if not devs:
        return {"poses": poses, "ok": False}
    p99 = quantile(devs, 0.99)
    return {"poses": poses, "p50_ms": round(statistics.median(devs), 3), "p99_ms": round(p99, 3),
            "max_ms": round(max(devs), 3), "missed": missed, "ok": p99 < TARGETS["spacing_p99_ms"]}


def latency(arrivals: dict[str, list[Arrival]], windows: list[tuple[float, float]]) -> dict[str, Any]:
    """Arrival (wall clock) minus the animator's stamp, and the stamps' own spacing against t."""
    lat: list[float] = []
    pub: list[float] = []
    for items in list(arrivals.values()):
        for since, until in windows:
            window = [a for a in list(items) if since <= a[0] <= until]
            lat += [(a[1] - a[4]) * 1000.0 for a in window]
            pub += [abs((a1[4] - a0[4]) - (a1[2] - a0[2])) * 1000.0 for a0, a1 in itertools.pairwise(window)
                    if a1[3] == a0[3] + 1]
    out: dict[str, Any] = {}
    if lat:
        out["latency"] = {"p50_ms": round(statistics.median(lat), 3), "p99_ms": round(quantile(lat, 0.99), 3)}
    if pub:
        out["publish_spacing"] = {"p50_ms": round(statistics.median(pub), 3), "p99_ms": round(quantile(pub, 0.99), 3)}
    return out


class Viewers:
    """One WebSocket per game at the gateway, on an event loop thread; every pose's arrival, t, frame and ts."""

    def __init__(self, base: str) -> None:
        self.base = base.replace("http://", "ws://")
        self.arrivals: dict[str, list[Arrival]] = defaultdict(list)
        self.ended: set[str] = set()  # games whose last pose arrived
        self.samples: list[bytes] = []  # pose payloads as the viewers got them, for the raw paho baseline
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()

    def open(self, game_id: str) -> None:
        asyncio.run_coroutine_threadsafe(self._view(game_id), self.loop)

    async def _view(self, game_id: str) -> None:
        import aiohttp

        async with aiohttp.ClientSession() as s, s.ws_connect(f"{self.base}/ws/games/{game_id}",
                                                              max_msg_size=0) as ws:
            async for msg in ws:
                if msg.type != aiohttp.WSMsgType.BINARY:
                    continue
                mono, wall = time.monotonic(), time.time()
                body = msgpack.unpackb(msg.data)
                if body.get("type") == "pegtwin.pose":
                    self.arrivals[game_id].append((mono, wall, float(body["t"]), int(body["frame"]),
                                                   float(body["ts"])))
                    if body.get("last"):
                        self.ended.add(game_id)
                    if len(self.samples) < 240:
                        self.samples.append(msg.data)

    def prioritise(self, policy: str) -> None:
        """The viewers' event loop thread under ``policy``."""
        from pegtwin.util import cpu_priority

        async def on_loop() -> str | None:  # the policy is a thread's: set it from the loop's own
            return cpu_priority.apply(policy)

        why = asyncio.run_coroutine_threadsafe(on_loop(), self.loop).result(5)
        if why is not None:
            raise SystemExit(f"capacity: cannot set the viewers' thread to {policy}: {why}")

    def streaming(self, since: float) -> int:
        return sum(1 for items in list(self.arrivals.values()) if items and items[-1][0] >= since)

    def close(self) -> None:
        async def stop() -> None:
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        asyncio.run_coroutine_threadsafe(stop(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(5)


class Child:
    """This script in another process (``--role``), so that what it does shares no GIL with the viewers; it runs
    until its stdin closes, then prints one JSON value."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, __file__, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     text=True)

    def result(self) -> Any:
        assert self.proc.stdin is not None
        out, _ = self.proc.communicate(timeout=30)
        return json.loads(out) if out.strip() else None


def role_mjpeg(url: str) -> None:
    """Read an MJPEG stream (a browser's ``<img>``) until stdin closes; print each frame's arrival and size."""
    frames: list[tuple[float, int]] = []

    def run() -> None:
        marker = b"Content-Length: "
        try:
            with urllib.request.urlopen(url, timeout=30) as resp:
                while True:
                    chunk = resp.read1(262144)
                    if not chunk:
                        return
                    at = chunk.find(marker)
                    while at >= 0:
                        end = chunk.find(b"\r", at)
                        size = int(chunk[at + len(marker):end]) if end > 0 else 0
                        frames.append((time.monotonic(), size))
                        at = chunk.find(marker, at + 1)
        except (OSError, http.client.HTTPException, ValueError):
            return  # the gateway stopped, or the stream ended

    threading.Thread(target=run, daemon=True).start()
    sys.stdin.read()
    print(json.dumps(frames))


def role_burn() -> None:
    """Spin one thread at ``SCHED_IDLE`` until stdin closes: CPU work that only ever takes what nothing else wants."""
    os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    done = threading.Event()

    def spin() -> None:
        while not done.is_set():
            pass

    worker = threading.Thread(target=spin, daemon=True)
    worker.start()
    sys.stdin.read()
    done.set()
    worker.join()
    print("null")


def role_tap(host: str, port: int) -> None:
    """A plain paho subscriber beside the gateway: every pose's arrival (and every frame's) at the broker's far side."""
    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    poses: list[tuple[float, float, str, float, int, float]] = []
    frames: list[tuple[float, str, int]] = []

    def on_message(client: Any, userdata: Any, msg: Any) -> None:
        mono, wall = time.monotonic(), time.time()
        game = msg.topic.split("/")[3]
        if msg.topic.endswith("/pose"):
            body = msgpack.unpackb(msg.payload)
            poses.append((mono, wall, game, float(body["t"]), int(body["frame"]), float(body["ts"])))
        else:
            frames.append((mono, game, len(msg.payload)))

    client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-tap-{os.getpid()}")
    client.on_socket_open = nodelay
    client.on_message = on_message
    client.on_connect = lambda c, *a: c.subscribe([("pegtwin/v1/games/+/pose", 0), ("pegtwin/v1/games/+/frame", 0)])
    client.connect(host, port)
    client.loop_start()
    sys.stdin.read()
    client.loop_stop()
    print(json.dumps({"poses": poses, "frames": frames}))


class SysCounters:
    """mosquitto's cumulative PUBLISH counters from $SYS, as they arrive each second."""

    def __init__(self, host: str, port: int) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion

        self.values: dict[str, tuple[float, int]] = {}
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-sys-{os.getpid()}")
        self.client.on_message = self._on
        self.client.on_connect = lambda c, *a: c.subscribe("$SYS/broker/publish/messages/#")
        self.client.connect(host, port)
        self.client.loop_start()

    def _on(self, client: Any, userdata: Any, msg: Any) -> None:
        with contextlib.suppress(ValueError):  # a $SYS value that is no count
            self.values[msg.topic.rsplit("/", 1)[1]] = (time.monotonic(), int(msg.payload))

    def snapshot(self) -> dict[str, tuple[float, int]]:
        return dict(self.values)

    @staticmethod
    def rates(a: dict[str, tuple[float, int]], b: dict[str, tuple[float, int]]) -> dict[str, float]:
        out: dict[str, float] = {}
        for key in ("received", "sent"):
            if key in a and key in b and b[key][0] > a[key][0]:
                out[key] = round((b[key][1] - a[key][1]) / (b[key][0] - a[key][0]), 1)
        return out

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


_SAMPLE = re.compile(r'^(\w+)\{([^}]*)\}\s+(\S+)$')


def scrape(base: str) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
    """The gateway's /metrics as {(name, labels): value}, the service and instance labels left out."""
    with urllib.request.urlopen(f"{base}/metrics", timeout=10) as resp:
        text = resp.read().decode()
    out: dict[tuple[str, frozenset[tuple[str, str]]], float] = {}
    for line in text.splitlines():
        m = _SAMPLE.match(line)
        if not m:
            continue
        labels = frozenset((k, v) for k, v in re.findall(r'(\w+)="([^"]*)"', m.group(2))
                           if k not in ("service", "instance"))
        with contextlib.suppress(ValueError):
            out[(m.group(1), labels)] = out.get((m.group(1), labels), 0.0) + float(m.group(3))
    return out


def delta(a: dict[Any, float], b: dict[Any, float]) -> dict[Any, float]:
    return {k: v - a.get(k, 0.0) for k, v in b.items()}


def histogram_quantiles(samples: dict[tuple[str, frozenset[tuple[str, str]]], float], name: str,
                        labels: dict[str, str]) -> dict[str, Any] | None:
    """p50/p99 (ms) of one histogram's bucket counts, linearly interpolated within a bucket, like Prometheus."""
    want = set(labels.items())
    buckets = sorted((float(dict(k[1])["le"]), v) for k, v in samples.items()
                     if k[0] == f"{name}_bucket" and want <= set(k[1]))
    if not buckets or buckets[-1][1] <= 0:
        return None
    total = buckets[-1][1]
    out: dict[str, Any] = {"count": int(total)}
    for q in (0.5, 0.99):
        rank, lower, below = q * total, 0.0, 0.0
        for le, cum in buckets:
            if cum >= rank:
                if math.isinf(le):
                    out[f"p{int(q * 100)}_ms"] = f">{lower * 1000:g}"
                else:
                    share = (rank - below) / (cum - below) if cum > below else 1.0
                    out[f"p{int(q * 100)}_ms"] = round((lower + (le - lower) * share) * 1000, 3)
                break
            lower, below = le, cum
    return out


def request(base: str, game_id: str, score: int) -> None:
    body = json.dumps({"game_id": game_id, "score": score, "realtime": True, "fps": 60}).encode()
    for _ in range(60):
        req = urllib.request.Request(f"{base}/api/games", body, {"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=10) as resp:
                if resp.status == 202:
                    return
        except urllib.error.HTTPError as exc:
            if exc.code not in (429, 503):
                raise RuntimeError(f"the gateway refused {game_id}: {exc.code} {exc.read()[:200]!r}") from None
        time.sleep(1.0)  # no solver online yet, or the rate limit: ask again
    raise RuntimeError(f"the gateway did not take game {game_id} in 60 s")


def wait_http(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as resp:
                if resp.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"{url} not healthy in {timeout:.0f} s")


class Games:
    """``n`` game slots, each streaming one game at a time: a game that ended is replaced by a new one."""

    def __init__(self, base: str, viewers: Viewers, score: int) -> None:
        self.base, self.viewers, self.score = base, viewers, score
        self.slots: list[str] = []
        self._made = 0

    def _new(self) -> str:
        gid = f"cap-{self._made}"
        self._made += 1
        self.viewers.open(gid)  # before the request: the viewer sees the game from its first message
        time.sleep(0.2)
        request(self.base, gid, self.score)
        return gid

    def finished(self, gid: str) -> bool:
        """Its last pose came, or no pose for 2 s (a last pose a slow viewer never got)."""
        items = self.viewers.arrivals.get(gid)
        return gid in self.viewers.ended or (items is not None and bool(items)
                                             and time.monotonic() - items[-1][0] > 2.0)

    def ensure(self, n: int) -> bool:
        """At least ``n`` slots, none of them on an ended game; True when a game was started."""
        started = False
        for k, gid in enumerate(self.slots):
            if self.finished(gid):
                self.slots[k] = self._new()
                started = True
        while len(self.slots) < n:
            self.slots.append(self._new())
            started = True
        if started:
            deadline = time.monotonic() + 180
            while time.monotonic() < deadline and any(not self.viewers.arrivals.get(g) for g in self.slots):
                time.sleep(0.2)
            time.sleep(1.0)  # settle: the newest game's first second
        return started


def raw_paho(host: str, port: int, payloads: list[bytes], games: int, seconds: float) -> dict[str, Any]:
    """Plain paho: one publisher, one subscriber, ``games`` streams of the captured payloads at 60 FPS."""
    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion

    arrivals: dict[str, list[Arrival]] = defaultdict(list)
    subscribed = threading.Event()

    def on_message(client: Any, userdata: Any, msg: Any) -> None:
        now = time.monotonic()
        k, frame = msg.topic.split("/")[2], int.from_bytes(msg.payload[-4:], "little")
        arrivals[k].append((now, 0.0, frame / 60.0, frame, 0.0))

    sub = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-raw-sub-{os.getpid()}")
    sub.on_socket_open = nodelay
    sub.on_message = on_message
    sub.on_subscribe = lambda *a: subscribed.set()
    sub.on_connect = lambda c, *a: c.subscribe("bench/raw/+/pose", qos=0)
    sub.connect(host, port)
    sub.loop_start()
    pub = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-raw-pub-{os.getpid()}")
    pub.on_socket_open = nodelay
    pub.connect(host, port)
    pub.loop_start()
    subscribed.wait(10)
    # Each payload carries its frame number in 4 trailing bytes, so the subscriber times it without decoding.
    start = time.monotonic()
    frame = 0
    l0 = load()
    while time.monotonic() - start < seconds + 0.5:
        for k in range(games):
            body = payloads[frame % len(payloads)] + frame.to_bytes(4, "little")
            pub.publish(f"bench/raw/{k}/pose", body, qos=0)
        frame += 1
        delay = start + frame / 60.0 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    time.sleep(0.3)
    for c in (pub, sub):
        c.loop_stop()
        c.disconnect()
    return {"games": games, "spacing": spacing(arrivals, [(start + 0.5, start + seconds + 0.5)]),
            "load": [l0, load()]}


class Run:
    """The stack, its viewers, the tap and the counters of one bench run."""

    def __init__(self, args: argparse.Namespace, watch_fps: float | None) -> None:
        from pegtwin.runtime.broker import MosquittoBroker, free_port
        from pegtwin.runtime.stack import SERVICES, Stack

        self.args, self.watch_fps = args, watch_fps
        self.broker = MosquittoBroker(free_port(), extra_conf="sys_interval 1\n", persistence=False)
        self.url = self.broker.start()
        port = free_port()
        self.base = f"http://127.0.0.1:{port}"
        self.stack = Stack(self.url, SERVICES, {"gateway": ["--host", "127.0.0.1", "--port", str(port),
                                                            "--foxglove-port", "off"]},
                           quiet=True, log_dir=args.log_dir)
        self.counters = SysCounters("127.0.0.1", self.broker.port)
        self.viewers: Viewers | None = None
        self.games: Games | None = None
        self.mjpeg: tuple[str, Child] | None = None
        self.mjpeg_frames: list[tuple[float, int]] = []
        self.tap: Child | None = None
        self.burner: Child | None = None
        self.pids: dict[str, int] = {}

    def start(self) -> float:
        t0 = time.monotonic()
        self.stack.start()
        wait_http(f"{self.base}/healthz", 120)
        up = time.monotonic() - t0
        self.pids = {p.instance: p.popen.pid for p in self.stack.procs if p.popen is not None}
        assert self.broker.proc is not None
        self.pids["broker"] = self.broker.proc.pid
        self.tap = Child("--role", "tap", "--port", str(self.broker.port))
        self.viewers = Viewers(self.base)
        self.games = Games(self.base, self.viewers, self.args.score)
        return up

    def render(self, on: bool) -> None:
        """The MJPEG stream on the first game (restarted when that game changed), or none."""
        assert self.games is not None
        want = self.games.slots[0] if on else None
        if self.mjpeg is not None and self.mjpeg[0] != want:
            self.mjpeg_frames += self.mjpeg[1].result() or []
            self.mjpeg = None
        if want is not None and self.mjpeg is None:
            url = f"{self.base}/api/games/{want}/video.mjpeg?fps={self.watch_fps or 'off'}"
            self.mjpeg = (want, Child("--role", "mjpeg", "--url", url))

    def burn(self, on: bool) -> None:
        """The idle-priority burner running, or not."""
        if on and self.burner is None:
            self.burner = Child("--role", "burn")
        elif not on and self.burner is not None:
            self.burner.result()
            self.burner = None

    def prioritise(self, policy: str) -> None:
        """Every thread of the pose path's processes under ``policy``."""
        from pegtwin.util import cpu_priority

        for name, pid in self.pids.items():
            if (name.startswith(("animator", "gateway")) or name == "broker") \
                    and (why := cpu_priority.apply_process(policy, pid)) is not None:
                raise SystemExit(f"capacity: cannot set {name}'s threads to {policy}: {why}")
        if self.args.realtime_viewers and self.viewers is not None:
            self.viewers.prioritise(policy)

    def window(self, n: int, mode: str) -> dict[str, Any]:
        """One measuring window of ``mode`` with ``n`` games; the games are topped up first."""
        assert self.games is not None and self.viewers is not None
        self.games.ensure(n)
        base, _, policy = mode.partition("@")
        rendered = base == "rendered"
        was = self.mjpeg is not None
        self.prioritise(policy or "normal")
        self.render(rendered)
        self.burn(base == "idle_burn")
        if rendered:
            time.sleep(2.0)  # the watch reaches the renderer, which subscribes and draws
        elif was:
            time.sleep(WATCH_TTL_S + 1.0)  # the last watch runs out: the renderer stops drawing
        if self.games.ensure(n):  # a game ended while settling
            self.render(rendered)
            time.sleep(2.0 if rendered else 0.0)
        c0 = {name: cpu_s(pid) for name, pid in self.pids.items()}
        m0 = scrape(self.base)
        time.sleep(0.3)  # the scrape's work on the gateway's loop stays out of the window
        s0, w0, l0 = self.counters.snapshot(), time.monotonic(), load()
        time.sleep(self.args.seconds)
        w1 = time.monotonic()
        s1, l1 = self.counters.snapshot(), load()
        cpu = {name: round(100 * (cpu_s(pid) - c0[name]) / (w1 - w0), 1) for name, pid in self.pids.items()}
        time.sleep(0.3)
        m1 = scrape(self.base)
        return {"games": n, "mode": mode, "span": (w0, w1), "cpu_pct_of_core": cpu,
                "broker_msgs_per_s": SysCounters.rates(s0, s1), "metrics": delta(m0, m1), "load": [l0, l1],
                "streaming": self.viewers.streaming(w0)}

    def close(self) -> tuple[list[bytes], dict[str, Any]]:
        """Stop the services; the captured pose payloads and what the tap saw."""
        self.render(False)
        self.burn(False)
        self.prioritise("normal")
        samples = self.viewers.samples if self.viewers is not None else []
        if self.viewers is not None:
            self.viewers.close()
        tapped = self.tap.result() if self.tap is not None else None
        self.stack.close()
        return samples, tapped or {"poses": [], "frames": []}


def summarise(mode_windows: list[dict[str, Any]], viewers: Viewers, tapped: dict[str, Any],
              mjpeg: list[tuple[float, int]]) -> dict[str, Any]:
    """One mode of one step: spacing, hops, frames and CPU pooled over its windows, and each window's p99."""
    spans = [w["span"] for w in mode_windows]
    seconds = sum(b - a for a, b in spans)
    tap_arrivals: dict[str, list[Arrival]] = defaultdict(list)
    for mono, wall, game, t, frame, ts in tapped["poses"]:
        tap_arrivals[game].append((mono, wall, t, frame, ts))
    metrics: dict[Any, float] = defaultdict(float)
    for w in mode_windows:
        for k, v in w["metrics"].items():
            metrics[k] += v
    viewer = latency(viewers.arrivals, spans)
    hops: dict[str, Any] = {"animator_publish": viewer.get("publish_spacing"),
                            "broker": latency(tap_arrivals, spans).get("latency")}
    for hop, stage in HOP_STAGES.items():
        hops[hop] = histogram_quantiles(metrics, "pegtwin_gateway_pose_latency_seconds", {"stage": stage})
    hops["viewer"] = viewer.get("latency")
    frames_at_broker = [f for f in tapped["frames"] if any(a <= f[0] <= b for a, b in spans)]
    at_client = [f for f in mjpeg if any(a <= f[0] <= b for a, b in spans)]
    dropped = {dict(k[1]).get("where", "?"): int(v) for k, v in metrics.items()
               if k[0] == "pegtwin_gateway_frames_dropped_total" and v}
    replaced = sum(v for k, v in metrics.items()
                   if k[0] == "pegtwin_gateway_viewer_drops_total" and dict(k[1]).get("channel") == "frame")
    cpu: dict[str, float] = defaultdict(float)
    for w in mode_windows:
        for name, pct in w["cpu_pct_of_core"].items():
            cpu[name] += pct / len(mode_windows)
    return {
        "spacing": spacing(viewers.arrivals, spans),
        "windows": [{"p99_ms": spacing(viewers.arrivals, [w["span"]]).get("p99_ms"), "load": w["load"],
                     "streaming": w["streaming"]} for w in mode_windows],
        "hops": hops,
        "frames": {"at_broker_per_s": round(len(frames_at_broker) / seconds, 1),
                   "at_mjpeg_client_per_s": round(len(at_client) / seconds, 1),
                   "mean_kb": round(statistics.mean(f[2] for f in frames_at_broker) / 1024, 1)
                   if frames_at_broker else None,
                   "dropped_by_gateway": dropped, "mjpeg_replaced_unsent": int(replaced)},
        "cpu_pct_of_core": {k: round(v, 1) for k, v in cpu.items()},
        "cpu_total_pct": round(sum(cpu.values()), 1),
        "broker_msgs_per_s": mode_windows[-1]["broker_msgs_per_s"],
    }


def verdict(steps: list[dict[str, Any]], suffix: str = "") -> dict[str, Any]:
    """The targets of each step, for the windows of ``suffix`` (``""`` or ``"@realtime"``)."""
    out: dict[str, Any] = {}
    for step in steps:
        r = step.get("rendered" + suffix, {}).get("spacing", {})
        nr = step.get("no_render" + suffix, {}).get("spacing", {})
        if "p99_ms" not in r or "p99_ms" not in nr:
            continue
        ratio = r["p99_ms"] / nr["p99_ms"] if nr["p99_ms"] > 0 else math.inf
        entry: dict[str, Any] = {"rendered_p99_ms": r["p99_ms"], "no_render_p99_ms": nr["p99_ms"],
                                 "ratio": round(ratio, 2),
                                 "ratio_ok": ratio <= TARGETS["rendered_over_no_render_p99"]}
        burn = step.get("idle_burn" + suffix, {}).get("spacing", {})
        if "p99_ms" in burn:
            entry["idle_burn_p99_ms"] = burn["p99_ms"]
            entry["rendered_over_idle_burn"] = round(r["p99_ms"] / burn["p99_ms"], 2) if burn["p99_ms"] > 0 else None
        if step["games"] == 1:
            entry["p99_ok"] = r["p99_ms"] <= TARGETS["rendered_1_game_p99_ms"]
        out[f"{step['games']}_games"] = entry
    return out


def main() -> int:
    global WATCH_TTL_S
    import importlib

    try:
        limits: Any = importlib.import_module("pegtwin.util.watchlimits")
        parse_max_fps = limits.parse_max_fps
    except ImportError:  # a checkout from before pegtwin.util (PYTHONPATH=<older checkout>/services): its own names
        limits = importlib.import_module("pegtwin.watchlimits")
        parse_max_fps = importlib.import_module("pegtwin.bus.watch").parse_max_fps
    DEFAULT_FRAME_FPS, WATCH_TTL_S = limits.DEFAULT_FRAME_FPS, limits.DEFAULT_WATCH_TTL_S

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", default="1,4,8", help="concurrent games at each step (default 1,4,8)")
    ap.add_argument("--seconds", type=float, default=8.0, help="measuring window (default 8)")
    ap.add_argument("--rounds", type=int, default=2, help="windows of each mode at each step, in turn (default 2)")
    ap.add_argument("--no-render", action="store_true", help="measure only the no_render windows")
    ap.add_argument("--realtime", action="store_true",
                    help="measure every mode again with the pose path at SCHED_FIFO (<mode>@realtime)")
    ap.add_argument("--realtime-viewers", action="store_true",
                    help="in the @realtime windows the viewers' thread runs at SCHED_FIFO too (a client that asks "
                         "for it; on this machine the viewers share the cores the renderer draws on)")
    ap.add_argument("--no-burn", action="store_true", help="leave out the idle_burn windows")
    ap.add_argument("--max-games", type=int, default=8, help="never more games than this (default 8)")
    ap.add_argument("--score", type=int, default=1, help="target pegs left of each game (default 1: 31 moves)")
    ap.add_argument("--watch-fps", default=f"{DEFAULT_FRAME_FPS:g}",
                    help=f"frame-rate cap of the MJPEG stream's watch, or off (default {DEFAULT_FRAME_FPS:g}, the "
                         "gateway's)")
    ap.add_argument("--log-dir", default=None, help="keep each service's log here (default: none)")
    ap.add_argument("--role", choices=("tap", "mjpeg", "burn"), help=argparse.SUPPRESS)
    ap.add_argument("--port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--url", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role == "tap":
        role_tap("127.0.0.1", args.port)
        return 0
    if args.role == "mjpeg":
        role_mjpeg(args.url)
        return 0
    if args.role == "burn":
        role_burn()
        return 0
    try:
        watch_fps = parse_max_fps(args.watch_fps)
    except ValueError as exc:
        print(f"capacity: --watch-fps {exc}", file=sys.stderr)
        return 2
    try:
        steps = sorted({min(int(s), args.max_games) for s in args.steps.split(",") if s.strip()})
    except ValueError:
        print(f"capacity: --steps must be comma-separated game counts, not {args.steps!r}", file=sys.stderr)
        return 2
    modes: tuple[str, ...] = ("no_render",) if args.no_render else ("no_render", "rendered")
    if not args.no_burn:
        modes += ("idle_burn",)
    if args.realtime:
        modes += tuple(f"{m}@realtime" for m in modes)
    run = Run(args, watch_fps)
    import pegtwin

    result: dict[str, Any] = {"bench": "capacity", "targets": TARGETS, "cores": os.cpu_count(), "load_start": load(),
                              "watch_fps": watch_fps, "seconds": args.seconds, "rounds": args.rounds,
                              "code": str(Path(pegtwin.__file__).parents[1]),
                              "render_priority": os.environ.get("PEGTWIN_RENDER_PRIORITY", "default"),
                              "realtime_viewers": args.realtime_viewers}
    windows: list[dict[str, Any]] = []
    try:
        result["stack_up_s"] = round(run.start(), 1)
        for n in steps:
            for _round in range(args.rounds):
                for mode in modes:
                    w = run.window(n, mode)
                    windows.append(w)
                    print(json.dumps({"games": n, "mode": mode, "load": w["load"], "cpu": w["cpu_pct_of_core"]}),
                          file=sys.stderr, flush=True)
                    if mode == "rendered" and "memory" not in result:
                        result["memory"] = {name: memory_mb(pid) for name, pid in run.pids.items()}
                        result["memory_total_mb"] = {k: round(sum(m[k] for m in result["memory"].values()), 1)
                                                     for k in ("pss", "rss", "uss")}
    finally:
        samples, tapped = run.close()
    assert run.viewers is not None
    rows = []
    for n in steps:
        row: dict[str, Any] = {"games": n}
        for mode in modes:
            mine = [w for w in windows if w["games"] == n and w["mode"] == mode]
            if mine:
                row[mode] = summarise(mine, run.viewers, tapped, run.mjpeg_frames)
        rows.append(row)
    result["steps"] = rows
    result["verdict"] = verdict(rows)
    if args.realtime:
        result["verdict_realtime"] = verdict(rows, "@realtime")
    result["most_games_p99_under_5ms"] = max((r["games"] for r in rows
                                              if r.get("rendered" if not args.no_render else "no_render", {})
                                              .get("spacing", {}).get("ok")), default=0)
    try:
        if samples:
            result["raw_paho"] = [raw_paho("127.0.0.1", run.broker.port, samples, n, args.seconds) for n in steps]
            result["pose_payload_bytes"] = round(statistics.mean(len(s) for s in samples))
        result["load_end"] = load()
    finally:
        run.counters.close()
        run.broker.close()
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
