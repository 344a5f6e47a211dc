"""Step 1 of Algorithm 1: find the task-irrelevant regions of a frame."""

from byovla_jax.localize.base import LOCALIZERS, FixedLocalizer, Localizer, check_regions


@LOCALIZERS.register("vlm_grounded")
def _vlm_grounded(*args, **kwargs) -> Localizer:
    """VLM names + Grounding DINO/SAM2 masks (``grounded.VlmGroundedLocalizer``), lazily."""
    from byovla_jax.localize.grounded import VlmGroundedLocalizer

    return VlmGroundedLocalizer(*args, **kwargs)


@LOCALIZERS.register("vlm_sam3")
def _vlm_sam3(*args, **kwargs) -> Localizer:
    """VLM names + SAM3 masks tracked through the episode (``sam3.VlmSam3Localizer``), lazily."""
    from byovla_jax.localize.sam3 import VlmSam3Localizer

    return VlmSam3Localizer(*args, **kwargs)


__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "check_regions"]
