"""Whole datasets: one job per scene or log, in this process or ``--jobs`` worker
processes, under one progress bar. A job that fails with a user error (or whose worker
dies) is reported on its own line while the others go on; the command then exits 2.
Outputs are written atomically by the jobs themselves, so a re-run skips what finished.
"""

from __future__ import annotations

import multiprocessing
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from semanticflow_core.errors import InputError


@dataclass(frozen=True)
class BatchResult:
    """What a batch did: each finished job's return value, in the jobs' order, and one
    line per failed job."""

    done: list[Any]
    failed: list[str]


def run_batch(
    fn: Callable[..., Any], jobs: Sequence[tuple], workers: int, desc: str, unit: str
) -> BatchResult:
    """Call ``fn(*job)`` for every job, ``workers`` at a time (1: in this process)."""
    from tqdm import tqdm

    results: dict[int, Any] = {}
    failed: dict[int, str] = {}
    with tqdm(total=len(jobs), desc=desc, unit=unit, leave=False) as bar:
        if workers == 1:
            for k, job in enumerate(jobs):
                try:
                    results[k] = fn(*job)
                except InputError as e:
                    failed[k] = str(e)
                bar.update(1)
        else:
            ctx = multiprocessing.get_context("spawn")  # open3d and torch dislike fork
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futures = {pool.submit(fn, *job): k for k, job in enumerate(jobs)}
                for fut in as_completed(futures):
                    k = futures[fut]
                    try:
                        results[k] = fut.result()
                    except InputError as e:
                        failed[k] = str(e)
                    except BrokenProcessPool:  # a worker died (killed, out of memory)
                        failed[k] = f"{jobs[k][0]}: its worker process died"
                    bar.update(1)
    return BatchResult([results[k] for k in sorted(results)], [failed[k] for k in sorted(failed)])


def report_failures(result: BatchResult, total: int, what: str) -> int:
    """Print one error line per failed job and a count; the exit status (0 or 2)."""
    for line in result.failed:
        print(f"semanticflow: error: {line}", file=sys.stderr)
    if not result.failed:
        return 0
    if total > 1:  # stdout: the error lines above stay one per failure
        print(
            f"{len(result.failed)} of {total} {what} failed; run the same command again "
            "to retry them (finished ones are skipped)"
        )
    return 2
