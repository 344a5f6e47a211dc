"""Step 1 of Algorithm 1: find the task-irrelevant regions of a frame.

Localizers are chosen by name from ``LOCALIZERS`` ("fixed", "client_regions", "grid",
"vlm_grounded", "vlm_sam3", "oracle"), each module imported the first time its name is used;
"oracle" reads a simulator's truth from the frame (``byovla_jax.benchmark.oracle``).
"""

from byovla_jax.localize.base import LOCALIZERS, FixedLocalizer, Localizer, check_regions

__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "check_regions"]
