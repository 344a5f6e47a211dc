"""The SAM2 / SAM3 image processors' pixel rules in plain torch (their own code needs
torchvision, which cannot sit beside the pinned CPU torch): the frame squashed into the
model's square input, and masks brought back from the model's square grid.

Shared by ``grounded`` (SAM2) and ``sam3``; torch is imported inside the functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.types import Image


def square_pixels(image: Image, size: int, mean: Sequence[float], std: Sequence[float]):
    """f32[1, 3, size, size] torch model input: antialiased bilinear resize of the whole frame
    to the model's square input (no padding, aspect not kept), scaled to [0, 1], then
    (x - mean) / std."""
    import torch

    x = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float()
    x = torch.nn.functional.interpolate(
        x, size=(size, size), mode="bilinear", align_corners=False, antialias=True
    )
    mean_t = torch.tensor(tuple(mean), dtype=torch.float32).view(1, 3, 1, 1)
    std_t = torch.tensor(tuple(std), dtype=torch.float32).view(1, 3, 1, 1)
    return (x / 255.0 - mean_t) / std_t


def upsample(maps, shape: tuple[int, int]):
    """f32[N, h, w] torch maps on the model's square grid -> f32[N, H, W] over the frame,
    bilinear with align_corners=False (the processors' mask post-processing)."""
    import torch

    return torch.nn.functional.interpolate(
        maps.float()[:, None], size=tuple(shape), mode="bilinear", align_corners=False
    )[:, 0]
