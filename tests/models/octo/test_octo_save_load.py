"""Saving and loading checkpoint directories; loader errors; the training loss."""

from __future__ import annotations

import dataclasses
import shutil

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.models.octo import OctoConfig, load_octo, save_octo
from byovla_jax.models.octo.action_heads import schedule
from byovla_jax.models.octo.checkpoint import flatten, write_params
from byovla_jax.models.octo.octo_module import OctoModule


def _word_level_tokenizer():
    from tokenizers import Tokenizer, models, pre_tokenizers, processors
    from transformers import PreTrainedTokenizerFast

    words = ["put", "the", "carrot", "on", "plate", "open", "drawer"]
    vocab = {"<pad>": 0, "</s>": 1, "<unk>": 2, **{w: i + 3 for i, w in enumerate(words)}}
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(
        single="$A </s>", special_tokens=[("</s>", 1)]
    )
    return PreTrainedTokenizerFast(
        tokenizer_object=tok, pad_token="<pad>", eos_token="</s>", unk_token="<unk>"
    )


def test_orbax_round_trip_is_bit_exact(tiny_model, tmp_path):
    d = save_octo(tiny_model, tmp_path / "ckpt", step=7, tokenizer=_word_level_tokenizer())
    assert (d / "7" / "default").is_dir() and (d / "tokenizer").is_dir()
    assert (d / "t5_config" / "config.json").is_file()  # not t5-base: its config travels along
    loaded = load_octo(d)
    a, b = flatten(tiny_model.params), flatten(loaded.params)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), k
    # Same config; a non-t5-base encoder is renamed to the folder written beside the params.
    lt, tt = loaded.octo_config.task_tokenizers[0], tiny_model.octo_config.task_tokenizers[0]
    assert lt.encoder == "t5_config" and lt.t5 == tt.t5
    assert dataclasses.replace(loaded.octo_config, task_tokenizers=(tt,)) == tiny_model.octo_config
    ea, eb = flatten(tiny_model.example_batch), flatten(loaded.example_batch)
    assert ea.keys() == eb.keys() and all(np.array_equal(ea[k], eb[k]) for k in ea)
    np.testing.assert_array_equal(
        loaded.dataset_statistics["bridge_dataset"]["action"]["std"],
        tiny_model.dataset_statistics["bridge_dataset"]["action"]["std"],
    )
    # The saved tokenizer is picked up from <dir>/tokenizer.
    ids = loaded.text_processor(["put the carrot"])["input_ids"]
    np.testing.assert_array_equal(ids[0, :5], [3, 4, 5, 1, 0])
    assert ids.shape == (1, 16)
    with pytest.raises(FileExistsError):
        save_octo(tiny_model, d, step=7)


@pytest.mark.slow
def test_bad_checkpoints_list_the_problem(tiny_model, tmp_path):
    d = save_octo(tiny_model, tmp_path / "ckpt", step=1)
    p = jax.tree.map(np.asarray, tiny_model.params)
    head = p["heads_action"]["diffusion_model"]
    del head["cond_encoder"]["Dense_1"]["bias"]
    head["reverse_network"]["Dense_0"]["kernel"] = np.zeros((3, 3), np.float32)
    p["heads_action"]["surplus"] = {"w": np.zeros(2, np.float32)}
    write_params(d / "2" / "default", p)
    with pytest.raises(ValueError) as e:
        load_octo(d)  # latest step: 2
    msg = str(e.value)
    assert "missing 1 keys" in msg and "cond_encoder/Dense_1/bias" in msg
    assert "extra 1 keys" in msg and "heads_action/surplus/w" in msg
    assert "mis-shaped heads_action/diffusion_model/reverse_network/Dense_0/kernel" in msg
    load_octo(d, step=1)  # the good step still loads
    with pytest.raises(FileNotFoundError, match="steps present"):
        load_octo(d, step=3)


def test_bad_aggregated_msgpack_checkpoint(octo_fixture_dir, tmp_path):
    d = tmp_path / "tiny"
    shutil.copytree(octo_fixture_dir / "tiny_checkpoint", d)
    shutil.copytree(octo_fixture_dir / "tiny_t5_config", tmp_path / "tiny_t5_config")
    f = d / "300000" / "default" / "checkpoint"
    f.chmod(0o644)
    raw = flax.serialization.msgpack_restore(f.read_bytes())
    raw["octo_transformer"]["obs_wrist_pos_embedding"] = np.zeros((1, 10, 63, 64), np.float32)
    f.write_bytes(flax.serialization.msgpack_serialize(raw))
    with pytest.raises(
        ValueError,
        match=r"mis-shaped octo_transformer/obs_wrist_pos_embedding: "
        r"stored \(1, 10, 63, 64\), expected \(1, 10, 64, 64\)",
    ):
        load_octo(d)


def test_missing_files_and_offline_hub(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_octo(tmp_path / "nope")
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(FileNotFoundError, match="example_batch.msgpack"):
        load_octo(tmp_path)
    with pytest.raises(FileNotFoundError, match="local folder"):  # HF_HUB_OFFLINE=1 in tests
        load_octo("hf://rail-berkeley/octo-small-1.5")


def test_from_config_dict_and_tokenizer_errors(tiny_model):
    cfg = OctoConfig.from_model_dict(tiny_model.config["model"])
    assert cfg == tiny_model.octo_config
    with pytest.raises(ValueError, match="text processor"):
        tiny_model.create_tasks(texts=["put the carrot"])


# ---------------------------------------------------------------------------------------
# Training loss


@pytest.mark.slow
def test_loss_formula_hand_case(tiny_model, tiny_inputs):
    """loss = action_dim * masked mean (eps_pred - noise)^2 with x_t = sqrt(a)x + sqrt(1-a)n."""
    obs, tasks = tiny_inputs
    pad = obs["timestep_pad_mask"]
    rs = np.random.RandomState(0)
    actions = rs.standard_normal((3, 2, 4, 7)).astype(np.float32)
    apm = np.ones((3, 2, 4, 7), bool)
    apm[2, :, 3] = False
    time = rs.randint(0, 20, (1, 3, 2, 1)).astype(np.int32)
    noise = rs.standard_normal((1, 3, 2, 28)).astype(np.float32)
    m, p = tiny_model.module, tiny_model.params
    with jax.default_matmul_precision("highest"):
        loss, _ = jax.jit(
            lambda p: m.apply(
                {"params": p},
                obs,
                tasks,
                pad,
                actions,
                apm,
                time,
                noise,
                False,
                method=OctoModule.loss,
            )
        )(p)
        readout = tiny_model.run_transformer(obs, tasks, pad)["readout_action"].tokens
        ah = np.asarray(schedule(20)[2])[time[..., 0]][..., None]
        x = np.sqrt(ah) * actions.reshape(3, 2, 28)[None] + np.sqrt(1 - ah) * noise
        eps = jax.jit(
            lambda p: m.apply({"params": p}, readout, time, x, method=OctoModule.predict_noise)
        )(p)
    mask = (pad[:, :, None, None] & apm).reshape(1, 3, 2, 28)
    want = 7 * ((np.asarray(eps) - noise) ** 2 * mask).sum() / mask.sum()
    np.testing.assert_allclose(loss, want, rtol=1e-5)


@pytest.mark.slow
def test_diffusion_loss_trains_and_keeps_t5_frozen(tiny_model, tiny_inputs):
    import optax

    obs, tasks = tiny_inputs
    actions = jnp.asarray(np.random.RandomState(1).standard_normal((3, 2, 4, 7)), jnp.float32) * 0.3
    opt = optax.adam(3e-3)

    @jax.jit
    def step(params, state, key):
        def loss_fn(p):
            return tiny_model.diffusion_loss(p, key, obs, tasks, actions)[0]

        loss, grads = jax.value_and_grad(loss_fn)(params)
        updates, state = opt.update(grads, state, params)
        return optax.apply_updates(params, updates), state, loss, grads

    params, state = tiny_model.params, opt.init(tiny_model.params)
    losses = []
    for i in range(12):
        params, state, loss, grads = step(params, state, jax.random.key(0))  # fixed draws
        losses.append(float(loss))
        if i == 0:
            g = flatten(grads)
            t5 = [k for k in g if "/hf_model/" in k]
            assert t5 and all(float(jnp.abs(g[k]).max()) == 0.0 for k in t5)  # frozen encoder
            for k in (
                "octo_transformer/obs_primary_projection/kernel",
                "heads_action/diffusion_model/reverse_network/Dense_1/kernel",
            ):
                assert float(jnp.abs(g[k]).max()) > 0, k
    assert losses[-1] < 0.8 * losses[0], losses
    with pytest.raises(ValueError, match="actions must be"):
        tiny_model.diffusion_loss(params, jax.random.key(0), obs, tasks, actions[:, :1])


def test_create_tasks_flags(tiny_model, word_tokenizer):
    from byovla_jax.models.octo import make_text_processor

    m = type(tiny_model)(
        tiny_model.module,
        tiny_model.params,
        tiny_model.config,
        tiny_model.example_batch,
        tiny_model.dataset_statistics,
        make_text_processor(word_tokenizer),
    )
    t = m.create_tasks(texts=["put the carrot", "open"])
    assert t["image_primary"].shape == (2, 48, 48, 3) and not t["image_primary"].any()
    assert t["pad_mask_dict"]["language_instruction"].all()
    assert not t["pad_mask_dict"]["image_primary"].any()
    np.testing.assert_array_equal(
        t["language_instruction"]["input_ids"][1, :3], [word_tokenizer("open")[0][0], 1, 0]
    )
    goal = {"image_primary": np.full((2, 48, 48, 3), 7, np.uint8)}
    g = m.create_tasks(goals=goal)
    assert g["pad_mask_dict"]["image_primary"].all()
    assert not g["pad_mask_dict"]["language_instruction"].any()
