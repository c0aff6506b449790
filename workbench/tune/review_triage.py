"""The triage section of the Review page: the dataset's failure tracks from its triage
database (``DIR/review.sqlite``, as ``semanticflow review DIR`` writes it), buttons that
mark the picked track (``label-bug``, ``model-bug``, ``sim-bug``, ``ok``, with a note;
by the OS user, at UTC now) and the overview figure. Marks go through the core's
:mod:`~semanticflow_core.review.triage`, so the app and the CLI can write at once.
"""

from __future__ import annotations

import getpass
import subprocess
import sys
from pathlib import Path

import streamlit as st

from semanticflow_core.review import triage


def _run_review(folder: Path, db: Path) -> None:
    cmd = [sys.executable, "-m", "workbench.cli", "review", str(folder), "--db", str(db)]
    with st.spinner(f"running semanticflow review {folder}"):
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["no output"])[-1]
        st.error(f"semanticflow review failed: {tail}")


def track_table(rows, marked) -> list[dict]:
    """The table's rows: one per track, with its mark (empty when open)."""
    out = []
    for k, r in enumerate(rows, start=1):
        m = marked.get(r.id)
        out.append(
            {
                "rank": k,
                "id": r.id,
                "scene": r.scene,
                "kind": r.kind,
                "track": r.track,
                "frames": f"{r.first}–{r.last}" if r.first != r.last else str(r.first),
                "points": r.points,
                "severity": round(r.severity, 2),
                "mark": m.mark if m else "",
                "reason": r.reason,
            }
        )
    return out


def render_triage(folder: Path, db: Path | None = None) -> None:
    """The triage section for the dataset in ``folder`` (module docstring)."""
    from workbench.cli.review_dataset import overview_figure, track_commands

    db = db or folder / triage.DB_NAME
    st.header("Triage of the dataset")
    st.caption(f"tracks of `semanticflow review {folder}`; marks in `{db}`")
    if st.button(f"review every scene of {folder.name}", key="triage_run"):
        _run_review(folder, db)
    if not db.is_file():
        st.info(f"no triage database yet: run `semanticflow review {folder}` or the button")
        return
    conn = triage.connect(db)
    try:
        rows = triage.load_tracks(conn)
        marked = triage.marks(conn)
        show_all = st.checkbox("show marked tracks too", key="triage_all")
        shown = triage.open_rows(rows, marked, show_all)
        st.write(f"{len(rows)} tracks, {len(marked)} marked, {len(shown)} shown")
        if shown:
            st.dataframe(track_table(shown, marked), hide_index=True, key="triage_table")
            by_id = {r.id: r for r in shown}  # ids as options: a marked track drops out
            pick = st.selectbox(
                "track",
                list(by_id),
                format_func=lambda i: (
                    f"{i} {by_id[i].scene} {by_id[i].kind} {by_id[i].track} "
                    f"frames {by_id[i].first}–{by_id[i].last}"
                ),
                key="triage_pick",
            )
            r = by_id[pick]
            st.write(r.reason)
            cmds = track_commands(r)
            st.code("\n".join(cmds.values()), language="bash")
            note = st.text_input("note", "", key="triage_note")
            cols = st.columns(len(triage.MARKS))
            for col, mark in zip(cols, triage.MARKS, strict=True):
                if col.button(mark, key=f"triage_mark_{mark}"):
                    m = triage.set_mark(conn, r.id, mark, getpass.getuser(), note)
                    st.session_state["triage_last"] = (
                        f"marked {m.id} {m.mark} ({m.who}, {m.at_utc})"
                    )
                    st.rerun()
        if "triage_last" in st.session_state:
            st.success(st.session_state["triage_last"])
        st.subheader("overview")
        from semanticflow_core.review.overview import overview

        st.pyplot(overview_figure(overview(rows)), clear_figure=True)
    finally:
        conn.close()
