"""``pegtwin demo``: broker, every service as its own process, one game played live, and its files.

The demo is a client like any other: it asks the gateway for the game over
HTTP (so a bad score gets the gateway's reason), records every message of the
game from the bus into MCAP, shows progress with rich, and at the end writes
the paper's CSV from the solution and an MP4 from the frames the renderer
streamed. Ctrl-C stops every process and still leaves a readable recording.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
import uuid
import webbrowser
from dataclasses import dataclass
from pathlib import Path

from pydantic import ValidationError
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from ..bus import Bus, BusError
from ..cli import CliError
from ..contracts import (
    DeadLetter,
    DecodeError,
    Frame,
    GameRequest,
    GameStatus,
    Message,
    Move,
    Pose,
    ServiceStatus,
    Solution,
    decode,
)
from ..contracts import topics as t
from ..recording import RecordingWriter, read_recording
from ..runtime.stack import SERVICES, Stack
from .api import validation_reason

SERVICES_TIMEOUT_S = 120.0  # the renderer compiles shaders and the solver may build its table on first start
FRAMES_IDLE_S = 3.0  # after the last pose, wait this long for the renderer's last frames


@dataclass(frozen=True)
class DemoOptions:
    request: GameRequest
    out: Path
    browser: bool
    broker: str | None
    port: int
    timeout: float
    video: str = "stream"

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> DemoOptions:
        board = None
        if args.board is not None:
            try:
                board = [int(c) for c in args.board.replace(" ", "").split(",") if c]
            except ValueError:
                raise CliError(f"--board must list cell numbers separated by commas, got {args.board!r}") from None
        score = args.score if args.score is not None or board is not None else 1
        try:
            request = GameRequest(game_id=f"demo-{uuid.uuid4().hex[:8]}", score=score, board=board,
                                  realtime=not args.fast, fps=args.fps)
        except ValidationError as exc:
            raise CliError(validation_reason(exc)) from None
        out = Path(args.out)
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CliError(f"cannot create --out directory {out}: {exc.strerror}") from None
        if not os.access(out, os.W_OK):
            raise CliError(f"--out directory {out} is not writable")
        video = args.video if args.video != "auto" else ("render" if args.fast else "stream")
        return cls(request, out, not args.no_browser, args.broker, args.port, args.timeout, video)


class GameWatcher:
    """Records the game's messages and keeps the facts the progress display needs (bus thread writes)."""

    def __init__(self, game_id: str, recording: RecordingWriter) -> None:
        self.game_id = game_id
        self.recording = recording
        self.lock = threading.Lock()
        self.online: set[str] = set()
        self.status: GameStatus | None = None
        self.solution: Solution | None = None
        self.moves = 0
        self.total: int | None = None
        self.animated = 0
        self.last_pose: Pose | None = None
        self.last_pose_at = 0.0  # monotonic time the game's last pose arrived
        self.frames = 0
        self.last_frame_at = 0.0
        self.dead_letters: list[str] = []

    def on_raw(self, topic: str, payload: bytes) -> None:
        if not payload:
            return
        if topic.startswith(f"{t.ROOT}/services/"):
            self._service(payload)
            return
        try:
            msg: Message = decode(payload)
        except DecodeError:
            return
        gid = t.game_id_of(topic)
        mine = gid == self.game_id or topic == t.SCENE or getattr(msg, "game_id", None) == self.game_id or (
            isinstance(msg, DeadLetter) and t.game_id_of(msg.topic) == self.game_id)
        if not mine:
            return
        self.recording.write(topic, payload, time.time())
        with self.lock:
            if isinstance(msg, GameStatus):
                self.status = msg
                self.total = msg.moves_total or self.total
            elif isinstance(msg, Solution):
                self.solution = msg
                self.total = len(msg.moves)
            elif isinstance(msg, Move):
                self.moves = max(self.moves, msg.seq)
                self.total = msg.total or self.total
            elif isinstance(msg, Pose):
                self.last_pose = msg
                self.animated = max(self.animated, msg.seq - 1, (self.total or 0) if msg.last else 0)
                if msg.last:
                    self.last_pose_at = time.monotonic()
            elif isinstance(msg, Frame):
                self.frames += 1
                self.last_frame_at = time.monotonic()
            elif isinstance(msg, DeadLetter):
                self.dead_letters.append(f"{msg.service}: {msg.reason}")

    def _service(self, payload: bytes) -> None:
        try:
            status = decode(payload, ServiceStatus)
        except DecodeError:
            return
        with self.lock:
            if status.state == "online":
                self.online.add(status.service)
            elif status.state == "offline":
                self.online.discard(status.service)

    @property
    def failed(self) -> str | None:
        s = self.status
        if s is not None and s.phase == "failed":
            extra = f" (reachable scores: {', '.join(map(str, s.achievable))})" if s.achievable else ""
            return f"{s.service}: {s.error or 'the game failed'}{extra}"
        return None

    def finished(self, now: float) -> bool:
        """The animator sent its last pose and the renderer has caught up (or gone quiet)."""
        return self.last_pose_at > 0 and now - max(self.last_frame_at, self.last_pose_at) > FRAMES_IDLE_S


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _http(method: str, url: str, body: object | None = None, timeout: float = 5.0) -> tuple[int, dict[str, object]]:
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


def _wait(cond: object, timeout: float, step: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():  # type: ignore[operator]
            return True
        time.sleep(step)
    return False


def write_outputs(recording: Path, opts: DemoOptions, solution: Solution | None, console: Console) -> list[Path]:
    """game.csv from the solution; game.mp4 from the streamed frames, or rendered offline from the poses."""
    game_id = opts.request.game_id
    assert game_id is not None
    written = []
    if solution is not None:
        from ..solver.csvio import to_csv

        csv_path = opts.out / "game.csv"
        jumps = [(m.from_cell, m.over_cell, m.to_cell) for m in solution.moves]
        csv_path.write_text(to_csv(game_id, solution.score, jumps))
        written.append(csv_path)
    else:
        console.print("[yellow]no solution arrived: game.csv not written")
    mp4 = opts.out / "game.mp4"
    if opts.video == "render":
        with console.status("rendering game.mp4 from the recorded poses (pegtwin render)…"):
            out = subprocess.run([sys.executable, "-m", "pegtwin", "render", str(recording), "--out", str(mp4),
                                  "--game", game_id, "--strip", str(opts.out / "keyframes.png")],
                                 capture_output=True, text=True)
        if out.returncode != 0:
            raise CliError(f"pegtwin render failed: {(out.stderr or out.stdout).strip()[-300:]}", code=1)
        written += [mp4, opts.out / "keyframes.png"]
    elif frames_to_mp4(recording, game_id, mp4, opts.request.fps):
        written.append(mp4)
    else:
        console.print("[yellow]the renderer streamed no frames: game.mp4 not written (try --video render)")
    return written


@dataclass
class _Decoded:
    """A streamed JPEG as the bottom-up RGB frame the renderer's MP4 writer takes."""

    data: bytes
    width: int
    height: int

    @classmethod
    def of(cls, jpeg: bytes) -> _Decoded:
        from PIL import Image

        img = Image.open(io.BytesIO(jpeg)).convert("RGB").transpose(Image.Transpose.FLIP_TOP_BOTTOM)
        return cls(img.tobytes(), img.width, img.height)


def frames_to_mp4(recording: Path, game_id: str, mp4: Path, fps: int) -> int:
    """The game's streamed frames at a constant rate: a frame the renderer skipped repeats the one before."""
    from ..renderer.encode import Mp4Writer

    topic = t.game(game_id, "frame")
    frames: list[tuple[float, bytes]] = []
    for rec in read_recording(recording):
        if rec.topic == topic:
            with contextlib.suppress(DecodeError):
                f = decode(rec.payload, Frame)
                frames.append((f.t, f.jpeg))
    if not frames:
        return 0
    frames.sort(key=lambda x: x[0])
    first = _Decoded.of(frames[0][1])
    written = 0
    shown, current = 0, first
    with Mp4Writer(mp4, first.width, first.height, fps) as writer:
        for k in range(int(frames[-1][0] * fps) + 1):
            i = shown
            while i + 1 < len(frames) and frames[i + 1][0] <= k / fps + 1e-9:
                i += 1
            if i != shown:
                shown, current = i, _Decoded.of(frames[i][1])
            writer.write(current)
            written += 1
    return written


def run_demo(opts: DemoOptions) -> int:
    console = Console(soft_wrap=True)
    req = opts.request
    game_id = req.game_id
    assert game_id is not None
    port = opts.port if _port_free(opts.port) else _free_port()
    if port != opts.port:
        console.print(f"port {opts.port} is taken; the gateway uses {port}")
    logs = opts.out / "logs"
    logs.mkdir(exist_ok=True)
    # Library logs (bus reconnects, paho) go to a file: the terminal shows progress only.
    logging.basicConfig(filename=logs / "demo.log", level=logging.INFO,
                        format="%(asctime)s demo %(levelname)s %(name)s: %(message)s")
    stack = Stack(opts.broker, SERVICES, {"gateway": ["--host", "127.0.0.1", "--port", str(port)]},
                  log_dir=logs, quiet=True)
    rec_path = opts.out / "recording.mcap"
    recording: RecordingWriter | None = None
    bus: Bus | None = None
    code = 0
    try:
        with console.status("starting the broker and five services…"):
            stack.start()
            recording = RecordingWriter(rec_path)
            watcher = GameWatcher(game_id, recording)
            bus = Bus(stack.broker_url, service="gateway", instance=f"demo-{os.getpid()}", announce=False)
            bus.subscribe_raw(f"{t.ROOT}/#", watcher.on_raw)
            try:
                bus.start()
            except BusError as exc:
                raise CliError(str(exc), code=1) from None
            base = f"http://127.0.0.1:{port}"
            ready = _wait(lambda: watcher.online >= set(SERVICES) and _healthy(base), SERVICES_TIMEOUT_S, 0.2)
        if not ready:
            missing = sorted(set(SERVICES) - watcher.online)
            raise CliError(f"services not online after {SERVICES_TIMEOUT_S:.0f} s: {', '.join(missing) or 'gateway'}"
                           f" (logs in {logs})", code=1)
        console.print(f"broker [bold]{stack.broker_url}[/] ({stack.broker_kind}) · services online: "
                      + ", ".join(SERVICES))
        viewer = f"{base}/?game={game_id}"
        console.print(f"viewer: [link={viewer}]{viewer}[/link]")
        if opts.browser and _open_browser(viewer):
            time.sleep(1.5)  # let the page connect so it sees the game from its first message
        elif opts.browser:
            console.print("no graphical display here: open the viewer URL in a browser yourself")
        body = req.model_dump(exclude={"type", "version", "ts"}, exclude_none=True)
        status, answer = _http("POST", f"{base}/api/games", body)
        if status != 202:
            raise CliError(f"the gateway refused the game ({status}): {answer.get('error')}", code=1)
        code = _follow(watcher, console, opts)
        if code == 0:
            bus.close()
            bus = None
            recording.close()
            written = write_outputs(rec_path, opts, watcher.solution, console)
            written.append(rec_path)
            s = watcher.solution
            if s is not None:
                console.print(f"[green]done[/]: {len(s.moves)} moves, {s.score} peg(s) left"
                              + (f" (best possible {s.best})" if s.best else ""))
            for path in written:
                console.print(f"  {path}")
    except KeyboardInterrupt:
        console.print("\n[yellow]stopped[/]: closing every service…")
        code = 130
    finally:
        if bus is not None:
            bus.close()
        if recording is not None:
            recording.close()
        stack.close()
    if code == 130:
        console.print(f"partial recording kept in {rec_path}")
    return code


def _open_browser(url: str) -> bool:
    """Open a graphical browser; never a console one, which would take over the terminal and block the demo."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        return webbrowser.open(url)
    except webbrowser.Error:
        return False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _healthy(base: str) -> bool:
    try:
        status, _ = _http("GET", f"{base}/healthz", timeout=1.0)
    except OSError:
        return False
    return status == 200


def _follow(watcher: GameWatcher, console: Console, opts: DemoOptions) -> int:
    """Progress bars until the game is played and rendered; 1 with the reason when it fails."""
    deadline = time.monotonic() + opts.timeout
    columns = (SpinnerColumn(), TextColumn("{task.description:<34}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn())
    with Progress(*columns, console=console, transient=False) as progress:
        solve = progress.add_task("solver", total=None)
        animate = progress.add_task("animator", total=None)
        render = progress.add_task("renderer", total=None)
        while True:
            now = time.monotonic()
            with watcher.lock:
                phase = watcher.status.phase if watcher.status else "requested"
                total = watcher.total
                progress.update(solve, description=f"solver: {phase}", completed=watcher.moves, total=total)
                progress.update(animate, completed=watcher.animated, total=total,
                                description=f"animator: {watcher.last_pose.state if watcher.last_pose else 'waiting'}")
                pose_frames = watcher.last_pose.frame + 1 if watcher.last_pose else None
                progress.update(render, completed=watcher.frames, total=pose_frames,
                                description=f"renderer: {watcher.frames} frames")
                failed = watcher.failed
                finished = watcher.finished(now)
            if failed:
                console.print(f"[red]game failed[/]: {failed}")
                return 1
            if finished:
                return 0
            if now > deadline:
                console.print(f"[red]the game did not finish in {opts.timeout:.0f} s[/] (logs in {opts.out / 'logs'})")
                return 1
            time.sleep(0.1)
