"""Data model, scene files, datasets and readers of public datasets."""

from .frame import Frame, FramePair
from .scene import Scene, SceneWriter, open_scene, scene_files

__all__ = ["Frame", "FramePair", "Scene", "SceneWriter", "open_scene", "scene_files"]
