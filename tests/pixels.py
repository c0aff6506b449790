"""Reading pictures back: how many pixels of a colour a PNG holds, in a part of it."""

from pathlib import Path

import numpy as np


def rgb(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 pixels of a PNG."""
    import matplotlib.image

    img = matplotlib.image.imread(str(path))
    return np.round(img[..., :3] * 255).astype(np.uint8)


def count(img: np.ndarray, colour: str, cols: tuple[float, float] = (0.0, 1.0), tol=24) -> int:
    """Pixels within ``tol`` (max over R, G, B) of ``colour`` ("#rrggbb") in the columns
    from ``cols[0]`` to ``cols[1]`` of the width (a panel of a side-by-side figure)."""
    want = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    w = img.shape[1]
    part = img[:, int(cols[0] * w) : int(cols[1] * w)].astype(int)
    return int((np.abs(part - want).max(axis=2) <= tol).sum())
