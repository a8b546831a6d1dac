"""examples/: the shortest twin clients in Python (paho), Node (MQTT.js) and a browser page (MQTT over WebSockets),
each run against the real stack (solver, planner and animator as their own processes on a real mosquitto).

Each client sees only the broker and the documented contract. Each must print every move of the game and, at
every grab, a hand position over the grabbed peg's hole.
"""

from __future__ import annotations

import functools
import http.server
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from pegtwin.boards import load_board
from pegtwin.contracts import ServiceStatus
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.runtime.stack import Stack

from .busutil import Collector

pytestmark = [pytest.mark.integration, pytest.mark.slow]
EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
NODE_MODULES = EXAMPLES / "node" / "node_modules"
MOVE = re.compile(r"^move (\d+): (\d+) -> (\d+) over (\d+), (\d+) pegs left$")
GRAB = re.compile(r"^grab peg (\d+) at cell (\d+): hand at (-?[\d.]+) (-?[\d.]+) (-?[\d.]+)$")


@pytest.fixture(scope="module")
def stack(mosquitto: MosquittoBroker, tmp_path_factory: pytest.TempPathFactory) -> Iterator[MosquittoBroker]:
    """solver, planner and animator, each its own process, online on the session's mosquitto."""
    services = ("solver", "planner", "animator")
    started = time.time()
    statuses = Collector(mosquitto.url, t.service_status("+", "+"))
    logs = tmp_path_factory.mktemp("example-stack-logs")
    with Stack(mosquitto.url, services, log_dir=logs, quiet=True):

        def online(items: list[tuple[str, Any]]) -> bool:
            up = {m.service for _, m in items if isinstance(m, ServiceStatus) and m.state == "online"
                  and (m.started or 0) >= started - 1}
            return up >= set(services)

        assert statuses.wait_for(online, timeout=120), f"stack not online; logs in {logs}"
        statuses.close()
        yield mosquitto


def check_output(lines: list[str]) -> None:
    """Six moves (score 26), and every grab's hand over the grabbed peg's hole."""
    board = load_board()
    moves = [MOVE.match(line) for line in lines if line.startswith("move ")]
    assert all(moves) and [int(m[1]) for m in moves if m] == list(range(1, 7)), lines
    assert [int(m[5]) for m in moves if m] == list(range(31, 25, -1))
    grabs = [GRAB.match(line) for line in lines if line.startswith("grab ")]
    assert len(grabs) == 6 and all(grabs), lines
    for g, m in zip(grabs, moves, strict=True):
        assert g and m and int(g[2]) == int(m[2])  # the peg that moves is the one grabbed
        x, _, z = board.world(int(g[2]))
        hand = (float(g[3]), float(g[5]))
        assert abs(hand[0] - x) < 0.05 and abs(hand[1] - z) < 0.05, (g[0], (x, z))


def test_python_client(stack: MosquittoBroker) -> None:
    out = subprocess.run([sys.executable, str(EXAMPLES / "python_client.py"), "--broker", stack.url, "--score", "26"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "import pegtwin" not in (EXAMPLES / "python_client.py").read_text()
    check_output(out.stdout.splitlines())


def test_node_client(stack: MosquittoBroker) -> None:
    node = shutil.which("node")
    assert node, "node is missing: run deploy/setup.sh"
    assert (NODE_MODULES / "mqtt").is_dir(), "MQTT.js is missing: npm ci --prefix examples/node (deploy/setup.sh)"
    out = subprocess.run([node, str(EXAMPLES / "node" / "client.mjs"), stack.url, "26"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    check_output(out.stdout.splitlines())


@pytest.fixture
def examples_site() -> Iterator[str]:
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(EXAMPLES))
    handler.log_message = lambda *a: None  # type: ignore[attr-defined]
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()
    server.server_close()


@pytest.mark.browser
def test_browser_client_over_websockets(stack: MosquittoBroker, examples_site: str, page: Any) -> None:
    assert stack.ws_url, "the test broker has no WebSocket listener"
    assert (NODE_MODULES / "mqtt" / "dist" / "mqtt.min.js").is_file(), "npm ci --prefix examples/node"
    page.goto(f"{examples_site}/browser/index.html?broker={stack.ws_url}&score=26")
    page.wait_for_function("document.body.dataset.done !== undefined", timeout=300_000)
    assert page.evaluate("document.body.dataset.done") == "0", page.inner_text("#log")
    check_output(page.inner_text("#log").splitlines())
    assert page.errors == []
