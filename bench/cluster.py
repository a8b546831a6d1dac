"""pegtwin on the 3-node NATS cluster of deploy/nats/, beside one mosquitto and raw paho, and the claim churn.

Prints one JSON object, every figure beside its baseline from the same run, with the load average.

- ``spacing``: realtime 60 FPS games streamed by one animator process, each read by a viewer (a paho subscriber
  that times every pose's arrival); for each pair of consecutive poses, how far the gap between their arrivals
  strays from the gap between their timestamps: p50/p99/max ms at each step of concurrent games (as
  bench/capacity.py measures it), for
  - ``cluster``: the animator connected to n3 (its bursts leave through n1), the viewer to n2, so every pose
    crosses a route between nodes;
  - ``mosquitto``: the same animator and viewer on one private mosquitto;
  - ``raw_paho_cluster``: plain paho relaying captured pose payloads at 60 FPS, n1 to n2, through the same cluster.
  The bench plays the planner: it publishes each game's plan (a random legal game to its dead end, 2 to 3 minutes
  long), so the games outlast every step.
  ``most_games_p99_under_5ms``: per setup, the most concurrent games whose p99 stayed under 5 ms.
- ``suback_ms``: how long NATS takes to grant a QoS 1 subscription (a JetStream consumer) with one replica in
  memory, three in memory and three on file (the configs' ``consumer_replicas``/``consumer_memory_storage``);
  ``consumer_survives_its_node``: a persistent QoS 1 subscriber on a surviving node, then the node leading its
  consumer killed: whether the messages published after the kill still reach it (within 40 s).
- ``claims``: the same realtime game (score 26) through solver, planner and animator processes on one mosquitto,
  ``before`` (a checkout of ``--base``, the code before claims were cut down) and ``after`` (this tree):
  retained writes per game-second (and per channel) at a subscriber that sees retain flags as published; then a
  ``--kills`` more games, each with its animator killed with SIGKILL mid-game and restarted under its name:
  ``takeover_s`` (kill to the restarted animator's first pose), and whether the resume is exact to the last
  completed move (the claim the restart read covers the last move released before the kill; frames sent twice;
  releases lost or repeated, against the solution's moves).

    python bench/cluster.py [--steps 1,2,4,8,12,16] [--seconds 6] [--base main]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import statistics
import sys
import threading
import time
import uuid
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgpack

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.natscluster: the cluster of deploy/nats/ on free ports
sys.path.insert(0, str(ROOT / "bench"))  # capacity.spacing: the same measure as bench/capacity.py

from tests.natscluster import NatsCluster  # noqa: E402

import worktree  # noqa: E402
from capacity import TARGETS, spacing  # noqa: E402

FPS = 60
Arrivals = dict[str, list[tuple[float, float, float, int, float]]]  # capacity.Arrival: monotonic, wall, t, frame, ts


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def raw_client(client_id: str) -> Any:
    import socket

    import paho.mqtt.client as mqtt
    from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

    def nodelay(client: Any, userdata: Any, sock: Any) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    c = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=client_id, protocol=MQTTProtocolVersion.MQTTv311)
    c.on_socket_open = nodelay
    return c


class Viewer:
    """A plain paho subscriber to every game's poses: arrival time, ``t`` and frame of each."""

    def __init__(self, host: str, port: int, topic: str = "pegtwin/v1/games/+/pose") -> None:
        self.arrivals: Arrivals = defaultdict(list)
        self.samples: list[bytes] = []
        self.client = raw_client(f"bench-viewer-{uuid.uuid4().hex[:6]}")
        subscribed = threading.Event()
        self.client.on_message = self._on
        self.client.on_subscribe = lambda *a: subscribed.set()
        self.client.on_connect = lambda c, *a: c.subscribe(topic, qos=0)
        self.client.connect(host, port)
        self.client.loop_start()
        if not subscribed.wait(30):
            raise RuntimeError(f"the viewer could not subscribe on {host}:{port}")

    def _on(self, client: Any, userdata: Any, msg: Any) -> None:
        now = time.monotonic()
        game = msg.topic.split("/")[3]
        if msg.topic.startswith("bench/"):  # raw paho: the frame rides in 4 trailing bytes
            frame = int.from_bytes(msg.payload[-4:], "little")
            self.arrivals[game].append((now, time.time(), frame / FPS, frame, 0.0))
            return
        body = msgpack.unpackb(msg.payload)
        self.arrivals[game].append((now, time.time(), float(body["t"]), int(body["frame"]), float(body.get("ts", 0.0))))
        if len(self.samples) < 240:
            self.samples.append(bytes(msg.payload))

    def streaming(self, since: float) -> int:
        return sum(1 for items in list(self.arrivals.values()) if items and items[-1][0] >= since)

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def plans(count: int) -> Iterator[list[Any]]:
    """Long realtime plans: random legal games to their dead end (the bench is the planner)."""
    from pegtwin.boards import load_board
    from pegtwin.planner.plan import plan_game, random_game

    board = load_board()
    for seed in range(count):
        yield plan_game("g", random_game(100 + seed, board=board), board=board)


def stream_steps(broker_urls: str, viewer_at: tuple[str, int], steps: list[int], seconds: float,
                 env: dict[str, str]) -> tuple[list[dict[str, Any]], list[bytes]]:
    """One animator process on ``broker_urls``; games added step by step; the viewer's spacing at each step."""
    from pegtwin.bus import Bus
    from pegtwin.contracts import topics as t
    from pegtwin.runtime.stack import Stack

    stack = Stack(broker_urls, (), quiet=True).start()
    stack.launch("animator", "animator-0", [sys.executable, "-m", "pegtwin", "animator", "--broker", broker_urls,
                                            "--instance", "animator-0"], env)
    viewer = Viewer(*viewer_at)
    feeder = Bus(broker_urls.split(",")[-1], "planner", f"bench-planner-{uuid.uuid4().hex[:6]}", announce=False)
    feeder.start(timeout=60)
    rows: list[dict[str, Any]] = []
    try:
        _wait(lambda: _online(broker_urls, "animator-0"), 120, "the animator to come online")
        all_plans = plans(max(steps))
        running: list[str] = []
        for n in steps:
            while len(running) < n:
                gid = f"b{len(running)}-{uuid.uuid4().hex[:6]}"
                for seg in next(all_plans):
                    feeder.publish(t.game(gid, "plan"), seg.model_copy(update={"game_id": gid}))
                running.append(gid)
            _wait(lambda: viewer.streaming(time.monotonic() - 0.5) >= len(running), 60, f"{n} games streaming")
            time.sleep(1.0)  # new games' first poses settle; the window starts after
            w0 = time.monotonic()
            time.sleep(seconds)
            rows.append({"games": n, "streaming": viewer.streaming(w0), "load": load(),
                         "spacing": spacing(viewer.arrivals, [(w0, w0 + seconds)])})
    finally:
        feeder.close()
        viewer.close()
        stack.close()
    return rows, viewer.samples


def raw_steps(pub_at: tuple[str, int], sub_at: tuple[str, int], payloads: list[bytes], steps: list[int],
              seconds: float) -> list[dict[str, Any]]:
    """Plain paho through the same cluster: one publisher, the viewer, ``n`` streams of captured poses at 60 FPS."""
    viewer = Viewer(*sub_at, topic="bench/raw/+/pose")
    pub = raw_client(f"bench-raw-pub-{uuid.uuid4().hex[:6]}")
    pub.connect(*pub_at)
    pub.loop_start()
    rows = []
    try:
        for n in steps:
            viewer.arrivals.clear()
            start = time.monotonic()
            frame = 0
            while time.monotonic() - start < seconds + 1.0:
                for k in range(n):
                    pub.publish(f"bench/raw/{k}/pose", payloads[frame % len(payloads)] + frame.to_bytes(4, "little"))
                frame += 1
                delay = start + frame / FPS - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            rows.append({"games": n, "load": load(), "spacing": spacing(viewer.arrivals,
                                                                          [(start + 1.0, start + 1.0 + seconds)])})
    finally:
        pub.loop_stop()
        pub.disconnect()
        viewer.close()
    return rows


def most_under_5ms(rows: list[dict[str, Any]]) -> int:
    return max((r["games"] for r in rows if r["spacing"].get("ok")), default=0)


def _online(urls: str, instance: str) -> bool:
    """Whether ``instance`` has said online (its retained status)."""
    from pegtwin.bus import Bus
    from pegtwin.contracts import ServiceStatus
    from pegtwin.contracts import topics as t

    got: list[ServiceStatus] = []
    bus = Bus(urls, "gateway", f"bench-probe-{uuid.uuid4().hex[:6]}", announce=False)
    bus.subscribe(t.service_status("+", instance), lambda tp, m: got.append(m), ServiceStatus)
    bus.start(timeout=30)
    deadline = time.monotonic() + 2
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    bus.close()
    return any(m.state == "online" for m in got)


def _wait(pred: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.2)


# --- NATS consumers ---------------------------------------------------------------------------------------------

def suback_ms(replicas: int, memory: bool, count: int = 12) -> dict[str, Any]:
    with NatsCluster(consumer_replicas=replicas, consumer_memory=memory) as cluster:
        client = raw_client(f"bench-suback-{uuid.uuid4().hex[:6]}")
        acks: dict[int, float] = {}
        client.on_subscribe = lambda c, u, mid, codes, p: acks.__setitem__(mid, time.monotonic())
        client.connect("127.0.0.1", cluster.ports["n1"]["MQTT"])
        client.loop_start()
        _wait(client.is_connected, 30, "the SUBACK client to connect")
        times = []
        for i in range(count):
            began = time.monotonic()
            _, mid = client.subscribe(f"bench/suback/{i}/+", qos=1)
            _wait(lambda mid=mid: mid in acks, 30, "a SUBACK")
            times.append((acks[mid] - began) * 1000.0)
        client.loop_stop()
        client.disconnect()
    return {"replicas": replicas, "memory": memory, "median_ms": round(statistics.median(times), 1),
            "max_ms": round(max(times), 1), "load": load()}


def consumer_survives(replicas: int, memory: bool, tries: int = 8) -> dict[str, Any]:
    """Kill the node leading a QoS 1 subscriber's consumer, the subscriber connected to another node: does it
    still get what is published after?"""
    from pegtwin.bus import Bus

    with NatsCluster(consumer_replicas=replicas, consumer_memory=memory) as cluster:
        got: list[int] = []
        sub = Bus(cluster.url("n1"), "gateway", f"bench-cons-{uuid.uuid4().hex[:6]}", announce=False,
                  persistent=True)
        sub.start(timeout=30)
        topic, leader = "", None
        for _ in range(tries):  # a consumer of one replica may land on the subscriber's own node: another one
            topic = f"bench/consumer/{uuid.uuid4().hex[:6]}"
            sub.subscribe_raw(topic, lambda tp, payload: got.append(int(payload)), qos=1)
            _wait(lambda tp=topic: tp.replace("/", ".") in "".join(_consumer_leaders(cluster)), 30, "the consumer")
            leader = next(v for k, v in _consumer_leaders(cluster).items() if k.endswith(topic.replace("/", ".")))
            if leader != "n1":
                break
            sub.unsubscribe(topic)
        victim = leader if leader not in (None, "n1") else "n2"
        pub = Bus(cluster.urls(next(n for n in ("n3", "n2") if n != victim)), "solver",
                  f"bench-cpub-{uuid.uuid4().hex[:6]}", announce=False, persistent=True)
        pub.start(timeout=30)
        pub.publish_raw(topic, b"0", qos=1)
        _wait(lambda: 0 in got, 30, "the first message")
        cluster.kill(victim)
        killed = time.monotonic()
        for i in range(1, 21):
            pub.publish_raw(topic, str(i).encode(), qos=1)
            time.sleep(0.1)
        deadline = time.monotonic() + 40
        while len(set(got)) < 21 and time.monotonic() < deadline:
            time.sleep(0.2)
        back = time.monotonic() - killed if len(set(got)) == 21 else None
        pub.close()
        sub.close()
    return {"replicas": replicas, "memory": memory, "consumer_leader": leader, "killed": victim,
            "after_kill_received": len(set(got) - {0}), "of": 20,
            "all_in_s": None if back is None else round(back, 1), "load": load()}


def _consumer_leaders(cluster: NatsCluster) -> dict[str, str]:
    """Filter subject -> leading node of each consumer of the QoS 1 message stream (each node lists its own)."""
    import urllib.request

    out: dict[str, str] = {}
    for node in cluster.procs:
        url = (f"http://127.0.0.1:{cluster.ports[node]['HTTP']}/jsz?accounts=true&streams=true&consumers=true"
               "&config=true")
        with urllib.request.urlopen(url, timeout=5) as r:
            data = json.load(r)
        for acc in data.get("account_details", []):
            for st in acc.get("stream_detail", []):
                for cd in st.get("consumer_detail") or () if st["name"] == "$MQTT_msgs" else ():
                    leader = cd.get("cluster", {}).get("leader")
                    if leader:  # every replica lists the consumer; only the leader's entry need name it
                        out[cd.get("config", {}).get("filter_subject", cd["name"])] = leader
    return out


# --- claims: retained writes, takeover, resume -----------------------------------------------------------------

class RetainedLog:
    """An MQTT 5 subscriber with retain-as-published: every retained write, with its topic, as the broker got it."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as mqtt
        from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion
        from paho.mqtt.subscribeoptions import SubscribeOptions

        self.writes: list[tuple[float, str, bytes]] = []
        self.poses: list[tuple[float, str, dict[str, Any]]] = []
        self.client = mqtt.Client(CallbackAPIVersion.VERSION2, client_id=f"bench-retained-{uuid.uuid4().hex[:6]}",
                                  protocol=MQTTProtocolVersion.MQTTv5)
        ready = threading.Event()
        self.client.on_message = self._on
        self.client.on_subscribe = lambda *a: ready.set()
        self.client.on_connect = lambda c, *a: c.subscribe("pegtwin/#", options=SubscribeOptions(
            qos=1, retainAsPublished=True))
        self.client.connect("127.0.0.1", port)
        self.client.loop_start()
        ready.wait(10)

    def _on(self, client: Any, userdata: Any, msg: Any) -> None:
        now = time.monotonic()
        if msg.retain:
            self.writes.append((now, msg.topic, bytes(msg.payload)))
        if msg.topic.endswith("/pose"):
            self.poses.append((now, msg.topic.split("/")[3], msgpack.unpackb(msg.payload)))

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


def claims_run(tree: Path, label: str, kills: int) -> dict[str, Any]:
    """One game through solver, planner and animator of ``tree`` on a private mosquitto; then a killed animator."""
    from pegtwin.bus import Bus
    from pegtwin.contracts import GameRequest
    from pegtwin.contracts import topics as t
    from pegtwin.runtime.broker import MosquittoBroker
    from pegtwin.runtime.stack import Stack

    broker = MosquittoBroker(persistence=False)
    broker.start()
    env = dict(os.environ, PYTHONPATH=str(tree / "services"))
    stack = Stack(broker.url, (), quiet=True).start()
    for service in ("solver", "planner", "animator"):
        stack.launch(service, f"{service}-0", [sys.executable, "-m", "pegtwin", service, "--broker", broker.url,
                                               "--instance", f"{service}-0"], env)
    log = RetainedLog(broker.port)
    client = Bus(broker.url, "gateway", f"bench-client-{uuid.uuid4().hex[:6]}", announce=False)
    client.start()
    out: dict[str, Any] = {"tree": label}
    try:
        for service in ("solver", "planner", "animator"):
            _wait(lambda s=service: _online(broker.url, f"{s}-0"), 120, f"{service} online")
        # 1. one game, undisturbed: its retained writes per game-second
        gid = f"claims-{uuid.uuid4().hex[:6]}"
        asked = time.monotonic()
        client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=26, realtime=True, fps=FPS))
        _wait(lambda: any(g == gid and p.get("last") for _, g, p in log.poses), 180, "the game's last pose")
        done = max(at for at, g, _ in log.poses if g == gid)
        game_s = done - min(at for at, g, _ in log.poses if g == gid)
        time.sleep(1.0)  # the claims' clearing and the last statuses come in
        mine = [(at, topic) for at, topic, _ in log.writes if f"/{gid}" in topic and at >= asked]
        per_channel = Counter(_channel(topic) for _, topic in mine)
        out["game_s"] = round(game_s, 1)
        out["retained_writes"] = len(mine)
        out["retained_writes_per_game_s"] = round(len(mine) / game_s, 2)
        out["per_channel"] = dict(sorted(per_channel.items()))
        out["claims_by_service"] = dict(Counter(topic.split("/")[3] for _, topic in mine if "/claims/" in topic))
        # 2. the animator killed mid-game, in each of ``kills`` games: takeover time and the resume
        out["takeover"] = [_takeover(stack, client, log) for _ in range(kills)]
        out["takeover_s_median"] = statistics.median(k["takeover_s"] for k in out["takeover"])
    finally:
        client.close()
        log.close()
        stack.close()
        broker.close()
    out["load"] = load()
    return out


def _takeover(stack: Any, client: Any, log: RetainedLog) -> dict[str, Any]:
    """A realtime game whose animator is killed with SIGKILL 2.5 s after its second move; the supervisor restarts
    it under its name and it resumes from its claim."""
    from pegtwin.contracts import GameClaim, GameRequest, decode
    from pegtwin.contracts import topics as t

    gid = f"takeover-{uuid.uuid4().hex[:6]}"
    client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=26, realtime=True, fps=FPS))
    _wait(lambda: _releases(log, gid) >= 2, 120, "two moves of the game")
    time.sleep(2.5)  # well inside the next move: the resume must go back to the last one released
    claims = [payload for _, topic, payload in log.writes if topic == t.claim(gid, "animator") and payload]
    claim = decode(claims[-1], GameClaim)
    poses_before = [p for _, g, p in log.poses if g == gid]
    pid = stack.pid("animator-0")
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    killed, killed_wall = time.monotonic(), time.time()
    last_release = max(p["frame"] for p in poses_before if any(e.get("kind") == "release"
                                                                for e in p.get("events") or ()))
    # the restarted process's first pose: stamped after the kill (poses in flight at the kill come in too)
    _wait(lambda: any(g == gid and p["ts"] > killed_wall for _, g, p in log.poses), 120, "poses after the kill")
    back = min(at for at, g, p in log.poses if g == gid and p["ts"] > killed_wall)
    _wait(lambda: any(g == gid and p.get("last") for _, g, p in log.poses), 180, "the game's end")
    poses = [p for _, g, p in log.poses if g == gid]
    frames = Counter(p["frame"] for p in poses)
    releases = [(e["peg"], e["cell"]) for p in poses for e in p.get("events") or () if e.get("kind") == "release"]
    return {
        "takeover_s": round(back - killed, 2),
        "claim_progress_at_kill": claim.progress, "last_release_before_kill": last_release,
        "claim_covers_last_move": claim.progress is not None and claim.progress >= last_release,
        "claim_age_at_kill_s": round(killed_wall - claim.ts, 2),
        "frames_sent_twice": sum(1 for c in frames.values() if c > 1),
        "releases": len(releases), "releases_repeated": len(releases) - len(set(releases)),
        "moves": len(_solution_moves(log, gid)),
    }


def _channel(topic: str) -> str:
    parts = topic.split("/")
    return "claims/" + parts[3] if parts[2] == "claims" else parts[-1]


def _releases(log: RetainedLog, gid: str) -> int:
    return sum(1 for _, g, p in log.poses if g == gid for e in p.get("events") or () if e.get("kind") == "release")


def _solution_moves(log: RetainedLog, gid: str) -> list[Any]:
    for _, topic, payload in reversed(log.writes):
        if topic.endswith(f"/{gid}/solution") and payload:
            moves: list[Any] = msgpack.unpackb(payload)["moves"]
            return moves
    return []


def checkout(ref: str) -> contextlib.AbstractContextManager[Path]:
    """A worktree of ``ref``: the code before this change, run beside it."""
    return worktree.checkout(ref, prefix="pegtwin-cluster-base-")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", default="1,2,4,8,12,16", help="concurrent games at each step (default 1,2,4,8,12,16)")
    ap.add_argument("--seconds", type=float, default=6.0, help="measuring window of each step (default 6)")
    ap.add_argument("--base", default="main", help="git ref of the code before the claim change (default main)")
    ap.add_argument("--kills", type=int, default=2, help="games whose animator is killed, per tree (default 2)")
    ap.add_argument("--only", default="spacing,consumers,claims", help="parts to run (default all)")
    args = ap.parse_args()
    try:
        steps = sorted({int(s) for s in args.steps.split(",") if s.strip()})
    except ValueError:
        print(f"cluster: --steps must be comma-separated game counts, not {args.steps!r}", file=sys.stderr)
        return 2
    parts = set(args.only.split(","))
    from pegtwin.runtime.broker import MosquittoBroker

    result: dict[str, Any] = {"load_at_start": load(), "cpus": os.cpu_count(), "target_p99_ms": TARGETS[
        "spacing_p99_ms"]}
    env = dict(os.environ)
    if "spacing" in parts:
        with NatsCluster() as cluster:
            n1, n2 = (("127.0.0.1", cluster.ports[n]["MQTT"]) for n in ("n1", "n2"))
            cluster_rows, samples = stream_steps(cluster.urls("n3"), n2, steps, args.seconds, env)
            raw_rows = raw_steps(n1, n2, samples or [b"\x00" * 600], steps, args.seconds)
        broker = MosquittoBroker(persistence=False)
        broker.start()
        try:
            mosquitto_rows, _ = stream_steps(broker.url, ("127.0.0.1", broker.port), steps, args.seconds, env)
        finally:
            broker.close()
        result["spacing"] = {"cluster": cluster_rows, "mosquitto": mosquitto_rows, "raw_paho_cluster": raw_rows}
        result["most_games_p99_under_5ms"] = {k: most_under_5ms(v) for k, v in result["spacing"].items()}
    if "consumers" in parts:
        settings = ((1, True), (3, True), (3, False))
        result["suback_ms"] = [suback_ms(r, m) for r, m in settings]
        result["consumer_survives_its_node"] = [consumer_survives(r, m) for r, m in ((1, True), (3, False))]
    if "claims" in parts:
        with checkout(args.base) as base:
            result["claims"] = {"before": claims_run(base, args.base, args.kills),
                                "after": claims_run(ROOT, "this tree", args.kills)}
    result["load_at_end"] = load()
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
