"""What the command modules share: the progress bar, the coarse config flags, and how
to call the Rerun viewer. Light on imports: every command's start pays for them."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from semanticflow_core.errors import InputError


class Bar:
    """tqdm as a ``progress(done, total)`` callback for the core. A count that starts
    again at 1 opens a new bar, named after the next of ``stages`` when given (the coarse
    stage counts the frames once per pass). Nothing is drawn before the first call, so a
    command refused before any work prints only its error line. ``postfix`` values
    (e.g. training's loss terms) are shown beside the count."""

    def __init__(
        self, desc: str, stages: tuple[str, ...] = (), unit: str = "frame", leave: bool = False
    ):
        self.bar: Any = None  # a tqdm bar once drawn
        self.desc = desc
        self.stages = stages
        self.unit = unit
        self.leave = leave
        self.opened = 0

    def __call__(self, done: int, total: int, postfix: dict | None = None) -> None:
        if self.bar is None or self.bar.total != total or done == 1:
            from tqdm import tqdm

            if self.bar is not None:
                self.bar.close()
            desc = self.desc
            if self.stages:
                desc += f" ({self.stages[min(self.opened, len(self.stages) - 1)]})"
            # initial: a resumed count (train --resume) starts where it stopped
            self.bar = tqdm(
                total=total, initial=done - 1, desc=desc, unit=self.unit, leave=self.leave
            )
            self.opened += 1
        bar = self.bar
        assert bar is not None  # opened above
        bar.update(done - bar.n)
        if postfix:
            bar.set_postfix(postfix, refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def plural(n: int, word: str) -> str:
    """``n`` and ``word``, with an s unless n is 1 (the tools say "1 frame", not "1 frames")."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def frames_text(n: int) -> str:
    return plural(n, "frame")


def add_drop_invalid(p) -> None:
    """``--drop-invalid``: read scenes without their NaN, Inf and corrupt points."""
    p.add_argument(
        "--drop-invalid",
        action="store_true",
        help="drop NaN, Inf and corrupt points (one warning line counts them per frame); "
        "per-point outputs keep a row per point, the dropped ones marked in 'point_valid'",
    )


def add_coarse_flags(p, presets: bool = True) -> None:
    """``--config`` (a CoarseConfig as JSON) and, with ``presets``, ``--preset``."""
    p.add_argument("--config", type=Path, help="a CoarseConfig as JSON")
    if presets:
        from semanticflow_core.coarse.config import PRESETS

        p.add_argument(
            "--preset", choices=sorted(PRESETS), help="a named config (default: default)"
        )


def coarse_config(config: Path | None, preset: str | None = None):
    """The CoarseConfig the flags name: ``--config``'s file, a preset, or the default."""
    from semanticflow_core.coarse.config import PRESETS, CoarseConfig

    if config and preset:
        raise InputError("--config", "give --config or --preset, not both")
    if config:
        return CoarseConfig.load(config)
    return PRESETS[preset or "default"]


def rerun_exe() -> str:
    """How to call the viewer: ``rerun`` when it is on PATH, else beside this Python
    (``make demo`` runs from .venv without activating it)."""
    import shutil
    import sys

    beside = Path(sys.executable).parent / "rerun"
    if shutil.which("rerun") or not beside.exists():
        return "rerun"
    try:
        return str(beside.relative_to(Path.cwd()))
    except ValueError:
        return str(beside)


def find_scenes(roots: list[Path]) -> tuple[list[Path], int]:
    """The scenes of ``roots`` (files or folders, taken by their ``kind`` attribute), and
    how many files could not be read. One note names the sidecars and predictions skipped;
    one error line per unreadable file, so a dataset goes on past a broken member (the
    command then exits 2). No scene at all is an error."""
    import sys

    from semanticflow_core.data.scene import discover

    found = discover(roots)
    if not found.scenes:  # nothing to go on with: the one line says why
        if found.broken:
            raise found.broken[0]
        if found.skipped and not any(Path(r).is_dir() for r in roots):
            path, kind = found.skipped[0]
            raise InputError(path, f"a {kind}, not a scene")
        where = roots[0] if len(roots) == 1 else " ".join(map(str, roots))
        skipped = f" ({len(found.skipped)} other files skipped)" if found.skipped else ""
        raise InputError(where, f"no scene files (*.h5){skipped}")
    if found.skipped:
        kinds: dict[str, int] = {}
        for _, kind in found.skipped:
            kinds[kind] = kinds.get(kind, 0) + 1
        what = ", ".join(f"{n} {k}{'s' if n > 1 else ''}" for k, n in kinds.items())
        names = ", ".join(p.name for p, _ in found.skipped[:3])
        more = f" and {len(found.skipped) - 3} more" if len(found.skipped) > 3 else ""
        print(f"semanticflow: note: skipped {what}, not scenes ({names}{more})", file=sys.stderr)
    for e in found.broken:
        print(f"semanticflow: error: {e}", file=sys.stderr)
    return found.scenes, len(found.broken)
