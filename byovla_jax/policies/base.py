"""The policy contract every VLA adapter (and BYOVLA itself) implements.

A policy samples action chunks for a batch of images and one instruction:

    sample_actions(key, images: uint8[B, H, W, 3], instruction, num_samples)
        -> float32[B, num_samples, T, A]

Common random numbers: sample k uses the same randomness for every row b, so row 0
(the original frame) and row i (a perturbed copy) differ only through the image. The
sensitivity probe relies on this: with an image-independent policy every Delta is 0.

JAX policies additionally expose a *pure* sampler, ``pure_sampler(instruction, K)``,
returning ``PureSampler(fn, params)`` with ``fn(params, key, images) -> actions`` pure and
jittable. ``params`` carries everything that varies at run time (weights, the tokenized
instruction, statistics) so that ``fn`` stays the same hashable object and the probe can
fuse perturbation, the policy and Eq. 1 into one jit without retracing. Non-JAX policies
(torch adapters) return None and are called once per probe on the host.
"""

from __future__ import annotations

import abc
import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax

from byovla_jax import xla
from byovla_jax.validate import check_images, check_num_samples

__all__ = [  # the checks are re-exported from ``validate`` for older imports
    "JaxPolicy", "Policy", "PureSampler", "SampleFn", "check_images", "check_num_samples",
]

PyTree = Any
SampleFn = Callable[[PyTree, jax.Array, jax.Array], jax.Array]


@dataclasses.dataclass(frozen=True)
class PureSampler:
    """A pure, jittable sampler: ``fn(params, key, images uint8[B,H,W,3]) -> f32[B,K,T,A]``.

    ``fn`` is used as a static jit argument: keep it the same object across calls
    (cache it per ``num_samples``), and put everything else in ``params``.
    """

    fn: SampleFn
    params: PyTree
    num_samples: int


class Policy(abc.ABC):
    """Samples action chunks for a batch of images under one instruction."""

    #: True when the policy ignores the key (OpenVLA greedy decoding): K = 1 suffices.
    deterministic: bool = False

    @abc.abstractmethod
    def sample_actions(
        self, key: jax.Array, images: Any, instruction: str, num_samples: int
    ) -> jax.Array:
        """Returns float32[B, num_samples, T, A] action chunks (common random numbers)."""

    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler | None:
        """A jittable sampler for the probe, or None for host-side (non-JAX) policies."""
        return None

    def reset(self) -> None:  # noqa: B027 - optional hook, stateless policies keep it
        """Called at the start of an episode (clears per-episode state, if any)."""


@functools.partial(xla.jit, static_argnums=0)
def _apply_sampler(fn: SampleFn, params: PyTree, key: jax.Array, images: jax.Array) -> jax.Array:
    return fn(params, key, images)


class JaxPolicy(Policy):
    """A policy whose sampling is a pure JAX function; implement ``pure_sampler``."""

    @abc.abstractmethod
    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler:  # type: ignore[override]
        ...

    def sample_actions(self, key, images, instruction, num_samples):
        check_images(images)
        sampler = self.pure_sampler(instruction, check_num_samples(num_samples))
        # the frames cross to the device explicitly; the params live there already
        return _apply_sampler(sampler.fn, sampler.params, key, jax.device_put(images))
