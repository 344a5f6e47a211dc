"""OctoPolicy: the policy contract, efficient sampling, history, un-normalisation, errors."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.models.octo import OctoModel, shared_noise, unnormalize
from byovla_jax.models.octo.t5 import T5Encoder
from byovla_jax.policies.octo import OctoPolicy, resize_images, warm_filter_lut

INSTR = "put the carrot on the plate"


@pytest.fixture(scope="module")
def images():
    return np.random.RandomState(1).randint(0, 256, (3, 60, 70, 3)).astype(np.uint8)


@pytest.mark.slow
def test_sampler_is_cached_and_carries_state(tiny_model, word_tokenizer):
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer)
    s1, s2 = pol.pure_sampler(INSTR, 5), pol.pure_sampler("open the drawer", 5)
    assert s1.fn is s2.fn and s1.num_samples == 5
    assert pol.pure_sampler(INSTR, 3).fn is not s1.fn
    assert not np.array_equal(
        s1.params["language"]["input_ids"], s2.params["language"]["input_ids"]
    )
    # the weights live on the device, put there once
    assert s1.params["weights"] is s2.params["weights"]
    for got, want in zip(
        jax.tree.leaves(s1.params["weights"]), jax.tree.leaves(tiny_model.params), strict=True
    ):
        assert isinstance(got, jax.Array) and np.array_equal(np.asarray(got), want)
    assert pol.image_size == (48, 48)  # the model's own size, from its example batch


@pytest.mark.slow
@pytest.mark.parametrize("history", [True, False], ids=["history", "no_history"])
def test_efficient_sampler_equals_naive_loop(tiny_model, word_tokenizer, images, history):
    """Transformer once (instruction and history shared by the rows) + K head samples == K
    full per-row, per-sample passes (window 2; with a past frame, or none: padded)."""
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer, window=2)
    prev = np.random.RandomState(2).randint(0, 256, (60, 70, 3)).astype(np.uint8)
    if history:
        pol.observe(prev)
    key, k = jax.random.key(11), 2
    with jax.default_matmul_precision("highest"):
        got = pol.sample_actions(key, images, INSTR, k)  # [B, K, 4, 7]
        cur = resize_images(jnp.asarray(images), (48, 48))
        b = images.shape[0]
        past = resize_images(jnp.asarray(prev)[None], (48, 48)).repeat(b, 0) if history else cur
        obs = {
            "image_primary": jnp.concatenate([past[:, None], cur[:, None]], 1),
            "pad_mask_dict": {"image_primary": np.ones((b, 2), bool)},
        }
        pad = np.ones((b, 2), bool)
        pad[:, 0] = history
        ids, mask = word_tokenizer(INSTR)
        lang = {
            "input_ids": np.zeros((b, 16), np.int32),
            "attention_mask": np.zeros((b, 16), np.int32),
        }
        lang["input_ids"][:, : len(ids)], lang["attention_mask"][:, : len(ids)] = ids, mask
        tasks = tiny_model.create_tasks(language=lang)
        n0, ns = shared_noise(key, k, b, 2, 28, 20)
        stats = tiny_model.dataset_statistics["bridge_dataset"]["action"]
        for i in range(k):
            want = tiny_model.sample_actions(
                obs,
                tasks,
                timestep_pad_mask=pad,
                noise=(n0[i], ns[:, i]),
                unnormalization_statistics=stats,
            )
            # The two paths are different XLA programs (the policy's compiles without CPU
            # YNNPACK fusions, ``xla.jit``): after 20 denoising steps one element of 84 differs
            # by up to 1.8e-5; a wrong noise or history would move them by ~0.1.
            np.testing.assert_allclose(got[:, i], want, rtol=1e-5, atol=5e-5, err_msg=f"sample {i}")


def _t5_calls(fn, *args) -> int:
    """T5 encoder calls while tracing ``fn(*args)`` (a fresh trace, no jit cache)."""
    calls = []

    def count(next_fun, call_args, kwargs, context):
        if isinstance(context.module, T5Encoder) and context.method_name == "__call__":
            calls.append(context.module.name)
        return next_fun(*call_args, **kwargs)

    with nn.intercept_methods(count):
        jax.make_jaxpr(fn)(*args)
    return len(calls)


@pytest.mark.slow
def test_language_encoded_once_per_instruction(tiny_model, word_tokenizer, images):
    """The cached T5 output gives the token-id path's actions, and T5 runs once per
    instruction: never inside the sampler, not again for later calls or other K."""
    model = OctoModel(  # own wrapper: its params are replaced below
        tiny_model.module,
        tiny_model.params,
        tiny_model.config,
        tiny_model.example_batch,
        tiny_model.dataset_statistics,
    )
    pol = OctoPolicy(model, tokenizer=word_tokenizer, window=2)
    pol.observe(images[2])
    key = jax.random.key(21)
    s = pol.pure_sampler(INSTR, 3)
    d = model.octo_config.task_tokenizers[0].t5.d_model
    assert s.params["language_encoded"].shape == (1, 16, d) and pol.encoder_runs == 1
    plain = {k: v for k, v in s.params.items() if k != "language_encoded"}  # ids only
    with jax.default_matmul_precision("highest"):
        cached = np.asarray(s.fn(s.params, key, images))
        uncached = np.asarray(s.fn(plain, key, images))
    # Actions un-normalised up to ~10; the readouts below agree to rounding, and the 20-step
    # DDPM loop, compiled into a different graph, rounds differently (~4e-5 seen on CPU).
    np.testing.assert_allclose(cached, uncached, rtol=1e-4, atol=1e-4)
    other = np.asarray(pol.sample_actions(key, images, "open the drawer", 3))
    assert np.abs(other - cached).max() > 1e-3  # the language reaches the actions
    assert pol.encoder_runs == 2
    # The jitted sampler never runs T5 on cached language; from ids it does (once per trace).
    assert _t5_calls(s.fn, s.params, key, images) == 0
    assert _t5_calls(s.fn, plain, key, images) == 1
    # Later calls, other K, other batch sizes: no new encoder pass for a known instruction.
    pol.sample_actions(key, images, INSTR, 2)
    pol.sample_actions(key, images[:1], INSTR, 5)
    pol.pure_sampler(INSTR, 4)
    assert pol.encoder_runs == 2
    # model_inputs describes the sampler's inputs; the ids form is the released model's.
    _, tasks, _ = pol.model_inputs(images, INSTR)
    np.testing.assert_array_equal(
        tasks["language_instruction"], np.broadcast_to(s.params["language_encoded"], (3, 16, d))
    )
    obs, tasks_ids, pad = pol.model_inputs(images, INSTR, encoded_language=False)
    assert set(tasks_ids["language_instruction"]) == {"input_ids", "attention_mask"}
    got, want = model.run_transformer(obs, tasks, pad), model.run_transformer(obs, tasks_ids, pad)
    for name in ("task_language", "obs_task_language", "readout_action"):
        np.testing.assert_allclose(
            got[name].tokens, want[name].tokens, rtol=1e-6, atol=1e-6, err_msg=name
        )
    # First seen while tracing (model_inputs inside a jit): encoded eagerly, no leaked tracer.
    jax.jit(lambda x: pol.model_inputs(x, "pick up the spoon")[1]["language_instruction"])(images)
    assert pol.encoder_runs == 3
    assert np.isfinite(np.asarray(pol.sample_actions(key, images, "pick up the spoon", 2))).all()
    assert pol.encoder_runs == 3
    # New weights invalidate the cache.
    model.params = jax.tree.map(lambda x: x, model.params)
    pol.pure_sampler(INSTR, 3)
    assert pol.encoder_runs == 4


@pytest.mark.slow
def test_common_random_numbers(tiny_model, word_tokenizer, images):
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer)
    key = jax.random.key(5)
    same = np.repeat(images[:1], 3, 0)
    a = np.asarray(pol.sample_actions(key, same, INSTR, 3))
    # Identical rows get identical noise, so their actions agree to float rounding (XLA's
    # CPU kernels may round a row differently by its place in the batch: up to 3e-5 here,
    # on actions of size 1-7, after 20 denoising steps). A row given another row's noise
    # would miss by more than 0.1 (samples differ by that much, checked below).
    tol = {"rtol": 1e-5, "atol": 1e-4}
    np.testing.assert_allclose(a[1], a[0], **tol)
    np.testing.assert_allclose(a[2], a[0], **tol)
    assert np.abs(a[0, 0] - a[0, 1]).max() > 0.1  # samples differ from each other
    # Row order does not change any row's noise; sample k does not depend on K.
    b = np.asarray(pol.sample_actions(key, images[::-1], INSTR, 3))
    c = np.asarray(pol.sample_actions(key, images, INSTR, 3))
    np.testing.assert_allclose(b[::-1], c, **tol)
    d = np.asarray(pol.sample_actions(key, images, INSTR, 2))
    np.testing.assert_allclose(d, c[:, :2], **tol)


@pytest.mark.slow
def test_history_window_padding_and_reset(tiny_model, word_tokenizer, images):
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer, window=2)
    key = jax.random.key(0)
    first = np.asarray(pol.sample_actions(key, images, INSTR, 2))
    pol.observe(images[0])
    second = np.asarray(pol.sample_actions(key, images, INSTR, 2))
    assert np.abs(first - second).max() > 0
    pol.reset()
    np.testing.assert_array_equal(np.asarray(pol.sample_actions(key, images, INSTR, 2)), first)
    # Empty history == the current frame repeated and marked padded (HistoryWrapper).
    obs, tasks, pad = pol.model_inputs(images, INSTR)
    assert obs["image_primary"].shape == (3, 2, 48, 48, 3)
    np.testing.assert_array_equal(obs["image_primary"][:, 0], obs["image_primary"][:, 1])
    np.testing.assert_array_equal(pad, [[False, True]] * 3)
    assert tasks["pad_mask_dict"]["language_instruction"].all()
    assert not tasks["pad_mask_dict"]["image_primary"].any()


@pytest.mark.slow
def test_unnormalisation_respects_gripper_mask(tiny_model, word_tokenizer, images):
    key = jax.random.key(9)
    bridge = np.asarray(
        OctoPolicy(tiny_model, tokenizer=word_tokenizer).sample_actions(key, images, INSTR, 2)
    )
    raw = np.asarray(
        OctoPolicy(tiny_model, tokenizer=word_tokenizer, dataset="other").sample_actions(
            key, images, INSTR, 2
        )
    )  # mean 0, std 1: identity
    st = tiny_model.dataset_statistics["bridge_dataset"]["action"]
    np.testing.assert_allclose(
        bridge[..., :6], raw[..., :6] * st["std"][:6] + st["mean"][:6], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_array_equal(bridge[..., 6], raw[..., 6])
    # Hand case for both normalisation types.
    a = jnp.array([[1.0, -1.0, 0.0]])
    stats = {
        "mean": np.array([1.0, 2.0, 3.0]),
        "std": np.array([2.0, 3.0, 4.0]),
        "p01": np.array([-2.0, 0.0, 0.0]),
        "p99": np.array([2.0, 4.0, 1.0]),
        "mask": np.array([True, True, False]),
    }
    np.testing.assert_allclose(unnormalize(a, stats), [[3.0, -1.0, 0.0]])
    np.testing.assert_allclose(unnormalize(a, stats, "bounds"), [[2.0, 0.0, 0.0]])


def test_warm_filter_curve_points():
    lut = warm_filter_lut()
    assert lut.dtype == np.uint8 and lut.shape == (3, 256)
    np.testing.assert_array_equal(lut[0, [0, 64, 128, 255]], [0, 95, 175, 255])
    np.testing.assert_array_equal(lut[2, [0, 64, 128, 255]], [0, 55, 105, 255])
    np.testing.assert_array_equal(lut[1], np.arange(256))
    assert (np.diff(lut[0].astype(int)) >= 0).all() and (np.diff(lut[2].astype(int)) >= 0).all()


@pytest.mark.slow
def test_warm_filter_and_wrist_options_run(tiny_model, word_tokenizer, images):
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer, warm_filter=True, use_wrist=True)
    a = pol.sample_actions(jax.random.key(0), images, INSTR, 2)
    assert a.shape == (3, 2, 4, 7) and a.dtype == jnp.float32 and np.isfinite(a).all()


def test_bad_inputs_give_clear_errors(tiny_model, word_tokenizer, images):
    with pytest.raises(ValueError, match="bridge_dataset"):
        OctoPolicy(tiny_model, tokenizer=word_tokenizer, dataset="kuka")
    stats = {"bridge_dataset": {"action": {"mean": [0.0] * 7}}}
    broken = type(tiny_model)(
        tiny_model.module, tiny_model.params, tiny_model.config, tiny_model.example_batch, stats
    )
    with pytest.raises(ValueError, match="std"):
        OctoPolicy(broken, tokenizer=word_tokenizer)
    with pytest.raises(FileNotFoundError, match="tokenizer/"):
        OctoPolicy(tiny_model)  # no tokenizer given, none in a checkpoint or the config
    with pytest.raises(ValueError, match="window"):
        OctoPolicy(tiny_model, tokenizer=word_tokenizer, window=0)
    pol = OctoPolicy(tiny_model, tokenizer=word_tokenizer)
    with pytest.raises(ValueError, match="uint8"):
        pol.sample_actions(jax.random.key(0), images.astype(np.float32), INSTR, 2)
    with pytest.raises(ValueError, match="shape"):
        pol.sample_actions(jax.random.key(0), images[0], INSTR, 2)
    with pytest.raises(ValueError, match="num_samples"):
        pol.sample_actions(jax.random.key(0), images, INSTR, 0)
