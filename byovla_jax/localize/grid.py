"""A fixed-region grid localizer, for data without labels (offline sweeps on real frames).

The frame is cut into ``rows x cols`` rectangular cells (the last row/column absorbs the
remainder), each returned as one region named ``"r{i}c{j}"``. Sweeping Delta over the
cells gives a coarse sensitivity map of the policy without any segmentation model.
"""

from __future__ import annotations

import numpy as np

from byovla_jax.localize.base import Localizer
from byovla_jax.types import REGION_KINDS, Region
from byovla_jax.validate import check_images


def grid_masks(height: int, width: int, rows: int, cols: int) -> np.ndarray:
    """bool[rows * cols, H, W]: cell (i, j) at index i * cols + j; cells tile the frame."""
    if rows < 1 or cols < 1:
        raise ValueError(f"grid must have at least 1 row and 1 column, got {rows}x{cols}")
    if rows > height or cols > width:
        raise ValueError(f"grid {rows}x{cols} is finer than the {height}x{width} image")
    ys = np.linspace(0, height, rows + 1).round().astype(int)
    xs = np.linspace(0, width, cols + 1).round().astype(int)
    masks = np.zeros((rows * cols, height, width), dtype=bool)
    for i in range(rows):
        for j in range(cols):
            masks[i * cols + j, ys[i] : ys[i + 1], xs[j] : xs[j + 1]] = True
    return masks


class GridLocalizer(Localizer):
    """Returns the same ``rows x cols`` grid cells for every frame.

    Args:
      rows, cols: grid size.
      kind: how the probe perturbs the cells: "object" (blur) or "background" (noise).
    """

    def __init__(self, rows: int = 3, cols: int = 3, kind: str = "object"):
        if kind not in REGION_KINDS:
            raise ValueError(f"kind must be one of {REGION_KINDS}, got {kind!r}")
        if rows < 1 or cols < 1:
            raise ValueError(f"grid must have at least 1 row and 1 column, got {rows}x{cols}")
        self.rows, self.cols, self.kind = int(rows), int(cols), kind

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The ``rows * cols`` cells of ``image`` (uint8[H, W, 3]) as regions of ``kind``.

        Named "r{i}c{j}", row-major; each mask is bool[H, W] (``grid_masks``). ``instruction``
        is not read.
        """
        check_images(image, name="image", batched=False)
        masks = grid_masks(image.shape[0], image.shape[1], self.rows, self.cols)
        return [
            Region(f"r{i}c{j}", self.kind, masks[i * self.cols + j])
            for i in range(self.rows)
            for j in range(self.cols)
        ]

    def reset(self) -> None:
        """Nothing to forget: the grid is the same on every frame."""
        pass
