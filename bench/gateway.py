"""Gateway fan-out: bus to browser latency and the gateway's CPU, beside a raw paho subscriber in the same run.

Prints one JSON object:
- setup: games, pose rate, viewers per game, seconds, pose payload bytes.
- baseline_paho: publish-to-receive latency (ms, p50/p99) of a raw paho subscriber on the same topics:
  the broker hop alone, the floor any relay sits on.
- gateway: publish-to-WebSocket-receive latency (ms, p50/p99) seen by the viewers of a `pegtwin gateway`
  process on the same broker, messages delivered vs expected, and the gateway's CPU seconds per 1000
  messages relayed (from /proc, user + system).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import threading
import time
import urllib.request
from typing import Any

import aiohttp
import numpy as np
import paho.mqtt.client as mqtt
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from pegtwin.bus import Bus
from pegtwin.contracts import Pose, decode, encode
from pegtwin.contracts import topics as t
from pegtwin.kinematics import pack_rotations
from pegtwin.runtime.broker import MosquittoBroker, free_port, wait_port

JOINTS = 21


def pctl(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q * 100)) if xs else float("nan")


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def pose(game_id: str, frame: int, fps: int) -> Pose:
    local = np.tile([0.0, 0.0, 0.0, 1.0], (JOINTS, 1))
    return Pose(game_id=game_id, frame=frame, t=frame / fps, seq=1, state="RunForward", speed=1.0, throw=False,
                dance=0, root_pos=(0.1 * frame, 0.9, 0.0), root_rot=(0.0, 0.0, 0.0, 1.0),
                rotations=pack_rotations(local))


def publish(url: str, games: list[str], fps: int, seconds: float, stop: threading.Event) -> int:
    bus = Bus(url, service="animator", instance="bench-pub", announce=False)
    bus.start()
    n = 0
    t0 = time.monotonic()
    for frame in range(int(fps * seconds)):
        delay = t0 + frame / fps - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        for g in games:
            bus.publish(t.game(g, "pose"), pose(g, frame, fps))  # ts stamped now: the latency clock
            n += 1
    time.sleep(0.5)
    bus.close()
    stop.set()
    return n


def paho_subscriber(url_port: int, out: list[float], ready: threading.Event) -> mqtt.Client:
    c = mqtt.Client(callback_api_version=CallbackAPIVersion.VERSION2, protocol=MQTTProtocolVersion.MQTTv5)

    def on_message(_c: Any, _u: Any, msg: mqtt.MQTTMessage) -> None:
        now = time.time()
        out.append((now - decode(bytes(msg.payload), Pose).ts) * 1000)

    def on_connect(cl: mqtt.Client, *_: Any) -> None:
        cl.subscribe(t.game_filter("pose"), qos=0)
        ready.set()

    c.on_message = on_message
    c.on_connect = on_connect
    c.connect("127.0.0.1", url_port)
    c.loop_start()
    return c


async def viewers(base: str, games: list[str], per_game: int, stop: threading.Event,
                  out: list[float], connected: threading.Event) -> None:
    async with aiohttp.ClientSession() as session:
        sockets = [await session.ws_connect(f"{base}/ws/games/{g}?channels=pose") for g in games
                   for _ in range(per_game)]
        connected.set()

        async def read(ws: aiohttp.ClientWebSocketResponse) -> None:
            while not stop.is_set():
                try:
                    msg = await ws.receive(timeout=0.5)
                except TimeoutError:
                    continue
                if msg.type != aiohttp.WSMsgType.BINARY:
                    return
                out.append((time.time() - decode(msg.data, Pose).ts) * 1000)

        await asyncio.gather(*(read(ws) for ws in sockets))
        for ws in sockets:
            await ws.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, default=4)
    ap.add_argument("--viewers", type=int, default=2, help="WebSocket viewers per game")
    ap.add_argument("--fps", type=int, default=60)
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args()
    games = [f"bench-{i}" for i in range(a.games)]
    broker = MosquittoBroker(persistence=False)
    url = broker.start()
    port = free_port()
    gw = subprocess.Popen([sys.executable, "-m", "pegtwin", "gateway", "--broker", url, "--port", str(port),
                           "--log-level", "WARNING"])
    try:
        assert wait_port("127.0.0.1", port, 20), "gateway did not start"
        base = f"http://127.0.0.1:{port}"
        for _ in range(100):
            try:
                if urllib.request.urlopen(base + "/healthz", timeout=1).status == 200:
                    break
            except OSError:
                time.sleep(0.1)
        raw: list[float] = []
        via_gw: list[float] = []
        ready, connected, stop = threading.Event(), threading.Event(), threading.Event()
        sub = paho_subscriber(broker.port, raw, ready)
        ready.wait(5)
        th = threading.Thread(target=lambda: asyncio.run(viewers(base, games, a.viewers, stop, via_gw, connected)))
        th.start()
        connected.wait(10)
        cpu0 = cpu_seconds(gw.pid)
        sent = publish(url, games, a.fps, a.seconds, stop)
        cpu1 = cpu_seconds(gw.pid)
        th.join(10)
        sub.loop_stop()
        sub.disconnect()
        relayed = sent * a.viewers
        print(json.dumps({
            "setup": {"games": a.games, "fps": a.fps, "viewers_per_game": a.viewers, "seconds": a.seconds,
                      "pose_bytes": len(encode(pose("bench-0", 0, a.fps)))},
            "baseline_paho": {"received": len(raw), "expected": sent, "p50_ms": round(pctl(raw, 0.5), 3),
                              "p99_ms": round(pctl(raw, 0.99), 3)},
            "gateway": {"received": len(via_gw), "expected": relayed, "p50_ms": round(pctl(via_gw, 0.5), 3),
                        "p99_ms": round(pctl(via_gw, 0.99), 3),
                        "cpu_s_per_1000_relayed": round((cpu1 - cpu0) / max(1, relayed) * 1000, 4)},
        }))
    finally:
        gw.terminate()
        gw.wait(10)
        broker.close()


if __name__ == "__main__":
    main()
