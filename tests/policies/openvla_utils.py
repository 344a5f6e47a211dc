"""Tiny OpenVLA-shaped models and checkpoints for the tests (built offline, no downloads).

    tokenizer(side)              a word-level tokenizer with OpenVLA's special tokens
    TinyPrismatic()              Prismatic's forward structure (patches after BOS)
    write_tiny_checkpoint(root)  a folder shaped like openvla-7b: config with auto_map,
                                 remote code, safetensors, tokenizer, preprocessor config
"""

from __future__ import annotations

import json
import pathlib

import torch
from tokenizers import Tokenizer, models, pre_tokenizers, processors
from transformers import LlamaConfig, LlamaForCausalLM, PreTrainedTokenizerFast

from byovla_jax.policies import openvla as ov

VOCAB = 32064  # OpenVLA's padded Llama vocabulary
WORDS = (
    "In : What action should the robot take to ? Out put pick up the red blue green "
    "cup spoon towel on in sink carrot pot move left right"
).split()
SIZE = 28  # tiny vision tower input
PATCH = 7


def tokenizer(padding_side: str) -> PreTrainedTokenizerFast:
    vocab = {"<unk>": 0, "<s>": 1, "</s>": 2, "<pad>": 3}
    for w in WORDS:
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(single="<s> $A", special_tokens=[("<s>", 1)])
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        bos_token="<s>",
        eos_token="</s>",
        unk_token="<unk>",
        pad_token="<pad>",
    )
    fast.add_special_tokens({"additional_special_tokens": ["<image>"]})
    fast.padding_side = padding_side
    return fast


def text_config(**kw) -> LlamaConfig:
    return LlamaConfig(
        vocab_size=VOCAB,
        hidden_size=24,
        intermediate_size=40,
        num_hidden_layers=2,
        num_attention_heads=2,
        num_key_value_heads=1,
        max_position_embeddings=256,
        initializer_range=0.3,
        **kw,
    )


def action_head_only(lm_head: torch.nn.Linear) -> None:
    """Zero every output row but the 256 action tokens (logit 0 there)."""
    with torch.no_grad():
        keep = torch.zeros(lm_head.weight.shape[0], dtype=torch.bool)
        keep[ov.ACTION_VOCAB_SIZE - ov.N_BINS : ov.ACTION_VOCAB_SIZE] = True
        lm_head.weight[~keep] = 0.0


class TinyPrismatic(torch.nn.Module):
    """Prismatic's forward structure: patches go in after BOS; cached steps only for batch 1."""

    def __init__(self):
        super().__init__()
        torch.manual_seed(1)
        text = text_config()
        self.vision = torch.nn.Conv2d(6, 12, kernel_size=PATCH, stride=PATCH)
        self.projector = torch.nn.Linear(12, text.hidden_size)
        self.language_model = LlamaForCausalLM(text)
        action_head_only(self.language_model.lm_head)

    def forward(self, input_ids, attention_mask=None, pixel_values=None, use_cache=None, **kw):
        if input_ids.shape[1] == 1:  # the released code's cached-generation branch
            assert input_ids.shape[0] == 1, (
                "Generation is only currently supported for batch size of 1!"
            )
            raise AssertionError("this test model is only prefilled; steps go to language_model")
        patches = self.projector(self.vision(pixel_values).flatten(2).transpose(1, 2))  # [B, P, D]
        emb = self.language_model.get_input_embeddings()(input_ids)
        ones = attention_mask.new_ones(patches.shape[:2])
        return self.language_model(
            inputs_embeds=torch.cat([emb[:, :1], patches, emb[:, 1:]], dim=1),
            attention_mask=torch.cat([attention_mask[:, :1], ones, attention_mask[:, 1:]], dim=1),
            use_cache=use_cache,
        )


# Remote code with the traps of openvla-7b's on transformers 5: an old-style config with
# its own __init__, a ``_supports_sdpa`` property that reads a submodule (raises during
# __init__), ``tie_weights`` without arguments, no GenerationMixin, a cached branch that
# refuses batch > 1, and "AutoModelForVision2Seq" in auto_map.
REMOTE_CONFIG = """
from transformers import PretrainedConfig
from transformers.models.auto import CONFIG_MAPPING


class TinyVLAConfig(PretrainedConfig):
    model_type = "tinyvla"

    def __init__(self, text_config=None, pad_to_multiple_of=64, norm_stats=None,
                 n_action_bins=256, **kwargs):
        self.pad_to_multiple_of = pad_to_multiple_of
        self.norm_stats, self.n_action_bins = norm_stats, n_action_bins
        self.text_config = CONFIG_MAPPING["llama"](**(text_config or {}))
        super().__init__(**kwargs)
"""
REMOTE_MODEL = """
import torch
from transformers import AutoModelForCausalLM, PreTrainedModel

from .configuration_tinyvla import TinyVLAConfig


class TinyVLAForActionPrediction(PreTrainedModel):
    config_class = TinyVLAConfig

    @property
    def _supports_sdpa(self):
        return self.language_model._supports_sdpa

    def __init__(self, config):
        super().__init__(config)
        self.vision = torch.nn.Conv2d(6, 12, kernel_size=7, stride=7)
        self.projector = torch.nn.Linear(12, config.text_config.hidden_size)
        self.language_model = AutoModelForCausalLM.from_config(
            config.text_config, attn_implementation=config._attn_implementation)
        self.norm_stats = config.norm_stats
        self.post_init()

    def _init_weights(self, module):
        pass

    def get_input_embeddings(self):
        return self.language_model.get_input_embeddings()

    def tie_weights(self):
        self.language_model.tie_weights()

    def forward(self, input_ids=None, attention_mask=None, pixel_values=None,
                past_key_values=None, use_cache=None, **kwargs):
        if input_ids.shape[1] == 1:
            assert input_ids.shape[0] == 1, "Generation is only supported for batch size of 1!"
            return self.language_model(input_ids=input_ids, past_key_values=past_key_values,
                                       use_cache=use_cache)
        assert past_key_values is None
        patches = self.projector(self.vision(pixel_values).flatten(2).transpose(1, 2))
        emb = self.get_input_embeddings()(input_ids)
        ones = attention_mask.new_ones(patches.shape[:2])
        return self.language_model(
            inputs_embeds=torch.cat([emb[:, :1], patches, emb[:, 1:]], dim=1),
            attention_mask=torch.cat([attention_mask[:, :1], ones, attention_mask[:, 1:]], dim=1),
            use_cache=use_cache)
"""
TOY_STATS = {"toy": {"action": {"q01": [-2.0] * 7, "q99": [2.0] * 7, "mask": [True] * 6 + [False]}}}



def write_tiny_checkpoint(root: pathlib.Path) -> TinyPrismatic:
    """Writes an openvla-7b-shaped folder at ``root``; returns the reference model it holds
    (the same weights, in this process)."""
    from safetensors.torch import save_file

    (root / "configuration_tinyvla.py").write_text(REMOTE_CONFIG)
    (root / "modeling_tinyvla.py").write_text(REMOTE_MODEL)
    reference = TinyPrismatic().eval()
    text = reference.language_model.config
    keys = (
        "vocab_size",
        "hidden_size",
        "intermediate_size",
        "num_hidden_layers",
        "num_attention_heads",
        "num_key_value_heads",
        "max_position_embeddings",
    )
    config = {
        "model_type": "tinyvla",
        "auto_map": {
            "AutoConfig": "configuration_tinyvla.TinyVLAConfig",
            "AutoModelForVision2Seq": "modeling_tinyvla.TinyVLAForActionPrediction",
        },
        "text_config": {k: getattr(text, k) for k in keys},
        "norm_stats": TOY_STATS,
        "pad_to_multiple_of": 64,
        "n_action_bins": 256,
    }
    (root / "config.json").write_text(json.dumps(config))
    save_file(
        {k: v.contiguous() for k, v in reference.state_dict().items()},
        str(root / "model.safetensors"),
    )
    tokenizer("left").save_pretrained(str(root))  # the loader must switch it to right padding
    means, stds = [list(m) for m in ov.OPENVLA_MEANS], [list(s) for s in ov.OPENVLA_STDS]
    (root / "preprocessor_config.json").write_text(json.dumps({"means": means, "stds": stds}))
    return reference
