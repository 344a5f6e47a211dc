import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax import gradcam
from byovla_jax.types import Region


def _box(shape, r0, r1, c0, c1):
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m

# ----------------------------------------------------------------------------- map functions


def test_top_quarter_selects_exactly_the_top_of_the_range():
    # Range [0, 8]: the cut is 8 - 0.25 * 8 = 6, so exactly the cells >= 6 survive.
    score = np.array(
        [
            [0.0, 1.0, 2.0],
            [5.9, 6.0, 7.0],
            [8.0, 3.0, 6.5],
        ],
        np.float32,
    )
    want = np.array(
        [
            [False, False, False],
            [False, True, True],
            [True, False, True],
        ]
    )
    np.testing.assert_array_equal(np.asarray(gradcam.top_quarter_mask(jnp.asarray(score))), want)


def test_top_quarter_uses_the_range_not_the_values():
    # Shifting and scaling the map by a positive factor selects the same pixels;
    # a negative-valued map is handled the same way (the cut is relative to min).
    rng = np.random.default_rng(3)
    score = rng.normal(size=(5, 7)).astype(np.float32)
    base = np.asarray(gradcam.top_quarter_mask(jnp.asarray(score)))
    shifted = np.asarray(gradcam.top_quarter_mask(jnp.asarray(3.0 * score - 10.0)))
    np.testing.assert_array_equal(base, shifted)
    cut = score.max() - 0.25 * (score.max() - score.min())
    np.testing.assert_array_equal(base, score >= cut)


def test_top_quarter_flat_map_selects_nothing_and_checks_fraction():
    assert not np.asarray(gradcam.top_quarter_mask(jnp.full((4, 4), 2.5))).any()
    with pytest.raises(ValueError, match="fraction"):
        gradcam.top_quarter_mask(jnp.zeros((2, 2)), fraction=0.0)


def test_token_map_averages_task_tokens_before_the_product():
    # 2 heads, 2 task tokens (queries), 3 image tokens (keys). By hand:
    # head 0: mean_i A = [.3,.5,.2], mean_i dA = [1, 0, -1] -> [.3, 0, -.2]
    # head 1: mean_i A = [.1,.1,.8], mean_i dA = [2, 2, 2] -> [.2, .2, 1.6]
    # L = mean over heads = [.25, .1, .7]
    a = np.array(
        [
            [[0.2, 0.6, 0.2], [0.4, 0.4, 0.2]],
            [[0.1, 0.1, 0.8], [0.1, 0.1, 0.8]],
        ],
        np.float32,
    )
    da = np.array(
        [
            [[2.0, 1.0, -3.0], [0.0, -1.0, 1.0]],
            [[1.0, 3.0, 2.0], [3.0, 1.0, 2.0]],
        ],
        np.float32,
    )
    got = gradcam.token_map(jnp.asarray(a), jnp.asarray(da), task_axis=1)
    np.testing.assert_allclose(np.asarray(got), [0.25, 0.1, 0.7], rtol=1e-6)
    # The same numbers with task tokens as keys ([H, image, task]).
    got_t = gradcam.token_map(
        jnp.asarray(a.transpose(0, 2, 1)), jnp.asarray(da.transpose(0, 2, 1)), task_axis=2
    )
    np.testing.assert_allclose(np.asarray(got_t), [0.25, 0.1, 0.7], rtol=1e-6)
    with pytest.raises(ValueError, match="task_axis"):
        gradcam.token_map(jnp.asarray(a), jnp.asarray(da), task_axis=0)


def test_upsample_and_blur_keeps_the_hot_cell_where_it_was():
    grid = np.zeros((4, 5), np.float32)
    grid[1, 3] = 1.0  # row 1, col 3 of a 4 x 5 token grid
    out = np.asarray(gradcam.upsample_and_blur(jnp.asarray(grid), (32, 40), sigma_px=2.0))
    assert out.shape == (32, 40)
    r, c = np.unravel_index(np.argmax(out), out.shape)
    # Cell (1, 3) covers rows 8..15 and cols 24..31 of the 32 x 40 frame.
    assert 8 <= r <= 15 and 24 <= c <= 31
    # Nearest upsampling without blur is a block copy.
    blocky = np.asarray(
        gradcam.upsample_and_blur(jnp.asarray(grid), (32, 40), sigma_px=0, method="nearest")
    )
    np.testing.assert_array_equal(blocky, np.kron(grid, np.ones((8, 8), np.float32)))


def test_gaussian_blur_preserves_mass_and_constants():
    x = np.zeros((21, 23), np.float32)
    x[10, 11] = 1.0
    y = np.asarray(gradcam.gaussian_blur(jnp.asarray(x), 1.5))
    np.testing.assert_allclose(y.sum(), 1.0, rtol=1e-5)
    assert y[10, 11] == y.max() and y[10, 11] < 1.0
    np.testing.assert_allclose(y, y[::-1, ::-1], atol=1e-7)  # symmetric kernel
    c = np.asarray(gradcam.gaussian_blur(jnp.full((6, 9), 3.0), 4.0))
    np.testing.assert_allclose(c, 3.0, rtol=1e-6)  # edge replication keeps a flat map flat


def test_upsample_and_blur_errors():
    with pytest.raises(ValueError, match="2-D"):
        gradcam.upsample_and_blur(jnp.zeros((2, 2, 2)), (4, 4), sigma_px=1.0)
    with pytest.raises(ValueError, match="method"):
        gradcam.upsample_and_blur(jnp.zeros((2, 2)), (4, 4), sigma_px=1.0, method="area")


def test_overlap_fractions():
    keep = np.zeros((4, 6), bool)
    keep[:2, :3] = True
    a = np.zeros((4, 6), bool)
    a[:2, :2] = True  # fully inside
    b = np.zeros((4, 6), bool)
    b[1:3, 2:4] = True  # 1 of 4 pixels inside
    c = np.zeros((4, 6), bool)
    c[3, 5] = True  # outside
    regions = [Region("a", "object", a), Region("b", "object", b), Region("c", "background", c)]
    np.testing.assert_allclose(gradcam.overlap_fractions(keep, regions), [1.0, 0.25, 0.0])
    with pytest.raises(ValueError, match="does not match"):
        gradcam.overlap_fractions(keep, [Region("d", "object", np.zeros((3, 3), bool))])


def test_map_functions_jit():
    f = jax.jit(
        lambda g: gradcam.top_quarter_mask(gradcam.upsample_and_blur(g, (16, 16), sigma_px=1.0))
    )
    out = f(jnp.arange(16.0).reshape(4, 4))
    assert out.shape == (16, 16) and out.dtype == jnp.bool_ and out[-1, -1] and not out[0, 0]


def test_select_regions_decisions_and_fallbacks():
    shape = (6, 8)
    grid = np.zeros((2, 2), np.float32)
    grid[0, 0] = 1.0  # hot top-left cell
    score = np.asarray(gradcam.upsample_and_blur(jnp.asarray(grid), shape, sigma_px=0,
                                                 method="nearest"))
    keep = np.asarray(gradcam.top_quarter_mask(jnp.asarray(score)))
    cam = gradcam.GradCamMap(grid, score, keep, target=0.0, layer=5, direction="task_to_image")
    regions = [Region("cup", "object", _box(shape, 0, 2, 0, 2)),  # inside the hot cell
               Region("half", "object", _box(shape, 2, 4, 2, 6)),  # 2 of its 8 pixels hot
               Region("wall", "background", _box(shape, 3, 6, 4, 8))]  # cold
    got = gradcam.select_regions(cam, regions)
    assert [r.sensitive for r in got] == [True, True, False]
    assert [r.extra["gradcam_overlap"] for r in got] == [1.0, 0.25, 0.0]
    assert not any(r.edited for r in got) and all(r.delta is None for r in got)
    assert [r.sensitive for r in gradcam.select_regions(cam, regions, min_overlap=0.5)] == [
        True, False, False]
    flat = dataclasses.replace(cam, score=np.zeros(shape, np.float32), keep=np.zeros(shape, bool))
    assert not any(r.sensitive for r in gradcam.select_regions(flat, regions))
    assert "flat" in gradcam.select_regions(flat, regions)[0].why
    bad = dataclasses.replace(cam, score=np.full(shape, np.nan, np.float32))
    assert "not finite" in gradcam.select_regions(bad, regions)[0].why


@pytest.mark.slow
def test_overlay_figure_writes_a_png(tmp_path):
    from byovla_jax.viz.gradcam_overlay import plot_gradcam

    img = np.full((24, 32, 3), 120, np.uint8)
    grid = np.zeros((3, 4), np.float32)
    grid[0, 0] = 1.0
    score = np.asarray(gradcam.upsample_and_blur(jnp.asarray(grid), (24, 32), sigma_px=1.0))
    keep = np.asarray(gradcam.top_quarter_mask(jnp.asarray(score)))
    m = np.zeros((24, 32), bool)
    m[:6, :6] = True
    path = plot_gradcam(img, score, keep, tmp_path / "fig" / "gradcam.png",
                        regions=[Region("cup", "object", m)], selected=[True], title="pick")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 1000
    with pytest.raises(ValueError, match="must match"):
        plot_gradcam(img, score[:-1], keep, tmp_path / "bad.png")


# ----------------------------------------------------------------------------- token layout

# Octo v1.5 layout with a 3 x 3 primary grid, no wrist camera, W = 2.
V15_LAYOUT = {
    "task_language": [(0, 16)],
    "obs_primary": [(16, 25), (42, 51)],
    "obs_task_language": [(25, 41), (51, 67)],
    "readout_action": [(41, 42), (67, 68)],
}
V10_LAYOUT = {
    "task_language": [(0, 16)],
    "obs_primary": [(16, 25), (26, 35)],
    "readout_action": [(25, 26), (35, 36)],
}


def test_default_layer_is_the_6th_of_12_blocks():
    cfg = gradcam.GradCamConfig()
    assert cfg.block(12) == 5 and cfg.block(2) == 0 and cfg.block(7) == 3
    assert gradcam.GradCamConfig(layer=3).block(12) == 3
    with pytest.raises(ValueError, match="has 4 blocks"):
        gradcam.GradCamConfig(layer=5).block(4)
    with pytest.raises(ValueError, match="last block"):
        gradcam.GradCamConfig(layer=3).block(4)
    with pytest.raises(ValueError, match="last block"):
        cfg.block(1)


def test_attention_slice_picks_last_step_task_and_image_tokens():
    cfg = gradcam.GradCamConfig(layer=1)
    sl = gradcam.attention_slice(V15_LAYOUT, (48, 48), num_layers=3, config=cfg)
    want = gradcam.AttentionSlice("encoderblock_1", (51, 67), (42, 51), 1, "task_to_image", (3, 3))
    assert sl == want
    # v1.0 has no repeated language tokens: image queries attend to the prefix language.
    sl = gradcam.attention_slice(V10_LAYOUT, (48, 48), num_layers=3, config=cfg)
    want = gradcam.AttentionSlice("encoderblock_1", (26, 35), (0, 16), 2, "image_to_task", (3, 3))
    assert sl == want
    forced = gradcam.GradCamConfig(layer=0, direction="image_to_task")
    assert gradcam.attention_slice(V15_LAYOUT, (48, 48), 2, forced).cols == (0, 16)


def test_attention_slice_errors():
    with pytest.raises(ValueError, match="has 2 blocks"):
        gradcam.attention_slice(V15_LAYOUT, (48, 48), 2, gradcam.GradCamConfig(layer=5))
    with pytest.raises(ValueError, match="repeated task tokens"):
        gradcam.attention_slice(
            V10_LAYOUT, (48, 48), 2, gradcam.GradCamConfig(layer=0, direction="task_to_image")
        )
    with pytest.raises(ValueError, match="do not form a grid"):
        gradcam.attention_slice(V15_LAYOUT, (48, 80), 2, gradcam.GradCamConfig(layer=0))
    with pytest.raises(ValueError, match="direction"):
        gradcam.GradCamConfig(direction="sideways")


# ----------------------------------------------------------------------------- tiny Octo

IMG = 48  # 3 x 3 primary tokens (odd, so row/column mix-ups show)


def _tiny(name):
    """A random ``name`` (2 blocks, 3 heads, d = 24) on 48x48 primary images, W = 1, with
    a batch-1 observation and a language task."""
    from byovla_jax.models.octo import OctoModel, get_config, make_example_batch

    cfg = get_config(name)
    eb = make_example_batch(cfg, image_sizes={"image_primary": IMG, "image_wrist": 32}, window=1)
    for part in ("observation", "task"):
        eb[part].pop("image_wrist")
        eb[part]["pad_mask_dict"].pop("image_wrist")
    # Seed 7 keeps the random head's x, y, z inside +-max_action (a clipped action has zero
    # gradient, which would make the finite-difference checks vacuous).
    model = OctoModel.from_config(cfg, eb, jax.random.key(7))
    rng = np.random.default_rng(0)
    obs = {
        "image_primary": rng.integers(0, 256, (1, 1, IMG, IMG, 3), dtype=np.uint8),
        "timestep_pad_mask": np.ones((1, 1), bool),
        "pad_mask_dict": {"image_primary": np.ones((1, 1), bool)},
    }
    ids = np.zeros((1, 16), np.int32)
    ids[0, :6] = rng.integers(2, 100, 6)
    mask = (ids > 0).astype(np.int32)
    tasks = model.create_tasks(language={"input_ids": ids, "attention_mask": mask})
    return model, obs, tasks


@pytest.fixture(scope="module")
def tiny_octo():
    """octo-tiny: the v1.5 token layout (repeated language tokens)."""
    return _tiny("octo-tiny")


def _slice_and_noise(model, obs, tasks, config, key):
    from byovla_jax.models.octo import shared_noise

    pad = obs["timestep_pad_mask"]
    layout = model.token_layout(obs, tasks, pad)
    sl = gradcam.attention_slice(layout, (IMG, IMG), model.octo_config.num_layers, config)
    h = model.octo_config.head
    n0, ns = shared_noise(key, config.num_samples, 1, 1, h.action_dim * h.action_horizon,
                          h.diffusion_steps)
    return sl, pad, n0, ns


def _check_against_finite_differences(model, obs, tasks, key, direction, entries):
    cfg = gradcam.GradCamConfig(layer=0)  # block 0 of 2: its task/image rows feed block 1
    sl, pad, n0, ns = _slice_and_noise(model, obs, tasks, cfg, key)
    assert sl.direction == direction and sl.grid == (3, 3)
    grad_fn, target_fn = gradcam.octo_target_fns(model.module, sl, 0, (0, 1, 2), None)
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), model.params)
        n64, s64 = jnp.asarray(n0, jnp.float64), jnp.asarray(ns, jnp.float64)
        out = grad_fn(p64, obs, tasks, pad, n64, s64)
        assert out["grads"].dtype == jnp.float64
        n_tok = model.token_layout(obs, tasks, pad)["readout_action"][-1][1]
        zero = jnp.zeros((1, model.octo_config.num_attention_heads, n_tok, n_tok), jnp.float64)
        # Central differences in float64. eps = 1e-4 balances the two errors: truncation
        # ~eps^2 (measured on this model: relative error 1e-5 at eps 1e-2, 1e-7 at 1e-3)
        # and rounding amplified by the 20 DDPM steps (visible below eps 1e-5). The rtol
        # of 1e-6 leaves a 100x margin; a wrong index or a missed path is off by O(1).
        eps = 1e-4
        for h, i, j in entries:  # (head, query row, key column) inside the slice
            e = zero.at[0, h, sl.rows[0] + i, sl.cols[0] + j].set(eps)
            up = target_fn(p64, e, obs, tasks, pad, n64, s64)
            down = target_fn(p64, -e, obs, tasks, pad, n64, s64)
            fd = float((up - down) / (2 * eps))
            assert abs(fd) > 1e-5
            np.testing.assert_allclose(float(out["grads"][h, i, j]), fd, rtol=1e-6)
        # The token map is the paper's formula applied to the returned slices.
        ax = sl.task_axis
        want = jnp.mean(out["grads"].mean(axis=ax) * out["weights"].mean(axis=ax), axis=0)
        np.testing.assert_allclose(np.asarray(out["tokens"]), np.asarray(want), rtol=1e-12)


@pytest.mark.slow
def test_jax_grad_matches_finite_differences_on_attention_entries(tiny_octo, key):
    # Rows: the 16 repeated language tokens; columns: the 9 image tokens.
    _check_against_finite_differences(*tiny_octo, key, "task_to_image",
                                      [(0, 0, 4), (1, 5, 0), (2, 15, 8)])


@pytest.mark.slow
def test_jax_grad_matches_finite_differences_v1_layout(key):
    # Octo v1.0 (no repeated language, off-by-one group assignment): rows are the image
    # tokens, columns the prefix language tokens.
    _check_against_finite_differences(*_tiny("octo-tiny-v1"), key, "image_to_task",
                                      [(0, 4, 3), (2, 8, 15)])


@pytest.mark.slow
def test_zero_perturbation_changes_no_output(tiny_octo, key):
    model, obs, tasks = tiny_octo
    cfg = gradcam.GradCamConfig(layer=0)
    sl, pad, n0, ns = _slice_and_noise(model, obs, tasks, cfg, key)
    _, target_fn = gradcam.octo_target_fns(model.module, sl, 0, (0, 1, 2), None)
    with jax.enable_x64(True):  # target_fn in float64 is already compiled by the test above
        p64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), model.params)
        n64, s64 = jnp.asarray(n0, jnp.float64), jnp.asarray(ns, jnp.float64)
        n_tok = model.token_layout(obs, tasks, pad)["readout_action"][-1][1]
        zero = jnp.zeros((1, model.octo_config.num_attention_heads, n_tok, n_tok), jnp.float64)
        hooked = target_fn(p64, zero, obs, tasks, pad, n64, s64)
        # The model's own sampler, with no perturbations collection at all.
        actions = model.sample_actions(obs, tasks, noise=(n64, s64), sample_shape=(1,),
                                       params=p64)  # [K=1, B, T, A]
        assert float(hooked) == float(jnp.sum(actions[0, 0, 0, :3]))  # bit for bit
        # A non-zero perturbation does change the output (the hook is live).
        bumped = target_fn(p64, zero.at[0, 0, sl.rows[0], sl.cols[0]].set(0.1), obs, tasks, pad,
                           n64, s64)
        assert float(bumped) != float(hooked)


# ----------------------------------------------------------------------------- OctoPolicy

STATS = {
    "bridge_dataset": {
        "action": {
            "mean": [0.01, -0.02, 0.03, 0.0, 0.1, -0.1, 0.5],
            "std": [0.5, 0.25, 2.0, 1.0, 0.1, 0.3, 0.5],
            "mask": [True] * 6 + [False],
        }
    }
}
INSTR = "put the cup in the sink"


def _word_ids(text):
    ids = [2 + sum(map(ord, w)) % 97 for w in text.split()] + [1]  # toy vocabulary, EOS = 1
    return ids, [1] * len(ids)


@pytest.fixture(scope="module")
def tiny_policy(tiny_octo):
    from byovla_jax.models.octo import OctoModel
    from byovla_jax.policies.octo import OctoPolicy

    model = tiny_octo[0]
    model = OctoModel(model.module, model.params, model.config, model.example_batch, STATS)
    return OctoPolicy(model, tokenizer=_word_ids)


@pytest.mark.slow
def test_policy_gradcam_target_is_the_policys_own_action(tiny_policy, key):
    from byovla_jax.policies.octo import OctoPolicy

    # Window 2 exercises the history: padded on the first frame, the observed frame after.
    policy = OctoPolicy(tiny_policy.model, tokenizer=_word_ids, window=2)
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (2, 60, 70, 3), dtype=np.uint8)
    cfg = gradcam.GradCamConfig(layer=0, num_samples=2)
    for step, frame in enumerate(frames):
        cam = gradcam.octo_gradcam(key, policy, frame, INSTR, cfg)
        assert cam.tokens.shape == (3, 3) and cam.score.shape == cam.keep.shape == (60, 70)
        assert cam.direction == "task_to_image" and cam.keep.any() and not cam.keep.all()
        # Same key -> same diffusion noise as the policy: the target is its first action's
        # x + y + z (un-normalised), averaged over the two samples.
        actions = np.asarray(policy.sample_actions(key, frame[None], INSTR, 2))  # [1, K, T, A]
        # (Two XLA programs, the traced forward of jax.grad and the jitted sampler, agree to
        # float32 rounding: a few 1e-6 relative here; another noise draw differs by ~1e-1.)
        np.testing.assert_allclose(cam.target, actions[0, :, 0, :3].sum(-1).mean(), rtol=1e-4,
                                   err_msg=f"step {step}")
        # The top-quarter mask is the rule applied to the returned score.
        cut = cam.score.max() - 0.25 * (cam.score.max() - cam.score.min())
        np.testing.assert_array_equal(cam.keep, cam.score >= cut)
        policy.observe(frame)


@pytest.mark.slow
def test_policy_gradcam_errors(tiny_policy, key):
    frame = np.zeros((60, 70, 3), np.uint8)
    with pytest.raises(ValueError, match="last block"):
        gradcam.octo_gradcam(key, tiny_policy, frame, INSTR, gradcam.GradCamConfig(layer=1))
    with pytest.raises(ValueError, match="uint8"):
        gradcam.octo_gradcam(key, tiny_policy, frame.astype(np.float32), INSTR)
    with pytest.raises(ValueError, match="needs an OctoPolicy"):
        gradcam.octo_gradcam(key, object(), frame, INSTR)


def test_gradcam_is_registered_as_a_selector():
    from byovla_jax.selectors import SELECTORS

    assert SELECTORS.get("gradcam") is gradcam.gradcam_selector


@pytest.mark.slow
def test_gradcam_selector_in_byovla_edits_only_the_hit_irrelevant_region(tiny_policy, key):
    from byovla_jax.byovla import Byovla, ByovlaConfig
    from byovla_jax.editors.inpaint import OpenCVInpainter, dilate
    from byovla_jax.localize import FixedLocalizer

    cfg = gradcam.GradCamConfig()  # the selector's default: block 0 of the tiny model's 2
    frame = np.random.default_rng(1).integers(0, 256, (60, 70, 3), dtype=np.uint8)
    # Byovla hands the selector the first half of its split key (documented in byovla.py).
    cam = gradcam.octo_gradcam(jax.random.split(key)[0], tiny_policy, frame, INSTR, cfg)
    # One irrelevant object over the hottest pixel, one in a frame corner that the kept
    # area does not touch; the kept area reaches beyond the first object.
    r, c = np.unravel_index(np.argmax(cam.score), cam.score.shape)
    hit = _box(frame.shape[:2], max(r - 2, 0), r + 2, max(c - 2, 0), c + 2)
    for corner in [(0, 0), (0, 69), (59, 0), (59, 69)]:
        dist = np.hypot(np.arange(60)[:, None] - corner[0], np.arange(70)[None] - corner[1])
        far = dist < 6
        if not (far & cam.keep).any() and not (far & hit).any():
            break
    else:
        pytest.fail("the kept mask touches every corner of the frame")
    assert cam.keep[hit].any() and not cam.keep[far].any() and (cam.keep & ~hit).any()
    regions = [Region("cup", "object", hit), Region("towel", "object", far)]

    byo = Byovla(tiny_policy, FixedLocalizer(regions), ByovlaConfig(selector="gradcam"),
                 object_editor=OpenCVInpainter("telea", 3.0, 1))
    edited, report = byo.edit(key, frame, INSTR)
    assert report.probed and not report.notes
    by_name = {x.name: x for x in report.regions}
    assert by_name["cup"].edited and by_name["cup"].sensitive
    assert not by_name["towel"].edited and not by_name["towel"].sensitive
    assert by_name["cup"].extra["gradcam_overlap"] > 0 == by_name["towel"].extra["gradcam_overlap"]
    assert "GradCAM" in by_name["cup"].why
    # Only the selected region (grown by the editor's 1-pixel dilation) changed: the hot
    # pixels outside every irrelevant region are task-relevant and stay as they were.
    changed = np.any(edited != frame, axis=-1)
    assert changed.any() and not changed[~dilate(hit, 1)].any()


def test_selector_options_and_safe_fallback():
    from byovla_jax.byovla import Byovla, ByovlaConfig
    from byovla_jax.localize import FixedLocalizer
    from byovla_jax.policies.analytic import BoxStatisticPolicy
    from byovla_jax.settings import PartSpec

    with pytest.raises(ValueError, match="does not take the options"):  # not a GradCamConfig field
        Byovla(
            BoxStatisticPolicy(),
            FixedLocalizer([]),
            config=ByovlaConfig(selector=PartSpec("gradcam", {"layr": 1})),
        )
    # A non-Octo policy: the selector fails, Byovla keeps the frame and says why.
    frame = np.random.default_rng(2).integers(0, 256, (20, 24, 3), dtype=np.uint8)
    region = Region("cup", "object", _box((20, 24), 2, 6, 2, 6))
    policy = BoxStatisticPolicy()
    byo = Byovla(policy, FixedLocalizer([region]), config=ByovlaConfig(selector="gradcam"))
    edited, report = byo.edit(jax.random.key(0), frame, INSTR)
    np.testing.assert_array_equal(edited, frame)
    assert not report.regions[0].edited and "needs an OctoPolicy" in " ".join(report.notes)


@pytest.mark.slow
def test_figure_script_writes_reloadable_results(tiny_policy, tmp_path):
    import json

    from byovla_jax.runs import gradcam_figure as script

    frame = np.random.default_rng(1).integers(0, 256, (60, 70, 3), dtype=np.uint8)
    regions = [Region("cup", "object", _box((60, 70), 0, 30, 0, 35)),
               Region("wall", "background", _box((60, 70), 30, 60, 35, 70))]
    summary = script.run(tiny_policy, frame, INSTR, tmp_path, regions=regions, seed=0)
    saved = json.loads((tmp_path / "gradcam.json").read_text())
    assert saved == summary and saved["layer"] == 0 and len(saved["regions"]) == 2
    with np.load(tmp_path / "gradcam.npz") as maps:
        assert maps["tokens"].shape == (3, 3) and maps["score"].shape == (60, 70)
        keep = maps["keep"]
    assert saved["kept_fraction"] == pytest.approx(keep.mean())
    assert [r["edit"] for r in saved["regions"]] == [bool((keep & r.mask).any()) for r in regions]
    assert (tmp_path / "gradcam.png").read_bytes()[:4] == b"\x89PNG"
