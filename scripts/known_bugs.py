"""Plant each of six plausible bugs in a copy of the project and check that its
known-answer test fails on it (issue 32; docs/testing.md). ``make known-bugs``.

Each bug is one exact text replacement in one core module. The copy holds the working
tree's files (tracked and untracked, not ignored), so uncommitted work is checked too.
The tests run against the copy (it is first on ``sys.path``; the editable install's
finder comes after it). Exit 1 if a planted bug passes its tests, or if the tests fail
on the unchanged copy.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Bug:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


L = "tests/core/losses/test_losses.py::"
P = "tests/core/coarse/test_pipeline.py::"
BUGS = (
    Bug(
        "Kabsch reflection fix removed",
        "semanticflow_core/losses/semantic.py",
        "R = Vh.transpose(1, 2) @ D @ U.transpose(1, 2)",
        "R = Vh.transpose(1, 2) @ U.transpose(1, 2)",
        (L + "test_kabsch_fixes_a_mirrored_target",),
    ),
    Bug(
        "static loss on F instead of F - F_ego",
        "semanticflow_core/losses/terms.py",
        "static_flow_loss(flow - x.ego_flow, ~x.dyn0)",
        "static_flow_loss(flow, ~x.dyn0)",
        (L + "test_static_term_measures_the_flow_beyond_the_ego_motion",),
    ),
    Bug(
        "bucketed EPE without the evaluation mask",
        "semanticflow_core/eval/evaluate.py",
        "bucket_table(flow, f0.flow, ego, cat, m, pair.dt_s)",
        "bucket_table(flow, f0.flow, ego, cat, None, pair.dt_s)",
        (
            "tests/core/eval/test_evaluate.py::test_errors_on_ground_or_outside_the_box_change_no_score",
        ),
    ),
    Bug(
        "consensus moves t+1's clusters by F_ego instead of its inverse",
        "semanticflow_core/coarse/pipeline.py",
        "return inv_se3(motions[t]) if t < len(motions) else None",
        "return motions[t] if t < len(motions) else None",
        (P + "test_neighbours_land_on_frame_t_under_a_turning_ego",),
    ),
    Bug(
        "poses chained with the ICP estimate instead of its inverse",
        "semanticflow_core/coarse/pipeline.py",
        "return prev @ inv_se3(motions[-1])",
        "return prev @ motions[-1]",
        (
            P + "test_poses_chained_from_ego_motions_are_the_true_ones",
            P + "test_scene_without_poses_estimates_ego_motion",
        ),
    ),
    Bug(
        "moving objects thresholded at 0.5 m a frame instead of 0.5 m/s",
        "semanticflow_core/eval/objects.py",
        "dyn = pair.dynamic_mask() &",
        "dyn = pair.dynamic_mask(threshold_m=0.5) &",
        ("tests/core/eval/test_objects.py",),
    ),
)


def _copy(dst: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", "-z"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout.decode().split("\0")  # fmt: skip
    for rel in filter(None, files):
        src = ROOT / rel
        if src.is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / rel)


def _failures(copy: Path, tests: tuple[str, ...]) -> list[str]:
    """Test ids that failed, run in ``copy`` (which must be the code imported)."""
    env = {**os.environ, "PYTHONPATH": str(copy)}
    check = "import semanticflow_core, sys; print(semanticflow_core.__file__)"
    where = subprocess.run([sys.executable, "-c", check], cwd=copy, env=env,
                           capture_output=True, text=True, check=True).stdout  # fmt: skip
    if not where.startswith(str(copy)):
        raise SystemExit(f"known_bugs: the copy is not what gets imported ({where.strip()})")
    out = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf", *tests],
        cwd=copy, env=env, capture_output=True, text=True,
    )  # fmt: skip
    return [ln.split()[1] for ln in out.stdout.splitlines() if ln.startswith("FAILED ")]


def main() -> int:
    every = tuple(dict.fromkeys(t for b in BUGS for t in b.tests))
    bad = 0
    with tempfile.TemporaryDirectory(prefix="known-bugs-") as tmp:
        copy = Path(tmp)
        _copy(copy)
        if failed := _failures(copy, every):
            print(f"the unchanged code fails its own tests: {failed}")
            return 1
        print(f"{'planted bug':<66} failing tests")
        for b in BUGS:
            target = copy / b.path
            text = target.read_text()
            if text.count(b.old) != 1:
                print(f"{b.name}: {b.path} no longer holds {b.old!r} once; update {__file__}")
                return 1
            target.write_text(text.replace(b.old, b.new))
            try:
                failed = _failures(copy, b.tests)
            finally:
                target.write_text(text)
            print(f"{b.name:<66} {len(failed)}")
            bad += not failed
    print("every planted bug is caught" if not bad else f"{bad} planted bug(s) pass the tests")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
