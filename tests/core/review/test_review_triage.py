"""The triage database: marks survive re-stored tracks, two writer processes at once
lose nothing (BEGIN IMMEDIATE + busy_timeout, WAL), unknown ids and marks are refused."""

import subprocess
import sys
import textwrap
import time

import pytest

from semanticflow_core.errors import InputError
from semanticflow_core.review import triage
from semanticflow_core.review.dataset import TrackRow


def _row(i: int, scene="s.h5") -> TrackRow:
    return TrackRow(f"id{i:04d}", scene, f"/d/{scene}", "missed", "labels", f"labels/gt:{i}",
                    i, i + 2, (i, i + 1, i + 2), 30, 100.0 - i, 1, i + 1, "why", i,
                    "regular vehicle", 12.0, 3.0)  # fmt: skip


def test_marks_survive_a_new_review_and_unknowns_are_refused(tmp_path):
    conn = triage.connect(tmp_path / "t.sqlite")
    triage.store_tracks(conn, [_row(1), _row(2), _row(3, "other.h5")], ["s.h5"])
    m = triage.set_mark(
        conn, "id0001", "label-bug", "ana", "the car", when="2026-01-01T00:00:00+00:00"
    )
    assert m == triage.Mark("id0001", "label-bug", "the car", "ana", "2026-01-01T00:00:00+00:00")
    triage.store_tracks(conn, [_row(1)], ["s.h5"])  # s.h5 reviewed again: id0002 is gone
    assert [r.id for r in triage.load_tracks(conn)] == ["id0001", "id0003"]
    assert triage.marks(conn)["id0001"].note == "the car"
    assert triage.load_tracks(conn)[0] == _row(1)  # the row comes back as it went in
    with pytest.raises(InputError, match="no track 'nope'"):
        triage.set_mark(conn, "nope", "ok", "ana")
    with pytest.raises(InputError, match="must be one of"):
        triage.set_mark(conn, "id0001", "bug", "ana")
    rows = triage.load_tracks(conn)
    assert [r.id for r in triage.open_rows(rows, triage.marks(conn))] == ["id0003"]
    assert triage.export_queue(tmp_path / "q.csv", rows, triage.marks(conn)) == 1
    lines = (tmp_path / "q.csv").read_text().splitlines()
    assert lines[1] == "/d/s.h5,1-3,labels/gt:1,missed,the car,id0001,ana,2026-01-01T00:00:00+00:00"
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    (tmp_path / "junk.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(InputError, match="not a triage database"):
        triage.connect(tmp_path / "junk.sqlite")


WRITER = textwrap.dedent(
    """
    import pathlib, sys, time
    from semanticflow_core.review import triage
    db, start, mark = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    conn = triage.connect(db)
    go = pathlib.Path(db).with_name("go")
    pathlib.Path(db).with_name(f"ready{start}").touch()
    while not go.exists():  # both start writing at once
        time.sleep(0.005)
    for i in range(start, start + 50):
        triage.set_mark(conn, f"id{i:04d}", mark, f"writer{start}", note=str(i))
    """
)


def test_two_writers_at_once_lose_no_mark(tmp_path):
    db = tmp_path / "t.sqlite"
    conn = triage.connect(db)
    triage.store_tracks(conn, [_row(i) for i in range(100)])
    procs = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(db), str(start), mark])
        for start, mark in ((0, "label-bug"), (50, "model-bug"))
    ]
    ready = [tmp_path / "ready0", tmp_path / "ready50"]
    deadline = time.monotonic() + 120
    while not all(r.exists() for r in ready):
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.01)
    (tmp_path / "go").touch()
    assert [p.wait(timeout=120) for p in procs] == [0, 0]
    marks = triage.marks(conn)
    assert len(marks) == 100
    assert all(marks[f"id{i:04d}"].mark == ("label-bug" if i < 50 else "model-bug")
               for i in range(100))  # fmt: skip
    assert {m.who for m in marks.values()} == {"writer0", "writer50"}
    assert all(marks[f"id{i:04d}"].note == str(i) for i in range(100))


def test_a_new_mark_without_a_note_keeps_the_earlier_note(tmp_path):
    """`review --mark ID ok` once erased the note written with the first mark."""
    conn = triage.connect(tmp_path / "t.sqlite")
    triage.store_tracks(conn, [_row(1)], ["s.h5"])
    triage.set_mark(conn, "id0001", "label-bug", "ana", "the car behind the bus")
    assert triage.set_mark(conn, "id0001", "ok", "ben").note == "the car behind the bus"
    assert triage.marks(conn)["id0001"] == triage.Mark(
        "id0001", "ok", "the car behind the bus", "ben", triage.marks(conn)["id0001"].at_utc
    )
    assert triage.set_mark(conn, "id0001", "ok", "ben", "").note == ""  # cleared on purpose
    assert triage.set_mark(conn, "id0001", "ok", "ben").note == ""
