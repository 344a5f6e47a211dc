"""The localizer contract: ``localize(image, instruction) -> list[Region]`` (step 1).

Real localizers ask a VLM for names once per episode and segment them on every probed
frame (``vlm.py`` + ``grounded.py``); the simulator has an oracle. ``reset()`` marks
the start of an episode.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence

import numpy as np

from byovla_jax.registry import Registry
from byovla_jax.types import Region
from byovla_jax.validate import check_images, check_regions


class Localizer(abc.ABC):
    """Finds the task-irrelevant regions of a frame.

    ``localize(image, instruction)`` gets the frame as the caller passed it (uint8[H, W, 3],
    possibly an ``AnnotatedFrame`` carrying ``types.frame_info``) and the instruction, and
    returns one ``Region`` per task-irrelevant object or background: a name, a kind
    ("object" or "background") and a bool[H, W] mask of the frame's size (an empty mask is
    allowed: the region is reported and left alone). ``reset()`` is called at the start of
    every episode (a localizer that caches per episode, e.g. the VLM's names, clears it).
    """

    #: True when the localizer reads what the frame carries (``types.frame_info``: a
    #: simulator's state or true regions), so it cannot run on frames that arrive over the
    #: network.
    needs_frame_info: bool = False

    @abc.abstractmethod
    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The task-irrelevant regions of ``image`` (uint8[H, W, 3]) for ``instruction``;
        masks bool[H, W]."""

    def reset(self) -> None:  # noqa: B027 - optional hook, a stateless localizer keeps it
        """Called at the start of an episode; the default does nothing."""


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


class FixedLocalizer(Localizer):
    """Returns the same regions for every frame (tests, scripted use, fixed cameras)."""

    def __init__(self, regions: Sequence[Region]):
        self.regions = list(regions)

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The fixed regions, checked against ``image``'s size (uint8[H, W, 3])."""
        check_images(image, name="image", batched=False)
        return check_regions(self.regions, image.shape)
