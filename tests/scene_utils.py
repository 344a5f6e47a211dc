"""Small synthetic frames, regions and policy wrappers shared by the core tests."""

from __future__ import annotations

import jax
import numpy as np

from byovla_jax.policies.base import Policy, PureSampler
from byovla_jax.types import Region

H, W = 29, 35  # odd sizes so that shape bugs surface


def textured_image(seed: int = 0, shape=(H, W)) -> np.ndarray:
    """Random texture: every blur or noise inside a mask changes its pixels."""
    return np.random.default_rng(seed).integers(0, 256, (*shape, 3), dtype=np.uint8)


def box_mask(r0, r1, c0, c1, shape=(H, W)) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[r0:r1, c0:c1] = True
    return m


def scene_regions(shape=(H, W)) -> list[Region]:
    """Two objects and a background touching the top-left quadrant, two elsewhere."""
    return [
        Region("cup", "object", box_mask(2, 8, 3, 9, shape)),  # inside top-left
        Region("towel", "object", box_mask(18, 27, 22, 33, shape)),  # bottom-right only
        Region("tiles", "background", box_mask(10, 20, 10, 25, shape)),  # straddles top-left
        Region("wall", "background", box_mask(24, 29, 0, 6, shape)),  # bottom-left only
        Region("spoon", "object", box_mask(1, 6, 26, 34, shape)),  # top-right only
    ]


class CountingPolicy(Policy):
    """Wraps a JAX policy and records every policy evaluation and its batch size.

    ``host=True`` hides the pure sampler (a stand-in for a torch policy) and counts
    ``sample_actions`` calls; otherwise the wrapped pure sampler reports each execution
    (also inside jit) through a host callback.
    """

    def __init__(self, inner: Policy, host: bool = False):
        self.inner, self.host = inner, host
        self.deterministic = inner.deterministic
        self.batches: list[int] = []
        self._fns: dict[int, object] = {}

    def sample_actions(self, key, images, instruction, num_samples):
        if self.host:
            self.batches.append(int(np.shape(images)[0]))
            return np.asarray(self.inner.sample_actions(key, images, instruction, num_samples))
        sampler = self.pure_sampler(instruction, num_samples)
        return jax.jit(sampler.fn)(sampler.params, key, images)

    def pure_sampler(self, instruction, num_samples):
        if self.host:
            return None
        inner = self.inner.pure_sampler(instruction, num_samples)
        if num_samples not in self._fns:
            inner_fn = inner.fn

            def fn(params, key, images):
                jax.debug.callback(lambda b: self.batches.append(int(b)), images.shape[0])
                return inner_fn(params, key, images)

            self._fns[num_samples] = fn
        return PureSampler(self._fns[num_samples], inner.params, num_samples)


def paper_and_small_frames(seed: int = 0):
    """A 640 x 480 frame (the paper's camera) and its 64 x 48 downscale, each textured at
    random and holding the same disc (radius 1/8 of the width, at the frame's centre, drawn
    at each frame's pixel centres): ((image, mask) at 640 px, (image, mask) at 64 px)."""
    out = []
    for w, h in ((640, 480), (64, 48)):
        yy, xx = np.mgrid[:h, :w] + 0.5
        mask = np.hypot(xx - w / 2, yy - h / 2) <= w / 8
        out.append((textured_image(seed, (h, w)), mask))
    return out[0], out[1]


def edit_tolerance(mask: np.ndarray, grown: float) -> float:
    """A pixel's width along the boundary of ``mask`` grown by ``grown`` px, as a fraction
    of the frame: the perimeter of the grown disc (in pixels) over the frame's pixels."""
    radius = np.sqrt(mask.sum() / np.pi) + grown
    return 2 * np.pi * radius / mask.size
