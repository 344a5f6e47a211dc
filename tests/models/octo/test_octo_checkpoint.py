"""The released parameter trees and the fixture's tiny checkpoint (golden outputs of the
reference implementation)."""

from __future__ import annotations

import json

import flax.linen as nn
import jax
import numpy as np
import pytest

from byovla_jax.models.octo import (
    OctoConfig,
    abstract_params,
    get_config,
    load_octo,
    octo_noise,
)
from byovla_jax.models.octo.action_heads import schedule
from byovla_jax.models.octo.checkpoint import flatten
from byovla_jax.models.octo.t5 import T5Encoder
from byovla_jax.models.octo.transformer import (
    OBS_RULES,
    TASK_RULES,
    Encoder1DBlock,
    GroupSpec,
    readout_rules,
    rule_mask,
)
from byovla_jax.models.octo.vit_encoders import SmallStem16

TOL = dict(rtol=1e-5, atol=1e-5)


def _tree(abstract):
    return {k: (list(v.shape), str(v.dtype)) for k, v in flatten(abstract).items()}


def _fixture_tree(path):
    return {k: (v["shape"], v["dtype"]) for k, v in json.loads(path.read_text())["params"].items()}


@pytest.mark.parametrize(
    "name,fixture",
    [
        ("octo-small-1.5", "param_tree_octo_small_1.5.json"),
        ("octo-base-1.5", "param_tree_octo_base_1.5.json"),
        ("octo-base", "param_tree_octo_base_1.5.json"),  # v1.0 has the same tree
    ],
)
def test_released_trees_match_reference(octo_fixture_dir, name, fixture):
    got = _tree(abstract_params(name))
    want = _fixture_tree(octo_fixture_dir / fixture)
    assert sorted(set(got) ^ set(want)) == []
    assert {k: v for k, v in got.items() if want[k] != v} == {}
    assert len(got) == 366


@pytest.mark.parametrize(
    "name,fixture",
    [
        ("octo-small-1.5", "config_octo_small_1.5.json"),
        ("octo-base-1.5", "config_octo_base_1.5.json"),
    ],
)
def test_named_configs_equal_reference_configs(octo_fixture_dir, name, fixture):
    model = json.loads((octo_fixture_dir / fixture).read_text())["model"]
    assert OctoConfig.from_model_dict(model) == get_config(name)


def test_v1_config_quirks():
    v1, v15 = get_config("octo-base"), get_config("octo-base-1.5")
    assert not v1.repeat_task_tokens and not v1.use_correct_attention
    assert v15.repeat_task_tokens and v15.use_correct_attention
    # v1.0 config.json spelling: pred_horizon instead of action_horizon, flags absent
    d = v15.to_model_dict()
    kw = d["heads"]["action"]["kwargs"]
    kw["pred_horizon"] = kw.pop("action_horizon")
    del d["repeat_task_tokens"], d["use_correct_attention"]
    parsed = OctoConfig.from_model_dict(d)
    assert parsed.head.action_horizon == 4 and not parsed.use_correct_attention


def test_unknown_config_name_suggests():
    with pytest.raises(KeyError, match="octo-small-1.5"):
        get_config("octo-smal-1.5")


# ---------------------------------------------------------------------------------------
# Tiny checkpoint vs golden arrays


@pytest.fixture(scope="module")
def golden(octo_fixture_dir):
    return dict(np.load(octo_fixture_dir / "tiny_golden.npz"))


def _nest(flat, prefix):
    out = {}
    for k, v in flat.items():
        if k.startswith(prefix):
            *parents, leaf = k[len(prefix) :].split("/")
            d = out
            for p in parents:
                d = d.setdefault(p, {})
            d[leaf] = v
    return out


@pytest.fixture(scope="module")
def tiny(octo_fixture_dir, golden):
    with jax.default_matmul_precision("highest"):
        model = load_octo(octo_fixture_dir / "tiny_checkpoint")
    obs = _nest(golden, "inputs/observation/")
    tasks = _nest(golden, "inputs/task/")
    return model, obs, tasks


def test_tiny_tree_and_loaded_values(tiny, octo_fixture_dir):
    model, _, _ = tiny
    assert _tree(model.params) == _fixture_tree(octo_fixture_dir / "param_tree_tiny.json")
    assert model.text_processor is None  # the fixture has text_processor null, no tokenizer
    assert set(model.dataset_statistics) == {"bridge_dataset"}


def test_tiny_transformer_matches_golden(tiny, golden):
    model, obs, tasks = tiny
    with jax.default_matmul_precision("highest"):
        out = model.run_transformer(obs, tasks, obs["timestep_pad_mask"])
    for g in (
        "task_language",
        "task",
        "obs_primary",
        "obs_wrist",
        "obs_task_language",
        "readout_action",
        "obs",
    ):
        np.testing.assert_allclose(
            out[g].tokens, golden[f"transformer/{g}/tokens"], **TOL, err_msg=g
        )
        np.testing.assert_array_equal(
            np.asarray(out[g].mask).astype(bool),
            golden[f"transformer/{g}/mask"].astype(bool),
            err_msg=g,
        )


def test_tiny_parts_match_golden(tiny, golden):
    """T5 tokens, the wrist stem and the diffusion schedule, each on its own."""
    model, obs, tasks = tiny
    p = model.params["octo_transformer"]
    t5cfg = model.octo_config.task_tokenizers[0].t5
    lang = tasks["language_instruction"]
    with jax.default_matmul_precision("highest"):
        t5 = jax.jit(T5Encoder(t5cfg).apply)(
            {"params": p["task_tokenizers_language"]["hf_model"]},
            lang["input_ids"],
            lang["attention_mask"],
        )
        np.testing.assert_allclose(
            t5, golden["intermediates/task_tokenizers_language/tokens"], **TOL
        )
        x = np.concatenate([obs["image_wrist"], np.repeat(tasks["image_wrist"][:, None], 2, 1)], -1)
        stem = jax.jit(
            lambda v, x: SmallStem16().apply(
                v, x, capture_intermediates=True, mutable=["intermediates"]
            )
        )
        _, state = stem(
            {"params": p["observation_tokenizers_wrist"]["SmallStem16_0"]},
            x.reshape(4, 128, 128, 6),
        )
    # Rows 0-1 (example 0); rows 2-3 are the blank wrist camera (masked, ill-conditioned
    # GroupNorm of a constant image). Tolerance relative to each layer's scale (up to ~100).
    prefix = "intermediates/observation_tokenizers_wrist/SmallStem16_0/"
    for k in [f"{n}_{i}" for i in range(4) for n in ("StdConv", "GroupNorm")] + ["embedding"]:
        want = golden[prefix + k]  # the fixture keeps row 0 of these (tests/fixtures/octo)
        got = np.asarray(state["intermediates"][k]["__call__"][0])[: len(want)]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-5 * np.abs(want).max(), err_msg=k)
    np.testing.assert_allclose(
        state["intermediates"]["__call__"][0][:2], golden[prefix + "__call__"][:2], **TOL
    )
    betas, alphas, alpha_hats = schedule(20)
    np.testing.assert_allclose(betas, golden["diffusion/betas"], rtol=1e-5)
    np.testing.assert_allclose(alpha_hats, golden["diffusion/alpha_hats"], rtol=1e-5, atol=1e-9)


def test_tiny_head_eps_matches_golden(tiny, golden):
    model, _, _ = tiny
    readout = golden["transformer/readout_action/tokens"]
    x = golden["head/noisy_actions"]
    eps_fn = jax.jit(
        lambda p, time: model.module.apply(
            {"params": p}, readout, time, x, method=type(model.module).predict_noise
        )
    )
    for t in (19, 10, 0):
        eps = eps_fn(model.params, np.full((2, 2, 1), t, np.int32))
        np.testing.assert_allclose(eps, golden[f"head/eps_pred_t{t}"], **TOL, err_msg=f"t={t}")


@pytest.mark.slow
def test_tiny_sampling_matches_golden(tiny, golden):
    model, obs, tasks = tiny
    stats = model.dataset_statistics["bridge_dataset"]["action"]
    want = golden["sample_actions/normalized"]
    # JAX >= 0.5 defaults to partitionable threefry; the reference's bits need it off.
    with jax.threefry_partitionable(False):
        noise = octo_noise(jax.random.PRNGKey(0), (5, 2, 2, 28), 20)
    # Same random bits; the normal transform may differ by one ulp from jax 0.4.20's.
    np.testing.assert_allclose(noise[0], golden["sample_actions/noise_init"], rtol=0, atol=1e-6)
    np.testing.assert_allclose(noise[1], golden["sample_actions/noise_steps"], rtol=0, atol=1e-6)
    with jax.default_matmul_precision("highest"):
        a = model.sample_actions(obs, tasks, noise=noise, sample_shape=(5,))
        a_un = model.sample_actions(
            obs, tasks, noise=noise, sample_shape=(5,), unnormalization_statistics=stats
        )
        # rng= draws exactly octo_noise(rng) (today's default bits).
        a_rng = model.sample_actions(obs, tasks, rng=jax.random.PRNGKey(3), sample_shape=(5,))
        a_ref = model.sample_actions(
            obs,
            tasks,
            noise=octo_noise(jax.random.PRNGKey(3), (5, 2, 2, 28), 20),
            sample_shape=(5,),
        )
    assert a.shape == (5, 2, 4, 7)
    np.testing.assert_allclose(a, want, atol=1e-4, rtol=0)
    np.testing.assert_allclose(
        a_un, golden["sample_actions/unnormalized_bridge"], atol=1e-4, rtol=0
    )
    np.testing.assert_array_equal(a_un[..., 6], a[..., 6])  # gripper stays normalised
    np.testing.assert_array_equal(a_rng, a_ref)


def test_tiny_attention_matches_golden_and_hook_is_inert(tiny, golden):
    model, obs, tasks = tiny
    pad = obs["timestep_pad_mask"]
    with jax.default_matmul_precision("highest"):
        weights, out = model.attention_weights(obs, tasks, pad)
        plain = model.run_transformer(obs, tasks, pad)
    # The block-rule mask on the real layout, ANDed with the key padding, is the reference's.
    groups = [
        ("obs_primary", 256, OBS_RULES),
        ("obs_wrist", 64, OBS_RULES),
        ("obs_task_language", 16, OBS_RULES),
        ("readout_action", 1, readout_rules("readout_action")),
    ]
    rules = rule_mask(
        [GroupSpec("task_language", 16, TASK_RULES)],
        [GroupSpec(*g) for g in groups],
        2,
        use_correct_attention=True,
    )
    key_pad = np.concatenate(
        [
            golden["transformer/task_language/mask"],
            np.concatenate(
                [golden[f"transformer/{g[0]}/mask"].astype(bool) for g in groups], axis=2
            ).reshape(2, -1),
        ],
        axis=1,
    )
    mask = rules[None, None] & key_pad[:, None, None, :]
    np.testing.assert_array_equal(mask, golden["intermediates/attention_mask"])
    # Masked keys get exactly zero weight.
    assert float(np.abs(np.where(mask, 0, weights["encoderblock_0"])).max()) == 0.0
    rows = golden["intermediates/attention_rows"]  # the fixture keeps these query rows
    assert {352, 689} <= set(rows.tolist())  # both readouts among them
    for k in ("encoderblock_0", "encoderblock_1"):
        want = golden[f"intermediates/{k}/attention_weights"]
        np.testing.assert_allclose(np.asarray(weights[k])[:, :, rows], want, **TOL)
    np.testing.assert_array_equal(out["readout_action"].tokens, plain["readout_action"].tokens)
    with pytest.raises(ValueError, match="unknown layer"):
        model.attention_weights(obs, tasks, pad, layers="encoderblock_9")


@pytest.mark.parametrize("steps", [0, 1])
def test_shared_prefix_runs_the_task_once_with_the_same_outputs(tiny, steps):
    """With one task for every row (the sampler's case), and with ``steps`` = 1 one first
    timestep too (a shared history), those tokens go through the transformer once, flat
    beside every row's own tokens, and every group's output is the per-row pass's."""
    model, obs, tasks = tiny
    one_task = jax.tree.map(lambda x: np.repeat(np.asarray(x)[:1], len(x), 0), tasks)
    obs = jax.tree.map(np.asarray, obs)
    if steps:  # row 0's first timestep in every row (images, pads)
        obs = jax.tree.map(
            lambda x: np.concatenate([x[:1, :1].repeat(len(x), 0), x[:, 1:]], 1), obs
        )
    pad = obs["timestep_pad_mask"]
    block_inputs, stem_batches = [], []

    def record(next_fun, args, kwargs, context):
        if isinstance(context.module, Encoder1DBlock):
            block_inputs.append(args[0].shape)
        if isinstance(context.module, SmallStem16):
            stem_batches.append(args[0].shape[0])
        return next_fun(*args, **kwargs)

    def run(shared):
        return model.module.apply(
            {"params": model.params},
            method=lambda m: m.octo_transformer(
                obs, one_task, pad, shared_prefix=shared, shared_steps=steps if shared else 0
            ),
        )

    with jax.default_matmul_precision("highest"):
        full = run(False)
        with nn.intercept_methods(record):
            shared = run(True)
    b, n_task, d = full["task"].tokens.shape
    _, w, n_obs, _ = full["obs"].tokens.shape
    per_step = n_obs + full["readout_action"].tokens.shape[2]
    n_shared = n_task + steps * per_step
    # The shared tokens once, then each row's own.
    assert set(block_inputs) == {(n_shared + b * (w - steps) * per_step, d)}
    # The stem too: row 0's copy of the shared timesteps, then every row's own.
    want = [1 * steps, b * (w - steps)] if steps else [b * w]
    assert stem_batches == want * 2  # primary, then wrist
    assert full.keys() == shared.keys()
    for g in full:
        np.testing.assert_allclose(shared[g].tokens, full[g].tokens, **TOL, err_msg=g)
        np.testing.assert_array_equal(shared[g].mask, full[g].mask, err_msg=g)
    with pytest.raises(ValueError, match="shared_steps must be in"):
        model.module.apply(
            {"params": model.params},
            method=lambda m: m.octo_transformer(
                obs, one_task, pad, shared_prefix=True, shared_steps=w
            ),
        )


@pytest.mark.slow
def test_attention_gradient_hook_matches_finite_differences(tiny):
    model, obs, tasks = tiny
    pad = obs["timestep_pad_mask"]
    layer = "encoderblock_1"
    r = np.random.RandomState(0).standard_normal((2, 2, 1, 64)).astype(np.float32)

    def target(z):
        _, out = model.attention_weights(obs, tasks, pad, layers=layer, perturbations=z)
        return (out["readout_action"].tokens * r).sum()

    with jax.default_matmul_precision("highest"):
        z0 = model.attention_perturbations(obs, tasks, pad, layers=layer)
        leaf = z0["octo_transformer"]["BlockTransformer_0"]["Transformer_0"][layer]
        assert leaf["MultiHeadDotProductAttention_0"]["attention_weights"].shape == (2, 2, 690, 690)
        g = jax.grad(target)(z0)
        gw = g["octo_transformer"]["BlockTransformer_0"]["Transformer_0"][layer][
            "MultiHeadDotProductAttention_0"
        ]["attention_weights"]
        assert float(np.abs(gw).max()) > 0
        # In the last block only the readout rows (352, 689) reach the readout outputs.
        rows = np.abs(np.asarray(gw)).max(axis=(0, 1, 3))
        assert set(np.nonzero(rows)[0]) == {352, 689}
        delta = jax.tree.map(lambda x: x / np.linalg.norm(gw), g)
        eps = 1e-2
        plus = target(jax.tree.map(lambda a, d: a + eps * d, z0, delta))
        minus = target(jax.tree.map(lambda a, d: a - eps * d, z0, delta))
    fd = (plus - minus) / (2 * eps)
    np.testing.assert_allclose(fd, np.linalg.norm(gw), rtol=2e-2)


def test_v1_attention_off_by_one_hand_case():
    """One prefix token, per step [obs 2, wrist 1, readout 1], W = 2 (N = 9)."""
    pre = [GroupSpec("task_language", 1, TASK_RULES)]
    step = [
        GroupSpec("obs_primary", 2, OBS_RULES),
        GroupSpec("obs_wrist", 1, OBS_RULES),
        GroupSpec("readout_action", 1, readout_rules("readout_action")),
    ]
    good = rule_mask(pre, step, 2, use_correct_attention=True)
    v1 = rule_mask(pre, step, 2, use_correct_attention=False)
    ro0, ro1, obs1 = 4, 8, 5  # readouts at t=0, t=1; first obs token of t=1
    assert good[:, 0].all()  # everyone sees the task prefix
    assert not good[obs1, ro0] and good[ro1, ro0]  # obs never sees readouts (v1.5)
    assert not good[0, 1:].any()  # the prefix sees only itself
    # v1.0: the readout counts as a wrist (obs) token: obs tokens at t' >= t see it ...
    assert v1[obs1, ro0] and v1[1, ro0] and not v1[1, ro1]
    # ... and as a query it follows the observation rules (it still sees t <= its own).
    np.testing.assert_array_equal(v1[ro1], good[ro1])
    # Everything not involving a readout key is unchanged.
    keep = np.ones(9, bool)
    keep[[ro0, ro1]] = False
    np.testing.assert_array_equal(v1[:, keep], good[:, keep])


def test_token_layout_and_input_errors(tiny):
    model, obs, tasks = tiny
    pad = obs["timestep_pad_mask"]
    layout = model.token_layout(obs, tasks, pad)
    assert layout["task_language"] == [(0, 16)]
    assert layout["obs_primary"] == [(16, 272), (353, 609)]
    assert layout["obs_wrist"] == [(272, 336), (609, 673)]
    assert layout["obs_task_language"] == [(336, 352), (673, 689)]
    assert layout["readout_action"] == [(352, 353), (689, 690)]
    bad = dict(obs, image_primary=obs["image_primary"][:, :, :128, :128])
    with pytest.raises(ValueError, match=r"image_primary.*256, 256, 3"):
        model.run_transformer(bad, tasks, pad)
    bad = dict(obs, image_primary=obs["image_primary"].astype(np.float32))
    with pytest.raises(ValueError, match="uint8"):
        model.run_transformer(bad, tasks, pad)
    with pytest.raises(ValueError, match="max_horizon"):
        model.run_transformer(obs, tasks, np.ones((2, 11), bool))


@pytest.mark.weights
def test_released_checkpoint_loads_and_samples(octo_fixture_dir):
    """Set OCTO_CHECKPOINT to a downloaded octo-small-1.5 / octo-base-1.5 / octo-base folder."""
    import os

    path = os.environ.get("OCTO_CHECKPOINT")
    if not path or not os.path.isdir(path):
        pytest.skip("set OCTO_CHECKPOINT to a released Octo checkpoint folder to run this")
    model = load_octo(path)
    size = "base" if model.octo_config.token_embedding_size == 768 else "small"
    want = _fixture_tree(octo_fixture_dir / f"param_tree_octo_{size}_1.5.json")
    assert _tree(model.params) == want
    eb = model.example_batch
    lang = eb["task"]["language_instruction"]
    tasks = model.create_tasks(language={k: np.asarray(v) for k, v in lang.items()})
    obs = {k: v for k, v in eb["observation"].items() if k.startswith("image_")}
    obs["pad_mask_dict"] = eb["observation"]["pad_mask_dict"]
    a = model.sample_actions(
        obs,
        tasks,
        timestep_pad_mask=eb["observation"]["timestep_pad_mask"],
        rng=jax.random.PRNGKey(0),
        sample_shape=(2,),
        unnormalization_statistics=model.dataset_statistics["bridge_dataset"]["action"],
    )
    assert a.shape == (2, 1, 4, 7) and np.isfinite(np.asarray(a)).all()
