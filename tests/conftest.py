"""Shared fixtures: a real mosquitto (own config, free port) and the embedded amqtt broker.

Unit tests never touch the brokers; integration tests use ``broker_url`` and unique game ids.
Shared helpers live in ``tests/helpers.py`` (waiting on a condition, a fake clock) and, for the bus,
``tests/integration/busutil.py``; test modules import them from there.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from pegtwin.runtime.broker import AmqttBroker, MosquittoBroker

from .helpers import FakeClock

if TYPE_CHECKING:
    from pegtwin.solver.table import Table

ARTIFACTS = Path(__file__).parent / "artifacts"


def _need_mosquitto() -> None:
    if not (shutil.which("mosquitto") or Path("/usr/sbin/mosquitto").exists()):
        pytest.fail("mosquitto is not installed: run deploy/setup.sh")


@pytest.fixture(scope="session")
def mosquitto() -> Iterator[MosquittoBroker]:
    """One private mosquitto for the whole session."""
    _need_mosquitto()
    broker = MosquittoBroker(persistence=False)
    broker.start()
    yield broker
    broker.close()


@pytest.fixture(scope="session")
def broker_url(mosquitto: MosquittoBroker) -> str:
    return mosquitto.url


@pytest.fixture
def fresh_mosquitto() -> Iterator[MosquittoBroker]:
    """A mosquitto of the test's own, for tests that restart or reconfigure it."""
    _need_mosquitto()
    broker = MosquittoBroker(persistence=True)
    broker.start()
    yield broker
    broker.close()


@pytest.fixture(scope="session")
def amqtt_url() -> Iterator[str]:
    broker = AmqttBroker()
    yield broker.start()
    broker.close()


@pytest.fixture
def fake_clock() -> FakeClock:
    """A monotonic clock that stands still until the test advances it (pass it as ``clock=``)."""
    return FakeClock(1000.0)


@pytest.fixture
def game_id() -> str:
    """A unique game id per test, so tests sharing a broker never see each other's games."""
    return f"t-{uuid.uuid4().hex[:12]}"


@pytest.fixture(scope="session")
def artifacts() -> Path:
    ARTIFACTS.mkdir(exist_ok=True)
    return ARTIFACTS


@pytest.fixture(scope="session")
def english(_isolated_cache: None) -> Table:
    """The solver's table of the English board, built once a session (in the session's own cache)."""
    from pegtwin.solver import table as tbl
    from pegtwin.solver.bitboard import load_geometry

    return tbl.load(load_geometry(), show_progress=False)


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    """Keep the solver's on-disk table out of the user's cache unless the caller chose one."""
    os.environ.setdefault("PEGTWIN_CACHE_DIR", str(tmp_path_factory.mktemp("pegtwin-cache")))
