"""The Review page's triage in a real browser: the dataset's tracks from its database,
a marking button clicked, and the mark in the database (who and when included)."""

from __future__ import annotations

import os
import time
from pathlib import Path

from semanticflow_core.review import triage
from semanticflow_core.review.dataset import TrackRow
from tests.conftest import write_toy_scene

from .conftest import free_port, server


def _rows() -> list[TrackRow]:
    return [
        TrackRow(f"track{i:02d}", "s.h5", "/d/s.h5", kind, "labels", f"labels/gt:{i}", i,
                 i + 3, tuple(range(i, i + 4)), 200 - 10 * i, 20.0 - i, 1, i + 1,
                 f"moving object {i}: reason {i}", i, "regular vehicle", 6.0 + 9 * i, 4.0)
        for i, kind in enumerate(("missed", "false_dynamic", "merged", "split"))
    ]  # fmt: skip


def test_a_mark_clicked_in_the_browser_lands_in_the_database(page, tmp_path):
    from playwright.sync_api import expect

    data = Path(os.environ.get("REVIEW_BROWSER_DATA", tmp_path))  # docs: a real dataset
    db = data / triage.DB_NAME
    if not db.exists():
        write_toy_scene(data / "s.h5")  # the tune app wants a scene in its folder
        with triage.connect(db) as conn:
            triage.store_tracks(conn, _rows())
    conn = triage.connect(db)
    first = triage.open_rows(triage.load_tracks(conn), triage.marks(conn))[0]
    port = free_port()
    url = f"http://127.0.0.1:{port}/"
    args = ["tune", "--data", str(data), "--port", str(port)]
    with server(args, url + "_stcore/health", tmp_path / "tune.log"):
        page.goto(url + "review")
        expect(page.get_by_role("heading", name="Review the label failures")).to_be_visible()
        page.get_by_text("dataset triage").click()
        expect(page.get_by_role("heading", name="Triage of the dataset")).to_be_visible()
        expect(page.get_by_text(first.reason).first).to_be_visible()
        page.get_by_label("note").fill("relabel: wrong box")
        page.get_by_label("note").press("Enter")
        time.sleep(1)  # the note's rerun
        page.get_by_role("button", name="label-bug", exact=True).click()
        expect(page.get_by_text(f"marked {first.id} label-bug")).to_be_visible()
        expect(page.locator('[data-testid="stImage"]')).to_be_visible()  # the overview
        page.set_viewport_size({"width": 1400, "height": 1900})  # the whole page in one shot
        time.sleep(1)
        shot = os.environ.get("REVIEW_BROWSER_SHOT")
        page.screenshot(path=shot or str(tmp_path / "review_triage.png"))
    m = triage.marks(conn)[first.id]
    assert (m.mark, m.note) == ("label-bug", "relabel: wrong box")
    assert m.who and m.at_utc.endswith("+00:00")
    conn.close()
