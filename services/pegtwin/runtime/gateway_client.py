"""The demo's side of the gateway's HTTP API, and where it finds a port and a browser."""

from __future__ import annotations

import json
import os
import socket
import sys
import urllib.error
import urllib.request
import webbrowser


def http(method: str, url: str, body: object | None = None, timeout: float = 5.0) -> tuple[int, dict[str, object]]:
    """Status and JSON answer of one request; an HTTP error status is an answer, not an exception."""
    data = json.dumps(body).encode() if body is not None else None
    req = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=timeout) as resp:
            return resp.status, json.loads(resp.read() or b"{}")
    except urllib.error.HTTPError as exc:
        try:
            return exc.code, json.loads(exc.read() or b"{}")
        except ValueError:
            return exc.code, {"error": exc.reason}


def healthy(base: str) -> bool:
    try:
        status, _ = http("GET", f"{base}/healthz", timeout=1.0)
    except OSError:
        return False
    return status == 200


def usable_port(port: int) -> int:
    """``port`` when it is free on loopback, else one the system picks."""
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return port
        except OSError:
            pass
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def open_browser(url: str) -> bool:
    """Open a graphical browser; never a console one, which would take over the terminal and block the demo."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        return webbrowser.open(url)
    except webbrowser.Error:
        return False
