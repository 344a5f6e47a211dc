"""Images across the JAX / torch boundary, and OpenVLA's resize and normalisation."""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import torch
import torch.nn.functional as F

from byovla_jax.policies.openvla.actions import OPENVLA_MEANS, OPENVLA_STDS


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
