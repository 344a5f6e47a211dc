"""The visual sensitivity probe (step 2 of Algorithm 1) and Eq. 1.

Data flow of one probe, for a frame and its R task-irrelevant regions:

    image uint8[H, W, 3], masks bool[R, H, W]
      -> perturb_regions      uint8[R + 1, H, W, 3]   row 0 original, row i region i perturbed
                              (objects blurred, backgrounds noised, each inside its own mask)
      -> policy sampler       f32[R + 1, K, T, A]     ONE batched call, K samples per row,
                                                      common random numbers across rows
      -> deltas_from_actions  f32[R]                  Eq. 1 between row 0 and row i

With a policy that offers a pure sampler the three stages run as one jitted function
(``probe_program.probe_deltas``). A host-side policy (torch) gets the perturbed batch from a
jitted perturbation and is called once. ``run_probe`` is the one-frame call of the package's
one probe driver, ``batched.run_probe_batch`` (many frames in one call); the pieces (the
settings, the perturbation, Eq. 1, the jitted program) live in ``probe_program`` and are
re-exported here. Eq. 1 is the release's form: mean over the K samples and the T actions of
the chunk of ``sqrt(sum_a w_a * (a - a~)_a ** 2)``.

Retracing: the number of regions changes from scene to scene. To keep one compiled probe for
many R, the masks are padded with empty masks up to a bucket size (``ProbeConfig.buckets``;
default 1-6, 8, 10, 12, 16, 24, 32, then multiples of 16: ``padding.bucket_size``). A
padded row is the original image again (an empty mask perturbs nothing); its Delta is
dropped. Typical scenes have up to
about six regions, which run unpadded; above that a padded probe does at most ~1/8 more
work than needed (R = 7: 9 rows instead of 8) in exchange for one compilation per bucket.
Set ``buckets=None`` to run exactly R + 1 rows (one compilation per distinct R).

Keys: ``k_perturb, k_policy = probe_keys(key)``; region i is perturbed with
``fold_in(k_perturb, i)`` (K-observations mode: copy j with ``fold_in(fold_in(k_perturb, i),
j)``), and the policy gets ``k_policy`` for every row (common random numbers).

K-observations mode (the paper's appendix ablation): instead of K action samples of one
perturbed image, K perturbed copies per region (objects: blur sigma drawn uniformly from
``k_obs_sigma_range`` of the width; backgrounds: K independent noise draws) and ONE action
sample per row, all in one call of 1 + R * K rows (row 0 the original, then region-major).

Non-finite actions do not raise: the Delta of a region is NaN when the actions of the
original or of that region's image are not all finite, and the caller decides (BYOVLA then
leaves the region unedited and says why).
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from byovla_jax.batched import run_probe_batch
from byovla_jax.padding import DEFAULT_BUCKETS, bucket_size
from byovla_jax.perturb import group_regions, split_group_deltas
from byovla_jax.policies.base import Policy
from byovla_jax.probe_program import (
    DEFAULT_WEIGHTS,
    ProbeConfig,
    ProbeMode,
    ProbeResult,
    action_distance,
    actions_deltas,
    check_actions,
    deltas_from_actions,
    deltas_k_observations,
    paired_deltas,
    perturb_regions,
    perturb_regions_jit,
    prepare_masks,
    probe_deltas,
    probe_keys,
    rows_deltas,
    trace_counts,
    trim_horizon,
)
from byovla_jax.types import Region

__all__ = [
    "DEFAULT_BUCKETS",
    "DEFAULT_WEIGHTS",
    "ProbeConfig",
    "ProbeMode",
    "ProbeResult",
    "action_distance",
    "actions_deltas",
    "bucket_size",
    "check_actions",
    "deltas_from_actions",
    "deltas_k_observations",
    "group_regions",
    "paired_deltas",
    "perturb_regions",
    "perturb_regions_jit",
    "prepare_masks",
    "probe_deltas",
    "probe_keys",
    "rows_deltas",
    "run_probe",
    "sensitivity",
    "split_group_deltas",
    "trace_counts",
    "trim_horizon",
]

_DEFAULT = ProbeConfig()


def run_probe(
    policy: Policy,
    key: jax.Array,
    image,
    regions: Sequence[Region],
    instruction: str,
    config: ProbeConfig = _DEFAULT,
) -> ProbeResult:
    """The probe of one frame (image uint8[H, W, 3], its R regions): ``run_probe_batch`` of
    that frame alone, so the same checks and, for one frame, the unvmapped jitted program.
    Raises ValueError on malformed input (including an instruction that is not a string
    with a non-blank character)."""
    return run_probe_batch(policy, [key], [image], [regions], [instruction], config)[0]


def sensitivity(
    policy: Policy,
    key: jax.Array,
    image,
    regions: Sequence[Region],
    instruction: str,
    config: ProbeConfig = _DEFAULT,
) -> np.ndarray:
    """Delta (Eq. 1) per region, f32[R], from one batched policy call; see ``run_probe``."""
    return run_probe(policy, key, image, regions, instruction, config).deltas
