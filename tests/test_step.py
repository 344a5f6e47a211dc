"""One BYOVLA step for many episodes: each episode as if it ran alone (``step.act_batch``)."""

import jax
import numpy as np
import pytest

from byovla_jax.batched import run_probe_batch, sample_rows
from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.localize.base import FixedLocalizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig, run_probe
from byovla_jax.step import act_batch, edit_batch
from byovla_jax.types import Region

# Deltas of one episode alone and inside a batch are rows of different XLA programs.
DELTA_ATOL = 1e-6
ACTION_ATOL = 1e-5


def _box(shape, r0, r1, c0, c1) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def _episode(seed: int, num_regions: int, size: int = 32):
    """A frame with a bright patch per region (objects, then one background), its regions."""
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
    regions = []
    for i in range(num_regions):
        r, c = divmod(i, 3)
        kind = "background" if i == num_regions - 1 and i else "object"
        mask = _box((size, size), 2 + 9 * r, 8 + 9 * r, 2 + 9 * c, 8 + 9 * c)
        regions.append(Region(f"thing{i}", kind, mask))
    return frame, regions


def _wrappers(policy, episodes, config):
    return [Byovla(policy, FixedLocalizer(regions), config) for _, regions in episodes]


CONFIG = ByovlaConfig(
    tau_object=0.002,
    tau_background=0.0,  # every background is searched (and none passes: the best is kept)
    probe_every=2,  # a probe, a reuse, a probe
    probe=ProbeConfig(num_samples=3),
    object_editor={"name": "opencv_telea", "options": {"dilation": 1}},
    background_editor={"name": "neutral_search", "options": {"max_rounds": 2}},
)


def _compare(batched, alone):
    (a_b, e_b, r_b), (a_1, e_1, r_1) = batched, alone
    np.testing.assert_array_equal(e_b, e_1)
    np.testing.assert_allclose(a_b, a_1, atol=ACTION_ATOL, rtol=0)
    assert r_b.probed == r_1.probed and r_b.fallback is None and r_1.fallback is None
    for x, y in zip(r_b.regions, r_1.regions, strict=True):
        assert (x.name, x.sensitive, x.edited) == (y.name, y.sensitive, y.edited)
        if "recolor" in y.extra:  # the colour search's choice (a batched one, or alone)
            got, want = x.extra["recolor"], y.extra["recolor"]
            assert (got["colour"], got["rounds"]) == (want["colour"], want["rounds"])
        if x.delta is None:
            assert y.delta is None
        else:
            assert abs(x.delta - y.delta) <= DELTA_ATOL


@pytest.mark.parametrize("num_regions", [(1, 3, 5), (2, 2)])
@pytest.mark.parametrize("shared_instruction", [False, True])
def test_each_episode_of_a_batch_equals_its_own_loop(num_regions, shared_instruction):
    """With one instruction, the episodes' colour searches run as one batch too."""
    policy = BoxStatisticPolicy("top_left", statistic="std", gain=0.1, noise_std=0.01)
    episodes = [_episode(s, n) for s, n in enumerate(num_regions)]
    together = _wrappers(policy, episodes, CONFIG)
    alone = _wrappers(policy, episodes, CONFIG)
    keys = [jax.random.key(10 + b) for b in range(len(episodes))]
    texts = ["task" if shared_instruction else f"task {b}" for b in range(len(episodes))]
    searched = 0
    for t in range(3):
        step_keys = [jax.random.fold_in(k, t) for k in keys]
        frames = [f for f, _ in episodes]
        batched = act_batch(together, step_keys, frames, texts, 2)
        for b, w in enumerate(alone):
            _compare(batched[b], w.act(step_keys[b], frames[b], texts[b], 2))
        searched += sum("recolor" in r.extra for _, _, rep in batched for r in rep.regions)
    with_background = sum(any(r.kind == "background" for r in rs) for _, rs in episodes)
    assert searched >= 2 * with_background  # each searched a colour at both probes
    assert [r.probed for _, _, r in batched] == [True] * len(episodes)  # t = 2: probed again
    assert any(r.edited for _, _, rep in batched for r in rep.regions)  # the test edits


def test_episodes_keep_their_own_noise():
    """Two episodes on the same frame with different keys get different actions (no shared
    noise between episodes), the same keys the same actions."""
    policy = BoxStatisticPolicy("top_left", noise_std=0.05)
    frame, regions = _episode(0, 2)
    ws = _wrappers(policy, [(frame, regions)] * 3, CONFIG)
    keys = [jax.random.key(1), jax.random.key(2), jax.random.key(1)]
    out = act_batch(ws, keys, [frame] * 3, ["x"] * 3, 1)
    assert not np.allclose(out[0][0], out[1][0])
    np.testing.assert_allclose(out[0][0], out[2][0], atol=ACTION_ATOL)


def test_run_probe_batch_equals_run_probe_per_frame():
    policy = BoxStatisticPolicy("top_left", statistic="std", noise_std=0.01)
    config = ProbeConfig(num_samples=2)
    episodes = [_episode(s, n) for s, n in [(0, 1), (1, 4), (2, 7)]]  # buckets 1, 4, 8
    keys = [jax.random.key(s) for s in range(3)]
    results = run_probe_batch(
        policy, keys, [f for f, _ in episodes], [r for _, r in episodes], ["a"] * 3, config
    )
    for k, (frame, regions), got in zip(keys, episodes, results, strict=True):
        want = run_probe(policy, k, frame, regions, "a", config)
        assert got.deltas.shape == want.deltas.shape == (len(regions),)
        np.testing.assert_allclose(got.deltas, want.deltas, atol=DELTA_ATOL, rtol=0)
        assert got.jitted and got.padded_regions == 8  # one bucket for the whole batch


def test_sample_rows_equals_one_call_per_row():
    policy = BoxStatisticPolicy("top_left", noise_std=0.05)
    frames = np.stack([_episode(s, 1)[0] for s in range(3)])
    keys = [jax.random.key(s) for s in range(3)]
    got = sample_rows(policy, keys, frames, ["a", "b", "c"], 2)
    for b in range(3):
        want = np.asarray(policy.sample_actions(keys[b], frames[b][None], "abc"[b], 2))[0]
        np.testing.assert_allclose(got[b], want, atol=ACTION_ATOL, rtol=0)


def test_bad_batches_are_refused_with_a_clear_error():
    policy = BoxStatisticPolicy()
    frame, regions = _episode(0, 1)
    w = Byovla(policy, FixedLocalizer(regions), CONFIG)
    with pytest.raises(ValueError, match="must be as many"):
        edit_batch([w], [jax.random.key(0)] * 2, [frame], ["x"])
    with pytest.raises(ValueError, match="appears twice"):
        edit_batch([w, w], [jax.random.key(0)] * 2, [frame] * 2, ["x"] * 2)
    with pytest.raises(ValueError, match="instruction"):
        edit_batch([w], [jax.random.key(0)], [frame], [" "])


def test_a_failing_localizer_falls_back_for_its_episode_only():
    class Broken(FixedLocalizer):
        def localize(self, image, instruction):
            raise RuntimeError("camera unplugged")

    policy = BoxStatisticPolicy()
    (f0, r0), (f1, r1) = _episode(0, 2), _episode(1, 2)
    ws = [Byovla(policy, Broken(r0), CONFIG), Byovla(policy, FixedLocalizer(r1), CONFIG)]
    out = act_batch(ws, [jax.random.key(0), jax.random.key(1)], [f0, f1], ["x", "x"])
    assert out[0][2].fallback == "localizer" and "camera unplugged" in out[0][2].notes[0]
    np.testing.assert_array_equal(out[0][1], f0)  # acted on the unedited frame
    assert out[1][2].fallback is None and out[1][2].probed


@pytest.mark.slow
def test_kitchenette_octo_batch_equals_each_episode_alone():
    """The shipped Octo, two instructions in one batch (their tokens stacked, the weights
    passed once), regions of different counts."""
    from byovla_jax.factory import create_policy
    from byovla_jax.kitchenette import catalogue as cat

    policy = create_policy("kitchenette").policy
    episodes = [_episode(s, n, size=64) for s, n in [(0, 2), (1, 4), (2, 3)]]
    texts = [cat.INSTRUCTIONS[b % 2] for b in range(3)]
    config = ByovlaConfig(tau_object=0.0, tau_background=0.0, probe=ProbeConfig(num_samples=2))
    together, alone = _wrappers(policy, episodes, config), _wrappers(policy, episodes, config)
    keys = [jax.random.key(b) for b in range(3)]
    batched = act_batch(together, keys, [f for f, _ in episodes], texts, 1)
    for b, w in enumerate(alone):
        _compare(batched[b], w.act(keys[b], episodes[b][0], texts[b], 1))
