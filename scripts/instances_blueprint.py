"""A Rerun blueprint (.rbl) that shows the predicted moving instances, looking at a point
(for docs/ pictures of one object: ``rerun_screenshot.py REC.rrd OUT.png --blueprint``).

    python scripts/instances_blueprint.py OUT.rbl --look 25,4,0.5 [--eye -8,-10,9]

One 3D view: frame t's points (the residual colours, as the harm layout draws them) and
the predicted instances in their colours, the camera following the car, ``--eye`` the
camera's offset from the point looked at.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from workbench.rerun_log import entities as E  # noqa: E402
from workbench.rerun_log.setup import APP_ID  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--look", default="25,4,0.5", help="X,Y,Z in the ego's frame (m)")
    ap.add_argument("--eye", default="-8,-10,9", help="the camera's offset from --look (m)")
    args = ap.parse_args()
    import rerun.blueprint as rrb

    look = [float(v) for v in args.look.split(",")]
    eye = [a + float(b) for a, b in zip(look, args.eye.split(","), strict=True)]
    view = rrb.Spatial3DView(
        name="Predicted instances", origin=E.WORLD, background=(18, 18, 24),
        contents=[f"+ {E.PC0}", f"+ {E.FLOW_RESIDUAL}", f"+ {E.INSTANCES_PRED}", f"+ {E.EGO}"],
        eye_controls=rrb.EyeControls3D(position=eye, look_target=look, eye_up=(0.0, 0.0, 1.0),
                                       tracking_entity=E.EGO),
    )  # fmt: skip
    rrb.Blueprint(view, collapse_panels=True).save(APP_ID, str(args.out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
