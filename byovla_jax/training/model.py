"""The trainer's data contract and its small Octo (config, tokenizer, statistics, build).

A ``Demos`` is a mapping of numpy arrays, one row per demonstration frame:

    images       uint8[N, H, W, 3]   the primary camera before acting
    actions      f32[N, T, A]        the expert's action chunk from that frame (raw units)
    action_mask  bool[N, T]          False where the chunk runs past the episode's end
    task         int32[N]            row of the run's instruction list (``train``'s
                                     ``instructions``)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import jax
import ml_collections
import numpy as np

from byovla_jax.models.octo import OctoModel, make_example_batch
from byovla_jax.models.octo.configs import (
    DiffusionHeadConfig,
    ImageTokenizerConfig,
    LanguageTokenizerConfig,
    OctoConfig,
    T5Config,
)

Demos = Mapping[str, np.ndarray]
TEXT_LENGTH = 16
PAD, UNK, EOS = "<pad>", "<unk>", "</s>"


def word_tokenizer(words: Iterable[str]):
    """A word-level tokenizer over ``words`` (HF ``PreTrainedTokenizerFast``): ids in sorted
    word order after <pad>, </s>, <unk>; lower-cased; </s> appended."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors
    from transformers import PreTrainedTokenizerFast

    vocab = {PAD: 0, EOS: 1, UNK: 2}
    for w in sorted(set(words)):
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token=UNK))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(
        single=f"$A {EOS}", special_tokens=[(EOS, 1)]
    )
    tok.normalizer = normalizers.Lowercase()
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token=PAD,
        unk_token=UNK,
        eos_token=EOS,
        model_max_length=TEXT_LENGTH,
    )


def action_stats(actions: np.ndarray, mask: np.ndarray) -> dict:
    """Octo-format action statistics over the valid actions [N, h, A] (mask [N, h]); every
    dimension but the last (the gripper) is normalised, as in Bridge's statistics."""
    a = actions[mask].astype(np.float64)  # [M, A]
    stat_mask = np.array([True] * (a.shape[-1] - 1) + [False])
    return {
        "mean": a.mean(0).tolist(),
        "std": a.std(0).tolist(),
        "min": a.min(0).tolist(),
        "max": a.max(0).tolist(),
        "p01": np.quantile(a, 0.01, axis=0).tolist(),
        "p99": np.quantile(a, 0.99, axis=0).tolist(),
        "mask": stat_mask.tolist(),
    }


def normalize_actions(actions, stats):
    """f32 actions [..., A] in Octo's scale: (a - mean) / std where ``stats["mask"]`` is on."""
    mean, std = np.asarray(stats["mean"], np.float32), np.asarray(stats["std"], np.float32)
    m = np.asarray(stats["mask"])
    return np.where(m, (actions - mean) / (std + 1e-8), actions).astype(np.float32)


def octo_config(
    config: ml_collections.ConfigDict, vocab_size: int, encoder: str = "kitchenette_t5"
) -> OctoConfig:
    """The policy's ``OctoConfig``: primary camera, window 1, a tiny T5 (named ``encoder``),
    a diffusion head."""
    t5 = T5Config(
        vocab_size=vocab_size,
        d_model=config.t5_d_model,
        d_kv=16,
        d_ff=2 * config.t5_d_model,
        num_layers=config.t5_layers,
        num_heads=2,
    )
    return OctoConfig(
        observation_tokenizers=(
            ImageTokenizerConfig("primary", ("image_primary",), ("image_primary",)),
        ),
        task_tokenizers=(LanguageTokenizerConfig("language", encoder, t5),),
        readouts=(("action", 1),),
        token_embedding_size=config.token_embedding_size,
        num_layers=config.num_layers,
        mlp_dim=config.mlp_dim,
        num_attention_heads=config.num_attention_heads,
        max_horizon=1,
        repeat_task_tokens=True,
        use_correct_attention=True,
        head=DiffusionHeadConfig(
            action_horizon=config.action_horizon,
            hidden_dim=config.head_hidden_dim,
            num_blocks=config.head_num_blocks,
            diffusion_steps=config.diffusion_steps,
            time_dim=16,
        ),
    )


def build_model(
    key: jax.Array,
    config: ml_collections.ConfigDict,
    tokenizer,
    stats: dict,
    dataset_name: str,
    encoder: str = "kitchenette_t5",
) -> OctoModel:
    """A freshly initialised Octo of ``octo_config``, carrying ``stats`` (under
    ``dataset_name``) and ``tokenizer``."""
    from byovla_jax.models.octo.text import from_hf

    oc = octo_config(config, len(tokenizer), encoder)
    eb = make_example_batch(
        oc, image_sizes={"image_primary": config.image_size}, window=1, text_length=TEXT_LENGTH
    )
    return OctoModel.from_config(
        oc,
        eb,
        key,
        dataset_statistics={dataset_name: {"action": stats}},
        text_processor=from_hf(tokenizer, TEXT_LENGTH),
    )
