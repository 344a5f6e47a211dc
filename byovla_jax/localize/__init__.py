"""Step 1 of Algorithm 1: find the task-irrelevant regions of a frame."""

from byovla_jax.localize.base import LOCALIZERS, FixedLocalizer, Localizer, check_regions
from byovla_jax.localize.grounded import VlmGroundedLocalizer  # registers "vlm_grounded"

__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "VlmGroundedLocalizer", "check_regions"]
