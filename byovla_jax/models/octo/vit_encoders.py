"""SmallStem16: Octo's convolutional image stem (spec §2.3).

uint8 images (obs and goal stacked on channels, [N, H, W, 6]) -> x/127.5 - 1 -> four times
[StdConv 3x3 stride 2 -> GroupNorm(32, eps 1e-6) -> ReLU] with 32/96/192/384 features ->
``embedding`` Conv (patch_size // 16, VALID) to 512 features. Output [N, H/16, W/16, 512].
StdConv standardises its kernel on every use: (w - mean) / (std + 1e-5) over (H, W, in) per
output channel; the checkpoint stores the raw kernel.
"""

from __future__ import annotations

import flax.linen as nn
import jax.numpy as jnp

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def normalize_images(img, img_norm_type: str = "default"):
    """uint8 [..., C] -> float32; "default" maps to [-1, 1] (all channels, goals included)."""
    if img_norm_type == "default":
        return img.astype(jnp.float32) / 127.5 - 1.0
    if img_norm_type == "imagenet":
        img = img.astype(jnp.float32) / 255.0
        reps = img.shape[-1] // 3
        mean = jnp.tile(jnp.asarray(IMAGENET_MEAN), reps)
        std = jnp.tile(jnp.asarray(IMAGENET_STD), reps)
        return (img - mean) / std
    raise ValueError(f"unknown img_norm_type {img_norm_type!r} (use 'default' or 'imagenet')")


class StdConv(nn.Conv):
    """Conv with weight standardisation (eps added to the population std)."""

    def param(self, name, *args, **kwargs):
        """flax's ``param``, with ``kernel`` standardised per output channel (over kh, kw, in)."""
        p = super().param(name, *args, **kwargs)
        if name == "kernel":
            # Same operation order as the reference: centre, then divide by the centred std.
            p = p - jnp.mean(p, axis=(0, 1, 2))
            p = p / (jnp.std(p, axis=(0, 1, 2)) + 1e-5)
        return p


class SmallStem16(nn.Module):
    """``[N, H, W, C] uint8 -> [N, H/16, W/16, 512] float32`` (patch_size 16)."""

    patch_size: int = 16
    kernel_sizes: tuple[int, ...] = (3, 3, 3, 3)
    strides: tuple[int, ...] = (2, 2, 2, 2)
    features: tuple[int, ...] = (32, 96, 192, 384)
    padding: tuple[int, ...] = (1, 1, 1, 1)
    num_features: int = 512
    img_norm_type: str = "default"

    @nn.compact
    def __call__(self, observations):
        x = normalize_images(observations, self.img_norm_type)
        for k, s, f, p in zip(
            self.kernel_sizes, self.strides, self.features, self.padding, strict=True
        ):
            x = StdConv(features=f, kernel_size=(k, k), strides=(s, s), padding=p)(x)
            x = nn.GroupNorm()(x)
            x = nn.relu(x)
        ps = self.patch_size // 16
        return nn.Conv(
            self.num_features,
            kernel_size=(ps, ps),
            strides=(ps, ps),
            padding="VALID",
            name="embedding",
        )(x)
