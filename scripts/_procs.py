"""What the screenshot scripts share: free loopback ports, servers started in their own
process group, and stopping every process of that group, also on errors and SIGTERM.

Imported as ``from _procs import ...`` (a script's own folder is first on ``sys.path``).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time


def free_port() -> int:
    """A TCP port nothing listens on now, on loopback."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start(argv: list[str], **kw) -> subprocess.Popen:
    """A process in a new session: its group holds every child it starts."""
    return subprocess.Popen(argv, start_new_session=True, **kw)


def stop(proc: subprocess.Popen, wait_s: float = 10) -> None:
    """SIGTERM to the process's whole group, wait, SIGKILL to what is left (a leader
    that is gone may leave children behind)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        time.sleep(0.5)
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if proc.poll() is None:
        proc.wait()


def stop_on_sigterm() -> None:
    """SIGTERM raises KeyboardInterrupt, so a script's ``finally`` stops its servers."""

    def _raise(signum, frame) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _raise)
