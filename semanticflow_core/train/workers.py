"""DataLoader workers that die with the run and never inherit a held lock.

A forked worker inherits every lock the training process held at the fork (HDF5's, an
OpenMP pool's, a logging handler's): one taken while another thread held it waits on it
forever. And a worker whose parent is SIGKILLed is not told (no handler runs): one left
asleep in such a wait outlived a killed ``train`` by 28 minutes, 435 MB resident, the
deleted scene still open (issue 37). So the workers are *spawned* (a fresh interpreter:
no inherited lock; the dataset is pickled to it, and each Scene opens its HDF5 file in the
process that reads it), and each asks the kernel to SIGKILL it when its parent dies
(Linux's ``PR_SET_PDEATHSIG``), whatever it is doing then.
"""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import sys
from typing import Any

_PR_SET_PDEATHSIG = 1


def _die_with(parent_pid: int, _worker_id: int) -> None:
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent_pid:  # the parent died before the request was made
        os._exit(1)


def loader_options(workers: int) -> dict[str, Any]:
    """DataLoader keyword arguments for ``workers`` worker processes (none for 0)."""
    if workers == 0:
        return {}
    return {
        "multiprocessing_context": "spawn",
        "worker_init_fn": functools.partial(_die_with, os.getpid()),
    }
