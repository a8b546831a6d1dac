"""deploy/mosquitto/mosquitto.conf runs on a real mosquitto (ports and data path rewritten for this machine)."""

from __future__ import annotations

import queue
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from pegtwin.bus import Bus
from pegtwin.contracts import GameStatus
from pegtwin.contracts import topics as t
from pegtwin.runtime.broker import free_port, wait_port

pytestmark = pytest.mark.integration
CONF = Path(__file__).resolve().parents[2] / "deploy" / "mosquitto" / "mosquitto.conf"


def test_compose_broker_config_serves_mqtt_and_websockets(tmp_path: Path, game_id: str) -> None:
    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    mqtt_port, ws_port = free_port(), free_port()
    data = tmp_path / "data"
    data.mkdir()
    data.chmod(0o777)  # mosquitto drops root to its own user
    text = CONF.read_text().replace("/mosquitto/data/", f"{data}/")
    text = re.sub(r"^listener 1883 0\.0\.0\.0$", f"listener {mqtt_port} 127.0.0.1", text, flags=re.M)
    text = re.sub(r"^listener 9001 0\.0\.0\.0$", f"listener {ws_port} 127.0.0.1", text, flags=re.M)
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(text)
    proc = subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        if not (wait_port("127.0.0.1", mqtt_port, 10) and wait_port("127.0.0.1", ws_port, 10)):
            proc.terminate()
            out = proc.communicate(timeout=10)[0].decode(errors="replace")
            raise AssertionError(f"mosquitto did not listen with deploy's config: {out[-500:]}")
        got: queue.Queue[GameStatus] = queue.Queue()
        pub = Bus(f"mqtt://127.0.0.1:{mqtt_port}", service="solver", instance="compose-pub", announce=False)
        pub.start()
        pub.publish(t.game(game_id, "status"), GameStatus(game_id=game_id, phase="solving"))
        sub = Bus(f"mqtt://127.0.0.1:{mqtt_port}", service="gateway", instance="compose-sub", announce=False)
        sub.subscribe(t.game(game_id, "status"), lambda _t, m: got.put(m), GameStatus)
        sub.start()
        assert got.get(timeout=5).phase == "solving"  # retained, as the channel table says
        assert sub.protocol == "5"
        pub.close()
        sub.close()
    finally:
        proc.terminate()
        proc.wait(10)
