"""The trainer on LIBERO's RLDS demonstrations: read, train a few steps, save, load, sample."""

import jax
import numpy as np
import pytest

from byovla_jax import create_policy
from byovla_jax.data.rlds_writer import ShardedWriter
from byovla_jax.libero import demos
from byovla_jax.libero import training as libero
from byovla_jax.training import loop
from byovla_jax.training import model as trainer
from experiments.configs import train_libero

TEXTS = (
    "pick up the soup and place it in the basket",
    "pick up the milk and place it in the basket",
)


def _episode(rng, steps: int, task: int) -> dict:
    last = np.arange(steps) == steps - 1
    return {
        "steps/observation/image": rng.integers(0, 255, (steps, 48, 48, 3), np.uint8),
        "steps/observation/state": rng.normal(size=(steps, 8)).astype(np.float32),
        "steps/action": rng.normal(size=(steps, 7)).astype(np.float32),
        "steps/reward": last.astype(np.float32),
        "steps/discount": np.ones(steps, np.float32),
        "steps/is_first": np.arange(steps) == 0,
        "steps/is_last": last,
        "steps/is_terminal": last,
        "steps/language_instruction": [TEXTS[task]] * steps,
        "episode_metadata/suite": "libero_object",
        "episode_metadata/task_id": task,
        "episode_metadata/seed": 0,
        "episode_metadata/file_path": f"libero_object/task_{task}/seed_0",
    }


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("rlds") / "libero_object_expert" / "1.0.0"
    writer = ShardedWriter(root, "libero_object_expert", demos.episode_specs(48), num_shards=2)
    rng = np.random.default_rng(0)
    writer.write(0, [_episode(rng, 5, 1), _episode(rng, 3, 0)])
    (root / writer.shard_path(1)).with_suffix(".tmp").write_bytes(b"half a shard")  # in progress
    return root


def tiny_config():
    c = train_libero.get_config()
    c.update(image_size=32, token_embedding_size=12, mlp_dim=20, num_attention_heads=3)
    c.update(num_layers=1, head_hidden_dim=14, head_num_blocks=1, diffusion_steps=3)
    c.update(t5_d_model=8, t5_layers=1, batch_size=4, num_steps=3, warmup_steps=1, log_every=1)
    return c


def test_episodes_become_chunks_with_pad_masks(data_dir):
    data, instructions = libero.load_demos(data_dir, image_size=32, action_horizon=4)
    assert instructions == sorted(TEXTS)
    assert data["images"].shape == (8, 32, 32, 3) and data["images"].dtype == np.uint8
    assert data["actions"].shape == (8, 4, 7) and data["action_mask"].shape == (8, 4)
    # Episode 0 (5 steps, task 1): the chunk of its step 3 holds steps 3, 4 then padding.
    np.testing.assert_array_equal(data["action_mask"][3], [True, True, False, False])
    np.testing.assert_array_equal(data["actions"][3, 2], data["actions"][4, 0])
    ids = [instructions.index(t) for t in (TEXTS[1], TEXTS[0])]
    np.testing.assert_array_equal(data["task"], [ids[0]] * 5 + [ids[1]] * 3)
    assert data["episode_success"].tolist() == [True, True]


def test_trains_saves_and_loads_as_the_libero_policy(data_dir, tmp_path):
    c = tiny_config()
    data, instructions = libero.cached_demos(c, data_dir, tmp_path / "work")
    tok = libero.build_tokenizer(instructions)
    stats = trainer.action_stats(data["actions"], data["action_mask"])
    model = libero.build_model(jax.random.key(0), c, tok, stats)
    result = loop.train(
        jax.random.key(1),
        model,
        data,
        c,
        instructions=instructions,
        dataset_name=libero.DATASET_NAME,
        progress=False,
        workdir=tmp_path / "work",
    )
    assert len(result.losses) == 3 and np.isfinite(result.losses).all()
    out = loop.save(result.model, tmp_path / "octo", tok)
    libero.write_instructions(out, instructions)
    trained = create_policy("libero", str(out))
    assert trained.metadata["instructions"] == instructions
    assert trained.metadata["dataset"] == libero.DATASET_NAME
    frames = data["images"][:2]
    actions = trained.policy.sample_actions(jax.random.key(2), frames, instructions[0], 3)
    assert np.asarray(actions).shape == (2, 3, 4, 7) and np.isfinite(actions).all()
    # The cache returns the same frames.
    again, _ = libero.cached_demos(c, data_dir, tmp_path / "work")
    np.testing.assert_array_equal(again["images"], data["images"])


def test_the_shipped_libero_policy_loads_by_default(tmp_path):
    from byovla_jax.libero.policy import SHIPPED_CHECKPOINT
    from byovla_jax.paths import PathError

    made = create_policy("libero")
    assert made.metadata["checkpoint"] == str(SHIPPED_CHECKPOINT)
    assert len(made.metadata["instructions"]) == 10  # the libero_object tasks it learned
    assert made.policy.image_size == (96, 96) and made.policy.resize_method == "area"
    with pytest.raises(PathError, match="nowhere"):
        create_policy("libero", str(tmp_path / "nowhere"))
