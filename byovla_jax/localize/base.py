"""The localizer protocol: ``localize(image, instruction) -> list[Region]``.

Real localizers ask a VLM for names once per episode and segment them on every probed
frame (``vlm.py`` + ``grounded.py``); the simulator has an oracle. ``reset()`` marks
the start of an episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

from byovla_jax.registry import Registry
from byovla_jax.types import Region
from byovla_jax.validate import check_images, check_regions


@runtime_checkable
class Localizer(Protocol):
    def localize(self, image: np.ndarray, instruction: str) -> list[Region]: ...

    def reset(self) -> None: ...


LOCALIZERS: Registry[Localizer] = Registry(
    "localizer",
    {
        "fixed": "byovla_jax.localize.base:FixedLocalizer",
        "client_regions": "byovla_jax.localize.client_regions:ClientRegionsLocalizer",
        "grid": "byovla_jax.localize.grid:GridLocalizer",
        "vlm_grounded": "byovla_jax.localize.grounded:VlmGroundedLocalizer",
        "vlm_sam3": "byovla_jax.localize.sam3:VlmSam3Localizer",
        "oracle": "byovla_jax.benchmark.oracle:OracleLocalizer",  # a simulator's truth
    },
)

__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "check_regions"]  # check: ``validate``


class FixedLocalizer:
    """Returns the same regions for every frame (tests, scripted use, fixed cameras)."""

    def __init__(self, regions: Sequence[Region]):
        self.regions = list(regions)

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        check_images(image, name="image", batched=False)
        return check_regions(self.regions, image.shape)

    def reset(self) -> None:
        pass
