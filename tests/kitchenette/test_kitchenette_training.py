"""The kitchenette policy: demos, statistics, tokenizer, training, the checkpoint."""

import jax
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import training as policy
from byovla_jax.models.octo import load_octo
from experiments.configs import train_kitchenette


def tiny_config():
    c = train_kitchenette.get_config()
    c.image_size = 32
    c.token_embedding_size = 12
    c.mlp_dim = 20
    c.num_attention_heads = 3
    c.num_layers = 1
    c.head_hidden_dim = 14
    c.head_num_blocks = 1
    c.diffusion_steps = 3
    c.t5_d_model = 8
    c.t5_layers = 1
    c.num_episodes = 2
    c.episode_steps = 50
    c.batch_size = 8
    c.num_steps = 3
    c.warmup_steps = 1
    return c


def test_action_stats_hand_checked():
    a = np.zeros((2, 2, 7), np.float32)
    a[0, :, 0] = [0.01, 0.03]
    a[1, :, 0] = [0.05, 0.07]  # masked out below
    a[..., 6] = 1.0
    mask = np.array([[True, True], [True, False]])
    s = policy.action_stats(a, mask)
    assert s["mean"][0] == pytest.approx(0.03)
    assert s["std"][0] == pytest.approx(np.std([0.01, 0.03, 0.05]))
    assert s["mask"] == [True] * 6 + [False]
    n = policy.normalize_actions(a, s)
    assert n[0, 0, 0] == pytest.approx((0.01 - 0.03) / s["std"][0], rel=1e-5)
    assert (n[..., 6] == 1.0).all()  # gripper not normalised


def test_tokenizer_covers_the_instructions():
    tok = policy.build_tokenizer()
    for text in cat.INSTRUCTIONS:
        ids = tok([text])["input_ids"][0]
        assert tok.unk_token_id not in ids and ids[-1] == tok.eos_token_id
    a, b = (tok([t])["input_ids"][0] for t in cat.INSTRUCTIONS)
    assert a != b


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    c = tiny_config()
    data = policy.collect_demos(c, batch=2)
    tok = policy.build_tokenizer()
    stats = policy.action_stats(data["actions"], data["action_mask"])
    model = policy.build_model(jax.random.key(1), c, tok, stats)
    before = jax.tree.map(np.asarray, model.params)
    result = policy.train(jax.random.key(2), model, data, c, progress=False)
    out = policy.save(result.model, tmp_path_factory.mktemp("ck") / "octo", tok)
    return c, data, before, result, out


@pytest.mark.slow
def test_demos_are_expert_episodes(tiny_run):
    c, data, *_ = tiny_run
    assert data["episode_success"].all()
    assert data["images"].shape[1:] == (c.image_size, c.image_size, 3)
    assert data["images"].dtype == np.uint8
    assert data["actions"].shape[1:] == (c.action_horizon, 7)
    assert set(np.unique(data["task"])) == {0, 1}
    # Labels are the clean expert's: bounded translations, binary gripper.
    assert np.abs(data["actions"][..., :3]).max() <= 0.01 + 1e-6
    assert set(np.unique(data["actions"][..., 6])) <= {0.0, 1.0}
    # A chunk's first action masks are valid; only tails can be padded.
    assert data["action_mask"][:, 0].all()


@pytest.mark.slow
def test_training_updates_all_but_the_frozen_t5(tiny_run):
    _, _, before, result, _ = tiny_run
    flat_b = jax.tree_util.tree_flatten_with_path(before)[0]
    flat_a = dict(jax.tree_util.tree_flatten_with_path(result.params)[0])
    changed = {jax.tree_util.keystr(p): not np.allclose(v, flat_a[p]) for p, v in flat_b}
    t5 = [k for k in changed if "task_tokenizers" in k]
    assert t5 and not any(changed[k] for k in t5)
    assert any(v for k, v in changed.items() if "task_tokenizers" not in k)
    assert np.isfinite(result.losses).all()


@pytest.mark.slow
def test_saved_checkpoint_reloads_with_tokenizer_and_stats(tiny_run):
    _, _, _, result, out = tiny_run
    model = load_octo(out)
    assert model.text_processor is not None
    assert policy.DATASET_NAME in model.dataset_statistics
    jax.tree.map(np.testing.assert_array_equal, model.params, result.params)
    ids = model.text_processor([cat.INSTRUCTIONS[0]])["input_ids"]
    assert ids.shape == (1, policy.TEXT_LENGTH)


def test_missing_checkpoint_says_how_to_train(tmp_path):
    with pytest.raises(FileNotFoundError, match="train_kitchenette_policy"):
        policy.load_model(tmp_path / "nothing")


@pytest.mark.slow
def test_demos_depend_on_the_config_alone():
    c = tiny_config()
    c.num_episodes = 1
    c.episode_steps = 12
    a, b = policy.collect_demos(c, batch=1), policy.collect_demos(c, batch=2)
    for k in ("images", "actions", "action_mask", "task"):
        np.testing.assert_array_equal(a[k], b[k])


@pytest.mark.slow
def test_interrupted_training_resumes_to_the_same_params(tmp_path):
    c = tiny_config()
    c.num_episodes = 2
    c.episode_steps = 12
    c.num_steps = 4
    c.checkpoint_every = 2
    c.milestone_every = 2
    data = policy.collect_demos(c, batch=2)
    tok = policy.build_tokenizer()
    stats = policy.action_stats(data["actions"], data["action_mask"])

    def fresh():
        return policy.build_model(jax.random.key(1), c, tok, stats)

    full = policy.train(jax.random.key(2), fresh(), data, c, progress=False)
    # The same run stopped after 2 steps (its state saved), then resumed to the end.
    c.num_steps = 2
    policy.train(jax.random.key(2), fresh(), data, c, progress=False, workdir=tmp_path)
    c.num_steps = 4
    resumed = policy.train(
        jax.random.key(2), fresh(), data, c, progress=False, workdir=tmp_path, resume=True
    )
    jax.tree.map(
        lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6),
        full.params,
        resumed.params,
    )
    assert resumed.log[-1]["step"] == full.log[-1]["step"] == 3
    assert resumed.log[-1]["loss"] == pytest.approx(full.log[-1]["loss"], rel=1e-4)
    saved = policy.milestone_params(tmp_path, fresh(), 2)
    assert jax.tree.structure(saved) == jax.tree.structure(full.params)
    with pytest.raises(FileNotFoundError, match="saved"):
        policy.milestone_params(tmp_path, fresh(), 3)


@pytest.mark.slow
def test_resume_without_saved_state_is_a_clear_error(tmp_path):
    c = tiny_config()
    c.num_episodes = 1
    c.episode_steps = 12
    data = policy.collect_demos(c, batch=1)
    tok = policy.build_tokenizer()
    model = policy.build_model(
        jax.random.key(1), c, tok, policy.action_stats(data["actions"], data["action_mask"])
    )
    with pytest.raises(FileNotFoundError, match="no saved training state"):
        policy.train(jax.random.key(2), model, data, c, workdir=tmp_path, resume=True)
