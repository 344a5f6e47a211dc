"""The group probe (``ProbeConfig(group=True)``): a cumulative effect no single region shows."""

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.policies.base import JaxPolicy, PureSampler
from byovla_jax.probe import (
    ProbeConfig,
    group_regions,
    perturb_regions,
    prepare_masks,
    probe_keys,
    run_probe,
)
from byovla_jax.types import Region

H = W = 32
BOXES = ((4, 12, 4, 12), (4, 12, 20, 28))  # two object regions


class SumOfTwoPolicy(JaxPolicy):
    """x reacts only when the two boxes' summed texture falls below ``threshold``: blurring
    one box alone does not get there, blurring both does."""

    def __init__(self, threshold: float, gain: float = 0.1):
        self.threshold, self.gain = threshold, gain

    def pure_sampler(self, instruction, num_samples):
        def fn(params, key, images):
            x = images.astype(jnp.float32) / 255.0
            t = sum(jnp.std(x[:, r0:r1, c0:c1], axis=(1, 2, 3)) for r0, r1, c0, c1 in BOXES)
            move = params["gain"] * jax.nn.relu(params["threshold"] - t)  # [B]
            a = jnp.zeros((images.shape[0], num_samples, 4, 7)).at[..., 0].set(move[:, None, None])
            return a

        return PureSampler(fn, {"gain": self.gain, "threshold": self.threshold}, num_samples)


def _scene():
    image = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    regions = []
    for i, (r0, r1, c0, c1) in enumerate(BOXES):
        m = np.zeros((H, W), bool)
        m[r0:r1, c0:c1] = True
        regions.append(Region(f"thing{i}", "object", m))
    wall = np.zeros((H, W), bool)
    wall[20:] = True
    return image, regions + [Region("wall", "background", wall)]


def _texture(images):
    x = np.asarray(images, np.float32) / 255.0
    return sum(x[:, r0:r1, c0:c1].std(axis=(1, 2, 3)) for r0, r1, c0, c1 in BOXES)


def test_the_group_row_sees_what_no_member_does():
    image, regions = _scene()
    # The threshold lies between "one box blurred" and "both blurred", measured on the
    # probe's own perturbed rows.
    config = ProbeConfig(num_samples=1, group=True)
    key = jax.random.key(0)
    objects = regions[:2]
    rows = [*objects, *group_regions(objects)]
    img, masks, is_object = prepare_masks(image, rows, config)
    t = _texture(perturb_regions(probe_keys(key)[0], img, masks, is_object, config))
    one, both = max(t[1], t[2]), t[3]
    assert both < one < t[0]
    policy = SumOfTwoPolicy(threshold=float((one + both) / 2))

    result = run_probe(policy, key, image, regions, "x", config)
    assert result.deltas.shape == (3,) and np.all(result.deltas[:2] < 1e-9)  # no member
    assert result.group_deltas["object"] > 1e-3  # the group does
    assert "background" not in result.group_deltas  # one background: no group row
    plain = run_probe(policy, key, image, regions, "x", ProbeConfig(num_samples=1))
    np.testing.assert_allclose(result.deltas, plain.deltas, atol=1e-6)
    assert plain.group_deltas == {}
