"""Settings of the shipped kitchenette policy (``byovla_jax.kitchenette.training``).

    python experiments/train_kitchenette_policy.py \
        --config=experiments/configs/train_kitchenette.py --config.num_steps=500
"""

import ml_collections

from byovla_jax.kitchenette import render


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    if arg:
        raise ValueError(f"train_kitchenette takes no config argument, got {arg!r}")
    return policy_config()


def policy_config() -> ml_collections.ConfigDict:
    """Model, data and optimisation settings of the shipped policy."""
    c = ml_collections.ConfigDict()
    c.seed = 0
    c.image_size = render.DEFAULT_SIZE
    c.action_horizon = 4
    # Octo transformer (primary camera only, window 1).
    c.token_embedding_size = 64
    c.num_layers = 2
    c.mlp_dim = 128
    c.num_attention_heads = 4
    c.head_hidden_dim = 128
    c.head_num_blocks = 2
    c.diffusion_steps = 20
    # Tiny random T5 (frozen).
    c.t5_d_model = 32
    c.t5_layers = 2
    # Demonstrations.
    c.num_episodes = 1000
    c.episode_steps = 52
    c.expert_noise = 0.004
    # Scenes: the protocol's training distribution (``byovla_jax.kitchenette.protocol``).
    # Optimisation.
    c.batch_size = 64
    c.num_steps = 12000
    c.learning_rate = 1e-3
    c.warmup_steps = 100
    c.weight_decay = 0.01
    c.grad_clip = 1.0
    c.random_shift = 0  # augmentation: frames moved by up to this many pixels (0: none)
    c.log_every = 100
    # Interruptions: the training state is saved to --workdir (outside the repository).
    c.checkpoint_every = 500
    c.checkpoint_minutes = 5.0
    c.milestone_every = 2000  # these steps are kept for screening
    return c
