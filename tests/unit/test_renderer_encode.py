"""JPEG, PNG and MP4 out of bottom-up frames: right way up, right size, right rate."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from pegtwin.renderer import encode


class RenderedImage:
    def __init__(self, top_down: np.ndarray) -> None:
        self.height, self.width = top_down.shape[:2]
        self.data = np.ascontiguousarray(top_down[::-1]).tobytes()  # as OpenGL reads: bottom row first


def picture(w: int = 64, h: int = 48) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[: h // 2] = (220, 30, 30)  # red on top
    img[h // 2 :] = (30, 30, 220)  # blue below
    return img


def test_jpeg_is_the_right_way_up() -> None:
    data = encode.jpeg(RenderedImage(picture()), 90)
    img = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    assert img.shape == (48, 64, 3)
    assert img[2, 32, 0] > 180 and img[-3, 32, 2] > 180


def test_jpeg_quality_is_checked() -> None:
    with pytest.raises(ValueError):
        encode.jpeg(RenderedImage(picture()), 0)


def test_mp4_has_every_frame_at_the_rate_with_odd_sizes_padded(tmp_path: Path) -> None:
    import imageio_ffmpeg

    path = tmp_path / "t.mp4"
    with encode.Mp4Writer(path, 65, 47, fps=25) as mp4:
        for _ in range(10):
            mp4.write(RenderedImage(picture(65, 47)))
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    frames = [np.frombuffer(f, np.uint8).reshape(48, 66, 3) for f in reader]
    assert meta["size"] == (66, 48) and abs(meta["fps"] - 25) < 0.01 and meta["codec"].startswith("h264")
    assert len(frames) == 10
    assert frames[0][3, 30, 0] > 150 and frames[0][40, 30, 2] > 150  # flipped upright


def test_mp4_refuses_a_frame_of_another_size(tmp_path: Path) -> None:
    mp4 = encode.Mp4Writer(tmp_path / "t.mp4", 64, 48, fps=10)
    with pytest.raises(ValueError, match="frame is"):
        mp4.write(RenderedImage(picture(32, 32)))
    mp4.write(RenderedImage(picture()))
    mp4.close()
