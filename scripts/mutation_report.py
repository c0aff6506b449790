"""Killed and surviving mutants per package, from the last ``mutmut run`` (make mutation).

Reads mutmut's own results (``mutants/**/*.py.meta``: the exit code of the tests on
each mutant) and prints one row per core package. A mutant counts as killed when the
tests failed on it or timed out; "no tests" (no test reaches the mutated function) and
"suspicious" count against the score, as survivors do; mutants not yet checked (a
sampled run, make mutation-sample) are left out of it. ``--survivors FILE`` writes
every survivor's diff (``mutmut show``) to FILE, grouped by module.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("losses", "eval", "coarse", "data")
TARGET = {"losses": 0.9, "eval": 0.9, "coarse": 0.8, "data": 0.8}  # issue 32
#: mutmut's exit code of the tests on a mutant -> what it means (mutation_sample.py too).
STATUS = {1: "killed", 3: "killed", 36: "timeout", -24: "timeout", 24: "timeout",
          152: "timeout", 255: "timeout", 0: "survived", 5: "no tests", 33: "no tests",
          34: "skipped", None: "not checked"}  # fmt: skip


def results(mutants: Path) -> dict[str, dict[str, str]]:
    """module path -> mutant name -> status."""
    out: dict[str, dict[str, str]] = {}
    for meta in sorted(mutants.rglob("*.py.meta")):
        rel = meta.relative_to(mutants).as_posix()[: -len(".meta")]
        codes = json.loads(meta.read_text()).get("exit_code_by_key", {})
        out[rel] = {k: STATUS.get(v, "suspicious") for k, v in codes.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mutants", type=Path, default=ROOT / "mutants")
    ap.add_argument("--survivors", type=Path, help="write every survivor's diff here")
    ap.add_argument("--sample", action="store_true",
                    help="score only the last sample (mutants/sample.txt)")  # fmt: skip
    args = ap.parse_args(argv)
    res = results(args.mutants)
    generated = Counter()
    for module, by_name in res.items():
        generated[module.split("/")[1] if module.count("/") >= 2 else module] += len(by_name)
    if args.sample:
        keep = set((args.mutants / "sample.txt").read_text().split())
        res = {m: {k: v for k, v in by.items() if k in keep} for m, by in res.items()}
    if not res:
        print(f"mutation_report: no mutmut results under {args.mutants} (run make mutation)")
        return 2
    per: dict[str, Counter] = defaultdict(Counter)
    survivors: dict[str, list[str]] = defaultdict(list)
    for module, by_name in res.items():
        pkg = module.split("/")[1] if module.count("/") >= 2 else module
        for name, status in by_name.items():
            per[pkg][status] += 1
            if status not in ("killed", "timeout", "skipped", "not checked"):
                survivors[module].append(name)
    cols = ("killed", "timeout", "survived", "no tests", "suspicious")
    print(f"{'package':<8} " + " ".join(f"{c:>10}" for c in cols)
          + "     tested  generated  killed %  target")  # fmt: skip
    short = False
    for pkg in PACKAGES:
        c = per.get(pkg, Counter())
        tested = sum(c[k] for k in cols)
        share = (c["killed"] + c["timeout"]) / tested if tested else float("nan")
        miss = not tested or share < TARGET[pkg]
        short |= miss
        counts = " ".join(f"{c[k]:>10}" for k in cols)
        flag = ("  (short)" if miss else "") + ("  (sample)" if tested < generated[pkg] else "")
        print(f"{pkg:<8} {counts} {tested:>10} {generated[pkg]:>10}"
              f"  {100 * share:8.1f}  {100 * TARGET[pkg]:5.0f}{flag}")  # fmt: skip
    if args.survivors:
        parts = []
        for module in sorted(survivors):
            parts.append(f"## {module}\n")
            for name in survivors[module]:
                diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=ROOT,
                                      capture_output=True, text=True).stdout  # fmt: skip
                parts.append(f"### {name} ({res[module][name]})\n\n```diff\n{diff.strip()}\n```\n")
        args.survivors.write_text("\n".join(parts))
        print(f"{sum(map(len, survivors.values()))} survivors written to {args.survivors}")
    return 1 if short else 0


if __name__ == "__main__":
    sys.exit(main())
