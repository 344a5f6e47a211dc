"""Step 1 of Algorithm 1: find the task-irrelevant regions of a frame.

Localizers are chosen by name from ``LOCALIZERS`` ("fixed", "client_regions", "grid",
"vlm_grounded", "vlm_sam3"), each module imported the first time its name is used; the
kitchenette's "oracle" is in the child registry ``byovla_jax.kitchenette.oracle.LOCALIZERS``.
"""

from byovla_jax.localize.base import LOCALIZERS, FixedLocalizer, Localizer, check_regions

__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "check_regions"]
