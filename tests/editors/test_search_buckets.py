"""The colour search's padding (``RecolorConfig.search_buckets``): rounds of different
numbers of searches in one bucket share one compiled program, and each search still gets
its own result."""

import jax
import numpy as np
import pytest
from scene_utils import box_mask, textured_image

from byovla_jax import padding
from byovla_jax.editors import NeutralRecolor, RecolorConfig
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs.compile_cache import CompileCounter

INSTR = "wipe the table"
PROBE = ProbeConfig(num_samples=2)
POLICY = BoxStatisticPolicy("top_left", gain=0.05)  # one sampler program for every search


def test_the_default_buckets_are_the_v3_searchs_and_bad_ones_are_refused():
    assert RecolorConfig().search_buckets == padding.SEARCH_BUCKETS
    assert RecolorConfig(search_buckets=[1, 4]).search_buckets == (1, 4)  # hashable
    with pytest.raises(ValueError, match="increasing positive ints"):
        RecolorConfig(search_buckets=(3, 2))


def _searches(search, n):
    """n searches that never pass (every round runs all n), and the sampler programs
    compiled for them."""
    img = textured_image()
    masks = [box_mask(r, r + 9, 2, 18) for r in range(0, 4 * n, 4)]
    keys = [jax.random.key(s) for s in range(n)]
    counter = CompileCounter().start()
    try:
        out = search.search_batch(keys, POLICY, [img] * n, masks, INSTR, [1e-9] * n, PROBE)
    finally:
        counter.stop()
    return out, counter.by_name().get("jit(pair_deltas)", (0, 0.0))[0]


def test_three_and_four_searches_share_one_program_in_one_bucket():
    coarse = NeutralRecolor(RecolorConfig(num_candidates=2, max_rounds=2, search_buckets=(1, 4)))
    three, compiled = _searches(coarse, 3)
    four, again = _searches(coarse, 4)
    assert compiled == 1 and again == 0  # both rounds of both batches: one padded program
    assert [i["colour"] for _, i in three] == [i["colour"] for _, i in four[:3]]  # own keys
    default, _ = _searches(NeutralRecolor(RecolorConfig(num_candidates=2, max_rounds=2)), 4)
    for (out, info), (want_out, want) in zip(four, default, strict=True):
        assert info["colour"] == want["colour"] and info["rounds"] == 2
        assert abs(info["delta"] - want["delta"]) <= 1e-6
        np.testing.assert_array_equal(out, want_out)
