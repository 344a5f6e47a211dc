"""The colour search against a policy without shared noise (a stock openpi server behind the
remote policy): every row draws its own noise, so Delta(recoloured, noised) is at least the
noise floor. The host round adds the recoloured frame again per candidate and subtracts
Delta(recoloured, recoloured again); these tests fail if that correction goes."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from scene_utils import box_mask, textured_image

from byovla_jax.editors import NeutralRecolor, RecolorConfig
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig

INSTR = "wipe the table"
# K T = 64 distances per Delta: the floor, sigma sqrt(2) E[chi_3] = 2.26 sigma = 22.6 mm,
# varies by about 1 mm from one Delta to the next, so floor minus floor stays below tau.
PROBE = ProbeConfig(num_samples=16)
SIGMA, TAU = 0.01, 0.005  # metres
MASK = box_mask(15, 29, 18, 35)  # the bottom-right quadrant of the 29 x 35 frame


class FreshNoise(Policy):
    """``inner`` (deterministic) plus Gaussian noise of ``sigma`` m drawn afresh for every
    row and sample from the policy's own generator, whatever the key: what a server that
    ignores seeds answers. A host policy; it records the rows of each call.

    ``claims_shared_noise`` makes it declare what it does not do (shared noise), so the
    search skips the correction: the case the correction is for."""

    def __init__(self, inner: Policy, sigma: float, claims_shared_noise: bool = False):
        self.inner, self.sigma = inner, sigma
        self.shared_noise = claims_shared_noise
        self.rng = np.random.default_rng(0)
        self.batches: list[int] = []

    def sample_actions(self, key, images, instruction, num_samples):
        """f32[B, K, T, A]: ``inner``'s actions plus fresh noise on x, y and z."""
        self.batches.append(len(images))
        clean = np.asarray(self.inner.sample_actions(key, images, instruction, num_samples))
        noise = np.zeros_like(clean)
        noise[..., :3] = self.rng.normal(0.0, self.sigma, clean[..., :3].shape)
        return (clean + noise).astype(np.float32)


def _search(policy: Policy, key) -> dict:
    search = NeutralRecolor(RecolorConfig(num_candidates=1, max_rounds=2))
    _, info = search(key, policy, textured_image(), MASK, INSTR, tau=TAU, probe=PROBE)
    return info


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_policy_that_ignores_the_region_gets_a_colour_despite_the_noise(seed):
    ignores = BoxStatisticPolicy("top_left", gain=0.1, noise_std=0.0)  # never sees the mask
    policy = FreshNoise(ignores, SIGMA)
    info = _search(policy, jax.random.key(seed))
    assert info["outcome"] == "passed" and info["rounds"] == 1, info
    assert abs(info["delta"]) < TAU
    assert policy.batches == [3]  # recoloured, noised, recoloured again: one call


def test_without_the_correction_the_noise_floor_alone_fails_every_colour(key):
    ignores = BoxStatisticPolicy("top_left", gain=0.1, noise_std=0.0)
    policy = FreshNoise(ignores, SIGMA, claims_shared_noise=True)
    info = _search(policy, key)
    assert info["outcome"] == "kept_best" and info["rounds"] == 2, info
    assert info["delta"] > 3 * TAU  # the floor, about 22.6 mm
    assert policy.batches == [2, 2]


def test_a_policy_that_reacts_to_the_region_is_still_refused_every_colour(key):
    # x follows the texture of the masked quadrant: noise on a flat colour moves it by centimetres
    reacts = BoxStatisticPolicy((0.5, 1.0, 0.5, 1.0), statistic="std", gain=5.0, noise_std=0.0)
    policy = FreshNoise(reacts, SIGMA)
    info = _search(policy, key)
    assert info["outcome"] == "kept_best" and info["rounds"] == 2, info
    assert info["delta"] > 3 * TAU
    assert policy.batches == [3, 3]
