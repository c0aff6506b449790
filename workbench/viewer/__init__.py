"""The Viser viewer of a scene: layers, colour-by, click-to-inspect and live coarse
thresholds (``semanticflow view``). viser is imported only when a server starts."""

from .app import ViewerApp

__all__ = ["ViewerApp"]
