"""The policy contract every VLA adapter implements (``byovla.Byovla`` wraps one).

A policy samples action chunks for a batch of images and one instruction:

    sample_actions(key, images: uint8[B, H, W, 3], instruction: str, num_samples: K)
        -> float32[B, K, T, A]

* images: RGB frames, uint8 in [0, 255], any H and W (the policy resizes to its own input,
  ``image_size``); one instruction for every row.
* key: a JAX PRNG key (``jax.random.key``); a deterministic policy ignores it.
* actions: K sampled chunks of T actions per row, each in the action space of the
  dataset the policy was trained on (``dataset``), un-normalised: for the 7-D end-effector
  policies of this package (Octo on Bridge, OpenVLA, the kitchenette) ``(dx, dy, dz,
  droll, dpitch, dyaw, gripper)``, translations in metres, rotations in radians and the
  gripper command in the dataset's convention (``kitchenette.env``: open at or above
  ``GRIPPER_OPEN_THRESHOLD``).
  Non-finite actions are returned, not raised (the probe reports them).

Common random numbers: sample k uses the same randomness for every row b, so row 0
(the original frame) and row i (a perturbed copy) differ only through the image. The
sensitivity probe relies on this: with an image-independent policy every Delta is 0.

Optional abilities, declared on ``Policy`` with their defaults (callers read them, never
``hasattr``):

    pure_sampler(instruction, K) -> PureSampler | None   None: a host (torch) policy
    deterministic: bool = False      True: the key is ignored, K = 1 suffices
    image_size: (H, W) | None = None the frame size the policy resizes to (None: any)
    window: int = 1                  frames per call: the current one and ``window - 1``
                                     kept from ``observe``
    observe(image) -> None           pushes the frame just acted on into the history
                                     (a no-op for a policy without one)
    dataset: str | None = None       the dataset whose action statistics un-normalise
    reset() -> None                  the start of an episode (clears ``observe``'s history)
    shared_noise: bool = True        rows of one call share sample k's randomness (common
                                     random numbers); False for a policy that cannot promise
                                     it (a remote server that draws fresh noise per request):
                                     the probe then measures the noise floor, the Delta of
                                     the original frame against itself, and subtracts it
    observe_fields(fields) -> None   the robot's other inputs (state, other cameras) for the
                                     coming calls (a served policy forwards them; a no-op)

A policy that cannot be reached (a remote server gone or too slow) raises
``PolicyUnavailable``: BYOVLA then fails the step instead of falling back, so nothing of the
episode advances on a half-run probe.

JAX policies expose a *pure* sampler, ``pure_sampler(instruction, K)``, returning
``PureSampler(fn, params, K)`` with ``fn(params, key, images) -> actions`` pure and
jittable. ``params`` carries everything that varies at run time (weights, the tokenized
instruction, statistics, the history) so that ``fn`` stays the same hashable object and
the probe can fuse perturbation, the policy and Eq. 1 into one jit without retracing; many
frames' rows share one vmapped call when their samplers share ``fn``
(``batched.one_call``). Non-JAX policies (torch adapters) return None and are called once
per probe on the host.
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
    "JaxPolicy",
    "Policy",
    "PolicyUnavailable",
    "PureSampler",
    "SampleFn",
    "check_images",
    "check_num_samples",
]

PyTree = Any
SampleFn = Callable[[PyTree, jax.Array, jax.Array], jax.Array]


class PolicyUnavailable(ConnectionError):
    """The policy could not be reached (a remote server gone, refusing or too slow); the
    message names it."""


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
    """Samples action chunks for a batch of images under one instruction; see the module
    docstring for shapes, units and the optional abilities declared here."""

    #: True when the policy ignores the key (OpenVLA greedy decoding): K = 1 suffices.
    deterministic: bool = False
    #: (H, W) the policy resizes its frames to (None: it takes any size as it is).
    image_size: tuple[int, int] | None = None
    #: Frames seen per call: the current one and ``window - 1`` earlier ones from ``observe``.
    window: int = 1
    #: The dataset whose action statistics un-normalise the actions (None: not applicable).
    dataset: str | None = None
    #: False: rows of one call draw their own noise (the probe subtracts the noise floor).
    shared_noise: bool = True

    @abc.abstractmethod
    def sample_actions(
        self, key: jax.Array, images: Any, instruction: str, num_samples: int
    ) -> jax.Array:
        """float32[B, K, T, A] action chunks for uint8[B, H, W, 3] ``images`` (common random
        numbers across rows; see the module docstring)."""

    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler | None:
        """A jittable sampler of ``num_samples`` samples per row for ``instruction``, or None
        for a host-side (non-JAX) policy (the default)."""
        return None

    def observe(self, image: Any) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Pushes the frame just acted on, uint8[H, W, 3], into the history a policy with
        ``window > 1`` keeps; a policy without a history ignores it."""

    def observe_fields(self, fields: Any) -> None:  # noqa: B027 - optional hook, a no-op
        """The robot's other observation fields ({key: value}: state, other cameras) for the
        coming calls; a policy that forwards them to a server keeps them, others ignore them."""

    def reset(self) -> None:  # noqa: B027 - optional hook, stateless policies keep it
        """Called at the start of an episode (clears per-episode state, if any)."""


@functools.partial(xla.jit, static_argnums=0)
def _apply_sampler(fn: SampleFn, params: PyTree, key: jax.Array, images: jax.Array) -> jax.Array:
    return fn(params, key, images)


class JaxPolicy(Policy):
    """A policy whose sampling is a pure JAX function; implement ``pure_sampler``, and
    ``sample_actions`` is its jitted call."""

    @abc.abstractmethod
    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler:  # type: ignore[override]
        """The jittable sampler of ``num_samples`` samples per row for ``instruction``."""

    def sample_actions(self, key, images, instruction, num_samples):
        """float32[B, K, T, A]: the pure sampler's ``fn`` jitted on uint8[B, H, W, 3]."""
        check_images(images)
        sampler = self.pure_sampler(instruction, check_num_samples(num_samples))
        # the frames cross to the device explicitly; the params live there already
        return _apply_sampler(sampler.fn, sampler.params, key, jax.device_put(images))
