"""OpenVLA (a torch Hugging Face model) as a BYOVLA policy.

Data flow of one ``sample_actions(key, images uint8[B,H,W,3], instruction, K)`` call::

    images (numpy or JAX) --dlpack--> torch uint8[B, H, W, 3] on the model's device
      -> resize to 224 x 224 (no centre crop: OpenVLA-7B on Bridge was trained on
         whole frames)                                    # [B, 3, 224, 224]
      -> the model's own processor when one is given, else a fixed normalisation
         (for openvla-7b: DINOv2 ImageNet + SigLIP 0.5/0.5, channel-stacked)
                                                          # pixel_values [B, C, 224, 224]
    prompt "In: What action should the robot take to {instruction}?\\nOut:" + token 29871
      -> prefill: model(input_ids, attention_mask, pixel_values, use_cache=True)
         with NO cache passed in (an empty cache object makes the remote code take
         its "cached generation" branch and ignore the image)
      -> 6 more greedy steps through the language model with an explicit attention
         mask and explicit positions, so left- and right-padded rows decode exactly
         as they would alone                              # tokens int64[B, 7]
      -> bin index clip(32000 - token - 1, 0, 254) -> one of 255 bin centres on [-1, 1]
      -> a = 0.5 (n + 1)(q99 - q01) + q01 where the statistics' mask is true
    actions torch f32[B, 7] --dlpack--> jax f32[B, K, 1, 7]  (repeated: greedy is deterministic)

Torch is imported here and only here (and in the other ``*_torch`` modules): the JAX
core never imports this module.

Loading ``openvla/openvla-7b`` on transformers 5 (see ``load_openvla``) works around the
known breakages of the released remote code: ``AutoModelForVision2Seq`` is gone (the
class is resolved from ``auto_map`` directly), the ``_supports_sdpa`` property raises
during ``__init__`` (overridden by a class attribute), ``tie_weights`` is now called with
arguments (overridden), ``generate`` is gone because ``PreTrainedModel`` no longer
inherits ``GenerationMixin`` (not used: decoding is written here), and the silent one,
the empty-cache prefill that ignores the image (never triggered here; checked at load
time with ``self_check=True``: black and white frames must give different actions).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import logging
import pathlib
import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

try:
    import torch
    import torch.nn.functional as F
except ImportError as e:  # pragma: no cover - exercised only without torch
    raise ImportError(
        "byovla_jax.policies.openvla_torch needs torch (pip install 'byovla-jax[torch]')"
    ) from e

from byovla_jax.policies.base import Policy
from byovla_jax.validate import check_images, check_num_samples

log = logging.getLogger(__name__)

PROMPT_TEMPLATE = "In: What action should the robot take to {instruction}?\nOut:"
#: Llama's empty-piece token that OpenVLA appends after "Out:" (as in its training data).
ACTION_PROMPT_SUFFIX_ID = 29871
#: Action tokens are the last ``N_BINS`` ids of the 32000-id Llama vocabulary.
ACTION_VOCAB_SIZE = 32000
N_BINS = 256
IMAGE_SIZE = 224

#: openvla-7b's fused backbone: DINOv2 (ImageNet statistics) then SigLIP (0.5 / 0.5).
OPENVLA_MEANS = ((0.485, 0.456, 0.406), (0.5, 0.5, 0.5))
OPENVLA_STDS = ((0.229, 0.224, 0.225), (0.5, 0.5, 0.5))


# --------------------------------------------------------------------------------------
# Action statistics, de-tokenisation, un-normalisation
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ActionStats:
    """Per-dimension action quantiles used to un-normalise, and which dims to un-normalise."""

    q01: tuple[float, ...]
    q99: tuple[float, ...]
    mask: tuple[bool, ...]

    def __post_init__(self):
        n = len(self.q01)
        if n == 0 or len(self.q99) != n or len(self.mask) != n:
            raise ValueError(
                f"action statistics need q01, q99 and mask of one positive length, got "
                f"{len(self.q01)}, {len(self.q99)}, {len(self.mask)}"
            )

    @property
    def action_dim(self) -> int:
        return len(self.q01)

    @classmethod
    def from_dict(cls, stats: Mapping[str, Any]) -> ActionStats:
        """From an ``{"q01", "q99", "mask"?}`` dict (the ``norm_stats[key]["action"]`` entry)."""
        try:
            q01 = tuple(float(v) for v in stats["q01"])
            q99 = tuple(float(v) for v in stats["q99"])
        except KeyError as e:
            raise ValueError(
                f"action statistics lack {e.args[0]!r} (have {sorted(stats)})"
            ) from None
        mask = tuple(bool(v) for v in stats.get("mask", [True] * len(q01)))
        return cls(q01, q99, mask)


#: Statistics reproduced from openvla-7b's config (``norm_stats["bridge_orig"]["action"]``);
#: the gripper (last dim) is not un-normalised.
BUILTIN_ACTION_STATS: dict[str, ActionStats] = {
    "bridge_orig": ActionStats(
        q01=(-0.028727, -0.041703, -0.026094, -0.080921, -0.092887, -0.207183, 0.0),
        q99=(0.028310, 0.040855, 0.040162, 0.081920, 0.077929, 0.203826, 1.0),
        mask=(True, True, True, True, True, True, False),
    ),
}


def resolve_action_stats(
    unnorm_key: str, norm_stats: Mapping[str, Any] | None = None
) -> ActionStats:
    """The action statistics named ``unnorm_key``.

    The checkpoint's own ``norm_stats`` (``{key: {"action": {...}}}``) take precedence over
    the statistics built in here. An unknown key raises ValueError listing the known ones.
    """
    norm_stats = dict(norm_stats or {})
    if unnorm_key in norm_stats:
        entry = norm_stats[unnorm_key]
        return ActionStats.from_dict(entry.get("action", entry))
    if unnorm_key in BUILTIN_ACTION_STATS:
        return BUILTIN_ACTION_STATS[unnorm_key]
    known = sorted(set(norm_stats) | set(BUILTIN_ACTION_STATS))
    raise ValueError(
        f"unknown action statistics key {unnorm_key!r}; known keys: {', '.join(known)}"
    )


def bin_centers(n_bins: int = N_BINS) -> np.ndarray:
    """The ``n_bins - 1`` centres of ``n_bins`` uniform edges on [-1, 1], float64."""
    edges = np.linspace(-1.0, 1.0, n_bins)
    return (edges[:-1] + edges[1:]) / 2.0


def tokens_to_normalized(
    tokens: torch.Tensor, *, vocab_size: int = ACTION_VOCAB_SIZE, n_bins: int = N_BINS
) -> torch.Tensor:
    """Action token ids int[...] -> normalised actions f32[...] in [-1, 1].

    Bin index = clip(vocab_size - token - 1, 0, n_bins - 2); tokens outside the action
    range land on the extreme bins (as in the released model).
    """
    centers = torch.as_tensor(bin_centers(n_bins), dtype=torch.float64, device=tokens.device)
    index = torch.clamp(vocab_size - tokens.long() - 1, 0, n_bins - 2)
    return centers[index].to(torch.float32)


def unnormalize(normalized: torch.Tensor, stats: ActionStats) -> torch.Tensor:
    """f32[..., A] in [-1, 1] -> actions: 0.5 (n + 1)(q99 - q01) + q01 where mask, else n."""
    if normalized.shape[-1] != stats.action_dim:
        raise ValueError(
            f"actions have {normalized.shape[-1]} dims but the statistics have {stats.action_dim}"
        )
    dev = normalized.device
    q01 = torch.tensor(stats.q01, dtype=torch.float32, device=dev)
    q99 = torch.tensor(stats.q99, dtype=torch.float32, device=dev)
    mask = torch.tensor(stats.mask, dtype=torch.bool, device=dev)
    scaled = 0.5 * (normalized + 1.0) * (q99 - q01) + q01
    return torch.where(mask, scaled, normalized)


# --------------------------------------------------------------------------------------
# Batched greedy decoding with an explicit KV cache
# --------------------------------------------------------------------------------------


def _cache_kwarg(module: torch.nn.Module) -> str:
    """transformers 5 renamed ``past_key_values`` to ``cache``; remote code may use either."""
    params = inspect.signature(module.forward).parameters
    return "cache" if "cache" in params else "past_key_values"


def _output_cache(out: Any) -> Any:
    cache = getattr(out, "cache", None)
    if cache is None:
        cache = getattr(out, "past_key_values", None)
    return cache


def _step_module(model: torch.nn.Module) -> torch.nn.Module:
    """The module that runs one cached text step for the whole batch.

    Prismatic/OpenVLA models hold a full causal LM in ``language_model`` and their own
    ``forward`` refuses cached steps with batch > 1, so steps go to the language model.
    Llava-style models (whose ``language_model`` has no head) take steps themselves.
    """
    lm = getattr(model, "language_model", None)
    if isinstance(lm, torch.nn.Module) and hasattr(lm, "get_output_embeddings"):
        if lm.get_output_embeddings() is not None:
            return lm
    return model


def padding_side(attention_mask: torch.Tensor) -> str:
    """'left' or 'right' for a 0/1 mask int[B, L] (unpadded counts as 'right')."""
    mask = attention_mask.bool()
    lengths = mask.sum(1)
    if bool((lengths == 0).any()):
        raise ValueError("a prompt row has no tokens (attention mask all zero)")
    pos = torch.arange(mask.shape[1], device=mask.device)
    if bool((mask == (pos[None] < lengths[:, None])).all()):
        return "right"
    if bool((mask == (pos[None] >= (mask.shape[1] - lengths)[:, None])).all()):
        return "left"
    raise ValueError("attention mask is neither left- nor right-padded (holes inside a row)")


def append_token(
    input_ids: torch.Tensor, attention_mask: torch.Tensor, token_id: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Append ``token_id`` after the last real token of each row that does not end with it.

    Works for left- and right-padded batches (int64[B, L] -> int64[B, L + 1]); pad
    positions get id 0 (masked out).
    """
    side = padding_side(attention_mask)
    b, length = input_ids.shape
    lengths = attention_mask.long().sum(1)  # [B]
    if side == "left":
        last = input_ids[:, -1]
    else:
        last = input_ids[torch.arange(b), lengths - 1]
    needs = last != token_id  # [B]
    if not bool(needs.any()):  # every row already ends with the token: keep the shape
        return input_ids, attention_mask
    new_len = lengths + needs.long()
    ids = torch.zeros((b, length + 1), dtype=input_ids.dtype, device=input_ids.device)
    mask = torch.zeros((b, length + 1), dtype=attention_mask.dtype, device=attention_mask.device)
    for i in range(b):
        n, m = int(lengths[i]), int(new_len[i])
        real = input_ids[i, length - n :] if side == "left" else input_ids[i, :n]
        row = torch.cat([real, input_ids.new_full((m - n,), token_id)])
        if side == "left":
            ids[i, length + 1 - m :], mask[i, length + 1 - m :] = row, 1
        else:
            ids[i, :m], mask[i, :m] = row, 1
    return ids, mask


@torch.no_grad()
def greedy_decode(
    model: torch.nn.Module,
    input_ids: torch.Tensor,
    attention_mask: torch.Tensor,
    pixel_values: torch.Tensor,
    num_tokens: int,
) -> torch.Tensor:
    """Greedy decoding of ``num_tokens`` tokens for a padded batch -> int64[B, num_tokens].

    Args:
      model: a vision-language causal LM whose ``forward(input_ids, attention_mask,
        pixel_values, use_cache=True)`` returns ``logits`` [B, L', V] over the full
        (multimodal) sequence and a KV cache. Image tokens may be inserted by the model
        (Prismatic: after BOS) or already sit in ``input_ids`` (Llava).
      input_ids: int64[B, L], left- or right-padded.
      attention_mask: int[B, L], 1 on real tokens.
      pixel_values: float[B, C, h, w], already normalised, in the model's dtype.
      num_tokens: how many tokens to decode per row.

    Each row decodes as it would alone: the prefill is called without a cache (the
    model creates one), pads stay masked, and every cached step passes the row's own
    next position (one past its last real token; the prefill numbered positions by
    index, and rotary attention only sees differences, so left pads shift nothing).
    """
    if input_ids.ndim != 2 or attention_mask.shape != input_ids.shape:
        raise ValueError(
            f"input_ids and attention_mask must both be [B, L], got {tuple(input_ids.shape)} "
            f"and {tuple(attention_mask.shape)}"
        )
    if pixel_values.shape[0] != input_ids.shape[0]:
        raise ValueError(f"{pixel_values.shape[0]} images for {input_ids.shape[0]} prompts")
    side = padding_side(attention_mask)
    b, length = input_ids.shape
    dev = input_ids.device
    lengths = attention_mask.long().sum(1)  # [B]

    out = model(
        input_ids=input_ids,
        attention_mask=attention_mask,
        pixel_values=pixel_values,
        use_cache=True,
    )
    logits, cache = out.logits, _output_cache(out)  # [B, L', V]
    if cache is None and num_tokens > 1:
        raise RuntimeError(f"{type(model).__name__} returned no KV cache from its prefill")
    full = logits.shape[1]
    inserted = full - length  # image positions the model inserted itself
    if inserted < 0:
        raise RuntimeError(f"model returned {full} positions for {length} input tokens")
    pos = torch.arange(full, device=dev)[None]  # [1, L']
    if side == "right":
        real = lengths + inserted  # [B]
        mm_mask = pos < real[:, None]
        last = real - 1
    else:
        mm_mask = pos >= (full - lengths - inserted)[:, None]
        last = torch.full((b,), full - 1, device=dev)
    mm_mask = mm_mask.to(attention_mask.dtype)  # [B, L']
    token = logits[torch.arange(b, device=dev), last].argmax(-1)  # [B]
    tokens = [token]

    step = _step_module(model)
    cache_kw = _cache_kwarg(step)
    ones = torch.ones((b, 1), dtype=mm_mask.dtype, device=dev)
    for s in range(1, num_tokens):
        mm_mask = torch.cat([mm_mask, ones], dim=1)  # [B, L' + s]
        out = step(
            input_ids=token[:, None],
            attention_mask=mm_mask,
            position_ids=(last + s)[:, None],
            use_cache=True,
            **{cache_kw: cache},
        )
        cache = _output_cache(out)
        token = out.logits[:, -1].argmax(-1)
        tokens.append(token)
    return torch.stack(tokens, dim=1)


# --------------------------------------------------------------------------------------
# Arrays across the JAX / torch boundary
# --------------------------------------------------------------------------------------


def to_torch(images: Any, device: torch.device) -> torch.Tensor:
    """numpy or JAX array -> torch tensor on ``device``, sharing memory where possible."""
    if isinstance(images, jax.Array):
        try:
            t = torch.from_dlpack(images)
        except Exception:  # a device this torch build cannot import: go through the host
            t = torch.from_numpy(np.asarray(images))
    else:
        arr = np.ascontiguousarray(images)
        with warnings.catch_warnings():  # read-only numpy input: torch only reads it
            warnings.simplefilter("ignore", UserWarning)
            t = torch.from_numpy(arr)
    return t.to(device)


def to_jax(t: torch.Tensor) -> jax.Array:
    """torch tensor -> JAX array, through dlpack when both sides share the device."""
    t = t.detach().contiguous()
    jax_platform = jax.default_backend()
    same = (t.device.type == "cpu" and jax_platform == "cpu") or (
        t.device.type == "cuda" and jax_platform == "gpu"
    )
    if same:
        try:
            return jax.dlpack.from_dlpack(t)
        except Exception:  # e.g. alignment or device mismatch: fall back to a copy
            pass
    return jnp.asarray(t.cpu().numpy())


# --------------------------------------------------------------------------------------
# Pre-processing
# --------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Normalization:
    """Fixed per-channel normalisation; several (mean, std) pairs are channel-stacked.

    openvla-7b feeds the same 224 x 224 frame to DINOv2 and SigLIP with different
    statistics, as 6 channels [B, 6, 224, 224]; a single pair gives [B, 3, H, W].
    """

    means: tuple[tuple[float, float, float], ...] = OPENVLA_MEANS
    stds: tuple[tuple[float, float, float], ...] = OPENVLA_STDS

    def __call__(self, images01: torch.Tensor) -> torch.Tensor:
        """f32[B, 3, H, W] in [0, 1] -> f32[B, 3 * len(means), H, W]."""
        outs = []
        for mean, std in zip(self.means, self.stds, strict=True):
            m = torch.tensor(mean, dtype=images01.dtype, device=images01.device)[
                None, :, None, None
            ]
            s = torch.tensor(std, dtype=images01.dtype, device=images01.device)[None, :, None, None]
            outs.append((images01 - m) / s)
        return torch.cat(outs, dim=1)

    @classmethod
    def from_preprocessor_config(cls, cfg: Mapping[str, Any]) -> Normalization:
        """From a preprocessor_config.json (Prismatic `means`/`stds`, or HF `image_mean`)."""
        if "means" in cfg and "stds" in cfg:
            return cls(tuple(map(tuple, cfg["means"])), tuple(map(tuple, cfg["stds"])))
        if "image_mean" in cfg and "image_std" in cfg:
            return cls((tuple(cfg["image_mean"]),), (tuple(cfg["image_std"]),))
        raise ValueError(
            f"preprocessor config has no normalisation statistics (keys {sorted(cfg)})"
        )


def resize_batch(images: torch.Tensor, size: int) -> torch.Tensor:
    """uint8[B, H, W, 3] -> f32[B, 3, size, size] in [0, 1]: bicubic with antialias, no crop.

    OpenVLA's own Bridge evaluation resizes with Lanczos (TensorFlow) and its processor
    with bicubic (PIL); this batched torch resize differs from both by a few grey levels.
    """
    x = images.permute(0, 3, 1, 2).float()  # [B, 3, H, W]
    if x.shape[-2:] != (size, size):
        x = F.interpolate(x, size=(size, size), mode="bicubic", antialias=True, align_corners=False)
    return (x / 255.0).clamp_(0.0, 1.0)


# --------------------------------------------------------------------------------------
# The policy
# --------------------------------------------------------------------------------------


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
        self.image_size = int(image_size)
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
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError(f"instruction must be a non-empty string, got {instruction!r}")
        text = instruction.strip()
        return self.prompt_template.format(instruction=text.lower() if self.lowercase else text)

    def encode(
        self, images: torch.Tensor, prompts: Sequence[str]
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """uint8[B, H, W, 3] on device + B prompts -> (input_ids, attention_mask, pixel_values)."""
        x = resize_batch(images, self.image_size)  # [B, 3, S, S] in [0, 1]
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
        s = self.image_size
        frames = np.stack([np.zeros((s, s, 3), np.uint8), np.full((s, s, 3), 255, np.uint8)])
        tokens = self.action_tokens(frames, [self.prompt(instruction)] * 2)
        if torch.equal(tokens[0], tokens[1]):
            raise RuntimeError(
                "OpenVLA self-check failed: a black and a white frame gave the same action "
                f"tokens {tokens[0].tolist()}; the model is ignoring the image (an empty KV "
                "cache passed to the prefill, a mis-loaded vision backbone, or wrong weights)"
            )


# --------------------------------------------------------------------------------------
# Loading a local openvla-7b directory
# --------------------------------------------------------------------------------------

KNOWN_INCOMPATIBILITIES = (
    "AutoModelForVision2Seq is gone in transformers 5 (the class is resolved from auto_map)",
    "the remote _supports_sdpa property raises during __init__ (overridden)",
    "tie_weights is now called with arguments (overridden)",
    "generate is missing: PreTrainedModel no longer inherits GenerationMixin "
    "(decoding is done by greedy_decode)",
    "an empty cache object at prefill makes the model ignore the image "
    "(never passed; self_check=True verifies)",
    "the remote code imports timm 0.9.10-0.9.16 (and its processor torchvision)",
)

_MODEL_AUTO_KEYS = ("AutoModelForVision2Seq", "AutoModelForImageTextToText", "AutoModelForCausalLM")


def _patched_class(cls: type) -> type:
    """A subclass of the remote model class that works on transformers 5."""

    def tie_weights(self, *args, **kwargs):
        lm = getattr(self, "language_model", None)
        if lm is not None:
            lm.tie_weights()

    return type(
        cls.__name__,
        (cls,),
        {"_supports_sdpa": True, "tie_weights": tie_weights, "__module__": cls.__module__},
    )


def default_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def load_openvla(
    path: str | pathlib.Path,
    *,
    device: str | torch.device | None = None,
    dtype: torch.dtype = torch.bfloat16,
    attn_implementation: str = "sdpa",
    unnorm_key: str = "bridge_orig",
    self_check: bool = False,
    **policy_kwargs,
) -> OpenVLAPolicy:
    """Load a local openvla-7b directory (remote code + safetensors) as an ``OpenVLAPolicy``.

    Args:
      path: a directory with ``config.json`` (``auto_map`` to the remote classes), the
        remote ``*.py`` files, weights and tokenizer files.
      device: default CUDA when available, else CPU.
      dtype: weights dtype (bf16 as released; about 15 GB).
      unnorm_key: which dataset's statistics un-normalise actions (the checkpoint's
        ``norm_stats`` first, then the built-in ones).
      self_check: run ``OpenVLAPolicy.self_check`` after loading (two forward passes).
      **policy_kwargs: passed on to ``OpenVLAPolicy``.

    The processor is the checkpoint's own when it loads (it needs timm and torchvision);
    otherwise the tokenizer is loaded alone and frames are normalised with the means and
    standard deviations of ``preprocessor_config.json`` (see ``resize_batch``).
    """
    import transformers
    from transformers.dynamic_module_utils import get_class_from_dynamic_module

    root = pathlib.Path(path).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"OpenVLA model directory not found: {root}")
    cfg_file = root / "config.json"
    if not cfg_file.is_file():
        raise FileNotFoundError(f"{root} has no config.json; is it an OpenVLA checkpoint?")
    cfg = json.loads(cfg_file.read_text())
    auto_map = cfg.get("auto_map", {})
    ref = next((auto_map[k] for k in _MODEL_AUTO_KEYS if k in auto_map), None)
    if ref is None:
        raise ValueError(
            f"{cfg_file} has no auto_map entry for a model class (looked for "
            f"{', '.join(_MODEL_AUTO_KEYS)}; found {sorted(auto_map)})"
        )
    device = torch.device(device) if device is not None else default_device()

    try:
        cls = get_class_from_dynamic_module(ref, str(root), local_files_only=True)
        model_cls = _patched_class(cls)
        model = model_cls.from_pretrained(
            str(root),
            dtype=dtype,
            attn_implementation=attn_implementation,
            local_files_only=True,
            trust_remote_code=True,
        )
    except Exception as e:
        raise RuntimeError(
            f"could not load the OpenVLA model in {root} with transformers "
            f"{transformers.__version__}: {type(e).__name__}: {e}\nKnown incompatibilities of the "
            "released remote code (handled here unless noted): "
            + "; ".join(KNOWN_INCOMPATIBILITIES)
        ) from e
    processor, tokenizer, normalization = None, None, None
    try:
        processor = transformers.AutoProcessor.from_pretrained(
            str(root), trust_remote_code=True, local_files_only=True
        )
    except Exception as e:  # timm / torchvision / renamed transformers modules
        log.warning("OpenVLA processor did not load (%s: %s)", type(e).__name__, e)
    if processor is not None and not hasattr(processor, "image_processor"):
        tokenizer, processor = processor, None  # AutoProcessor fell back to the tokenizer
    if processor is None:
        log.warning("using the tokenizer alone and the preprocessor_config.json normalisation")
        if tokenizer is None:
            tokenizer = transformers.AutoTokenizer.from_pretrained(str(root), local_files_only=True)
        pre = root / "preprocessor_config.json"
        if pre.is_file():
            normalization = Normalization.from_preprocessor_config(json.loads(pre.read_text()))
    else:
        tokenizer = processor.tokenizer
    # Prismatic inserts the image after position 0, which must be BOS: pad on the right.
    tokenizer.padding_side = "right"
    if getattr(tokenizer, "pad_token", None) is None:
        tokenizer.pad_token = tokenizer.unk_token or tokenizer.eos_token

    text_cfg = getattr(model.config, "text_config", None)
    pad_multiple = getattr(model.config, "pad_to_multiple_of", None)
    if text_cfg is not None and pad_multiple:
        policy_kwargs.setdefault("action_vocab_size", text_cfg.vocab_size - pad_multiple)
    n_bins = getattr(model.config, "n_action_bins", None)
    if n_bins:
        policy_kwargs.setdefault("n_bins", int(n_bins))
    policy = OpenVLAPolicy(
        model,
        processor=processor,
        tokenizer=tokenizer,
        action_stats=unnorm_key,
        normalization=normalization,
        device=device,
        **policy_kwargs,
    )
    if self_check:
        policy.self_check()
    return policy
