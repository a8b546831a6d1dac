"""A real solver process publishes its census, retained; the gateway serves it over HTTP with no shared files."""

from __future__ import annotations

import json
import subprocess
import sys
import time
import urllib.error
import urllib.request
from typing import Any

import pytest

from pegtwin.runtime.broker import MosquittoBroker
from pegtwin.solver.bitboard import load_geometry
from pegtwin.solver.table import open_table

from ..helpers import wait_until
from .gateway_feed import running_gateway

pytestmark = [pytest.mark.integration, pytest.mark.slow]
TABLE_BUILD_S = 300.0  # a first build of the table on a shared machine


def get(url: str) -> tuple[int, Any]:
    try:
        with urllib.request.urlopen(url, timeout=5) as resp:
            return resp.status, json.loads(resp.read())
    except urllib.error.HTTPError as exc:
        return exc.code, json.loads(exc.read())


def test_the_gateway_serves_the_census_the_solver_published(fresh_mosquitto: MosquittoBroker) -> None:
    url = fresh_mosquitto.url
    with running_gateway(url, None) as gateway:
        status, body = get(gateway.url + "/api/census")
        assert status == 503 and "no solver has published its census yet" in body["error"]
        solver = subprocess.Popen([sys.executable, "-m", "pegtwin", "solver", "--broker", url,
                                   "--instance", "census-solver"], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + TABLE_BUILD_S
            while (status := get(gateway.url + "/api/census")[0]) != 200 and time.monotonic() < deadline:
                assert solver.poll() is None, f"the solver exited: {solver.communicate()[0][-2000:]}"
                time.sleep(0.2)
            assert status == 200, "the solver never published its census"
            served = get(gateway.url + "/api/census")[1]
        finally:
            solver.terminate()
            solver.communicate(timeout=30)
    table = open_table(load_geometry())  # what the solver built, read here only to compare
    assert table is not None
    assert served == table.census.to_json()
    assert [d["score"] for d in served["dead_ends"]] == table.scores
    assert max(d["games"] for d in served["dead_ends"]) > 2**64  # exact beyond msgpack's integers
    with running_gateway(url, None) as late:  # a gateway started later gets the retained census at once
        wait_until(lambda: get(late.url + "/api/census")[0] == 200, 10, "the later gateway to serve the census")
        assert get(late.url + "/api/census") == (200, served)
