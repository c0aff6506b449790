"""User-facing errors.

An :class:`InputError` is a problem with something the user gave (a file, a shape, a
threshold). The CLI prints it as one line, ``semanticflow: error: <source>: <problem>``,
and exits non-zero without a traceback. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad user input: names the offending file (or argument) and the problem."""

    def __init__(self, source: str | Path | None, problem: str):
        self.source = str(source) if source is not None else None
        self.problem = problem
        super().__init__(f"{self.source}: {problem}" if self.source else problem)

    def __reduce__(self):
        # Pickled as (source, problem), so one raised in a worker process (label --jobs,
        # DataLoader workers) reaches the CLI as itself, not as a BrokenProcessPool.
        return (type(self), (self.source, self.problem))


def require_file(path: str | Path) -> Path:
    """``path`` as a Path; :class:`InputError` when nothing is there or it is a folder."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder, not a file")
    if not path.is_file():
        raise InputError(path, "no such file")
    return path
