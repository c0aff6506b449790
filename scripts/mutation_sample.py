"""Run mutmut on a seeded random sample of each package's mutants (make mutation-sample).

The full run (``make mutation``) tests every one of the ~8,100 mutants of ``losses``,
``eval``, ``coarse`` and ``data``: hours on two cores. A uniform sample of N per
package estimates each package's kill rate to within about ±1/√N (95 %: ±2·√(p(1−p)/N))
in a fraction of that time. The sample is drawn from the mutants mutmut generated (its
``mutants/**/*.py.meta``); when there are none yet, it has mutmut generate them first.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
from pathlib import Path

from mutation_report import PACKAGES, ROOT, STATUS  # one table of mutmut's exit codes

KILLED = {code for code, status in STATUS.items() if status in ("killed", "timeout")}


def names_by_package(mutants: Path) -> tuple[dict[str, list[str]], dict[str, int | None]]:
    """Each package's mutant names, and every mutant's last exit code (None: not run)."""
    out: dict[str, list[str]] = {p: [] for p in PACKAGES}
    codes: dict[str, int | None] = {}
    for meta in sorted(mutants.rglob("*.py.meta")):
        pkg = meta.relative_to(mutants).parts[1]
        if pkg in out:
            by_name = json.loads(meta.read_text()).get("exit_code_by_key", {})
            out[pkg] += sorted(by_name)
            codes.update(by_name)
    return out, codes


def _mutmut() -> str:
    return str(Path(sys.executable).with_name("mutmut"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-package", type=int, default=150, help="mutants drawn per package")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--packages", nargs="+", default=list(PACKAGES), choices=PACKAGES)
    ap.add_argument("--list", type=Path, help="write the drawn names here instead of running")
    ap.add_argument("--unkilled", action="store_true",
                    help="run only the drawn mutants not killed yet")  # fmt: skip
    args = ap.parse_args(argv)
    names, codes = names_by_package(ROOT / "mutants")
    if not any(names.values()):
        # mutmut has no generate-only command: a run filtered to a name that matches
        # nothing generates the mutants and collects the test stats, then stops
        print("mutation_sample: generating the mutants first (a few minutes)")
        subprocess.run([_mutmut(), "run", "__no_such_mutant__"], cwd=ROOT,
                       env={**os.environ, "OMP_NUM_THREADS": "1"}, capture_output=True)  # fmt: skip
        names, codes = names_by_package(ROOT / "mutants")
    if not any(names.values()):
        print("mutation_sample: mutmut generated no mutants (run mutmut run to see why)")
        return 2
    rng = random.Random(args.seed)
    drawn = []
    for pkg in args.packages:
        pool = names[pkg]
        got = rng.sample(pool, min(args.per_package, len(pool)))
        if args.unkilled:
            got = [n for n in got if codes.get(n) not in KILLED]
        drawn += got
        print(f"{pkg}: {len(got)} of {len(pool)} mutants to run")
    if args.list:
        args.list.write_text("\n".join(drawn) + "\n")
        return 0
    if not args.unkilled:  # what mutation_report.py --sample scores
        (ROOT / "mutants" / "sample.txt").write_text("\n".join(drawn) + "\n")
    cmd = [_mutmut(), "run", "--max-children", "2", *drawn]
    return subprocess.run(cmd, cwd=ROOT, env={**os.environ, "OMP_NUM_THREADS": "1"}).returncode


if __name__ == "__main__":
    sys.exit(main())
