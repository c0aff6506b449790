"""Frozen config dataclasses whose tunable fields declare their bounds once.

A field made with :func:`param` carries its help text, bounds and step in
``dataclasses.field(metadata=...)``. ``__post_init__`` of :class:`Config` checks every
bound, and the viewers build their sliders from the same declaration, so a threshold's
range is written in exactly one place.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import typing
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .errors import InputError

C = TypeVar("C", bound="Config")


def param(
    default: Any,
    doc: str,
    *,
    lo: float | None = None,
    hi: float | None = None,
    step: float | None = None,
    lo_open: bool = False,
) -> Any:
    """A config field with its help text and, for numbers, its bounds and slider step.

    ``lo_open`` makes the lower bound exclusive (``value > lo``), for quantities such as
    a DBSCAN eps that must be strictly positive.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "step": step, "lo_open": lo_open}
    if isinstance(default, list | dict | set):
        raise TypeError("mutable defaults are not allowed in a frozen config; use a tuple")
    return dataclasses.field(default=default, metadata=meta)


@dataclasses.dataclass(frozen=True)
class Config:
    """Base class: checks every declared bound after construction."""

    def __post_init__(self) -> None:
        hints = _hints(type(self))
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            _check_type(f"{type(self).__name__}.{f.name}", value, hints[f.name])
            lo, hi = f.metadata.get("lo"), f.metadata.get("hi")
            if lo is None and hi is None:
                continue
            if not isinstance(value, int | float) or isinstance(value, bool):
                continue
            name = f"{type(self).__name__}.{f.name}"
            if not math.isfinite(value):
                raise InputError(name, f"must be a finite number, got {value}")
            if lo is not None:
                bad = value <= lo if f.metadata.get("lo_open") else value < lo
                if bad:
                    op = ">" if f.metadata.get("lo_open") else ">="
                    raise InputError(name, f"must be {op} {lo}, got {value}")
            if hi is not None and value > hi:
                raise InputError(name, f"must be <= {hi}, got {value}")

    def to_dict(self) -> dict[str, Any]:
        """Plain, JSON-ready dict (nested configs become nested dicts, tuples lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls: type[C], data: dict[str, Any], source: str = "config") -> C:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming ``source``."""
        hints = typing.get_type_hints(cls)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise InputError(source, f"unknown {cls.__name__} keys: {', '.join(unknown)}")
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            hint = hints[key]
            if isinstance(hint, type) and issubclass(hint, Config) and isinstance(value, dict):
                value = hint.from_dict(value, source)
            elif isinstance(value, list):
                value = tuple(value)
            kwargs[key] = value
        return cls(**kwargs)

    @classmethod
    def load(cls: type[C], path: str | Path) -> C:
        """A config from a JSON file (any subset of fields), errors naming the file."""
        path = Path(path)
        if not path.is_file():
            raise InputError(path, "no such file")
        try:
            data = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            raise InputError(path, f"not valid JSON ({e})") from None
        if not isinstance(data, dict):
            raise InputError(path, "expected a JSON object of config fields")
        try:
            return cls.from_dict(data, source=str(path))
        except InputError as e:
            if e.source == str(path):
                raise
            raise InputError(path, str(e)) from None
        except TypeError as e:
            raise InputError(path, f"bad config value ({e})") from None

    def save(self, path: str | Path) -> None:
        """The resolved config as sorted JSON, written atomically (:meth:`load` reads it)."""
        from .atomic import atomic_path

        with atomic_path(Path(path)) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True) + "\n")

    def digest(self) -> str:
        """Short stable hash of the resolved config (sorted-key JSON, SHA-256)."""
        blob = json.dumps(self.to_dict(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_type(name: str, value: Any, hint: Any) -> None:
    """Reject values of the wrong kind (from JSON, say) with a message naming the field."""
    origin = typing.get_origin(hint)
    if hint is bool:
        ok = isinstance(value, bool | np.bool_)
    elif hint is int:
        ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    elif hint is float:
        ok = isinstance(value, int | float | np.integer | np.floating) and not isinstance(
            value, bool
        )
    elif hint is str:
        ok = isinstance(value, str)
    elif origin is tuple:
        ok = isinstance(value, tuple)
        args = typing.get_args(hint)
        if ok and args and args[-1] is not Ellipsis and len(args) != len(value):
            raise InputError(name, f"must have {len(args)} values, got {len(value)}")
        if ok and args:
            for v in value:
                _check_type(name, v, args[0])
    else:
        return  # nested configs and unions check themselves
    if not ok:
        kind = getattr(hint, "__name__", str(hint))
        raise InputError(name, f"must be {kind}, got {value!r}")


def tunables(cfg_cls: type[Config]) -> list[dataclasses.Field]:
    """Fields of ``cfg_cls`` that declare both bounds: the ones a UI can put on a slider."""
    return [
        f
        for f in dataclasses.fields(cfg_cls)
        if f.metadata.get("lo") is not None and f.metadata.get("hi") is not None
    ]
