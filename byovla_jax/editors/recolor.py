"""Background recolouring: a bounded, batched search for a neutral colour (step 3, backgrounds).

The paper fills a sensitive background region with a random neutral colour and redraws the
colour until the policy is insensitive to noise on it: Delta(recoloured, recoloured + noise)
< tau. The release draws one colour at a time (a base grey level uniform in [0, 255), each
channel jittered by up to +-30, clipped), makes 2K batch-1 policy calls per colour, and has
no cap. Here each round draws M colours at once and evaluates all of them in ONE policy call
of 2M rows (M recoloured images, then the same M with noise inside the region; K samples per
row, common random numbers), and takes the first colour, in draw order, below tau. After
``max_rounds`` rounds without success the search stops and says so; it then keeps the best
colour tried or leaves the region unedited (``on_failure``).

Shading (``shading="keep"``, the ``byovla_shade`` variant): instead of one flat colour, each
pixel gets the colour times the region's local luminance ratio in the frame being edited
(``perturb.luminance_ratio``), so shadows on the region (the gripper's, a height cue) and
its shading survive while its colour and texture go. The search, the noise and Eq. 1 are
unchanged; only the fill differs.

Keys: round i uses ``fold_in(key, i)``, split into colour, noise and policy keys.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import perturb
from byovla_jax.editors.inpaint import check_mask
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig, check_actions, paired_deltas, trim_horizon
from byovla_jax.registry import Registry
from byovla_jax.validate import check_images


@dataclasses.dataclass(frozen=True)
class RecolorConfig:
    """Settings of the neutral-colour search.

    Attributes:
      num_candidates: M, colours evaluated per round (one policy call of 2M rows).
      max_rounds: rounds before giving up.
      base_range: inclusive range of the base grey level (release: any level).
      jitter: each channel is the base plus an integer in [-jitter, jitter], clipped.
      on_failure: "keep_best" (use the lowest-Delta colour tried) or "leave" (no edit).
      shading: "flat" (the paper: one colour) or "keep" (the colour times the region's
        local luminance ratio, ``perturb.luminance_ratio``).
    """

    num_candidates: int = 8
    max_rounds: int = 4
    base_range: tuple[int, int] = (0, 254)
    jitter: int = 30
    on_failure: Literal["keep_best", "leave"] = "keep_best"
    shading: Literal["flat", "keep"] = "flat"

    def __post_init__(self):
        if self.num_candidates < 1 or self.max_rounds < 1:
            raise ValueError(
                f"num_candidates and max_rounds must be >= 1, "
                f"got {self.num_candidates}, {self.max_rounds}"
            )
        lo, hi = self.base_range
        if not 0 <= lo <= hi <= 255 or self.jitter < 0:
            raise ValueError(
                f"base_range must lie in [0, 255] and jitter >= 0, "
                f"got {self.base_range}, {self.jitter}"
            )
        if self.on_failure not in ("keep_best", "leave"):
            raise ValueError(f"on_failure must be 'keep_best' or 'leave', got {self.on_failure!r}")
        if self.shading not in ("flat", "keep"):
            raise ValueError(f"shading must be 'flat' or 'keep', got {self.shading!r}")


BACKGROUND_EDITORS: Registry[Any] = Registry("background editor")
_DEFAULT_PROBE = ProbeConfig()


def draw_colours(key: jax.Array, num: int, config: RecolorConfig) -> jax.Array:
    """uint8[num, 3] neutral colours: a base grey level plus a per-channel jitter."""
    k_base, k_jitter = jax.random.split(key)
    lo, hi = config.base_range
    base = jax.random.randint(k_base, (num, 1), lo, hi + 1)
    jitter = jax.random.randint(k_jitter, (num, 3), -config.jitter, config.jitter + 1)
    return jnp.clip(base + jitter, 0, 255).astype(jnp.uint8)


def shade_of(image, mask, shading: str):
    """The fill's shade map: None for flat colours, else ``perturb.luminance_ratio``."""
    return None if shading == "flat" else perturb.luminance_ratio(image, mask)


def candidate_batch(
    key: jax.Array, image, mask, colours, noise_std: float, shading: str = "flat"
) -> jax.Array:
    """uint8[2M, H, W, 3]: M recoloured images, then the same M with noise inside the mask."""
    shade = shade_of(image, mask, shading)
    recoloured = jax.vmap(perturb.fill_in_mask, in_axes=(None, None, 0, None))(
        image, mask, colours, shade
    )
    keys = jax.random.split(key, colours.shape[0])
    noised = jax.vmap(perturb.noise_in_mask, in_axes=(0, 0, None, None))(
        keys, recoloured, mask, noise_std
    )
    return jnp.concatenate([recoloured, noised], axis=0)


def candidate_deltas(actions, num: int, probe: ProbeConfig) -> jax.Array:
    """f32[M]: Eq. 1 between each recoloured row and its noised twin."""
    actions = trim_horizon(actions, probe)
    return paired_deltas(actions[:num], actions[num:], jnp.asarray(probe.weights, jnp.float32))


def round_keys(key: jax.Array, i: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(colour, noise, policy) keys of round i."""
    k_colour, k_noise, k_policy = jax.random.split(jax.random.fold_in(key, i), 3)
    return k_colour, k_noise, k_policy


@functools.partial(jax.jit, static_argnames=("fn", "recolor", "probe"))
def colour_round(fn, params, key, image, mask, recolor: RecolorConfig, probe: ProbeConfig):
    """One round of the colour search as one jit: M colours, 2M rows, (colours, Deltas)."""
    k_colour, k_noise, k_policy = key
    colours = draw_colours(k_colour, recolor.num_candidates, recolor)  # [M, 3]
    images = candidate_batch(k_noise, image, mask, colours, probe.noise_std, recolor.shading)
    actions = fn(params, k_policy, images)  # [2M, K, T, A]
    check_actions(actions.shape, images.shape[0], probe.num_samples, "the pure sampler")
    return colours, candidate_deltas(actions, recolor.num_candidates, probe)


_draw_jit = jax.jit(draw_colours, static_argnums=(1, 2))
_batch_jit = jax.jit(candidate_batch, static_argnums=(4, 5))


@functools.partial(jax.jit, static_argnums=(3,))
def _shaded_fill(image, mask, colour, shading: str):
    return perturb.fill_in_mask(image, mask, colour, shade_of(image, mask, shading))


def _host_round(policy, instruction, keys, image, mask, recolor: RecolorConfig, probe: ProbeConfig):
    k_colour, k_noise, k_policy = keys
    m = recolor.num_candidates
    colours = _draw_jit(k_colour, m, recolor)
    images = np.asarray(_batch_jit(k_noise, image, mask, colours, probe.noise_std, recolor.shading))
    actions = np.asarray(policy.sample_actions(k_policy, images, instruction, probe.num_samples))
    check_actions(
        actions.shape, 2 * m, probe.num_samples, f"{type(policy).__name__}.sample_actions"
    )
    return colours, candidate_deltas(jnp.asarray(actions, jnp.float32), m, probe)


def fill_colour(image: np.ndarray, mask: np.ndarray, colour, shading: str = "flat") -> np.ndarray:
    """A copy of ``image`` with ``mask`` painted ``colour`` (re-applying a cached decision).

    ``shading="keep"`` multiplies the colour by the frame's local luminance ratio in the mask.
    """
    if shading != "flat":
        return np.asarray(_shaded_fill(image, mask, np.asarray(colour, np.uint8), shading))
    out = np.array(image, copy=True)
    out[mask] = np.asarray(colour, np.uint8)
    return out


class NeutralRecolor:
    """The bounded batched colour search; ``__call__`` returns (image, info).

    ``info`` (JSON-serialisable) holds: outcome ("passed", "kept_best", "left_unedited",
    "empty_mask"), edited, colour, delta, rounds, candidates, policy_calls, why.
    """

    def __init__(self, config: RecolorConfig = RecolorConfig()):
        self.config = config

    def fill(self, image: np.ndarray, mask: np.ndarray, colour) -> np.ndarray:
        """Paints a colour found earlier into a new frame, as the search painted it."""
        return fill_colour(image, mask, colour, self.config.shading)

    def __call__(
        self,
        key: jax.Array,
        policy: Policy,
        image: np.ndarray,
        mask: np.ndarray,
        instruction: str,
        *,
        tau: float,
        probe: ProbeConfig = _DEFAULT_PROBE,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        image = np.asarray(check_images(image, name="image", batched=False))
        mask = check_mask(mask, image.shape)
        cfg = self.config
        info: dict[str, Any] = {
            "colour": None,
            "delta": None,
            "rounds": 0,
            "candidates": 0,
            "policy_calls": 0,
        }
        if not mask.any():
            return image.copy(), {
                **info,
                "outcome": "empty_mask",
                "edited": False,
                "why": "mask is empty",
            }
        sampler = policy.pure_sampler(instruction, probe.num_samples)
        best_colour, best_delta = None, np.inf
        for i in range(cfg.max_rounds):
            keys = round_keys(key, i)
            if sampler is not None:
                colours, deltas = colour_round(
                    sampler.fn, sampler.params, keys, image, mask, recolor=cfg, probe=probe
                )
            else:
                colours, deltas = _host_round(policy, instruction, keys, image, mask, cfg, probe)
            colours, deltas = np.asarray(colours), np.asarray(deltas, np.float64)
            info["rounds"], info["policy_calls"] = i + 1, i + 1
            info["candidates"] += len(colours)
            finite = np.isfinite(deltas)
            passing = np.flatnonzero(finite & (deltas < tau))
            if passing.size:
                j = int(passing[0])
                info.update(colour=colours[j].tolist(), delta=float(deltas[j]))
                why = f"colour {colours[j].tolist()} has Delta {deltas[j]:.3g} < tau {tau:g}"
                why += f" (round {i + 1})"
                return self.fill(image, mask, colours[j]), {
                    **info,
                    "outcome": "passed",
                    "edited": True,
                    "why": why,
                }
            if finite.any() and deltas[finite].min() < best_delta:
                j = int(np.flatnonzero(finite)[np.argmin(deltas[finite])])
                best_colour, best_delta = colours[j], float(deltas[j])
        tried = (
            f"no colour of {info['candidates']} tried in {cfg.max_rounds} rounds "
            f"reached Delta < tau {tau:g}"
        )
        if cfg.on_failure == "keep_best" and best_colour is not None:
            info.update(colour=best_colour.tolist(), delta=best_delta)
            why = f"{tried}; kept the best, {best_colour.tolist()} with Delta {best_delta:.3g}"
            return self.fill(image, mask, best_colour), {
                **info,
                "outcome": "kept_best",
                "edited": True,
                "why": why,
            }
        if best_colour is None:
            tried += " (the policy returned non-finite actions for every candidate)"
        return image.copy(), {
            **info,
            "outcome": "left_unedited",
            "edited": False,
            "why": f"{tried}; left unedited",
        }


def neutral_search(**kwargs) -> NeutralRecolor:
    return NeutralRecolor(RecolorConfig(**kwargs))
