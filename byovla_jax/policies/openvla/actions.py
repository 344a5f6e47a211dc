"""openvla-7b's constants; action tokens -> actions (bins, statistics, un-normalisation)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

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
        """A, the number of action dimensions."""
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
