"""Step 1 of Algorithm 1: find the task-irrelevant regions of a frame.

Localizers are chosen by name from ``LOCALIZERS`` ("fixed", "grid", "vlm_grounded"; the
simulator's "oracle" lives in ``byovla_jax.kitchenette.oracle``), resolved lazily
(``registry.BUILTINS``).
"""

from byovla_jax.localize.base import LOCALIZERS, FixedLocalizer, Localizer, check_regions

__all__ = ["LOCALIZERS", "FixedLocalizer", "Localizer", "check_regions"]
