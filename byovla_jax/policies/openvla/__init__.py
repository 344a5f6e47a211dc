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

Torch is imported in this package and the other ``*_torch`` modules only: the JAX core never
imports it. ``actions.py`` (bins, statistics), ``decoding.py`` (greedy decoding),
``preprocessing.py`` (dlpack, resize, normalisation), ``policy.py`` (``OpenVLAPolicy``),
``loading.py`` (``load_openvla`` and the transformers-5 workarounds).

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

try:
    import torch  # noqa: F401 - a clear error first, before the submodules import it
except ImportError as e:  # pragma: no cover - exercised only without torch
    raise ImportError(
        "byovla_jax.policies.openvla needs torch (pip install 'byovla-jax[torch]')"
    ) from e

from byovla_jax.policies.openvla.actions import (
    ACTION_PROMPT_SUFFIX_ID,
    ACTION_VOCAB_SIZE,
    BUILTIN_ACTION_STATS,
    IMAGE_SIZE,
    N_BINS,
    OPENVLA_MEANS,
    OPENVLA_STDS,
    PROMPT_TEMPLATE,
    ActionStats,
    bin_centers,
    resolve_action_stats,
    tokens_to_normalized,
    unnormalize,
)
from byovla_jax.policies.openvla.decoding import append_token, greedy_decode, padding_side
from byovla_jax.policies.openvla.loading import (
    KNOWN_INCOMPATIBILITIES,
    default_device,
    load_openvla,
)
from byovla_jax.policies.openvla.policy import OpenVLAPolicy
from byovla_jax.policies.openvla.preprocessing import Normalization, resize_batch, to_jax, to_torch

__all__ = [
    "ACTION_PROMPT_SUFFIX_ID",
    "ACTION_VOCAB_SIZE",
    "ActionStats",
    "BUILTIN_ACTION_STATS",
    "IMAGE_SIZE",
    "KNOWN_INCOMPATIBILITIES",
    "N_BINS",
    "Normalization",
    "OPENVLA_MEANS",
    "OPENVLA_STDS",
    "OpenVLAPolicy",
    "PROMPT_TEMPLATE",
    "append_token",
    "bin_centers",
    "default_device",
    "greedy_decode",
    "load_openvla",
    "padding_side",
    "resize_batch",
    "resolve_action_stats",
    "to_jax",
    "to_torch",
    "tokens_to_normalized",
    "unnormalize",
]
