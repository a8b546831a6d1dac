"""Prometheus' own checker accepts deploy/prometheus/prometheus.yml, and the Grafana dashboard is well formed
(its queries are held against a live scrape in tests/integration/test_metrics_scrape.py)."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_promtool_accepts_the_prometheus_config() -> None:
    promtool = shutil.which("promtool")
    assert promtool, "promtool is missing: apt-get install prometheus (deploy/setup.sh)"
    out = subprocess.run([promtool, "check", "config", str(ROOT / "deploy" / "prometheus" / "prometheus.yml")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stdout + out.stderr


def test_the_dashboard_shows_games_pose_rate_latency_and_health() -> None:
    dashboard = json.loads((ROOT / "deploy" / "grafana" / "dashboards" / "pegtwin.json").read_text())
    assert dashboard["uid"] == "pegtwin"
    ids = [p["id"] for p in dashboard["panels"]]
    assert len(ids) == len(set(ids))
    exprs = " ".join(t["expr"] for p in dashboard["panels"] for t in p["targets"])
    for needed in ("pegtwin_service_up", "pegtwin_animator_active_games", "rate(pegtwin_animator_poses_total",
                   "pegtwin_solver_solve_seconds_bucket", "pegtwin_animator_frame_spacing_seconds_bucket"):
        assert needed in exprs, needed
