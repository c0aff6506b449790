"""Frozen config dataclasses whose tunable fields declare their bounds once.

A field made with :func:`param` carries its help text, bounds and step in
``dataclasses.field(metadata=...)``. ``__post_init__`` of :class:`Config` checks every
bound, and the viewers build their sliders from the same declaration, so a threshold's
range is written in exactly one place.
"""

from __future__ import annotations

import dataclasses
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
    choices: tuple[str, ...] | None = None,
) -> Any:
    """A config field with its help text and, for numbers, its bounds and slider step;
    for a string, the values it may take (``choices``: checked, and the UIs' drop-downs).

    ``lo_open`` makes the lower bound exclusive (``value > lo``), for quantities such as
    a DBSCAN eps that must be strictly positive.
    """
    meta = {"doc": doc, "lo": lo, "hi": hi, "step": step, "lo_open": lo_open, "choices": choices}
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
            allowed = f.metadata.get("choices")
            if allowed and value not in allowed:
                raise InputError(
                    f"{type(self).__name__}.{f.name}",
                    f"must be one of {', '.join(allowed)}, got {value!r}",
                )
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


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    """``cls``'s resolved field types, computed once per class."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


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
    elif isinstance(hint, type) and issubclass(hint, Config):
        ok = isinstance(value, hint)  # its own fields were checked when it was made
        if not ok:  # from JSON: a nested config must be an object of its fields
            raise InputError(name, f"must be an object of {hint.__name__} fields, got {value!r}")
    else:
        return  # unions check themselves
    if not ok:
        kind = getattr(hint, "__name__", str(hint))
        raise InputError(name, f"must be {kind}, got {value!r}")


#: Above this many steps a slider is too fine to drag; UIs show a number box instead.
MAX_SLIDER_STEPS = 1000


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """One tunable field as every UI reads it (Viser, Streamlit, the CLI's help).

    Attributes:
        path: field names from the top config down, e.g. ``("cluster", "eps_m")``.
        kind: ``"float"``, ``"int"``, ``"bool"`` or ``"choice"`` (a string with choices).
        value: the field's value in the config read.
        doc: the field's help text.
        lo, hi, step: the range a control offers and its step (None for a bool or a
            choice); ``lo`` is the least valid value, one step above an open bound.
        lo_open: the declared lower bound itself is invalid.
        choices: a choice's allowed values.
    """

    path: tuple[str, ...]
    kind: str
    value: Any
    doc: str
    lo: float | None = None
    hi: float | None = None
    step: float | None = None
    lo_open: bool = False
    choices: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return ".".join(self.path)

    @property
    def widget(self) -> str:
        """``"checkbox"``, ``"select"``, ``"slider"`` or ``"number"`` (too fine to drag)."""
        if self.kind == "bool":
            return "checkbox"
        if self.kind == "choice":
            return "select"
        assert self.lo is not None and self.hi is not None and self.step is not None  # a number
        steps = (self.hi - self.lo) / self.step
        return "slider" if steps <= MAX_SLIDER_STEPS else "number"


def field_specs(cfg: Config, prefix: tuple[str, ...] = ()) -> list[FieldSpec]:
    """The tunable fields of ``cfg`` and its nested configs, in declaration order: numbers
    with both bounds, bools, and strings with choices. The one reader of ``param``'s
    metadata; other fields are left to config files."""
    hints = _hints(type(cfg))
    out: list[FieldSpec] = []
    for f in dataclasses.fields(cfg):
        value, path = getattr(cfg, f.name), (*prefix, f.name)
        if isinstance(value, Config):
            out += field_specs(value, path)
            continue
        m, hint = f.metadata, hints[f.name]
        doc = m.get("doc", "")
        if hint is bool:
            out.append(FieldSpec(path, "bool", bool(value), doc))
        elif hint is str and m.get("choices"):
            out.append(FieldSpec(path, "choice", value, doc, choices=tuple(m["choices"])))
        elif hint in (int, float) and m.get("lo") is not None and m.get("hi") is not None:
            is_int = hint is int
            step = m.get("step") or (1 if is_int else (m["hi"] - m["lo"]) / 100)
            lo = m["lo"] + step if m.get("lo_open") else m["lo"]
            lo, hi = (int(lo), int(m["hi"])) if is_int else (lo, m["hi"])
            kind = "int" if is_int else "float"
            out.append(FieldSpec(path, kind, value, doc, lo, hi, step, bool(m.get("lo_open"))))
    return out


def _field(cls: type[Config], name: str) -> dataclasses.Field:
    return next(f for f in dataclasses.fields(cls) if f.name == name)


def field_choices(cls: type[Config], name: str) -> tuple[str, ...]:
    """A string field's declared choices (empty when it declares none)."""
    return tuple(_field(cls, name).metadata.get("choices") or ())


def field_help(cls: type[Config], name: str) -> str:
    """A field's doc and default, for a command-line flag that sets it (``--help``)."""
    f = _field(cls, name)
    if f.default is not dataclasses.MISSING:
        default = f.default
    else:  # a nested config or a tuple: its factory makes the default
        assert f.default_factory is not dataclasses.MISSING, name
        default = f.default_factory()
    return f"{f.metadata.get('doc', name)} (default {default})"
