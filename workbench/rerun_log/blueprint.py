"""The default Rerun blueprint: the scene in 3D with the layers a developer starts from,
error and loss views one tab away, time series of losses and metrics, the frame's
document and the selection panel (hovering a point shows its ψ ratio, EPE or loss).

A recording without flow labels but with a model and poses (``harm``: a real sequence)
has no EPE or segmentation to plot: its Scene view shows the points of t coloured by
‖F − F_ego‖ instead of their plain colour, and the harm scores take the metric views'
place."""

from __future__ import annotations

from typing import Any

from . import entities as E

# Visible when the recording opens; every other layer is one click away in the tree.
# pc0 holds frame t off the ground and ground the rest: shown together, the whole sweep.
SCENE_LAYERS = (E.PC0, E.GROUND, E.CLUSTERS, E.FLOW_PRED, E.FLOW_GT, E.TRAJECTORY)
HIDDEN_IN_SCENE = (
    E.PC1, E.DYNAMIC, E.CLUSTERS_RAW, E.ICP_RESIDUALS, E.GRU, E.FLOW_EPE, E.FLOW_RESIDUAL,
    E.FLOW_CONFUSION, E.INSTANCES, E.LOSS, E.COMPARE,
)  # fmt: skip


def _eye(rrb):
    # Behind and above the car, following it: the street ahead fills the view.
    return rrb.EyeControls3D(
        position=(-22.0, -12.0, 18.0), look_target=(10.0, 2.0, 0.0), eye_up=(0.0, 0.0, 1.0),
        tracking_entity=E.EGO,
    )  # fmt: skip


def compare_tab(rrb):
    """A and B side by side (the same eye, following the car: Rerun 0.41 cannot link
    two views' cameras while you drag, so both start from one), the delta below, and
    both models' metrics beside."""
    # The EPE layer draws the points off the ground; pc0 would cover it.
    common = [f"+ {E.GROUND}", f"+ {E.EGO}", f"+ {E.TRAJECTORY}"]
    a = rrb.Spatial3DView(
        name="A", origin=E.WORLD, eye_controls=_eye(rrb), background=(18, 18, 24),
        contents=[*common, f"+ {E.FLOW_PRED}", f"+ {E.FLOW_EPE}", f"+ {E.INSTANCES_PRED}"],
        overrides={E.INSTANCES_PRED: rrb.EntityBehavior(visible=False)},
    )  # fmt: skip
    b = rrb.Spatial3DView(
        name="B", origin=E.WORLD, eye_controls=_eye(rrb), background=(18, 18, 24),
        contents=[*common, f"+ {E.compared(E.FLOW_PRED)}", f"+ {E.compared(E.FLOW_EPE)}",
                  f"+ {E.compared(E.INSTANCES_PRED)}"],
        overrides={E.compared(E.INSTANCES_PRED): rrb.EntityBehavior(visible=False)},
    )  # fmt: skip
    delta = rrb.Spatial3DView(
        name="B − A (blue: B better)", origin=E.WORLD, eye_controls=_eye(rrb),
        background=(18, 18, 24), contents=[f"+ {E.EPE_DELTA}", f"+ {E.EGO}", f"+ {E.TRAJECTORY}"],
    )  # fmt: skip
    metrics = rrb.Vertical(
        rrb.TimeSeriesView(
            name="A vs B: 3-way and FD EPE (m)",
            origin=f"{E.METRICS}/compare",
            contents=[f"+ $origin/{m}/flow/{k}" for m in "AB" for k in ("three_way", "fd")],
        ),
        rrb.TimeSeriesView(
            name="A vs B: segmentation",
            origin=f"{E.METRICS}/compare",
            contents=[
                "+ $origin/A/seg/pq",
                "+ $origin/B/seg/pq",
                "+ $origin/A/seg/f1",
                "+ $origin/B/seg/f1",
            ],  # fmt: skip
        ),
    )
    return rrb.Horizontal(
        rrb.Vertical(rrb.Horizontal(a, b), delta), metrics, column_shares=[3, 1], name="Compare"
    )


def harm_views(rrb) -> tuple[list, list]:
    """(the harm series for the metric column, the harm tabs beside the frame's
    document): ``metrics/harm`` and ``metrics/motion`` of
    :mod:`semanticflow_core.inspect.harm_view`."""
    deviation = rrb.TimeSeriesView(
        name="Harm: ‖F − F_ego‖ median, p90 (m)", origin=E.HARM,
        contents=["+ $origin/**", "- $origin/share/**", "- $origin/band/**",
                  "- $origin/static_instances"],
    )  # fmt: skip
    shares = rrb.TimeSeriesView(name="Harm: share above (all; ψ-static)", origin=f"{E.HARM}/share")
    bands = rrb.TimeSeriesView(name="Harm by band (ψ-static moved)", origin=f"{E.HARM}/band")
    instances = rrb.TimeSeriesView(
        name="Instances on ψ-static", origin=f"{E.HARM}/static_instances"
    )
    motion = rrb.TimeSeriesView(
        name="Motion: share of dynamic points left short of their rigid fit",
        origin=f"{E.MOTION}/share_short",
    )
    return [deviation, shares, motion], [bands, instances]


def default_blueprint(compare: bool = False, harm: bool = False, losses: bool = True):
    """The layout above; with ``compare`` (an A/B recording) the Compare tab opens first;
    with ``harm`` (no flow labels; a model and poses) the harm layout of the module doc;
    without ``losses`` (no checkpoint, or predictions read from a file) no loss series."""
    from .setup import import_rerun

    import_rerun()
    import rerun.blueprint as rrb

    hidden: dict[Any, Any] = {p: rrb.EntityBehavior(visible=False) for p in HIDDEN_IN_SCENE}
    if harm:  # the same points as pc0, in the residual's colours
        hidden[E.PC0] = hidden.pop(E.FLOW_RESIDUAL)
    scene = rrb.Spatial3DView(
        name="Scene", origin=E.WORLD, overrides=hidden, eye_controls=_eye(rrb),
        background=(18, 18, 24),
    )  # fmt: skip
    errors = rrb.Spatial3DView(
        name="Errors",
        origin=E.WORLD,
        contents=[f"+ {E.FLOW_EPE}", f"+ {E.FLOW_RESIDUAL}", f"+ {E.FLOW_CONFUSION}",
                  f"+ {E.INSTANCES}/**", f"+ {E.EGO}", f"+ {E.TRAJECTORY}"],
        overrides={E.FLOW_CONFUSION: rrb.EntityBehavior(visible=False),
                   E.INSTANCES: rrb.EntityBehavior(visible=False),
                   # with the EPE (the same points) the residual is one click away
                   **({} if harm else {E.FLOW_RESIDUAL: rrb.EntityBehavior(visible=False)})},
        eye_controls=_eye(rrb),
        background=(18, 18, 24),
    )  # fmt: skip
    loss_view = rrb.Spatial3DView(
        name="Losses",
        origin=E.WORLD,
        contents=[f"+ {E.LOSS}/**", f"+ {E.EGO}"],
        eye_controls=_eye(rrb),
        background=(18, 18, 24),
    )  # fmt: skip
    gru = rrb.Spatial3DView(
        name="GRU iterations",
        origin=E.WORLD,
        contents=[f"+ {E.GRU}/**", f"+ {E.PC0}", f"+ {E.GROUND}", f"+ {E.EGO}"],
        eye_controls=_eye(rrb),
        background=(18, 18, 24),
    )  # fmt: skip
    if harm:  # no EPE, segmentation or pseudo-label quality without flow labels
        metric_views, tabs = harm_views(rrb)
    else:
        metric_views = [
            rrb.TimeSeriesView(
                name="Flow EPE (m)",
                origin=f"{E.METRICS}/flow",
                contents=["+ $origin/**", "- $origin/bucket/**"],
            ),
            rrb.TimeSeriesView(name="Segmentation", origin=f"{E.METRICS}/seg"),
            rrb.TimeSeriesView(name="Pseudo-labels", origin=f"{E.METRICS}/coarse"),
        ]
        tabs = [rrb.TimeSeriesView(name="Bucketed EPE", origin=f"{E.METRICS}/flow/bucket")]
    if losses:
        metric_views.insert(0, rrb.TimeSeriesView(name="Losses", origin=f"{E.METRICS}/loss"))
    series = rrb.Vertical(
        *metric_views,
        rrb.Tabs(
            rrb.TextDocumentView(name="Frame", origin=E.DOC),
            rrb.TextDocumentView(name="Config", origin=E.CONFIG_DOC),
            *tabs,
        ),
    )
    main = rrb.Horizontal(
        rrb.Tabs(scene, errors, *([loss_view] if losses else []), gru),
        series,
        column_shares=[3, 1],
        name="Scene",
    )
    top = rrb.Tabs(compare_tab(rrb), main) if compare else main
    return rrb.Blueprint(
        top,
        rrb.SelectionPanel(expanded=True),
        rrb.TimePanel(state="collapsed", timeline=E.FRAME, fps=2.0),
        rrb.BlueprintPanel(expanded=False),
        collapse_panels=False,
    )
