"""The Viser viewer in a real browser: dragging the frame slider changes the frame, and
a click on a drawn point of t shows that point's values in the panel."""

from __future__ import annotations

import re

import numpy as np

from semanticflow_core.data import open_scene

from .conftest import SAMPLE, free_port, screenshot_rgb, server

GREY = np.array([120, 120, 120])  # palette.BACKGROUND: points of t in no instance


def _grey_pixel(img: np.ndarray, right_edge: int) -> tuple[int, int]:
    """The grey pixel nearest the image centre whose 5×5 block is all grey, left of the
    panel (a point of t drawn large enough to be hit)."""
    near = np.abs(img[..., :3].astype(int) - GREY).max(axis=2) <= 12
    h, w = near.shape
    solid = near.copy()
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            solid &= np.roll(np.roll(near, dy, 0), dx, 1)
    solid[:, right_edge:] = False
    solid[:60], solid[-60:] = False, False
    ys, xs = np.nonzero(solid)
    assert len(ys), "no point of t drawn on the canvas"
    k = np.argmin((ys - h / 2) ** 2 + (xs - w / 3) ** 2)
    return int(xs[k]), int(ys[k])


def _settled_box(page, locator) -> dict:
    """``locator``'s bounding box once two reads 0.5 s apart agree (the panel lays out
    late on a slow machine; a drag aimed at a moving thumb misses it)."""
    box = locator.bounding_box()
    for _ in range(60):
        page.wait_for_timeout(500)
        again = locator.bounding_box()
        if again == box:
            return box
        box = again
    raise AssertionError(f"{locator} kept moving for 30 s")


def test_the_frame_slider_drags_and_a_clicked_point_shows_its_values(page, tmp_path):
    from playwright.sync_api import expect

    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    with server(["view", str(SAMPLE), "--port", str(port)], url, tmp_path / "view.log"):
        page.goto(url)
        expect(page.get_by_text(re.compile(r"^frame 0 \(0–6;"))).to_be_visible()
        # the panel's last folder: every control exists before one is dragged
        expect(page.get_by_text("Frame metrics", exact=True)).to_be_visible()

        # drag the frame slider's thumb to its track's right end: the last frame
        thumb = page.get_by_role("slider").first
        box = _settled_box(page, thumb)
        track = _settled_box(page, thumb.locator("xpath=.."))
        y = box["y"] + box["height"] / 2
        page.mouse.move(box["x"] + box["width"] / 2, y)
        page.mouse.down()
        # stay inside the viewport: events past its edge are not delivered everywhere
        end = min(track["x"] + track["width"] + 5, page.viewport_size["width"] - 2)
        page.mouse.move(end, y, steps=10)
        page.mouse.up()
        expect(page.get_by_text(re.compile(r"^frame 6 \(0–6;"))).to_be_visible()

        # only the points of t drawn, then click one of them
        page.get_by_text("points of t+1", exact=True).click()
        panel = page.get_by_text("SemanticFlow", exact=True).bounding_box()
        page.wait_for_timeout(2000)  # let the software rasteriser draw the change
        x, y = _grey_pixel(screenshot_rgb(page), int(panel["x"]) - 10)
        page.mouse.click(x, y)
        expect(page.get_by_role("cell", name="range_m", exact=True)).to_be_visible()
        expect(page.get_by_text("Click a point of t to see its values.")).to_have_count(0)
        # the panel shows that point of frame 6 as the scene file holds it
        cells = page.get_by_role("cell").all_inner_texts()
        value = lambda name: cells[cells.index(name) + 1]  # noqa: E731
        xyz = [float(v) for v in value("xyz").strip("()").split(",")]
        with open_scene(SAMPLE) as scene:
            frame = scene.frame(6)
        i = int(value("point"))
        np.testing.assert_allclose(xyz, frame.points[i], atol=6e-4)  # shown to 3 decimals
        expected = np.linalg.norm(frame.points[i] - frame.sensor_origin)
        assert abs(float(value("range_m")) - expected) < 1e-3 * max(1.0, expected)


DELTA_WHITE = np.array([235, 235, 235])  # palette.diverging at zero: B and A agree


def _near(img: np.ndarray, colour: np.ndarray, right_edge: int) -> int:
    return int((np.abs(img[:, :right_edge, :3].astype(int) - colour).max(axis=2) <= 8).sum())


def test_the_ab_buttons_flip_between_a_b_and_the_delta(page, tmp_path):
    from playwright.sync_api import expect

    from .conftest import REPO

    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    argv = ["view", str(SAMPLE), "--port", str(port), "--checkpoint",
            str(REPO / "checkpoints" / "tiny.pt"), "--compare",
            str(REPO / "checkpoints" / "tiny_varied.pt")]  # fmt: skip
    with server(argv, url, tmp_path / "view.log"):
        page.goto(url)
        expect(page.get_by_text(re.compile(r"^showing A$"))).to_be_visible()
        expect(page.get_by_text("Frame metrics", exact=True)).to_be_visible()
        for name in ("predicted flow", "ground-truth flow"):  # arrows off: points alone
            page.get_by_text(name, exact=True).click()
        panel = page.get_by_text("SemanticFlow", exact=True).bounding_box()
        edge = int(panel["x"]) - 10
        page.get_by_role("button", name="B", exact=True).click()
        expect(page.get_by_text(re.compile(r"^showing B$"))).to_be_visible()
        page.wait_for_timeout(2000)  # let the software rasteriser draw the change
        before = _near(screenshot_rgb(page), DELTA_WHITE, edge)
        page.get_by_role("button", name="B − A", exact=True).click()
        expect(page.get_by_text(re.compile(r"^showing B − A$"))).to_be_visible()
        expect(page.get_by_text(re.compile("blue where B is better"))).to_be_visible()
        page.wait_for_timeout(2000)
        after = _near(screenshot_rgb(page), DELTA_WHITE, edge)
        # the points of t turn to the delta's colours: white where the models agree
        assert after > 2000 and after > 10 * max(before, 1), (before, after)
