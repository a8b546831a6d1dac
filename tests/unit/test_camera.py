"""The camera adapter's core on boards drawn with OpenCV: finding, learning, reading, holding still, bad input."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pegtwin.boards import load_board
from pegtwin.camera import look
from pegtwin.camera.adapter import Adapter, Calibration
from pegtwin.camera.geometry import CALIBRATION_CELLS, BoardModel, calibration_points, front_first, lifted, project
from pegtwin.camera.look import Reading
from pegtwin.camera.source import FrameSource
from pegtwin.camera.track import Stabiliser
from tests.camera_views import drawn_board

BOARD = load_board()
START = BOARD.start
MOVED = frozenset(START - {10, 17} | {24})  # 10 jumped over 17 into the centre


def following(start: frozenset[int] = START, **kw: object) -> Adapter:
    adapter = Adapter(BOARD, **kw)  # type: ignore[arg-type]
    frame = drawn_board(start)
    for i in range(7):
        adapter.frame(i * 0.1, frame)
    assert adapter.state == "following", adapter._reason
    return adapter


def published(adapter: Adapter, frame: np.ndarray, t0: float, frames: int = 8, dt: float = 0.1) -> list:
    out = []
    for i in range(frames):
        step = adapter.frame(t0 + i * dt, frame)
        if step.board is not None:
            out.append(step.board)
    return out


def test_the_outline_has_the_crosss_twelve_corners_and_the_front_is_row_6() -> None:
    model = BoardModel(BOARD)
    assert len(model.outline) == 12 and {tuple(p) for p in model.outline} >= {(2, 0), (5, 0), (7, 2), (0, 5)}
    # a camera behind the board (row 0 nearest the bottom): turned so row 6 is nearest the bottom again
    flip = np.array([[-1, 0, 7], [0, -1, 7], [0, 0, 1]], np.float64)
    h = front_first(model, np.diag([40.0, 40.0, 1.0]) @ flip)
    front = project(h, calibration_points(model, (45,)))[0]
    back = project(h, calibration_points(model, (3,)))[0]
    assert front[1] > back[1]


def test_a_drawn_board_is_found_learnt_and_a_move_read_once_still() -> None:
    adapter = following()
    boards = published(adapter, drawn_board(MOVED), 1.0)
    assert boards and boards[-1].pegs == MOVED and not boards[-1].uncertain
    assert all(not (b.pegs - MOVED) and not (MOVED - b.pegs - b.uncertain) for b in boards)  # never a wrong cell


def test_a_hand_over_the_board_makes_its_cells_uncertain_never_empty() -> None:
    adapter = following()
    boards = published(adapter, drawn_board(START, hand=(5.0, 3.5)), 1.0)
    assert boards
    for b in boards:
        assert b.uncertain and b.pegs | b.uncertain >= START and not b.pegs - START


def test_four_clicked_holes_calibrate_without_a_search_and_the_calibration_round_trips() -> None:
    auto = following()
    assert auto.calibration.homography is not None
    corners = [tuple(p) for p in project(auto.calibration.homography, calibration_points(auto.model))]
    adapter = Adapter(BOARD)
    adapter.calibrate(corners, (640, 480))  # type: ignore[arg-type]
    for i in range(6):
        adapter.frame(i * 0.1, drawn_board(START))
    assert adapter.state == "following"
    saved = Calibration.from_json(adapter.calibration.as_json())
    again = Adapter(BOARD, calibration=saved)
    assert again.state == "following" and published(again, drawn_board(MOVED), 0.0)[-1].pegs == MOVED
    assert len(CALIBRATION_CELLS) == 4


@pytest.mark.parametrize("frame, words", [
    (np.full((480, 640, 3), 128, np.uint8), "no board"),
    (drawn_board(START, shape="square"), "no board of this shape"),
], ids=["nothing", "wrong-shape"])
def test_a_frame_without_the_board_says_why_and_publishes_nothing(frame: np.ndarray, words: str) -> None:
    adapter = Adapter(BOARD)
    steps = [adapter.frame(i * 0.6, frame) for i in range(4)]
    assert adapter.state == "searching" and all(s.board is None for s in steps)
    assert words in (steps[0].reason or "") and "\n" not in (steps[0].reason or "")


def test_a_board_gone_mid_game_is_lost_then_found_again_without_learning() -> None:
    adapter = following()
    blank = np.full((480, 640, 3), 128, np.uint8)
    steps = [adapter.frame(1 + i * 0.5, blank) for i in range(12)]
    assert adapter.state in ("lost", "searching") and all(s.board is None for s in steps)
    assert any(s.state == "lost" for s in steps)
    published(adapter, drawn_board(MOVED), 10.0, frames=3)
    assert adapter.state == "following"
    assert published(adapter, drawn_board(MOVED), 11.0)[-1].pegs == MOVED


def test_no_frame_is_no_source_with_its_reason() -> None:
    adapter = Adapter(BOARD)
    step = adapter.no_frame("cannot open webcam 3: is it plugged in and free?")
    assert step.state == "no_source" and "webcam 3" in (step.reason or "") and step.board is None


def test_a_cell_counts_only_once_it_held_still() -> None:
    track = Stabiliser((1, 2, 3), still_s=0.25, min_interval_s=0.0)
    assert track.push(0.0, Reading(frozenset({1, 2}), frozenset())) is None  # nothing still yet
    board = track.push(0.3, Reading(frozenset({1, 2}), frozenset()))
    assert board is not None and board.pegs == {1, 2} and not board.uncertain
    board = track.push(0.4, Reading(frozenset({1}), frozenset({3})))  # 2 changed, 3 is hidden
    assert board is not None and board.pegs == {1} and board.uncertain == {2, 3}
    board = track.push(0.7, Reading(frozenset({1}), frozenset({3})))
    assert board is not None and board.uncertain == {3}
    assert track.push(0.8, Reading(frozenset({1}), frozenset({3}))) is None  # the same board: not again


def test_sources_say_why_they_give_no_frame(tmp_path: Path) -> None:
    _, frame, reason = FrameSource(str(tmp_path / "missing.mp4")).read()
    assert frame is None and reason is not None and "no video file" in reason
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "holds no images" in (FrameSource(str(empty)).read()[2] or "")
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"not a video")
    assert "cannot open" in (FrameSource(str(bad)).read()[2] or "")


def test_a_folder_and_a_video_are_read_in_order_to_their_end(tmp_path: Path) -> None:
    folder = tmp_path / "shots"
    folder.mkdir()
    video = cv2.VideoWriter(str(tmp_path / "v.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (640, 480))
    for i, pegs in enumerate((START, START, MOVED)):
        img = drawn_board(pegs)
        cv2.imwrite(str(folder / f"{i:03d}.png"), img)
        video.write(img)
    video.release()
    for spec in (str(folder), str(tmp_path / "v.mp4")):
        source = FrameSource(spec, realtime=False)
        times = []
        while not source.ended:
            t, frame, _ = source.read()
            if frame is not None:
                times.append(t)
        assert len(times) == 3 and times == sorted(times)


def test_an_unplugged_camera_is_tried_again(monkeypatch: pytest.MonkeyPatch) -> None:
    class Cap:
        reads = 0

        def __init__(self, *_: object) -> None:
            pass

        def isOpened(self) -> bool:
            return True

        def read(self) -> tuple[bool, np.ndarray | None]:
            Cap.reads += 1
            return (Cap.reads != 2, np.zeros((4, 4, 3), np.uint8) if Cap.reads != 2 else None)

        def release(self) -> None:
            pass

    monkeypatch.setattr(cv2, "VideoCapture", Cap)
    now = [0.0]
    source = FrameSource("0", clock=lambda: now[0], sleep=lambda s: None, retry_s=1.0)
    assert source.read()[1] is not None
    _, frame, reason = source.read()
    assert frame is None and "unplugged" in (reason or "")
    assert source.read()[1] is None  # too soon to try again
    now[0] = 2.0
    assert source.read()[1] is not None and not source.ended


def _camera_over_the_board(elevation_deg: float, distance: float = 12.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(camera matrix, rvec, tvec) of a camera ``distance`` cells from the board's centre, in front of row 6 and
    ``elevation_deg`` above the board (-z)."""
    k = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    el = np.radians(elevation_deg)
    centre = np.array([3.5, 3.5 + distance * np.cos(el), -distance * np.sin(el)])
    forward = np.array([3.5, 3.5, 0.0]) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, -1.0] if elevation_deg < 89 else [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    rot = np.stack((right, np.cross(forward, right), forward))
    return k, cv2.Rodrigues(rot)[0], -rot @ centre


def test_a_point_above_a_hole_seen_from_straight_above_hardly_moves_when_the_focal_length_cannot_be_told() -> None:
    model = BoardModel(BOARD)
    k, rvec, tvec = _camera_over_the_board(88.0, distance=17.0)
    plane = np.hstack((model.centres, np.zeros((len(model.centres), 1))))
    seen = cv2.projectPoints(plane, rvec, tvec, k, None)[0].reshape(-1, 2)
    seen += np.random.default_rng(3).normal(0, 0.3, seen.shape)  # a found board's holes are a little off
    hom = cv2.findHomography(model.centres, seen)[0]
    truth = project(np.linalg.inv(hom), cv2.projectPoints(plane - [0, 0, 0.8], rvec, tvec, k, None)[0].reshape(-1, 2))
    got = lifted(model, hom, (640, 480), 0.8)
    # the focal length from one view straight down is lost in the holes' noise: the guess stands in, and a hand
    # 0.8 cells up is seen within a few tenths of a cell of the hole, never cells away
    assert np.abs(got - truth).max() < 0.1
    assert float(np.linalg.norm(got - model.centres, axis=1).max()) < 0.3


def test_a_point_above_a_hole_is_seen_over_the_board_beyond_it_where_the_camera_puts_it() -> None:
    model = BoardModel(BOARD)
    size = (640, 480)
    k, rvec, tvec = _camera_over_the_board(45.0)
    plane = np.hstack((model.centres, np.zeros((len(model.centres), 1))))
    seen = cv2.projectPoints(plane, rvec, tvec, k, None)[0].reshape(-1, 2)
    hom = cv2.findHomography(model.centres, seen)[0]
    above = cv2.projectPoints(plane - [0, 0, 0.5], rvec, tvec, k, None)[0].reshape(-1, 2)
    truth = project(np.linalg.inv(hom), above)
    got = lifted(model, hom, size, 0.5)
    assert np.abs(got - truth).max() < 0.05
    assert np.all(project(hom, got)[:, 1] < seen[:, 1])  # further from the camera: higher in the picture
    assert 0.4 < float(np.median(np.linalg.norm(got - model.centres, axis=1))) < 0.7  # about 0.5 / tan(45)



def test_a_hand_seen_beyond_a_peg_where_its_top_is_makes_it_uncertain() -> None:
    adapter = following()
    hom, size = adapter.calibration.homography, adapter.calibration.size
    assert adapter.reader is not None and hom is not None and size is not None
    index = {c: i for i, c in enumerate(adapter.model.cells)}
    top = lifted(adapter.model, hom, size, look.HAND_HEIGHT)[[index[10]]]
    frame = drawn_board(START)
    x, y = project(hom, top)[0]
    cv2.circle(frame, (round(x), round(y)), 7, (180, 110, 50), -1)  # a sleeve's colour, a hand's size
    rect = look.rectify(frame, hom, adapter.regions.shape)
    assert 10 in adapter.reader.read(rect).uncertain
    flat = look.Reader(adapter.model, adapter.regions, adapter.reader.appearance)  # looking only around the hole
    assert 10 in flat.read(rect).pegs


def _moved_cell(rect: np.ndarray, centre: np.ndarray, dx: int) -> np.ndarray:
    """``rect`` with one cell's square drawn ``dx`` pixels to the right of where it was."""
    out = rect.copy()
    cx, cy, half = int(centre[0]), int(centre[1]), look.SCALE // 2
    out[cy - half:cy + half, cx - half + dx:cx + half + dx] = rect[cy - half:cy + half, cx - half:cx + half]
    return out


def test_an_empty_hole_a_tenth_of_a_cell_off_the_grid_still_reads_empty(monkeypatch: pytest.MonkeyPatch) -> None:
    adapter = following()
    reader, regions, hom = adapter.reader, adapter.regions, adapter.calibration.homography
    assert reader is not None and hom is not None
    rect = look.rectify(drawn_board(MOVED), hom, regions.shape)
    off = _moved_cell(rect, regions.centres_px[adapter.model.cells.index(17)], round(look.EMPTY_SHIFT * look.SCALE))
    reading = reader.read(off)
    assert 17 not in reading.pegs | reading.uncertain  # empty, as it is
    monkeypatch.setattr(look, "EMPTY_SHIFT", 0.0)  # the empty look matched only where the grid puts the hole
    assert 17 in look.Reader(adapter.model, regions, reader.appearance).read(off).uncertain
    too_far = _moved_cell(rect, regions.centres_px[adapter.model.cells.index(17)], 2 * look.SCALE // 10 + 2)
    assert 17 in reader.read(too_far).uncertain  # further off than the homography's error: not guessed


def test_a_glint_on_a_peg_hides_nothing_but_a_hand_sized_blob_or_one_over_the_edge_does() -> None:
    adapter = following()
    reader, regions, hom = adapter.reader, adapter.regions, adapter.calibration.homography
    assert reader is not None and hom is not None
    rect = look.rectify(drawn_board(START), hom, regions.shape)
    cx, cy = (int(v) for v in regions.centres_px[adapter.model.cells.index(31)])

    def spot(x: int, y: int, size: int) -> look.Reading:
        frame = rect.copy()
        frame[y:y + size, x:x + size] = (255, 255, 255)  # a colour the board never showed
        return reader.read(frame)

    assert 31 in spot(cx + 4, cy - 6, 3).pegs  # a highlight on the peg: still a peg
    assert 31 in spot(cx + 4, cy - 6, 5).uncertain  # bigger than a glint: maybe a fingertip
    edge = round(regions.centres_px[adapter.model.cells.index(2)][1]) - look.SCALE // 2 + look.EDGE
    assert 2 in spot(round(regions.centres_px[adapter.model.cells.index(2)][0]) + 3, edge, 3).uncertain  # over the edge
