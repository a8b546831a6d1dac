"""Frames out: JPEG for the live stream (Pillow), PNG, and H.264 MP4 through imageio-ffmpeg's ffmpeg.

Frames arrive bottom-up (OpenGL's row order); JPEG decodes them with a negative
row step and ffmpeg flips them with ``vflip``, so no frame is copied to turn it.
"""

from __future__ import annotations

import contextlib
import io
import subprocess
from fractions import Fraction
from pathlib import Path
from typing import Any, Protocol

from PIL import Image as PILImage


class RenderedImage(Protocol):
    data: bytes
    width: int
    height: int


def pil_image(frame: RenderedImage) -> PILImage.Image:
    """A top-down Pillow image of a bottom-up RGB frame (one copy, inside Pillow)."""
    return PILImage.frombuffer("RGB", (frame.width, frame.height), frame.data, "raw", "RGB", 0, -1)


def jpeg(frame: RenderedImage, quality: int = 85) -> bytes:
    if not 1 <= quality <= 95:
        raise ValueError(f"JPEG quality {quality} is outside 1..95")
    buf = io.BytesIO()
    pil_image(frame).save(buf, format="JPEG", quality=quality)
    return buf.getvalue()


def png(frame: RenderedImage, path: str | Path) -> None:
    pil_image(frame).save(path, format="PNG")


class Mp4Writer:
    """H.264 (libx264), yuv420p, at ``fps``; raw RGB frames are piped to ffmpeg as they come.

    yuv420p needs even dimensions: an odd width or height is padded by one
    black column or row, so the picture itself is never scaled.
    """

    def __init__(self, path: str | Path, width: int, height: int, fps: float, crf: int = 20,
                 preset: str = "veryfast") -> None:
        import imageio_ffmpeg

        if fps <= 0:
            raise ValueError(f"fps must be positive, not {fps}")
        self.path = Path(path)
        self.width, self.height = width, height
        self.frames = 0
        rate = Fraction(fps).limit_denominator(1001)
        cmd = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", str(rate), "-i", "-",
            "-an", "-vf", "vflip,pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264", "-preset", preset,
            "-crf", str(crf), "-pix_fmt", "yuv420p", "-movflags", "+faststart", str(self.path),
        ]
        self._proc: subprocess.Popen[bytes] | None = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )

    def write(self, frame: RenderedImage) -> None:
        if (frame.width, frame.height) != (self.width, self.height):
            raise ValueError(f"frame is {frame.width}x{frame.height}, video is {self.width}x{self.height}")
        proc = self._proc
        if proc is None or proc.stdin is None:
            raise ValueError("video already closed")
        try:
            proc.stdin.write(frame.data)
        except BrokenPipeError:
            self.close()  # raises with ffmpeg's own message
        self.frames += 1

    def close(self) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        assert proc.stdin is not None and proc.stderr is not None
        with contextlib.suppress(BrokenPipeError):
            proc.stdin.close()
        err = proc.stderr.read().decode(errors="replace").strip()
        if proc.wait() != 0:
            raise RuntimeError(f"ffmpeg failed writing {self.path}: {err.splitlines()[-1] if err else proc.returncode}")

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
