"""Settings of the LIBERO policy (``byovla_jax.libero.training``, the project's trainer).

    python experiments/train_libero_policy.py --config.num_steps=500

The shipped policy's settings: the kitchenette's small Octo made wider and deeper (128
wide, 4 layers, MLP 256), on 96 px images (the demonstrations' 128 px frames,
area-averaged: on 2 CPU cores a step costs about half a 128 px one, and 55,000 frames take
1.5 GB instead of 2.7 GB), each training frame moved by up to 4 px (``random_shift``).
"""

import ml_collections

from experiments.configs import train_kitchenette


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    if arg:
        raise ValueError(f"train_libero takes no config argument, got {arg!r}")
    return policy_config()


def policy_config() -> ml_collections.ConfigDict:
    """The kitchenette's model and optimiser settings, LIBERO's data settings."""
    c = train_kitchenette.policy_config()
    for k in ("num_episodes", "episode_steps", "expert_noise"):
        del c[k]  # the kitchenette's collector only
    c.image_size = 96
    c.random_shift = 4
    c.token_embedding_size = 128
    c.num_layers = 4
    c.mlp_dim = 256
    c.action_horizon = 4
    c.max_episodes = ml_collections.config_dict.placeholder(int)  # None: every episode
    c.num_steps = 12000
    c.milestone_every = 2000
    return c
