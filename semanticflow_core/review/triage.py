"""Triage that persists: the tracks of a dataset review and what reviewers made of them,
in one SQLite file next to the dataset (stdlib :mod:`sqlite3`, WAL journal).

Two tables. ``tracks`` holds every track a review found (its :class:`~.dataset.TrackRow`
as JSON, keyed by its stable id, :func:`.tracks.track_id`); a re-run on the same files
finds the same ids and replaces those rows. ``marks`` holds one mark per id
(:data:`MARKS`), with a note, who set it (the OS user) and when (UTC, ISO 8601); a re-run
never touches it, so a mark survives every re-run that finds its track again.

Several writers at once (the tune app's Review page and the CLI) lose nothing: every
write is one ``BEGIN IMMEDIATE`` transaction (the write lock is taken at its start, so
two writers queue instead of failing on upgrade) under a ``busy_timeout`` of
:data:`BUSY_TIMEOUT_MS`.
"""

from __future__ import annotations

import csv
import json
import sqlite3
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from ..atomic import atomic_path
from ..errors import InputError
from .dataset import TrackRow

#: What a reviewer can say of a track.
MARKS = ("label-bug", "model-bug", "sim-bug", "ok")
#: The database's file name in the dataset's (first) folder.
DB_NAME = "review.sqlite"
BUSY_TIMEOUT_MS = 30_000

_SCHEMA = """
CREATE TABLE IF NOT EXISTS tracks (
    id TEXT PRIMARY KEY, scene TEXT NOT NULL, kind TEXT NOT NULL, first INTEGER NOT NULL,
    severity REAL NOT NULL, row TEXT NOT NULL, reviewed_utc TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS marks (
    id TEXT PRIMARY KEY, mark TEXT NOT NULL, note TEXT NOT NULL DEFAULT '',
    who TEXT NOT NULL, at_utc TEXT NOT NULL
);
"""


@dataclass(frozen=True)
class Mark:
    """A reviewer's verdict on one track."""

    id: str
    mark: str
    note: str
    who: str
    at_utc: str


def now_utc() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def connect(path: str | Path) -> sqlite3.Connection:
    """Open (creating) the triage database at ``path``: WAL journal, busy timeout, the
    schema. A file that is no SQLite database is one :class:`InputError` line."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "a folder, not a triage database (give a .sqlite file)")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        conn = sqlite3.connect(path, timeout=BUSY_TIMEOUT_MS / 1000, isolation_level=None)
        conn.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        conn.execute("PRAGMA journal_mode = WAL")
        conn.executescript(_SCHEMA)
    except sqlite3.DatabaseError as e:
        raise InputError(path, f"not a triage database ({e})") from None
    return conn


@contextmanager
def _write(conn: sqlite3.Connection) -> Iterator[sqlite3.Connection]:
    """One write transaction, the lock taken at its start (module docstring)."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        yield conn
    except BaseException:
        conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


def store_tracks(
    conn: sqlite3.Connection,
    rows: Iterable[TrackRow],
    scenes: Iterable[str] = (),
    when: str | None = None,
) -> None:
    """Store the tracks of a review, in place of the earlier tracks of ``scenes`` (file
    names: the scenes reviewed, so a track no longer found goes); marks are kept."""
    when = when or now_utc()
    data = [
        (r.id, r.scene, r.kind, r.first, r.severity, json.dumps(r.to_json()), when) for r in rows
    ]
    with _write(conn):
        conn.executemany("DELETE FROM tracks WHERE scene = ?", [(s,) for s in scenes])
        conn.executemany("INSERT OR REPLACE INTO tracks VALUES (?, ?, ?, ?, ?, ?, ?)", data)


def set_mark(
    conn: sqlite3.Connection,
    track: str,
    mark: str,
    who: str,
    note: str | None = None,
    when: str | None = None,
) -> Mark:
    """Mark track ``track`` (an id the database holds) as ``mark`` (one of
    :data:`MARKS`), replacing an earlier mark; ``note`` None keeps the earlier mark's
    note (a new mark must not silently erase what someone wrote), "" clears it."""
    if mark not in MARKS:
        raise InputError("--mark", f"must be one of {', '.join(MARKS)}, got {mark!r}")
    with _write(conn):
        if conn.execute("SELECT 1 FROM tracks WHERE id = ?", (track,)).fetchone() is None:
            raise InputError("--mark", f"no track {track!r} in this triage database")
        if note is None:
            row = conn.execute("SELECT note FROM marks WHERE id = ?", (track,)).fetchone()
            note = row[0] if row else ""
        m = Mark(track, mark, note, who, when or now_utc())
        conn.execute(
            "INSERT OR REPLACE INTO marks VALUES (?, ?, ?, ?, ?)",
            (m.id, m.mark, m.note, m.who, m.at_utc),
        )
    return m


def clear_mark(conn: sqlite3.Connection, track: str) -> None:
    with _write(conn):
        conn.execute("DELETE FROM marks WHERE id = ?", (track,))


def marks(conn: sqlite3.Connection) -> dict[str, Mark]:
    rows = conn.execute("SELECT id, mark, note, who, at_utc FROM marks").fetchall()
    return {r[0]: Mark(*r) for r in rows}


def load_tracks(conn: sqlite3.Connection, scenes: Iterable[str] | None = None) -> list[TrackRow]:
    """Every stored track (of ``scenes``, file names, when given), tier then severity
    first."""
    rows = [TrackRow.from_json(json.loads(r[0])) for r in conn.execute("SELECT row FROM tracks")]
    if scenes is not None:
        keep = set(scenes)
        rows = [r for r in rows if r.scene in keep]
    return sorted(rows, key=lambda r: (r.tier, -r.severity, r.scene, r.first, r.id))


def open_rows(rows: Iterable[TrackRow], marked: dict[str, Mark], show_all: bool = False):
    """The rows still to look at (unmarked), or with ``show_all`` every row."""
    return [r for r in rows if show_all or r.id not in marked]


QUEUE_COLUMNS = ("scene", "frames", "track", "kind", "note", "id", "who", "at_utc")


def export_queue(path: str | Path, rows: Iterable[TrackRow], marked: dict[str, Mark]) -> int:
    """Write the tracks marked ``label-bug`` as a relabel queue (CSV, atomically): scene,
    frames ("first-last"), track, kind, note, id, who and when. Returns the rows written."""
    queue = [(r, marked[r.id]) for r in rows if r.id in marked and marked[r.id].mark == "label-bug"]
    with atomic_path(path) as tmp:
        with tmp.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(QUEUE_COLUMNS)
            for r, m in queue:
                w.writerow((r.scene_path, f"{r.first}-{r.last}", r.track, r.kind, m.note, r.id,
                            m.who, m.at_utc))  # fmt: skip
    return len(queue)
