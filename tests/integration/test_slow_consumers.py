"""Slow consumers: a subscriber that reads slowly stalls no producer and grows no memory without bound.

Two real slow readers run as processes beside the real services while one realtime and three
as-fast-as-possible games stream: a pegtwin Bus whose handler is slower than the pose stream
(its bounded queue drops stale poses, counted, and never a move), and a raw MQTT client that
reads its socket at a trickle (the broker's per-client queue, ``max_queued_messages``, bounds what
waits for it).  A well-behaved collector meanwhile sees the realtime game on time.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import GameRequest, Move, Pose
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import Stack

from .busutil import Collector, wait_online

pytestmark = [pytest.mark.integration, pytest.mark.slow]
CORE = ("solver", "planner", "animator")
BROKER_QUEUE = 5000  # mosquitto's max_queued_messages for this test's broker
READER_QUEUE = 64  # the slow Bus's dispatch queue
MIB = 1024 * 1024

# A pegtwin Bus with a handler 10 ms a pose (the stream of 4 games is far faster); stats on stdin EOF.
SLOW_BUS = """
import json, sys, time, resource
from pegtwin.bus import Bus
from pegtwin.contracts import Move, Pose
from pegtwin.contracts import topics as t
url, name, queue = sys.argv[1], sys.argv[2], int(sys.argv[3])
bus = Bus(url, "gateway", name, announce=False, queue_size=queue)
moves, poses = [], [0]
def on_pose(topic, pose):
    poses[0] += 1
    time.sleep(0.010)  # the slow consumer under test: paces the handler, nothing waits on it
def on_move(topic, move):
    moves.append([move.game_id, move.seq])
bus.subscribe(t.game_filter("pose"), on_pose, Pose)
bus.subscribe(t.game_filter("moves"), on_move, Move)
bus.start()
print("ready", flush=True)
sys.stdin.read()
deadline = time.monotonic() + 30
while bus._queue.qsize() and time.monotonic() < deadline:  # let the queued moves through
    time.sleep(0.1)
print(json.dumps({"moves": moves, "poses": poses[0], "dropped": bus.stats.dropped,
                  "received": bus.stats.received,
                  "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}), flush=True)
bus.close()
"""

# A raw MQTT 3.1.1 client with a small socket buffer that reads 2 KiB every 50 ms (about 27 poses/s).
TRICKLE = """
import json, socket, struct, sys, time
host, port = sys.argv[1], int(sys.argv[2])
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8192)
s.connect((host, port))
cid = b"trickle-" + sys.argv[3].encode()
body = b"\\x00\\x04MQTT\\x04\\x02\\x00\\x3c" + struct.pack(">H", len(cid)) + cid
s.sendall(bytes([0x10, len(body)]) + body)
assert s.recv(4)[:2] == b"\\x20\\x02"
topic = sys.argv[4].encode()
sub = struct.pack(">H", 1) + struct.pack(">H", len(topic)) + topic + b"\\x00"
s.sendall(bytes([0x82, len(sub)]) + sub)
s.recv(5)
print("ready", flush=True)
s.setblocking(False)
got = 0
deadline = time.monotonic() + float(sys.argv[5])
while time.monotonic() < deadline:
    try:
        got += len(s.recv(2048))
    except BlockingIOError:
        pass
    time.sleep(0.05)  # the trickle under test: a reader this slow is what the broker must survive
print(json.dumps({"bytes": got}), flush=True)
"""


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


class _Sampler(threading.Thread):
    """Peak RSS of some processes, sampled every 0.2 s."""

    def __init__(self, pids: dict[str, int]) -> None:
        super().__init__(daemon=True)
        self.pids = pids
        self.first = {k: _rss_mb(p) for k, p in pids.items()}
        self.peak = dict(self.first)
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.wait(0.2):
            for k, p in self.pids.items():
                with contextlib.suppress(OSError):  # the process is gone
                    self.peak[k] = max(self.peak[k], _rss_mb(p))

    def stop(self) -> dict[str, float]:
        self._halt.set()
        self.join(2)
        return {k: round(self.peak[k] - self.first[k], 1) for k in self.pids}


def _spawn(code: str, *args: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, "-c", code, *args], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    return proc


def _result(proc: subprocess.Popen[str], timeout: float) -> dict[str, Any]:
    out, _ = proc.communicate("", timeout=timeout)  # EOF on stdin: report and exit
    return json.loads(out.strip().splitlines()[-1])  # type: ignore[no-any-return]


def test_slow_readers_stall_no_producer_and_lose_no_move() -> None:
    run = uuid.uuid4().hex[:6]
    realtime = f"slow-rt-{run}"
    fast = [f"slow-fast-{run}-{i}" for i in range(3)]
    games = [realtime, *fast]
    broker = MosquittoBroker(persistence=False, extra_conf=f"max_queued_messages {BROKER_QUEUE}\n")
    url = broker.start()
    since = time.time()
    readers: list[subprocess.Popen[str]] = []
    try:
        with Stack(url, CORE, quiet=True, log_dir=os.environ.get("PEGTWIN_TEST_LOGS")) as stack:
            sink = Collector(url, t.game_filter("pose"), t.game_filter("moves"))
            wait_online(url, dict.fromkeys(CORE, 1), since)
            slow_bus = _spawn(SLOW_BUS, url, f"slow-{run}", str(READER_QUEUE))
            trickle = _spawn(TRICKLE, broker.host, str(broker.port), run, t.game_filter("pose"), "600")
            readers += [slow_bus, trickle]
            animator = stack.pid("animator-0")
            assert animator is not None and broker.proc is not None
            sampler = _Sampler({"animator": animator, "broker": broker.proc.pid, "slow_bus": slow_bus.pid})
            sampler.start()
            client = Bus(url, "gateway", f"slow-client-{run}", announce=False)
            client.start()
            client.publish(t.REQUESTS_GAME, GameRequest(game_id=realtime, score=26, realtime=True, fps=60))
            for gid in fast:
                client.publish(t.REQUESTS_GAME, GameRequest(game_id=gid, score=26, realtime=False, fps=60))
            client.close()

            def all_done(items: list[tuple[str, Any]]) -> bool:
                return {m.game_id for _, m in items if isinstance(m, Pose) and m.last} >= set(games)

            if not sink.wait_for(all_done, 180):
                seen = {g: sorted(m.frame for m in sink.of(Pose) if m.game_id == g) for g in games}
                pytest.fail("not every game finished while slow readers were attached: " + ", ".join(
                    f"{g}: {len(f)} poses, last frame {f[-1] if f else None}" for g, f in seen.items()))
            growth = sampler.stop()
            reader = _result(slow_bus, 60)
            trickle.kill()
            trickle.wait()
            sink.close()
    finally:
        for proc in readers:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        broker.close()

    mine = [m for _, m in sink.items if getattr(m, "game_id", None) in games]
    # The realtime game kept its pace (send times, ts): the producer never waited for a slow reader.
    rt = [(m.ts, m.frame) for m in mine if isinstance(m, Pose) and m.game_id == realtime]
    frames = {f for _, f in rt}
    last = max(frames)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(rt)]
    assert len(frames) >= 0.9 * (last + 1), f"the realtime game lost {last + 1 - len(frames)} of {last + 1} poses"
    assert max(gaps) < 1.0, f"the realtime pose stream stalled for {max(gaps):.2f} s"
    assert rt[-1][0] - rt[0][0] < last / 60 + 3.0, "the realtime game fell behind its clock"
    # Every move reached the slow Bus, once and in order; stale poses were dropped and counted.
    expected = sorted((m.game_id, m.seq) for m in mine if isinstance(m, Move))
    got = [tuple(x) for x in reader["moves"] if x[0] in games]
    assert sorted(got) == expected and len(set(got)) == len(got), "the slow reader lost or repeated a move"
    for gid in games:
        seqs = [s for g, s in got if g == gid]
        assert seqs == sorted(seqs), f"moves of {gid} out of order"
    assert reader["dropped"] > 0, "the slow reader dropped nothing: it was not slow"
    total_poses = sum(1 for m in mine if isinstance(m, Pose))
    assert reader["poses"] < total_poses
    # Memory stayed bounded: the slow Bus by its queue, the broker by its per-client queue, the animator
    # by never queueing for a consumer at all.
    print(f"\nslow consumers: peak RSS growth MB {growth}; slow bus handled {reader['poses']} poses, dropped "
          f"{reader['dropped']} of {total_poses}; realtime max gap {max(gaps):.3f} s")
    assert growth["slow_bus"] < 64, growth
    assert growth["broker"] < 64, growth
    assert growth["animator"] < 128, growth
