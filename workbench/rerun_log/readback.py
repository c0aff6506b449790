"""Reading a recording back (rerun 0.41: ``rerun.chunk.RrdReader``) as numpy, per entity
and row, for the tests and the benchmark's size breakdown."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from semanticflow_core.errors import InputError

TIMELINES = ("frame", "sensor_time", "gru_iter", "step")


@dataclass
class Row:
    """One logged row: its times and its components (``"Points3D:positions"`` ...)."""

    times: dict[str, int]
    components: dict[str, object]

    def array(self, component: str) -> np.ndarray:
        return np.asarray(self.components[component])


@dataclass
class Recording:
    rows: dict[str, list[Row]] = field(default_factory=lambda: defaultdict(list))
    static: dict[str, dict[str, object]] = field(default_factory=lambda: defaultdict(dict))
    nbytes: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    @property
    def entities(self) -> set[str]:
        return set(self.rows) | set(self.static)

    def at(self, entity: str, **times: int) -> list[Row]:
        """The rows of ``entity`` logged at the given times (e.g. ``frame=2``)."""
        return [r for r in self.rows[entity] if all(r.times.get(k) == v for k, v in times.items())]

    def one(self, entity: str, **times: int) -> Row:
        rows = self.at(entity, **times)
        if len(rows) != 1:
            raise AssertionError(f"{entity} at {times}: {len(rows)} rows, expected 1")
        return rows[0]


def _value(cell):
    """A list cell as numpy: lists of fixed-size vectors become (n, k) arrays."""
    import pyarrow as pa

    if cell is None or not cell.is_valid:
        return None
    values = cell.values
    if isinstance(values, pa.FixedSizeListArray):
        n = values.type.list_size
        return values.flatten().to_numpy(zero_copy_only=False).reshape(-1, n)
    if pa.types.is_primitive(values.type):
        return values.to_numpy(zero_copy_only=False)
    return values.to_pylist()


def read_recording(path: str | Path) -> Recording:
    try:
        from rerun.chunk import RrdReader
    except ImportError:
        raise InputError("rerun", "reading recordings needs rerun-sdk 0.41") from None
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    out = Recording()
    for chunk in RrdReader(path).stream():
        rb = chunk.to_record_batch()
        entity = chunk.entity_path.lstrip("/")
        out.nbytes[entity] += rb.nbytes
        skip = {"rerun.controls.RowId", "log_time", *TIMELINES}
        names = [n for n in rb.schema.names if n not in skip]
        if chunk.is_static:
            for n in names:
                out.static[entity][n] = _value(rb.column(n)[0])
            continue
        times = {t: rb.column(t) for t in TIMELINES if t in rb.schema.names}
        for i in range(rb.num_rows):
            ts = {}
            for t, col in times.items():
                v = col[i]
                if v.is_valid:
                    ts[t] = int(v.cast("int64").as_py()) if t == "sensor_time" else int(v.as_py())
            comps = {n: _value(rb.column(n)[i]) for n in names}
            out.rows[entity].append(Row(ts, {k: v for k, v in comps.items() if v is not None}))
    return out
