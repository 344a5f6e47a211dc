"""The localizer protocol: ``localize(image, instruction) -> list[Region]``.

Real localizers ask a VLM for names once per episode and segment them on every probed
frame (``vlm.py`` + ``grounded.py``); the simulator has an oracle. ``reset()`` marks
the start of an episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from byovla_jax.policies.base import check_images
from byovla_jax.registry import Registry
from byovla_jax.types import Region


@runtime_checkable
class Localizer(Protocol):
    def localize(self, image: np.ndarray, instruction: str) -> list[Region]: ...

    def reset(self) -> None: ...


LOCALIZERS: Registry[Localizer] = Registry("localizer")


def check_regions(regions: Sequence[Region], image_shape: tuple[int, ...]) -> list[Region]:
    """Checks every region's mask matches the image's [H, W]; raises ValueError naming it."""
    h, w = image_shape[:2]
    out = []
    for r in regions:
        if not isinstance(r, Region):
            raise ValueError(f"expected Region, got {type(r).__name__}")
        if r.mask.shape != (h, w):
            raise ValueError(
                f"region {r.name!r}: mask shape {r.mask.shape} "
                f"does not match image [H, W] = {(h, w)}"
            )
        out.append(r)
    return out


@LOCALIZERS.register("fixed")
class FixedLocalizer:
    """Returns the same regions for every frame (tests, scripted use, fixed cameras)."""

    def __init__(self, regions: Sequence[Region]):
        self.regions = list(regions)

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        check_images(image, name="image", batched=False)
        return check_regions(self.regions, image.shape)

    def reset(self) -> None:
        pass
