import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scene_utils import CountingPolicy, box_mask, scene_regions, textured_image

from byovla_jax import perturb, probe
from byovla_jax.policies.analytic import QUADRANTS, BoxStatisticPolicy, box_pixels
from byovla_jax.probe import ProbeConfig, action_distance
from byovla_jax.types import Region

INSTR = "put the carrot on the plate"
# Shared instances: the jitted probe is cached per (sampler, config, shapes), so tests that
# reuse them do not compile again.
GAIN = 0.5
POLICY = BoxStatisticPolicy("top_left", gain=GAIN, noise_std=0.05)
CFG = ProbeConfig(num_samples=2)


def test_action_distance_by_hand():
    # K = 2 samples, T = 2 actions, A = 3 dims; weights (1, 1, 0): the third dim is ignored.
    a = np.zeros((2, 2, 3), np.float32)
    b = np.array(
        [
            [[3, 4, 100], [0, 0, 0]],  # sqrt(9 + 16) = 5, then 0
            [[1, 0, -7], [0, 2, 0]],
        ],  # 1, then 2
        np.float32,
    )
    assert float(action_distance(a, b, jnp.array([1.0, 1.0, 0.0]))) == pytest.approx(
        (5 + 0 + 1 + 2) / 4
    )
    # The weight sits inside the square root: w = 4 on x doubles the x distance.
    assert float(action_distance(a, b, jnp.array([4.0, 0.0, 0.0]))) == pytest.approx(
        (6 + 0 + 2 + 0) / 4
    )
    with pytest.raises(ValueError, match="weights has"):
        action_distance(a, b, jnp.ones(7))
    with pytest.raises(ValueError, match=r"\[K, T, A\]"):
        action_distance(a, b[:1], jnp.ones(3))


def test_deltas_from_actions_marks_nonfinite_rows_nan():
    acts = np.zeros((4, 2, 3, 7), np.float32)
    acts[1, :, :, 0] = 0.5
    acts[2, 1, 2, 1] = np.nan
    acts[3, 0, 0, 0] = np.inf
    d = np.asarray(probe.deltas_from_actions(jnp.asarray(acts), jnp.asarray(probe.DEFAULT_WEIGHTS)))
    assert d[0] == pytest.approx(0.5) and np.isnan(d[1]) and np.isnan(d[2])


def _touches_quadrant(mask, quadrant="top_left"):
    rows, cols = box_pixels(mask.shape, QUADRANTS[quadrant])
    return bool(mask[rows, cols].any())


@pytest.mark.parametrize("mode", ["single", "k_observations"])
def test_exactly_the_regions_touching_the_watched_pixels_are_sensitive(key, mode):
    img, regions = textured_image(), scene_regions()
    cfg = CFG if mode == "single" else ProbeConfig(num_samples=3, mode=mode)
    deltas = probe.sensitivity(POLICY, key, img, regions, INSTR, cfg)
    assert deltas.shape == (len(regions),) and deltas.dtype == np.float32
    for r, d in zip(regions, deltas, strict=True):
        if _touches_quadrant(r.mask):
            assert d > 1e-5, r.name
        else:
            assert d == 0.0, r.name  # exact: common random numbers, identical pixels


def test_delta_equals_the_hand_computed_change_of_the_watched_statistic(key):
    img, regions = textured_image(), scene_regions()
    cfg = CFG
    deltas = probe.sensitivity(POLICY, key, img, regions, INSTR, cfg)
    k_perturb, _ = probe.probe_keys(key)
    masks = np.stack([r.mask for r in regions])
    is_obj = np.array([r.kind == "object" for r in regions])
    batch = np.asarray(probe.perturb_regions(k_perturb, img, masks, is_obj, cfg)).astype(np.float64)
    rows, cols = box_pixels(img.shape[:2], QUADRANTS["top_left"])
    means = batch[:, rows, cols].mean(axis=(1, 2, 3)) / 255.0
    # Only x moves, by gain * (change of the mean); sqrt(w_x dx^2) = |dx| for every k and t.
    np.testing.assert_allclose(deltas, GAIN * np.abs(means[1:] - means[0]), rtol=1e-4, atol=1e-7)


@pytest.mark.parametrize("host", [False, True])
def test_batched_probe_equals_a_loop_and_calls_the_policy_once(key, host):
    img, regions = textured_image(1), scene_regions()
    inner = POLICY
    counting = CountingPolicy(inner, host=host)
    cfg = CFG  # 5 regions: bucket 5, no padding
    result = probe.run_probe(counting, key, img, regions, INSTR, cfg)
    jax.effects_barrier()
    assert counting.batches == [len(regions) + 1]
    assert result.jitted is (not host)

    # Reference: one region at a time, two-row batches, the documented keys.
    k_perturb, k_policy = probe.probe_keys(key)
    expected = []
    for i, r in enumerate(regions):
        k_i = jax.random.fold_in(k_perturb, i)
        pert = (
            perturb.blur_in_mask(k_i, img, r.mask, cfg.blur_sigma_frac)
            if r.kind == "object"
            else perturb.noise_in_mask(k_i, img, r.mask, cfg.noise_std)
        )
        acts = inner.sample_actions(
            k_policy, np.stack([img, np.asarray(pert)]), INSTR, cfg.num_samples
        )
        expected.append(float(action_distance(acts[0], acts[1], jnp.asarray(cfg.weights))))
    np.testing.assert_allclose(result.deltas, expected, rtol=1e-5, atol=1e-7)  # f32 box means


@pytest.mark.slow
def test_k_observations_is_one_call_of_one_sample_per_copy(key):
    img, regions = textured_image(), scene_regions()[:3]
    counting = CountingPolicy(POLICY, host=True)
    cfg = ProbeConfig(num_samples=4, mode="k_observations")
    batch = np.asarray(
        probe.perturb_regions(
            key, img, np.stack([r.mask for r in regions]), np.array([True, True, False]), cfg
        )
    )
    assert batch.shape == (1 + 3 * 4, *img.shape)
    # The K blurred copies of one object differ (different sigmas), the noised copies too.
    assert (
        len({c.tobytes() for c in batch[1:5]}) == 4 and len({c.tobytes() for c in batch[9:13]}) == 4
    )
    probe.sensitivity(counting, key, img, regions, INSTR, cfg)
    assert counting.batches == [1 + 3 * 4]


@pytest.mark.slow
def test_no_retracing_when_r_changes_within_a_bucket(key):
    img = textured_image()
    policy = BoxStatisticPolicy("top_right")  # a fresh sampler: its own compilations
    regions = [
        Region(f"r{i}", "object" if i % 2 else "background", box_mask(i, i + 3, 0, 9))
        for i in range(10)
    ]
    cfg = CFG
    before = probe.trace_counts().get("probe", 0)
    probe.sensitivity(policy, key, img, regions[:7], INSTR, cfg)  # bucket 8
    probe.sensitivity(policy, key, img, regions[:8], INSTR, cfg)  # bucket 8
    assert probe.trace_counts()["probe"] - before == 1
    probe.sensitivity(policy, key, img, regions[:9], INSTR, cfg)  # bucket 10
    probe.sensitivity(policy, key, img, regions[:10], INSTR, cfg)
    assert probe.trace_counts()["probe"] - before == 2
    assert probe.bucket_size(33, cfg.buckets) == 48 and probe.bucket_size(5, None) == 5


def test_padding_does_not_change_the_deltas(key):
    img, regions = textured_image(2), scene_regions()
    exact = probe.sensitivity(POLICY, key, img, regions, INSTR, CFG)  # 5 regions, bucket 5
    padded = probe.sensitivity(
        POLICY, key, img, regions, INSTR, ProbeConfig(num_samples=2, buckets=(8,))
    )
    np.testing.assert_allclose(padded, exact, rtol=1e-6)


def test_bad_inputs_raise_clear_errors(key):
    img, regions = textured_image(), scene_regions()
    policy = BoxStatisticPolicy()
    with pytest.raises(ValueError, match="uint8"):
        probe.sensitivity(policy, key, img.astype(np.float32), regions, INSTR)
    with pytest.raises(ValueError, match="3 \\(RGB\\) channels"):
        probe.sensitivity(policy, key, np.zeros((29, 35, 4), np.uint8), regions, INSTR)
    with pytest.raises(ValueError, match="shape"):
        probe.sensitivity(policy, key, img[0], regions, INSTR)
    with pytest.raises(ValueError, match="does not match"):
        probe.sensitivity(policy, key, img[:20], regions, INSTR)
    with pytest.raises(ValueError, match="empty"):
        probe.sensitivity(policy, key, img, [], INSTR)
    with pytest.raises(ValueError, match="list of Region"):
        probe.sensitivity(policy, key, img, regions[0], INSTR)
    with pytest.raises(ValueError, match="mode"):
        ProbeConfig(mode="many")


@pytest.mark.slow
def test_empty_mask_gives_zero_and_nan_actions_give_nan_without_raising(key):
    img = textured_image()
    regions = [Region("gone", "object", np.zeros((29, 35), bool)), scene_regions()[0]]
    d = probe.sensitivity(POLICY, key, img, regions, INSTR, CFG)
    assert d[0] == 0.0 and d[1] > 0
    # gain = NaN: every action is NaN. Both paths report NaN Deltas instead of raising.
    nan_policy = BoxStatisticPolicy("top_left", gain=float("nan"))
    for policy in (nan_policy, CountingPolicy(nan_policy, host=True)):
        d = probe.sensitivity(policy, key, img, regions, INSTR, CFG)
        assert np.isnan(d).all()


@pytest.mark.parametrize("bad", ["", "  \t", None, 0, b"put the carrot on the plate"])
def test_probe_rejects_a_missing_instruction(key, bad):
    policy = CountingPolicy(POLICY, host=True)
    img, regions = textured_image(0), scene_regions()
    with pytest.raises(ValueError, match="instruction must be a"):
        probe.run_probe(policy, key, img, regions, bad, CFG)
    with pytest.raises(ValueError, match="instruction must be a"):
        probe.sensitivity(policy, key, img, regions, bad, CFG)
    assert policy.batches == []  # the policy never ran
