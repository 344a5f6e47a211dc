"""Small analytic JAX policies whose actions depend on known pixels (tests, demos, benchmarks).

``BoxStatisticPolicy`` looks at one axis-aligned box of the image (given as fractions of
height and width) and moves x by ``gain`` times a statistic of the box's pixels on the [0, 1]
scale (their mean, or their standard deviation, which reacts to texture and noise):

    a[b, k, t, 0] = gain * stat(images[b, box]) + noise[k, t, 0]
    a[b, k, t, i] = noise[k, t, i]                        (i > 0)

The sampling noise ``noise_std * N(0, 1)`` of shape [K, T, A] is drawn once per call from the
key and shared by every row b (common random numbers), so two rows differ exactly by the
change of the statistic, and a region that does not touch the box has Delta = 0 exactly.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp

from byovla_jax.policies.base import JaxPolicy, PureSampler

Box = tuple[float, float, float, float]  # (top, bottom, left, right) as fractions of H and W
QUADRANTS: dict[str, Box] = {
    "top_left": (0.0, 0.5, 0.0, 0.5),
    "top_right": (0.0, 0.5, 0.5, 1.0),
    "bottom_left": (0.5, 1.0, 0.0, 0.5),
    "bottom_right": (0.5, 1.0, 0.5, 1.0),
}


def box_pixels(shape: tuple[int, int], box: Box) -> tuple[slice, slice]:
    """Pixel slices (rows, cols) of a fractional box on an image of shape [H, W]."""
    h, w = shape
    top, bottom, left, right = box
    r0, r1 = round(top * h), max(round(bottom * h), round(top * h) + 1)
    c0, c1 = round(left * w), max(round(right * w), round(left * w) + 1)
    return slice(r0, r1), slice(c0, c1)


class BoxStatisticPolicy(JaxPolicy):
    """x moves with a statistic of one image box; see the module docstring.

    Args:
      box: a name from ``QUADRANTS`` or a (top, bottom, left, right) fractional box.
      statistic: "mean" (reacts to colour) or "std" (reacts to texture and noise).
      gain: metres of x per unit of the statistic.
      noise_std: sampling noise (0 makes the policy deterministic).
      horizon: T, actions per chunk.
      action_dim: A.
    """

    def __init__(
        self,
        box: str | Box = "top_left",
        *,
        statistic: Literal["mean", "std"] = "mean",
        gain: float = 0.1,
        noise_std: float = 0.01,
        horizon: int = 4,
        action_dim: int = 7,
    ):
        self.box: Box = QUADRANTS[box] if isinstance(box, str) else tuple(box)
        if not (0 <= self.box[0] < self.box[1] <= 1 and 0 <= self.box[2] < self.box[3] <= 1):
            raise ValueError(
                f"box must be (top, bottom, left, right) fractions in [0, 1], got {self.box}"
            )
        if statistic not in ("mean", "std"):
            raise ValueError(f"statistic must be 'mean' or 'std', got {statistic!r}")
        self.statistic = statistic
        self.gain = float(gain)
        self.noise_std = float(noise_std)
        self.horizon = int(horizon)
        self.action_dim = int(action_dim)
        self.deterministic = self.noise_std == 0.0
        self._fns: dict[int, object] = {}

    def _make_fn(self, num_samples: int):
        box, statistic = self.box, self.statistic
        shape_kta = (num_samples, self.horizon, self.action_dim)

        def fn(params, key, images):  # images uint8[B, H, W, 3] -> f32[B, K, T, A]
            rows, cols = box_pixels(images.shape[1:3], box)
            pixels = images[:, rows, cols].astype(jnp.float32) / 255.0  # [B, h, w, 3]
            axes = (1, 2, 3)
            stat = jnp.mean(pixels, axes) if statistic == "mean" else jnp.std(pixels, axes)  # [B]
            noise = params["noise_std"] * jax.random.normal(
                key, shape_kta, jnp.float32
            )  # [K, T, A]
            x = params["gain"] * stat  # [B]
            shift = (
                jnp.zeros((images.shape[0], 1, 1, shape_kta[2]), jnp.float32).at[:, 0, 0, 0].set(x)
            )
            return noise[None] + shift  # [B, K, T, A]

        return fn

    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler:
        """The sampler of the module docstring (the instruction is ignored); ``fn`` cached
        per K, params {gain, noise_std} f32 scalars."""
        if num_samples not in self._fns:
            self._fns[num_samples] = self._make_fn(num_samples)
        params = {"gain": jnp.float32(self.gain), "noise_std": jnp.float32(self.noise_std)}
        return PureSampler(self._fns[num_samples], params, num_samples)
