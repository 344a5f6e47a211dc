"""``batched.reuse_identical_probes``: a probe batch already run is not run again."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.batched import reuse_identical_probes, run_probe_batch
from byovla_jax.policies.base import JaxPolicy, PureSampler
from byovla_jax.probe import ProbeConfig
from byovla_jax.types import Region

H = W = 16
CONFIG = ProbeConfig(num_samples=2)


class CountingPolicy(JaxPolicy):
    """Actions from the image mean, the instruction's length (a per-instruction param, so
    two instructions stack it) and the noise; counts its program's executions (once per
    frame of a vmapped call)."""

    def __init__(self):
        self.weight = jnp.float32(0.5)  # one device array shared by every instruction
        self.runs = 0
        self._fns = {}  # one function per K, as a policy's sampler must be

    def _ran(self):
        self.runs += 1

    def _fn(self, num_samples):
        if num_samples in self._fns:
            return self._fns[num_samples]

        def fn(params, key, images):
            jax.debug.callback(self._ran)
            x = images.astype(jnp.float32).mean(axis=(1, 2, 3)) / 255.0
            noise = jax.random.normal(key, (images.shape[0], num_samples, 4, 7))
            return (params["w"] * x + params["length"])[:, None, None, None] + 0.01 * noise

        return self._fns.setdefault(num_samples, fn)

    def pure_sampler(self, instruction, num_samples):
        params = {"w": self.weight, "length": jnp.float32(len(instruction))}
        return PureSampler(self._fn(num_samples), params, num_samples)


def _frames(n: int):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
    box, floor = np.zeros((H, W), bool), np.zeros((H, W), bool)
    box[2:8, 2:8], floor[10:] = True, True
    regions = [[Region("cup", "object", box), Region("floor", "background", floor)]] * n
    keys = [jax.random.key(i) for i in range(n)]
    return keys, images, regions


def _deltas(results):
    return np.stack([r.deltas for r in results])


@pytest.mark.parametrize(
    "prompts",
    [
        ["pick", "pick", "put it down"],  # the length param is stacked
        ["pick"] * 3,  # it is shared, and a new array of the same value at every call
    ],
)
def test_an_identical_batch_returns_the_same_bits_without_running_the_policy(prompts):
    policy = CountingPolicy()
    keys, images, regions = _frames(3)
    alone = _deltas(run_probe_batch(policy, keys, images, regions, prompts, CONFIG))
    with reuse_identical_probes() as memo:
        runs = policy.runs
        first = _deltas(run_probe_batch(policy, keys, images, regions, prompts, CONFIG))
        jax.effects_barrier()
        computed = policy.runs
        assert computed > runs
        again = _deltas(run_probe_batch(policy, keys, images, regions, prompts, CONFIG))
        jax.effects_barrier()
        assert policy.runs == computed  # the second batch was not computed
        assert (memo.calls, memo.hits) == (2, 1)
    np.testing.assert_array_equal(first, alone)
    np.testing.assert_array_equal(again, alone)


@pytest.mark.parametrize("change", ["key", "pixel", "mask", "instruction", "weights", "config"])
def test_any_changed_input_runs_the_policy_again(change):
    policy = CountingPolicy()
    keys, images, regions = _frames(2)
    prompts, config = ["pick", "pick"], CONFIG
    with reuse_identical_probes() as memo:
        run_probe_batch(policy, keys, images, regions, prompts, config)
        if change == "key":
            keys = [keys[0], jax.random.key(99)]
        elif change == "pixel":
            images = [images[0], images[1].copy()]
            images[1][0, 0] ^= 1
        elif change == "mask":
            bigger = regions[1][0].mask.copy()
            bigger[8, 8] = True
            regions = [regions[0], [Region("cup", "object", bigger), regions[1][1]]]
        elif change == "instruction":
            prompts = ["pick", "put it down"]  # its own per-instruction param
        elif change == "weights":
            policy.weight = jnp.float32(0.7)  # new shared params
        else:
            config = ProbeConfig(num_samples=2, noise_std=0.2)
        changed = _deltas(run_probe_batch(policy, keys, images, regions, prompts, config))
        assert (memo.calls, memo.hits) == (2, 0)
    fresh = _deltas(run_probe_batch(policy, keys, images, regions, prompts, config))
    np.testing.assert_array_equal(changed, fresh)


def test_the_block_is_not_reentrant_and_closes():
    with reuse_identical_probes():
        with pytest.raises(RuntimeError, match="already open"):
            with reuse_identical_probes():
                pass
    with reuse_identical_probes() as memo:  # closed, so it opens again, empty
        assert memo.calls == 0
