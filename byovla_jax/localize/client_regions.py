"""A localizer that reads the regions the robot sent with its observation.

Robots that localize themselves (the kitchenette's oracle, a perception stack of their own)
send ``regions`` with every observation; the server hands them to BYOVLA through this
localizer (``byovla_jax.serving``). It is the default for a served policy that has no
localizer of its own; by name, ``LOCALIZERS.create("client_regions")``.

    loc = ClientRegionsLocalizer()
    loc.set_regions(observation.regions)     # before every step (None: none were sent)
    loc.localize(image, instruction)         # -> those regions, checked against the image

An observation without ``regions`` makes ``localize`` raise, so BYOVLA acts on the unedited
frame and its report says why; an empty list means "nothing task-irrelevant here".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from byovla_jax.types import Region
from byovla_jax.validate import check_images, check_regions

NAME = "client_regions"


class ClientRegionsLocalizer:
    """Localizer protocol over the regions of the current observation."""

    name = NAME

    def __init__(self):
        self._regions: list[Region] | None = None

    def set_regions(self, regions: Sequence[Region] | None) -> None:
        self._regions = None if regions is None else list(regions)

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        check_images(image, name="image", batched=False)
        if self._regions is None:
            raise ValueError(
                "the observation carried no 'regions' (list of {name, kind, mask}); this "
                "server localizes with the regions the robot sends"
            )
        return check_regions(self._regions, image.shape)

    def reset(self) -> None:
        self._regions = None
