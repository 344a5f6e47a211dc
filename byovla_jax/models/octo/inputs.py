"""Octo's inputs: checks against the example batch, and zero example batches."""

from __future__ import annotations

import numpy as np

from byovla_jax.models.octo.configs import RELEASED_IMAGE_SIZES, OctoConfig


def check_inputs(
    observations: dict, tasks: dict, timestep_pad_mask, example_batch: dict, max_horizon: int
) -> None:
    """Raises ValueError for inputs that do not fit the model (shapes from the example batch)."""
    if not isinstance(observations, dict) or not isinstance(tasks, dict):
        raise ValueError("observations and tasks must be dicts with Octo's keys")
    ex_obs, ex_task = example_batch["observation"], example_batch["task"]
    tpm = np.shape(timestep_pad_mask)
    if len(tpm) != 2:
        raise ValueError(f"timestep_pad_mask must be [B, W], got shape {tpm}")
    if tpm[1] > max_horizon:
        raise ValueError(f"window {tpm[1]} exceeds max_horizon {max_horizon}")
    if not any(k.startswith("image_") for k in observations):
        raise ValueError(f"observations hold no image (keys: {sorted(observations)})")
    for k, v in observations.items():
        if not k.startswith("image_"):
            continue
        if k not in ex_obs:
            raise ValueError(
                f"observation key {k!r} is unknown to this model (has {sorted(ex_obs)})"
            )
        want = tuple(ex_obs[k].shape[2:])
        if tuple(np.shape(v)[:2]) != tpm or tuple(np.shape(v)[2:]) != want:
            raise ValueError(
                f"observations[{k!r}] must have shape [B, W, *{want}] with [B, W] = {tpm}, "
                f"got {tuple(np.shape(v))}"
            )
        if np.dtype(v.dtype) != np.uint8:
            raise ValueError(
                f"observations[{k!r}] must be uint8 RGB, got dtype {np.dtype(v.dtype)}"
            )
    for k, v in tasks.items():
        if k in ("pad_mask_dict", "language_instruction") or k not in ex_task:
            continue
        want = tuple(ex_task[k].shape[1:])
        if tuple(np.shape(v)[1:]) != want:
            raise ValueError(f"tasks[{k!r}] must have shape [B, *{want}], got {tuple(np.shape(v))}")
    lang = tasks.get("language_instruction")
    if isinstance(lang, dict):
        ex = ex_task.get("language_instruction", {})
        for kk in ("input_ids", "attention_mask"):
            if kk not in lang:
                raise ValueError(f"tasks['language_instruction'] lacks {kk!r}")
            if "input_ids" in ex and np.shape(lang[kk])[1:] != tuple(ex["input_ids"].shape[1:]):
                raise ValueError(
                    f"tasks['language_instruction'][{kk!r}] must be [B, "
                    f"{ex['input_ids'].shape[1]}], got {np.shape(lang[kk])}"
                )


def init_args(example_batch):
    """``(observations, tasks, timestep_pad_mask)`` of an example batch: ``OctoModule.init``'s
    positional arguments after the key.
    """
    obs = example_batch["observation"]
    return obs, example_batch["task"], obs["timestep_pad_mask"]


def make_example_batch(
    config: OctoConfig,
    image_sizes: dict[str, int] | None = None,
    window: int = 2,
    text_length: int = 16,
) -> dict:
    """A zero example batch (batch size 1) for a config: image keys from its tokenizers."""
    sizes = dict(RELEASED_IMAGE_SIZES)
    sizes.update(image_sizes or {})
    obs, task = {"pad_mask_dict": {}}, {"pad_mask_dict": {}}
    for t in config.observation_tokenizers:
        for k in t.obs_stack_keys:
            s = sizes.get(k, 256)
            obs[k] = np.zeros((1, window, s, s, 3), np.uint8)
            obs["pad_mask_dict"][k] = np.ones((1, window), bool)
            task[k] = np.zeros((1, s, s, 3), np.uint8)
            task["pad_mask_dict"][k] = np.ones((1,), bool)
    obs["timestep_pad_mask"] = np.ones((1, window), bool)
    if config.task_tokenizers:
        task["language_instruction"] = {
            "input_ids": np.zeros((1, text_length), np.int32),
            "attention_mask": np.ones((1, text_length), np.int32),
        }
        task["pad_mask_dict"]["language_instruction"] = np.ones((1,), bool)
    a = config.head
    return {
        "observation": obs,
        "task": task,
        "action": np.zeros((1, window, a.action_horizon, a.action_dim), np.float32),
        "action_pad_mask": np.ones((1, window, a.action_horizon, a.action_dim), bool),
    }


