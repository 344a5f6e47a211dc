"""A localizer that reads the regions carried by the frame it is given.

Robots that localize themselves (the kitchenette's oracle, a perception stack of their own)
send ``regions`` with every observation; the server attaches them to the frame
(``types.annotate(image, regions=...)``) and hands it to BYOVLA, which passes it to this
localizer. A dataset that knows its frames' regions can attach them the same way. By name:
``LOCALIZERS.create("client_regions")``.

    loc = ClientRegionsLocalizer()
    loc.localize(annotate(image, regions=regions), instruction)   # -> those regions, checked

A frame without ``regions`` (or ``regions=None``) makes ``localize`` raise, so BYOVLA acts
on the unedited frame and its report says why; an empty list means "nothing
task-irrelevant here".
"""

from __future__ import annotations

import numpy as np

from byovla_jax.localize.base import Localizer
from byovla_jax.types import Region, frame_info
from byovla_jax.validate import check_images, check_regions

NAME = "client_regions"


class ClientRegionsLocalizer(Localizer):
    """Localizer protocol over the regions the frame carries (``frame_info(image)["regions"]``)."""

    name = NAME

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The regions ``image`` (uint8[H, W, 3]) carries, each mask checked to be bool[H, W].

        ``instruction`` is not read. ValueError when the frame carries no ``regions`` or a mask
        does not match the image.
        """
        check_images(image, name="image", batched=False)
        regions = frame_info(image).get("regions")
        if regions is None:
            raise ValueError(
                "the frame carries no 'regions' (list of {name, kind, mask}): this localizer "
                "uses the regions sent with the observation"
            )
        return check_regions(list(regions), image.shape)

    def reset(self) -> None:
        """Nothing to forget: the regions come with every frame."""
        pass
