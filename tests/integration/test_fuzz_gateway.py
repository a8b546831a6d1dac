"""Bad input on the gateway's HTTP and WebSocket side, and the rate limit on game requests.

Hypothesis sends bodies that are not JSON, JSON that is no game request, game requests with wrong
types, values out of range, NaN, unknown fields and huge arrays, under right and wrong content
types, plus bodies over the size cap (with and without a Content-Length). Every answer must be a
4xx with a JSON reason (or 202 for a body that is in fact a good request, which must then reach the
bus as that request); the server must keep serving. WebSockets get bad ids and garbage frames.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import json
import math
import os
import queue
import random
import re
import subprocess
import sys
import time
import urllib.parse
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import aiohttp
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pegtwin.boards import load_board
from pegtwin.bus import Bus
from pegtwin.contracts import GameRequest, Move
from pegtwin.contracts import topics as t
from pegtwin.gateway.api import MAX_BODY, InvalidRequest, parse_game_request
from pegtwin.gateway.ratelimit import RateLimit
from pegtwin.gateway.service import GatewayService
from pegtwin.runtime.broker import free_port, wait_port

from .gateway_feed import running_gateway, wait_gateway_sees_online

pytestmark = pytest.mark.integration
HOLES = load_board().cell_set
JSON_TYPES = ("application/json", "application/json; charset=utf-8", "application/vnd.pegtwin+json", None)
OTHER_TYPES = ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x",
               "application/msgpack", "image/png", "", "application/jsonx", "garbage;;;=")


def gateway_on(broker_url: str, rate_limit: RateLimit | None) -> contextlib.AbstractContextManager[GatewayService]:
    return running_gateway(broker_url, {"scores": [1]}, rate_limit)


@contextmanager
def solver_listening(broker_url: str, gw: GatewayService) -> Iterator[queue.Queue[GameRequest]]:
    """A stand-in solver: says it is online and keeps every request the gateway publishes."""
    got: queue.Queue[GameRequest] = queue.Queue()
    bus = Bus(broker_url, service="solver", instance=f"fuzz-listen-{time.monotonic_ns()}")
    bus.subscribe(t.REQUESTS_GAME, lambda _t, m: got.put(m), GameRequest)
    bus.start()
    wait_gateway_sees_online(gw, "solver")
    try:
        yield got
    finally:
        bus.close()


def post(port: int, body: bytes, ctype: str | None = "application/json", *, chunked: bool = False,
         source: str | None = None) -> tuple[int, dict[str, str], bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10,
                                      source_address=(source, 0) if source else None)
    try:
        headers = {} if ctype is None else {"Content-Type": ctype}
        if chunked:
            conn.putrequest("POST", "/api/games")
            for k, v in headers.items():
                conn.putheader(k, v)
            conn.putheader("Transfer-Encoding", "chunked")
            conn.endheaders()
            for i in range(0, len(body), 8192):
                piece = body[i:i + 8192]
                conn.send(f"{len(piece):x}\r\n".encode() + piece + b"\r\n")
            conn.send(b"0\r\n\r\n")
        else:
            conn.request("POST", "/api/games", body=body, headers=headers)
        resp = conn.getresponse()
        return resp.status, dict(resp.getheaders()), resp.read()
    except (ConnectionResetError, BrokenPipeError):
        return 0, {}, b""  # the server may hang up on a body it refused before reading it all
    finally:
        conn.close()


def get(port: int, path: str) -> tuple[int, bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", path)
        resp = conn.getresponse()
        return resp.status, resp.read()
    finally:
        conn.close()


def _reason(body: bytes) -> str:
    data = json.loads(body)
    assert isinstance(data, dict) and isinstance(data.get("error"), str) and data["error"], data
    return str(data["error"])


# ------------------------------------------------------------------------------------------------ bodies
JSON_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70),
                        st.floats(), st.text(max_size=30))
ANY_JSON = st.recursive(JSON_LEAVES, lambda inner: st.one_of(st.lists(inner, max_size=5),
                                                             st.dictionaries(st.text(max_size=8), inner, max_size=5)),
                        max_leaves=20)
FIELD_NAMES = st.sampled_from([*GameRequest.model_fields, "type", "version", "ts", "marker", "Score", ""])


@st.composite
def request_like(draw: st.DrawFn) -> dict[str, Any]:
    """A game request with one or more fields swapped for something else."""
    data: dict[str, Any] = {"score": 1, "realtime": True, "fps": 30}
    for _ in range(draw(st.integers(min_value=1, max_value=3))):
        name = draw(FIELD_NAMES)
        data[name] = draw(st.one_of(
            ANY_JSON, st.just(math.nan), st.just(math.inf), st.just(-math.inf),
            st.lists(st.integers(min_value=-5, max_value=60), max_size=60),
            st.integers(min_value=2000, max_value=20000).map(lambda n: [0] * n),
            st.text(min_size=60, max_size=300), st.sampled_from(["a/b", "+", "#", "x/+/#", "g1\n", ""]),
        ))
    return data


BODIES = st.one_of(
    st.binary(max_size=300),
    ANY_JSON.map(lambda v: json.dumps(v).encode()),
    request_like().map(lambda v: json.dumps(v).encode()),  # json writes NaN and Infinity, as some clients do
    request_like().map(lambda v: json.dumps(v).encode()[:-1]),  # cut short
    st.text(max_size=200).map(lambda s: s.encode("utf-8", "surrogatepass")),
)


def expected(body: bytes) -> InvalidRequest | GameRequest:
    try:
        return parse_game_request(body, holes=HOLES)
    except InvalidRequest as exc:
        return exc


def test_fuzz_post_games_never_errors_and_says_why(broker_url: str) -> None:
    with gateway_on(broker_url, rate_limit=None) as gw, solver_listening(broker_url, gw) as published:
        counts: dict[int, int] = {}

        @settings(max_examples=400, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(body=BODIES, ctype=st.sampled_from(JSON_TYPES))
        def json_bodies(body: bytes, ctype: str | None) -> None:
            status, _, answer = post(gw.port, body, ctype)
            counts[status] = counts.get(status, 0) + 1
            want = expected(body)
            if len(body) > MAX_BODY:  # the size is checked first, from Content-Length
                assert status == 413 and "exceeds" in _reason(answer), (status, answer[:200])
            elif isinstance(want, InvalidRequest):
                assert status == 422, (status, body[:200], answer[:200])
                assert _reason(answer) == str(want)
            else:
                assert status in (202, 409), (status, body[:200], answer[:200])
                if status == 202:
                    sent = published.get(timeout=5)
                    assert sent.game_id == json.loads(answer)["game_id"]
                    named = json.loads(body).get("game_id")
                    assert named is None or sent.game_id == named == want.game_id
                    assert sent.model_dump(exclude={"ts", "game_id"}) == want.model_dump(exclude={"ts", "game_id"})
                else:
                    assert "already exists" in _reason(answer)

        @settings(max_examples=100, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(body=BODIES, ctype=st.sampled_from(OTHER_TYPES))
        def wrong_types(body: bytes, ctype: str) -> None:
            status, _, answer = post(gw.port, body, ctype)
            counts[status] = counts.get(status, 0) + 1
            if len(body) > MAX_BODY:
                assert status == 413 and "exceeds" in _reason(answer), (status, answer[:200])
            else:
                assert status == 415 and "must be JSON" in _reason(answer), (status, ctype, answer[:200])

        @settings(max_examples=20, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(size=st.integers(min_value=MAX_BODY + 1, max_value=4 * 1024 * 1024), chunked=st.booleans())
        def too_big(size: int, chunked: bool) -> None:
            body = b'{"score": 1, "pad": "' + b"x" * size + b'"}'
            status, _, answer = post(gw.port, body, chunked=chunked)
            counts[status] = counts.get(status, 0) + 1
            assert status in (413, 0), status  # 0: it hung up mid-upload, after saying 413 or before
            if status == 413:
                assert "exceeds" in _reason(answer)

        json_bodies()
        wrong_types()
        too_big()
        print(f"\nPOST /api/games answers: {dict(sorted(counts.items()))}")
        assert not [s for s in counts if s >= 500], counts
        assert counts.get(422, 0) > 100 and counts.get(415, 0) > 50 and counts.get(413, 0) > 0, counts
        # still serving, and a good request still goes through
        assert get(gw.port, "/healthz")[0] == 200
        status, _, answer = post(gw.port, json.dumps({"score": 1}).encode())
        assert status == 202, answer
        assert published.get(timeout=5).game_id == json.loads(answer)["game_id"]
        _, metrics = get(gw.port, "/metrics")
        assert re.search(rb'^pegtwin_gateway_requests_total\{[^}]*result="invalid"', metrics, re.M)
        assert re.search(rb'^pegtwin_gateway_requests_total\{[^}]*result="too_large"', metrics, re.M)


# ------------------------------------------------------------------------------------------------ sockets
BAD_WS_IDS = ["x" * 65, "a b", "a/b", "+", "#", "ü", "a\x00b", "g1\n", "..", "$SYS", "", "g1 "]


def test_websocket_bad_ids_garbage_frames_and_the_server_keeps_serving(broker_url: str, game_id: str) -> None:
    with gateway_on(broker_url, rate_limit=None) as gw:
        base = f"http://127.0.0.1:{gw.port}"

        async def main() -> None:
            async with aiohttp.ClientSession() as session:
                for bad in BAD_WS_IDS:
                    url = f"{base}/ws/games/{urllib.parse.quote(bad, safe='')}"
                    async with session.get(url) as resp:  # the id is refused before any upgrade
                        assert resp.status in (404, 422), (bad, resp.status)
                        if resp.status == 422:
                            assert "bad game id" in (await resp.json())["error"]
                async with session.get(f"{base}/ws/games/{game_id}?channels=moves,nope") as resp:
                    assert resp.status == 422 and "unknown channel" in (await resp.json())["error"]

                ws = await session.ws_connect(f"{base}/ws/games/{game_id}?channels=moves")
                rng = random.Random(7)
                for i in range(300):
                    if i % 2:
                        await ws.send_bytes(rng.randbytes(rng.randrange(2000)))
                    else:
                        await ws.send_str("".join(chr(rng.randrange(1, 0xD7FF)) for _ in range(rng.randrange(300))))
                    if i % 50 == 0:
                        await ws.ping()
                big = await session.ws_connect(f"{base}/ws/games/{game_id}?channels=moves")
                await big.send_bytes(b"\x00" * (MAX_BODY * 2))  # over the frame cap: that socket is closed
                closed = await big.receive(timeout=5)
                while closed.type == aiohttp.WSMsgType.BINARY:  # the retained scene, when a test left one
                    closed = await big.receive(timeout=5)
                assert closed.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED, aiohttp.WSMsgType.CLOSING)
                assert closed.type != aiohttp.WSMsgType.CLOSE or closed.data == aiohttp.WSCloseCode.MESSAGE_TOO_BIG
                await big.close()

                feeder = Bus(broker_url, service="solver", instance=f"fz-feed-{game_id}", announce=False)
                feeder.start()
                move = Move(game_id=game_id, seq=1, from_cell=10, over_cell=17, to_cell=24, pegs_left=31)
                late = await session.ws_connect(f"{base}/ws/games/{game_id}?channels=moves")
                feeder.publish(t.game(game_id, "moves"), move)
                for sock in (ws, late):  # the socket that sent garbage, and one that joined after
                    while True:
                        msg = await sock.receive(timeout=5)
                        assert msg.type == aiohttp.WSMsgType.BINARY, msg
                        if b"pegtwin.move" in msg.data:
                            break
                    await sock.close()
                feeder.close()
                async with session.get(f"{base}/healthz") as resp:
                    assert resp.status == 200

        asyncio.run(main())


# ------------------------------------------------------------------------------------------------ rate limit
def test_game_requests_are_rate_limited_per_client_with_retry_after(broker_url: str) -> None:
    with gateway_on(broker_url, rate_limit=RateLimit(rate=2.0, burst=3)) as gw, \
            solver_listening(broker_url, gw) as published:
        good = json.dumps({"score": 1}).encode()
        answers = [post(gw.port, good) for _ in range(3)] + [post(gw.port, b"not json")]
        assert [a[0] for a in answers[:3]] == [202, 202, 202]
        status, headers, body = answers[3]
        assert status == 429, answers[3]  # even a bad body spends a token: it is turned away unread
        assert "too many game requests" in _reason(body)
        retry = int(headers["Retry-After"])
        assert retry >= 1
        assert post(gw.port, good, source="127.0.0.2")[0] == 202  # another client has its own bucket
        time.sleep(retry)  # the behaviour under test: waiting as told; a longer wait only adds tokens
        assert post(gw.port, good)[0] == 202  # a client that waits as told gets through
        for _ in range(5):
            published.get(timeout=5)
        _, metrics = get(gw.port, "/metrics")
        assert re.search(rb'^pegtwin_gateway_requests_total\{[^}]*result="rate_limited"[^}]*\} 1\.0$', metrics, re.M)


def test_gateway_command_takes_the_rate_limit_from_the_environment(broker_url: str) -> None:
    port = free_port()
    env = {**os.environ, "PEGTWIN_GATEWAY_RATE_LIMIT": "1/min", "PEGTWIN_GATEWAY_RATE_BURST": "2"}
    proc = subprocess.Popen([sys.executable, "-m", "pegtwin", "gateway", "--broker", broker_url, "--port", str(port),
                             "--instance", f"cli-rl-{port}"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        assert wait_port("127.0.0.1", port, 20), "the gateway did not listen"

        statuses = [post(port, b"{}")[0] for _ in range(3)]
        assert statuses == [422, 422, 429], statuses
    finally:
        proc.terminate()
        proc.wait(15)
    bad = subprocess.run([sys.executable, "-m", "pegtwin", "gateway", "--broker", broker_url, "--rate-limit",
                          "lots"], capture_output=True, text=True, timeout=30)
    assert bad.returncode != 0 and bad.stderr.strip().splitlines()[-1].startswith("pegtwin gateway: --rate-limit")
