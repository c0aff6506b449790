"""The Review page's triage section (AppTest): the stored tracks, a mark button that
writes the mark to the database, marked tracks hidden, the overview figure."""

import pytest

pytest.importorskip("streamlit")
from streamlit.testing.v1 import AppTest  # noqa: E402

from semanticflow_core.review import triage  # noqa: E402
from semanticflow_core.review.dataset import TrackRow  # noqa: E402


def _app(scene):
    from workbench.tune.review_page import render

    render(scene)


def _row(i):
    return TrackRow(f"t{i}", "s.h5", "/d/s.h5", "missed", "labels", f"labels/gt:{i}", i, i + 3,
                    tuple(range(i, i + 4)), 40, 10.0 - i, 1, i + 1, f"reason {i}", i,
                    "regular vehicle", 5.0 + 10 * i, 3.0)  # fmt: skip


def test_a_mark_button_writes_the_database_and_hides_the_track(tmp_path):
    db = tmp_path / triage.DB_NAME
    with triage.connect(db) as conn:
        triage.store_tracks(conn, [_row(0), _row(1), _row(2)])
    at = AppTest.from_function(_app, args=(str(tmp_path / "s.h5"),), default_timeout=60).run()
    at.radio(key="review_mode").set_value("dataset triage").run()
    assert not at.exception and not at.error
    assert list(at.dataframe[0].value["id"]) == ["t0", "t1", "t2"]
    at.selectbox(key="triage_pick").set_value("t1").run()
    assert "reason 1" in [m.value for m in at.markdown]
    at.text_input(key="triage_note").set_value("wrong car").run()
    at.button(key="triage_mark_label-bug").click().run()
    assert not at.exception
    m = triage.marks(triage.connect(db))["t1"]
    assert (m.mark, m.note) == ("label-bug", "wrong car") and m.who and m.at_utc
    assert list(at.dataframe[0].value["id"]) == ["t0", "t2"]  # hidden once marked
    assert any("marked t1 label-bug" in s.value for s in at.success)
    at.checkbox(key="triage_all").check().run()
    table = at.dataframe[0].value
    assert list(table["mark"]) == ["", "label-bug", ""]
    assert [getattr(e, "type", None) for e in at.main][-2:] == ["subheader", "image"]
