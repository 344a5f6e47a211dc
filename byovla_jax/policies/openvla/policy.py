"""``OpenVLAPolicy``: prompt, prefill + greedy decoding, de-tokenised actions."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np
import torch

from byovla_jax.policies.base import Policy
from byovla_jax.policies.openvla.actions import (
    ACTION_PROMPT_SUFFIX_ID,
    ACTION_VOCAB_SIZE,
    IMAGE_SIZE,
    N_BINS,
    PROMPT_TEMPLATE,
    ActionStats,
    resolve_action_stats,
    tokens_to_normalized,
    unnormalize,
)
from byovla_jax.policies.openvla.decoding import append_token, greedy_decode
from byovla_jax.policies.openvla.preprocessing import Normalization, resize_batch, to_jax, to_torch
from byovla_jax.validate import check_images, check_num_samples

log = logging.getLogger(__name__)

def _model_device_dtype(model: torch.nn.Module) -> tuple[torch.device, torch.dtype]:
    p = next(iter(model.parameters()), None)
    if p is None:
        return torch.device("cpu"), torch.float32
    return p.device, p.dtype


class OpenVLAPolicy(Policy):
    """A torch OpenVLA-style model behind the core Policy contract (greedy, deterministic).

    Args:
      model: the Hugging Face model (eval mode is set here). Prismatic/OpenVLA remote
        code and Llava-style models both work (see ``greedy_decode``).
      processor: the model's processor (``processor(text=[...], images=[PIL...],
        padding=True, return_tensors="pt")``). When None, ``tokenizer`` tokenises the
        prompt and ``normalization`` turns frames into ``pixel_values``.
      tokenizer: used only without a processor.
      action_stats: an ``ActionStats``, or a key (``"bridge_orig"``) looked up in the
        model's ``norm_stats`` and then in ``BUILTIN_ACTION_STATS``.
      image_size: frames are resized (no crop) to this square size first.
      normalization: the fixed normalisation without a processor (openvla-7b's default).
      prompt_template: with ``{instruction}``; the instruction is stripped and lowercased
        (as in OpenVLA's evaluation scripts) unless ``lowercase=False``.
      suffix_token_id: appended to each prompt that does not end with it (None: no suffix).
      action_vocab_size, n_bins: the action tokeniser (last ``n_bins`` ids of the vocab).
      max_batch: rows per forward pass (bounds memory for large probes).
      device, dtype: move the model there first (default: leave it where it is).
    """

    deterministic = True

    def __init__(
        self,
        model: torch.nn.Module,
        *,
        processor: Any = None,
        tokenizer: Any = None,
        action_stats: ActionStats | str = "bridge_orig",
        image_size: int = IMAGE_SIZE,
        normalization: Normalization | None = None,
        prompt_template: str = PROMPT_TEMPLATE,
        lowercase: bool = True,
        suffix_token_id: int | None = ACTION_PROMPT_SUFFIX_ID,
        action_vocab_size: int = ACTION_VOCAB_SIZE,
        n_bins: int = N_BINS,
        max_batch: int = 16,
        device: str | torch.device | None = None,
        dtype: torch.dtype | None = None,
    ):
        if processor is None and tokenizer is None:
            raise ValueError("OpenVLAPolicy needs a processor or a tokenizer")
        if "{instruction}" not in prompt_template:
            raise ValueError(f"prompt_template must contain '{{instruction}}': {prompt_template!r}")
        if max_batch < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        if device is not None or dtype is not None:
            model = model.to(device=device, dtype=dtype)
        self.model = model.eval()
        self.processor = processor
        self.tokenizer = (
            tokenizer if tokenizer is not None else getattr(processor, "tokenizer", None)
        )
        if isinstance(action_stats, str):
            norm_stats = getattr(model, "norm_stats", None) or getattr(
                getattr(model, "config", None), "norm_stats", None
            )
            action_stats = resolve_action_stats(action_stats, norm_stats)
        self.action_stats = action_stats
        self.resize_to = int(image_size)  # the square side frames are resized to
        self.image_size = (self.resize_to, self.resize_to)  # the contract's (H, W)
        self.normalization = normalization or Normalization()
        self.prompt_template = prompt_template
        self.lowercase = lowercase
        self.suffix_token_id = suffix_token_id
        self.action_vocab_size = action_vocab_size
        self.n_bins = n_bins
        self.max_batch = int(max_batch)
        self.device, self.dtype = _model_device_dtype(model)

    # -- pieces -------------------------------------------------------------------------

    def prompt(self, instruction: str) -> str:
        """The model's prompt for ``instruction`` (the template, lower-cased by default)."""
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError(f"instruction must be a non-empty string, got {instruction!r}")
        text = instruction.strip()
        return self.prompt_template.format(instruction=text.lower() if self.lowercase else text)

    def encode(
        self, images: torch.Tensor, prompts: Sequence[str]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """uint8[B, H, W, 3] on device + B prompts -> (input_ids, attention_mask, pixel_values)."""
        x = resize_batch(images, self.resize_to)  # [B, 3, S, S] in [0, 1]
        if self.processor is not None:
            from PIL import Image

            frames = (x * 255.0).round_().to(torch.uint8).permute(0, 2, 3, 1).cpu().numpy()
            batch = self.processor(
                text=list(prompts),
                images=[Image.fromarray(f) for f in frames],
                padding=True,
                return_tensors="pt",
            )
            ids, mask, pixels = batch["input_ids"], batch["attention_mask"], batch["pixel_values"]
        else:
            tok = self.tokenizer(list(prompts), padding=True, return_tensors="pt")
            ids, mask = tok["input_ids"], tok["attention_mask"]
            pixels = self.normalization(x)
        ids, mask = ids.to(self.device), mask.to(self.device)
        if self.suffix_token_id is not None:
            ids, mask = append_token(ids, mask, self.suffix_token_id)
        return ids, mask, pixels.to(self.device, self.dtype)

    def decode_actions(self, tokens: torch.Tensor) -> torch.Tensor:
        """int64[B, A] action tokens -> f32[B, A] un-normalised actions."""
        normalized = tokens_to_normalized(
            tokens, vocab_size=self.action_vocab_size, n_bins=self.n_bins
        )
        return unnormalize(normalized, self.action_stats)

    @torch.no_grad()
    def action_tokens(self, images: Any, prompts: Sequence[str]) -> torch.Tensor:
        """Greedy action tokens int64[B, A] for B frames and B prompts (rows may differ)."""
        check_images(images)
        if len(prompts) != images.shape[0]:
            raise ValueError(f"{len(prompts)} prompts for {images.shape[0]} images")
        frames = to_torch(images, self.device)
        chunks = []
        for start in range(0, frames.shape[0], self.max_batch):
            sl = slice(start, start + self.max_batch)
            ids, mask, pixels = self.encode(frames[sl], prompts[sl])
            chunks.append(
                greedy_decode(self.model, ids, mask, pixels, self.action_stats.action_dim)
            )
        return torch.cat(chunks, dim=0)

    # -- the contract -------------------------------------------------------------------

    def sample_actions(self, key, images, instruction, num_samples):
        """f32[B, K, 1, A]; ``key`` is unused (greedy decoding), K copies of one action."""
        del key
        check_images(images)
        k = check_num_samples(num_samples)
        prompt = self.prompt(instruction)
        tokens = self.action_tokens(images, [prompt] * images.shape[0])
        actions = to_jax(self.decode_actions(tokens))  # [B, A]
        b, a = actions.shape
        return jnp.broadcast_to(actions[:, None, None, :], (b, k, 1, a))

    def self_check(self, instruction: str = "put the spoon on the towel") -> None:
        """Raise if a black and a white frame give the same action tokens.

        The released remote code on current transformers can silently ignore the image
        (every input then gives the same action); this catches that and a broken vision
        tower alike.
        """
        s = self.resize_to
        frames = np.stack([np.zeros((s, s, 3), np.uint8), np.full((s, s, 3), 255, np.uint8)])
        tokens = self.action_tokens(frames, [self.prompt(instruction)] * 2)
        if torch.equal(tokens[0], tokens[1]):
            raise RuntimeError(
                "OpenVLA self-check failed: a black and a white frame gave the same action "
                f"tokens {tokens[0].tolist()}; the model is ignoring the image (an empty KV "
                "cache passed to the prefill, a mis-loaded vision backbone, or wrong weights)"
            )
