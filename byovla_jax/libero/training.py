"""LIBERO's demonstrations as the trainer's dataset, and its policy's settings.

    load_demos(data_dir, image_size, action_horizon)  RLDS episodes (``libero.demos``'s
                 features) -> a ``Demos`` (frames resized, action chunks from every step
                 with pad masks at the episode's end, task ids) and the instructions
    cached_demos  the same, cached as ``workdir/demos.npz``
    build_tokenizer / build_model   the word tokenizer over the instructions, the small Octo

Reads the RLDS files only (``byovla_jax.data.rlds``): nothing here imports LIBERO or MuJoCo.
Shards still being written (``*.tmp``) are skipped, so a dataset can be read while its
collector runs.
"""

from __future__ import annotations

import json
import os

import cv2
import jax
import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import paths
from byovla_jax.data.rlds import RLDSDataset
from byovla_jax.models.octo import OctoModel
from byovla_jax.training import model as model_lib

DATASET_NAME = "libero_object"
ENCODER = "libero_t5"
INSTRUCTIONS_FILE = "instructions.json"  # next to the checkpoint: the task ids' texts


def _chunks(actions: np.ndarray, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """Action chunks f32[T, h, A] from every step and their masks bool[T, h] (False past
    the episode's last step, whose action repeats there)."""
    t = len(actions)
    idx = np.arange(t)[:, None] + np.arange(horizon)[None]  # [T, h]
    return actions[np.minimum(idx, t - 1)].astype(np.float32), idx < t


def _resize(frames: np.ndarray, size: int) -> np.ndarray:
    """uint8[T, H, W, 3] -> uint8[T, size, size, 3] (area averaging)."""
    if frames.shape[1:3] == (size, size):
        return frames
    return np.stack([cv2.resize(f, (size, size), interpolation=cv2.INTER_AREA) for f in frames])


def load_demos(
    data_dir, image_size: int, action_horizon: int, max_episodes: int | None = None
) -> tuple[dict, list[str]]:
    """The demonstrations under ``data_dir`` (an RLDS version folder) as a ``Demos``.

    Returns ``(data, instructions)``: ``data`` holds ``images`` uint8[N, S, S, 3]
    (S = ``image_size``), ``actions`` f32[N, h, 7], ``action_mask`` bool[N, h], ``task``
    int32[N] (index into ``instructions``, the sorted distinct instructions) and
    ``episode_success`` bool[E] (the episode's last step is terminal).
    """
    ds = RLDSDataset(
        paths.checked_folder(data_dir, "LIBERO demonstrations"),
        keys=["observation/image", "action", "language_instruction", "is_terminal"],
    )
    ds.shard_paths = [p for p in ds.shard_paths if not p.endswith(".tmp")]
    episodes = []
    for ep in tqdm(ds.episodes(stop=max_episodes), desc="LIBERO demos"):
        img = _resize(np.asarray(ep.steps["observation/image"]), image_size)
        act, mask = _chunks(np.asarray(ep.steps["action"], np.float32), action_horizon)
        text = ep.instruction
        episodes.append((img, act, mask, text, bool(np.asarray(ep.steps["is_terminal"])[-1])))
    if not episodes:
        raise ValueError(f"no finished demonstration shards under {data_dir}")
    instructions = sorted({e[3] for e in episodes})
    data = {
        "images": np.concatenate([e[0] for e in episodes]),
        "actions": np.concatenate([e[1] for e in episodes]),
        "action_mask": np.concatenate([e[2] for e in episodes]),
        "task": np.concatenate(
            [np.full(len(e[0]), instructions.index(e[3]), np.int32) for e in episodes]
        ),
        "episode_success": np.asarray([e[4] for e in episodes]),
    }
    return data, instructions


def cached_demos(config: ml_collections.ConfigDict, data_dir, workdir=None):
    """``load_demos`` of ``data_dir`` at the config's image size and horizon, cached as
    ``workdir/demos.npz`` (reused when the same settings made it); no cache without it."""
    keys = ("images", "actions", "action_mask", "task", "episode_success")
    meta = json.dumps(
        {
            "data_dir": os.fspath(paths.local_path(data_dir)),
            "image_size": config.image_size,
            "action_horizon": config.action_horizon,
            "max_episodes": config.max_episodes,
        }
    )
    cache = paths.local_path(workdir) / "demos.npz" if workdir is not None else None
    if cache is not None and cache.exists():
        with np.load(cache) as z:
            if str(z["meta"]) == meta:
                return {k: z[k] for k in keys}, [str(t) for t in z["instructions"]]
    data, instructions = load_demos(
        data_dir, config.image_size, config.action_horizon, config.max_episodes
    )
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, meta=meta, instructions=np.asarray(instructions), **data)
        tmp.replace(cache)
    return data, instructions


def build_tokenizer(instructions):
    """A word-level tokenizer over the words of ``instructions``."""
    return model_lib.word_tokenizer(w for s in instructions for w in s.lower().split())


def build_model(
    key: jax.Array, config: ml_collections.ConfigDict, tokenizer, stats: dict
) -> OctoModel:
    """A freshly initialised LIBERO Octo (``byovla_jax.training.model.build_model``)."""
    return model_lib.build_model(key, config, tokenizer, stats, DATASET_NAME, ENCODER)


def write_instructions(directory, instructions) -> None:
    """Writes the task ids' instructions next to a checkpoint (``INSTRUCTIONS_FILE``)."""
    (paths.local_path(directory) / INSTRUCTIONS_FILE).write_text(
        json.dumps(list(instructions), indent=1)
    )
