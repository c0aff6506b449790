"""Atomic output: write to a temporary name in the target folder, then rename.

A crash or Ctrl-C in the middle never leaves a half-written file under the final name,
and an existing file is only replaced once the new one is complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The temporary file is removed if the block raises (including KeyboardInterrupt).
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; outputs get normal modes
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def check_output_file(target: str | Path | None) -> None:
    """Raise :class:`InputError` where ``target`` cannot become a file (a folder is there,
    or its parent is a file); ``None`` (an output not asked for) passes."""
    if target is None:
        return
    target = Path(target)
    if target.is_dir():
        raise InputError(target, "is a folder; give a file name for this output")
    parent = next((p for p in target.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise InputError(target, f"cannot be written: {parent} is a file, not a folder")
