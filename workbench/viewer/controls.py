"""Config fields -> GUI controls, built from each field's declaration (``param``).

A tunable threshold declares its help text, bounds and step once, in its dataclass field
metadata (:func:`semanticflow_core.config.param`). :func:`control_specs` takes them from
the core's one reader (:func:`semanticflow_core.config.field_specs`), and
:func:`add_config_controls` turns each into a viser slider, number box or checkbox, so a
new threshold shows up in the viewer without a line of viewer code.
:meth:`ConfigControls.config` rebuilds the config from the controls' values; a
combination the config refuses raises its ``InputError``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from typing import Any

from semanticflow_core.config import Config, FieldSpec, field_specs

#: One control: a :class:`~semanticflow_core.config.FieldSpec` (the core's one reader of
#: the declarations).
ControlSpec = FieldSpec


def control_specs(cfg: Config) -> list[ControlSpec]:
    """The controls of every tunable number and bool of ``cfg`` and its nested configs,
    in order. Choices (method names) are left to config files here."""
    return [s for s in field_specs(cfg) if s.kind != "choice"]


def with_values(cfg: Config, values: dict[tuple[str, ...], Any]) -> Config:
    """``cfg`` with the fields at ``values``' paths replaced (nested configs rebuilt).

    Raises the config's ``InputError`` when the combination is invalid.
    """
    groups: dict[str, dict[tuple[str, ...], Any]] = {}
    changes: dict[str, Any] = {}
    for path, v in values.items():
        if len(path) == 1:
            changes[path[0]] = v
        else:
            groups.setdefault(path[0], {})[path[1:]] = v
    for name, sub in groups.items():
        changes[name] = with_values(getattr(cfg, name), sub)
    return dataclasses.replace(cfg, **changes)


def _cast(spec: ControlSpec, v: Any) -> Any:
    if spec.kind == "bool":
        return bool(v)
    if spec.kind == "int":
        return int(round(v))
    # Slider values carry float noise (0.1 + 0.2); keep the step's decimals.
    decimals = max(0, len(f"{spec.step:.10f}".rstrip("0").split(".")[1]))
    return round(float(v), decimals + 2)


class ConfigControls:
    """The viser controls of one config; rebuilds the config from their values."""

    def __init__(self, base: Config, specs: list[ControlSpec]):
        self.base = base
        self.specs = specs
        self.handles: dict[str, Any] = {}
        self.muted = False  # set while show() moves the controls: no change callbacks

    def values(self) -> dict[tuple[str, ...], Any]:
        return {s.path: _cast(s, self.handles[s.key].value) for s in self.specs}

    def config(self) -> Config:
        """The config the controls show (raises ``InputError`` when it is invalid)."""
        return with_values(self.base, self.values())

    def show(self, cfg: Config) -> None:
        """Move the controls to ``cfg``'s values without firing ``on_change``."""
        self.muted = True
        try:
            for s in self.specs:
                v = cfg
                for name in s.path:
                    v = getattr(v, name)
                self.handles[s.key].value = v
        finally:
            self.muted = False


def add_config_controls(
    gui,
    cfg: Config,
    on_change: Callable[[ControlSpec], None],
    folders: dict[str, str] | None = None,
    first: Iterable[tuple[str, ...]] = (),
) -> ConfigControls:
    """Add a control per tunable field of ``cfg`` to viser's ``gui``.

    Args:
        gui: ``server.gui``.
        cfg: the config whose values the controls start at.
        on_change: called with the spec of a control the user moved.
        folders: top-level field name -> folder title (default: the field name).
        first: paths shown first, in a "main thresholds" folder, open.
    """
    specs = control_specs(cfg)
    first = list(first)
    by_path = {s.path: s for s in specs}
    controls = ConfigControls(cfg, specs)

    def changed(spec: ControlSpec) -> None:
        if not controls.muted:
            on_change(spec)

    def add(spec: ControlSpec, label: str) -> None:
        hint = f"{spec.key}: {spec.doc}"
        if spec.widget == "checkbox":
            h = gui.add_checkbox(label, spec.value, hint=hint)
        elif spec.widget == "slider":
            h = gui.add_slider(label, spec.lo, spec.hi, spec.step, spec.value, hint=hint)
        else:
            h = gui.add_number(
                label, spec.value, min=spec.lo, max=spec.hi, step=spec.step, hint=hint
            )
        h.on_update(lambda _event, s=spec: changed(s))
        controls.handles[spec.key] = h

    if first:
        with gui.add_folder("Main thresholds"):
            for path in first:
                add(by_path[path], ".".join(path))
    groups: dict[str, list[ControlSpec]] = {}
    for s in specs:
        if s.path not in first:
            groups.setdefault(s.path[0] if len(s.path) > 1 else "", []).append(s)
    for group, members in groups.items():
        title = (folders or {}).get(group, group or type(cfg).__name__)
        with gui.add_folder(title, expand_by_default=False):
            for s in members:
                add(s, ".".join(s.path[1:]) or s.path[0])
    return controls
