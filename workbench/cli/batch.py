"""Whole datasets: one job per scene or log, in this process, in ``--jobs`` worker
processes or as Ray tasks (``--ray [ADDRESS]``), under one progress bar. A job that fails
with a user error (or whose worker dies) is reported on its own line while the others go
on; the command then exits 2. Outputs are written atomically by the jobs themselves, so
a re-run skips what finished.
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


#: ``--ray`` without an address: a Ray started here, on this machine's cores.
LOCAL = "local"


def add_ray_flag(p) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL,
        metavar="ADDRESS",
        help="one Ray task per item: on a Ray started here, or on the cluster at ADDRESS "
        "(host:port of its head, as `ray start --head` prints; every node needs this "
        "package and the paths, docs/coarse.md)",
    )


def run_batch(
    fn: Callable[..., Any],
    jobs: Sequence[tuple],
    workers: int,
    desc: str,
    unit: str,
    ray: str | None = None,
) -> BatchResult:
    """Call ``fn(*job)`` for every job, ``workers`` at a time (1: in this process), or
    as Ray tasks on ``ray`` (:data:`LOCAL` or a cluster address)."""
    from tqdm import tqdm

    results: dict[int, Any] = {}
    failed: dict[int, str] = {}
    if ray is not None:
        session = _ray_session(ray)  # refused before the bar is drawn
    with tqdm(total=len(jobs), desc=desc, unit=unit, leave=False) as bar:
        if ray is not None:
            _run_ray(session, fn, jobs, results, failed, bar)
        elif workers == 1:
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


def _ray_session(address: str):
    """The ``ray`` module, initialised on ``address``; one line when it cannot be."""
    import os

    try:
        import ray
    except ImportError:
        raise InputError(
            "--ray", "needs the ray package (pip install 'semanticflow[ray]')"
        ) from None
    if address != LOCAL:
        _probe(address)  # ray.init retries an unreachable head for minutes
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    opts: dict[str, Any] = {
        "include_dashboard": False, "log_to_driver": False, "configure_logging": False,
    }  # fmt: skip
    try:
        if address == LOCAL:
            ray.init(num_cpus=os.cpu_count(), object_store_memory=200 * 1024**2, **opts)
        else:
            ray.init(address=address, **opts)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise InputError("--ray", f"cannot start Ray on {address} ({_first_line(e)})") from None
    return ray


def _probe(address: str) -> None:
    import socket

    host, _, port = address.removeprefix("ray://").rpartition(":")
    if not host or not port.isdigit():
        raise InputError("--ray", f"{address!r} is not a Ray head's host:port")
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise InputError("--ray", f"cannot reach the Ray head at {address} ({e})") from None


def _run_ray(ray, fn, jobs, results: dict, failed: dict, bar) -> None:
    from ray.exceptions import RayError, RayTaskError

    try:
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        pending = {task.remote(*job): k for k, job in enumerate(jobs)}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            k = pending.pop(ref)
            try:
                results[k] = ray.get(ref)
            except RayTaskError as e:  # the task raised: a user error is its one line
                cause = e.cause
                if isinstance(cause, InputError):
                    failed[k] = str(cause)
                elif "failed to import on the worker" in str(cause):
                    raise InputError(
                        "--ray",
                        "a Ray worker cannot import semanticflow: install it on every "
                        "node (docs/coarse.md)",
                    ) from None
                else:
                    raise cause from None
            except RayError as e:  # the worker died, or the node went away
                failed[k] = f"{jobs[k][0]}: its Ray worker failed ({type(e).__name__})"
            bar.update(1)
    finally:
        ray.shutdown()


def _first_line(e: BaseException) -> str:
    return (str(e).splitlines() or [type(e).__name__])[0][:200]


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
