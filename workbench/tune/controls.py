"""Streamlit widgets built from a config class's field metadata.

Each threshold is declared once, in ``semanticflow_core/coarse/config.py`` (``param``:
doc, lo, hi, step); this module turns those declarations into widgets, so a bound
changed there changes the slider here. A numeric field with both bounds becomes a
slider (a number box when the range holds more than 1000 steps), a bool a checkbox, a
string with declared choices a drop-down. Widget keys are ``section.field``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from semanticflow_core.coarse.config import CoarseConfig
from semanticflow_core.config import FieldSpec, field_specs

#: Sub-configs of CoarseConfig in the order the sidebar shows them.
SECTIONS = ("dynamic", "cluster", "ego", "ground")


@dataclass(frozen=True)
class Control:
    """One widget: where its value goes (``section.name``) and how it is bounded."""

    section: str
    name: str
    kind: str  # "slider" | "number" | "checkbox" | "select"
    default: Any
    doc: str
    lo: float | None = None  # the least valid value (one step above an open bound)
    hi: float | None = None
    step: float | None = None
    is_int: bool = False
    options: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        return f"{self.section}.{self.name}"

    @property
    def numeric(self) -> bool:
        return self.kind in ("slider", "number")

    @property
    def decimals(self) -> int:
        if self.is_int or not self.step:
            return 0
        return max(0, -math.floor(math.log10(self.step) + 1e-9))

    def clean(self, value: Any) -> Any:
        """A widget value as the field wants it (slider floats drift: 0.15000000000000002)."""
        if self.is_int:
            return int(value)
        if self.kind in ("slider", "number"):
            return round(float(value), self.decimals + 2)
        return value


def controls(cfg_cls: type[CoarseConfig] = CoarseConfig) -> list[Control]:
    """The widgets of every sub-config of ``cfg_cls`` in :data:`SECTIONS` order, from the
    core's one reader of the declarations (:func:`~semanticflow_core.config.field_specs`)."""
    defaults = cfg_cls()
    out = []
    for section in SECTIONS:
        for spec in field_specs(getattr(defaults, section)):
            out.append(_control(section, spec))
    return out


def _control(section: str, spec: FieldSpec) -> Control:
    name = spec.path[-1]
    if spec.kind == "bool":
        return Control(section, name, "checkbox", spec.value, spec.doc)
    if spec.kind == "choice":
        return Control(section, name, "select", spec.value, spec.doc, options=spec.choices)
    kind = "slider" if spec.widget == "slider" else "number"
    is_int = spec.kind == "int"
    return Control(section, name, kind, spec.value, spec.doc, spec.lo, spec.hi, spec.step, is_int)


def values_of(cfg: CoarseConfig, ctrls: list[Control]) -> dict[str, Any]:
    """``section.name`` -> value of ``cfg``, for filling the widgets."""
    return {c.key: getattr(getattr(cfg, c.section), c.name) for c in ctrls}


def config_from_values(values: dict[str, Any], ctrls: list[Control], base: CoarseConfig):
    """``base`` with every control's value (raises InputError for a nonsense combination)."""
    data = base.to_dict()
    for c in ctrls:
        if c.key in values:
            data[c.section][c.name] = c.clean(values[c.key])
    return CoarseConfig.from_dict(data, source="the thresholds")


def sweep_values(c: Control, n: int) -> list:
    """``n`` values spread evenly over the control's bounds, on its step grid (``lo`` is
    the least valid value, one step in from an open bound; ints are unique, so there may
    be fewer than ``n``)."""
    if not c.numeric:
        raise ValueError(f"{c.key} is not numeric")
    assert c.lo is not None and c.hi is not None and c.step is not None  # numeric
    lo, hi, step = c.lo, c.hi, c.step
    raw = np.linspace(lo, hi, max(n, 2))
    snapped = lo + np.round((raw - lo) / step) * step
    vals = [c.clean(v) for v in np.clip(snapped, lo, hi)]
    return list(dict.fromkeys(vals))


def widget(where, c: Control) -> Any:
    """Draw ``c`` into ``where`` (``st`` or a container). Its value lives in session state
    under ``c.key``, which the page fills before drawing (so presets can set it)."""
    label = c.name
    if c.kind == "checkbox":
        return where.checkbox(label, key=c.key, help=c.doc)
    if c.kind == "select":
        return where.selectbox(label, c.options, key=c.key, help=c.doc)
    assert c.lo is not None and c.hi is not None and c.step is not None  # a number
    lo: int | float
    hi: int | float
    step: int | float
    if c.is_int:
        lo, hi, step, fmt = int(c.lo), int(c.hi), int(c.step), None
    else:
        lo, hi, step, fmt = float(c.lo), float(c.hi), float(c.step), f"%.{c.decimals}f"
    if c.kind == "slider":
        return where.slider(
            label, min_value=lo, max_value=hi, step=step, format=fmt, key=c.key, help=c.doc
        )
    return where.number_input(
        label, min_value=lo, max_value=hi, step=step, format=fmt, key=c.key, help=c.doc
    )
