"""The probe as a program: its settings, its perturbed rows, Eq. 1 and one frame's jitted probe.

    ProbeConfig                      the probe's settings (a static jit argument)
    perturb_regions(key, image, masks, is_object, config) -> uint8[N, H, W, 3]
                                     row 0 the original, then each region perturbed
    probe_deltas(fn, params, key, image, masks, is_object, config) -> f32[Rp]
                                     perturb -> the pure sampler -> Eq. 1, ONE jitted call
    rows_deltas(fn, params, key, images, config) -> f32[N - 1]
                                     Eq. 1 of given rows (counterfactual frames), jitted
    action_distance, paired_deltas, deltas_from_actions, deltas_k_observations
                                     Eq. 1 and its batched forms
    prepare_masks(image, regions, config) -> (image, masks[Rp, H, W], is_object[Rp])
                                     the checked inputs, padded to the region bucket
    ProbeResult                      one probe's outcome

``probe.py`` describes the data flow and holds the entry points (``run_probe``); the driver
over frames that runs these pieces is ``batched.run_probe_batch``.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
from collections.abc import Sequence
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, UInt8

from byovla_jax import perturb, xla
from byovla_jax.padding import DEFAULT_BUCKETS, bucket_size, check_buckets
from byovla_jax.policies.base import SampleFn
from byovla_jax.settings import fields_from_dict, fields_to_dict
from byovla_jax.types import Region
from byovla_jax.validate import check_images, check_regions

DEFAULT_WEIGHTS: tuple[float, ...] = (1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0)  # x, y, z translations
# Repeats of the original frame (empty regions) whose mean Delta is the noise floor of a
# policy without shared noise (``Policy.shared_noise``); each adds ``ProbeConfig.rows(1) - 1``
# rows to the probe.
NOISE_FLOOR_REGIONS = 2
ProbeMode = Literal["single", "k_observations"]

# Trace counts of the jitted probe pieces (a Python side effect runs only while tracing).
_TRACES: collections.Counter[str] = collections.Counter()


def trace_counts() -> dict[str, int]:
    """How many times each jitted probe function has been traced in this process."""
    return dict(_TRACES)


@dataclasses.dataclass(frozen=True)
class ProbeConfig:
    """Probe settings (hashable: it is a static argument of the jitted probe).

    Attributes:
      num_samples: K, action chunks sampled per image (single mode) or perturbed copies per
        region (K-observations mode).
      weights: w of Eq. 1, one per action dimension (default: translations only).
      blur_sigma_frac: object blur standard deviation as a fraction of image width.
      noise_std: background noise standard deviation on the [0, 1] scale.
      mode: "single" (K action samples of one perturbed image) or "k_observations".
      k_obs_sigma_range: [low, high) of the blur sigma fraction in K-observations mode.
      horizon: use only the first ``horizon`` actions of each chunk (None: all).
      buckets: sizes R is padded up to (None: no padding, one compilation per R).
      background_perturbation: "noise" (the paper: additive noise in the region) or
        "recolour" (the edit it would get: a random neutral colour, shading kept,
        ``perturb.recolour_in_mask``), which sees a surface whose colour is what matters.
      group: also probe each region kind with two or more regions as one group: one extra
        row per such kind, all its regions perturbed together, in the same call
        (``ProbeResult.group_deltas``); the members keep their perturbations and keys, so
        their Deltas are the plain probe's up to float rounding.
    """

    num_samples: int = 5
    weights: tuple[float, ...] = DEFAULT_WEIGHTS
    blur_sigma_frac: float = perturb.DEFAULT_BLUR_SIGMA_FRAC
    noise_std: float = perturb.DEFAULT_NOISE_STD
    mode: ProbeMode = "single"
    k_obs_sigma_range: tuple[float, float] = (15.0 / 640.0, 30.0 / 640.0)
    horizon: int | None = None
    buckets: tuple[int, ...] | None = DEFAULT_BUCKETS
    background_perturbation: Literal["noise", "recolour"] = "noise"
    group: bool = False

    def __post_init__(self):
        if (
            isinstance(self.num_samples, bool)
            or not isinstance(self.num_samples, int)
            or self.num_samples < 1
        ):
            raise ValueError(f"num_samples must be a positive int, got {self.num_samples!r}")
        object.__setattr__(self, "weights", tuple(float(w) for w in self.weights))
        if not self.weights or any(not np.isfinite(w) or w < 0 for w in self.weights):
            raise ValueError(f"weights must be finite and >= 0, got {self.weights}")
        if self.background_perturbation not in ("noise", "recolour"):
            raise ValueError(
                "background_perturbation must be 'noise' or 'recolour', "
                f"got {self.background_perturbation!r}"
            )
        if self.mode not in ("single", "k_observations"):
            raise ValueError(f"mode must be 'single' or 'k_observations', got {self.mode!r}")
        if not self.blur_sigma_frac > 0 or not self.noise_std > 0:
            raise ValueError("blur_sigma_frac and noise_std must be > 0")
        lo, hi = self.k_obs_sigma_range
        if not 0 < lo < hi:
            raise ValueError(
                f"k_obs_sigma_range must be 0 < low < high, got {self.k_obs_sigma_range}"
            )
        if self.horizon is not None and self.horizon < 1:
            raise ValueError(f"horizon must be >= 1 or None, got {self.horizon}")
        if self.buckets is not None:
            object.__setattr__(self, "buckets", check_buckets(self.buckets))

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain types (tuples stay tuples; ``horizon``/``buckets`` may be None)."""
        return fields_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> ProbeConfig:
        """The config ``to_dict`` wrote (a Mapping or ConfigDict; missing fields: defaults)."""
        return fields_from_dict(cls, d)

    @property
    def samples_per_row(self) -> int:
        """K given to the policy: 1 in K-observations mode."""
        return 1 if self.mode == "k_observations" else self.num_samples

    def rows(self, num_regions: int) -> int:
        """Policy batch rows for R regions (no padding counted)."""
        per_region = self.num_samples if self.mode == "k_observations" else 1
        return 1 + num_regions * per_region


def probe_keys(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Splits a probe key into (k_perturb, k_policy)."""
    k_perturb, k_policy = jax.random.split(key)
    return k_perturb, k_policy


# ----------------------------------------------------------------------------- Eq. 1


def action_distance(
    actions: Float[Array, "K T A"], perturbed: Float[Array, "K T A"], weights: Float[Array, " A"]
) -> Float[Array, ""]:
    """Eq. 1 for one region: mean over k and t of sqrt(sum_a w_a (a - a~)_a^2)."""
    if actions.ndim != 3 or actions.shape != perturbed.shape:
        raise ValueError(
            "actions and perturbed must both be [K, T, A]; "
            f"got {actions.shape} and {perturbed.shape}"
        )
    weights = jnp.asarray(weights, jnp.float32)
    if weights.shape != (actions.shape[-1],):
        raise ValueError(
            f"weights has {weights.shape} entries, actions have A = {actions.shape[-1]}"
        )
    d = actions.astype(jnp.float32) - perturbed.astype(jnp.float32)  # [K, T, A]
    return jnp.mean(jnp.sqrt(jnp.sum(weights * d * d, axis=-1)))


def _finite_rows(x: Float[Array, "N ..."]) -> Bool[Array, " N"]:
    return jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=1)


def paired_deltas(
    actions: Float[Array, "N K T A"],
    perturbed: Float[Array, "N K T A"],
    weights: Float[Array, " A"],
) -> Float[Array, " N"]:
    """Eq. 1 for N pairs of action sets; NaN where either side has a non-finite action."""
    d = jax.vmap(action_distance, in_axes=(0, 0, None))(actions, perturbed, weights)  # [N]
    ok = _finite_rows(actions) & _finite_rows(perturbed)
    return jnp.where(ok, d, jnp.nan)


def deltas_from_actions(
    actions: Float[Array, "R1 K T A"], weights: Float[Array, " A"]
) -> Float[Array, " R"]:
    """Eq. 1 between row 0 (original) and every other row; NaN where actions are non-finite."""
    if actions.ndim != 4 or actions.shape[0] < 2:
        raise ValueError(f"actions must be [R + 1, K, T, A] with R >= 1, got {actions.shape}")
    pert = actions[1:]  # [R, K, T, A]
    return paired_deltas(jnp.broadcast_to(actions[0], pert.shape), pert, weights)


def deltas_k_observations(
    actions: Float[Array, "N 1 T A"], weights: Float[Array, " A"], num_copies: int
) -> Float[Array, " R"]:
    """K-observations Eq. 1: row 0's single chunk against each region's K copies (rows 1..)."""
    n, s, t, a = actions.shape
    if s != 1 or (n - 1) % num_copies or n < 1 + num_copies:
        raise ValueError(f"expected [1 + R * {num_copies}, 1, T, A] actions, got {actions.shape}")
    pert = actions[1:, 0].reshape(-1, num_copies, t, a)  # [R, K, T, A]
    return paired_deltas(jnp.broadcast_to(actions[0], pert.shape), pert, weights)


def trim_horizon(actions: Float[Array, "N K T A"], config: ProbeConfig) -> Float[Array, "N K T2 A"]:
    """The first ``config.horizon`` actions of every chunk (all when None)."""
    return actions if config.horizon is None else actions[:, :, : config.horizon]


def _deltas(actions, config: ProbeConfig):
    actions = trim_horizon(actions, config)
    w = jnp.asarray(config.weights, jnp.float32)
    if config.mode == "k_observations":
        d = deltas_k_observations(actions, w, config.num_samples)
    else:
        d = deltas_from_actions(actions, w)
    return d


# ----------------------------------------------------------------------------- perturbation


def perturb_regions(
    key: jax.Array,
    image: UInt8[Array, "H W 3"],
    masks: Bool[Array, "R H W"],
    is_object: Bool[Array, " R"],
    config: ProbeConfig = ProbeConfig(),
) -> UInt8[Array, "N H W 3"]:
    """The probe's input batch: row 0 the original, then each region perturbed in its mask.

    Objects are blurred, backgrounds noised. Single mode returns R + 1 rows; K-observations
    mode returns 1 + R * K rows (region-major). Jittable; ``config`` must be static.
    """
    if masks.ndim != 3 or tuple(masks.shape[1:]) != tuple(image.shape[:2]):
        raise ValueError(
            f"masks must be [R, H, W] matching image {tuple(image.shape[:2])}, got {masks.shape}"
        )
    if is_object.shape != masks.shape[:1]:
        raise ValueError(f"is_object must be [R] = {masks.shape[:1]}, got {is_object.shape}")
    num_regions = masks.shape[0]
    region_keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(num_regions))  # [R]
    if config.mode == "single":
        # The blur of the whole frame does not depend on the mask: compute it once and
        # composite it through every object mask.
        blurred = perturb.blur_in_mask(
            key, image, jnp.ones(image.shape[:2], bool), config.blur_sigma_frac
        )
        if config.background_perturbation == "recolour":
            noised = jax.vmap(perturb.recolour_in_mask, in_axes=(0, None, 0))(
                region_keys, image, masks
            )  # [R, H, W, 3]
        else:
            noised = jax.vmap(perturb.noise_in_mask, in_axes=(0, None, 0, None))(
                region_keys, image, masks, config.noise_std
            )  # [R, H, W, 3]
        rows = jnp.where(
            is_object[:, None, None, None], jnp.where(masks[..., None], blurred, image), noised
        )
    else:
        k = config.num_samples
        lo, hi = config.k_obs_sigma_range

        def one_copy(region_key, j, mask, obj):
            k_sigma, k_noise = jax.random.split(jax.random.fold_in(region_key, j))
            sigma = jax.random.uniform(k_sigma, (), jnp.float32, lo, hi)
            blurred = perturb.blur_in_mask(k_sigma, image, mask, sigma, max_sigma_frac=hi)
            if config.background_perturbation == "recolour":
                noised = perturb.recolour_in_mask(k_noise, image, mask)
            else:
                noised = perturb.noise_in_mask(k_noise, image, mask, config.noise_std)
            return jnp.where(obj, blurred, noised)

        copies = jax.vmap(  # over regions, then copies
            jax.vmap(one_copy, in_axes=(None, 0, None, None)), in_axes=(0, None, 0, 0)
        )(region_keys, jnp.arange(k), masks, is_object)  # [R, K, H, W, 3]
        rows = copies.reshape(-1, *image.shape)
    return jnp.concatenate([image[None], rows], axis=0)


@functools.partial(xla.jit, static_argnames=("config",))
def actions_deltas(actions: Float[Array, "N K T A"], config: ProbeConfig) -> Float[Array, " R"]:
    """f32[R] Deltas (Eq. 1 in ``config.mode``) of a probe's actions, jitted: the host
    policy's probe, whose actions come back from the policy's own call."""
    return _deltas(actions, config)


@functools.partial(xla.jit, static_argnames=("config",))
def perturb_regions_jit(key, image, masks, is_object, config):
    """``perturb_regions`` jitted (its trace counted): the host policy's probe rows."""
    _TRACES["perturb"] += 1
    return perturb_regions(key, image, masks, is_object, config)


@functools.partial(xla.jit, static_argnames=("fn", "config"))
def probe_deltas(
    fn: SampleFn,
    params,
    key: jax.Array,
    image: UInt8[Array, "H W 3"],
    masks: Bool[Array, "Rp H W"],
    is_object: Bool[Array, " Rp"],
    config: ProbeConfig,
) -> Float[Array, " Rp"]:
    """The whole probe of one frame as one jitted call: f32[Rp] Deltas of the (padded) regions.

    perturb_regions -> ``fn(params, k_policy, images)`` -> Eq. 1. ``run_probe`` calls it
    for one frame; the sweep vmaps it over frames inside its own jit. R is not a static
    argument: no retrace within a bucket.
    """
    _TRACES["probe"] += 1
    k_perturb, k_policy = probe_keys(key)
    images = perturb_regions(k_perturb, image, masks, is_object, config)  # [N, H, W, 3]
    actions = fn(params, k_policy, images)  # [N, K, T, A]
    check_actions(actions.shape, images.shape[0], config.samples_per_row, "the pure sampler")
    return _deltas(actions, config)


@functools.partial(xla.jit, static_argnames=("fn", "config"))
def rows_deltas(
    fn: SampleFn, params, key: jax.Array, images: UInt8[Array, "N H W 3"], config: ProbeConfig
) -> Float[Array, " N1"]:
    """f32[N - 1]: Eq. 1 between row 0 of ``images`` (the original) and each other row, the
    rows given instead of perturbed (the removal analysis' counterfactual frames). Every row
    gets the probe's policy key (``probe_keys(key)[1]``: common random numbers)."""
    _, k_policy = probe_keys(key)
    actions = trim_horizon(fn(params, k_policy, images), config)
    return deltas_from_actions(actions, jnp.asarray(config.weights, jnp.float32))


def check_actions(shape, rows: int, samples: int, who: str) -> None:
    """ValueError unless a policy's actions have shape [rows, samples, T, A]."""
    if len(shape) != 4 or shape[0] != rows or shape[1] != samples:
        raise ValueError(
            f"{who} returned actions of shape {tuple(shape)}; expected [{rows}, {samples}, T, A]"
        )


# ----------------------------------------------------------------------------- entry points


@dataclasses.dataclass
class ProbeResult:
    """One probe's outcome.

    Attributes:
      deltas: f32[R], Eq. 1 per region; NaN where the policy's actions were non-finite.
      batch_rows: rows of the one policy call (padding included).
      padded_regions: R after padding up to the bucket size.
      jitted: True when perturbation, policy and Eq. 1 ran as one jitted function.
      group_deltas: {kind: Delta} of the group rows (``config.group``; else empty).
      noise_floor: metres; for a policy without shared noise, the mean Delta of the original
        frame against ``NOISE_FLOOR_REGIONS`` repeats of itself, already subtracted from
        ``deltas`` (0 otherwise).
    """

    deltas: np.ndarray
    batch_rows: int
    padded_regions: int
    jitted: bool
    group_deltas: dict[str, float] = dataclasses.field(default_factory=dict)
    noise_floor: float = 0.0

    @property
    def nonfinite(self) -> np.ndarray:
        """bool[R]: the regions whose Delta is NaN (non-finite actions)."""
        return ~np.isfinite(self.deltas)


def with_empty_regions(masks: np.ndarray, is_object: np.ndarray, num: int):
    """(masks bool[max(Rp, num), H, W], is_object bool[...]): padded with empty masks (rows
    that repeat the original frame) up to ``num`` regions."""
    extra = num - masks.shape[0]
    if extra <= 0:
        return masks, is_object
    empty = np.zeros((extra, *masks.shape[1:]), bool)
    return np.concatenate([masks, empty]), np.concatenate([is_object, np.zeros(extra, bool)])


def subtract_noise_floor(deltas: np.ndarray, num: int) -> tuple[np.ndarray, float]:
    """(f32[num] Deltas minus the floor, the floor): the floor is the mean Delta of the
    regions after the first ``num``, empty ones (the original frame again); with none, the
    Deltas as they are and 0."""
    if deltas.shape[0] == num:
        return deltas, 0.0
    floor = float(np.mean(deltas[num:]))
    return (deltas[:num] - np.float32(floor)).astype(np.float32), floor


def prepare_masks(
    image, regions: Sequence[Region], config: ProbeConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Validates the inputs and stacks (padded) masks: (image, masks[Rp,H,W], is_object[Rp])."""
    image = np.asarray(check_images(image, name="image", batched=False))
    if isinstance(regions, Region) or not isinstance(regions, Sequence):
        raise ValueError(f"regions must be a list of Region, got {type(regions).__name__}")
    if len(regions) == 0:
        raise ValueError("regions is empty: there is nothing to probe")
    regions = check_regions(regions, image.shape)
    num = len(regions)
    padded = bucket_size(num, config.buckets)
    masks = np.zeros((padded, *image.shape[:2]), bool)
    masks[:num] = np.stack([r.mask for r in regions])
    is_object = np.zeros((padded,), bool)
    is_object[:num] = [r.kind == "object" for r in regions]
    return image, masks, is_object
