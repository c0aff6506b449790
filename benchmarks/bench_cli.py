"""Command-line start-up: ``semanticflow --help`` and ``semanticflow info --help``
against, in the same run, a bare Python and the imports that building the parser used
to pay for (torch, scikit-learn, open3d, rerun; 4-7 s before workbench/cli/). Each a
fresh process, best of 5. The issue's aim: --help in at most 1.5 s."""

from __future__ import annotations

import subprocess
import sys

from _common import best_of, table

HEAVY = "import torch, sklearn.cluster, open3d, rerun"


def run(*args: str) -> None:
    subprocess.run([sys.executable, *args], check=True, capture_output=True)


def main() -> None:
    cases = [
        ("bare python", ["-c", "pass"]),
        ("semanticflow --help", ["-m", "workbench.cli", "--help"]),
        ("semanticflow info --help", ["-m", "workbench.cli", "info", "--help"]),
        ("the old parser's imports (torch, sklearn, open3d, rerun)", ["-c", HEAVY]),
    ]
    times = {name: best_of(lambda a=argv: run(*a), repeat=5) for name, argv in cases}
    base = times["bare python"]
    rows = [[name, t, t / base] for name, t in times.items()]
    table("CLI start-up (s, best of 5)", ["process", "seconds", "× bare python"], rows)


if __name__ == "__main__":
    main()
