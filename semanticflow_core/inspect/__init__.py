"""What the workbench shows per frame: coarse labels, prediction, losses and metrics,
computed with a Trace (viewer-free; the workbench renders it)."""

from .scene import inspect_scene, load_setup
from .state import CONFUSION_NAMES, FrameState, LossView, ModelSetup, frame_state

__all__ = [
    "CONFUSION_NAMES",
    "FrameState",
    "LossView",
    "ModelSetup",
    "frame_state",
    "inspect_scene",
    "load_setup",
]
