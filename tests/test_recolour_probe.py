"""The edit-consistent background probe (``background_perturbation="recolour"``): a policy
that reacts to a region's colour but not to noise on it is seen by it, not by noise."""

import jax
import numpy as np
import pytest

from byovla_jax import perturb
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig, run_probe
from byovla_jax.types import Region

TAU = 0.001


def _scene():
    image = np.full((32, 32, 3), 128, np.uint8)
    image[16:] = (150, 140, 120)  # a beige wall on the bottom half
    wall = np.zeros((32, 32), bool)
    wall[16:] = True
    return image, [Region("wall", "background", wall)]


@pytest.mark.parametrize("mode", ["single", "k_observations"])
def test_recolouring_sees_a_surface_whose_colour_matters(mode):
    image, regions = _scene()
    # x follows the mean colour of the bottom half; zero-mean noise barely moves it.
    policy = BoxStatisticPolicy("bottom_left", statistic="mean", gain=0.05, noise_std=0.0)
    key = jax.random.key(3)
    noise = run_probe(policy, key, image, regions, "x", ProbeConfig(num_samples=3, mode=mode))
    recolour = ProbeConfig(num_samples=3, mode=mode, background_perturbation="recolour")
    colour = run_probe(policy, key, image, regions, "x", recolour)
    assert noise.deltas[0] < TAU <= colour.deltas[0]


def test_the_recolour_perturbation_is_the_editors_kind_of_edit():
    image, (wall,) = _scene()
    image[24:, :8] = (75, 70, 60)  # a shadow on the wall
    out = np.asarray(perturb.recolour_in_mask(jax.random.key(0), image, wall.mask))
    np.testing.assert_array_equal(out[~wall.mask], image[~wall.mask])  # only the region
    lit, shadow = out[18, 20].astype(int), out[28, 4].astype(int)
    assert np.abs(lit[:, None] - lit[None]).max() <= 60  # a neutral colour (jitter +-30)
    assert shadow.sum() < lit.sum()  # the shading survives
    with pytest.raises(ValueError, match="background_perturbation"):
        ProbeConfig(background_perturbation="paint")
