"""Background recolouring: a bounded search for a neutral colour (step 3, backgrounds).

The paper fills a sensitive background region with a random neutral colour and redraws the
colour until the policy is insensitive to noise on it: Delta(recoloured, recoloured + noise)
< tau. The release draws one colour at a time (a base grey level uniform in [0, 255), each
channel jittered by up to +-30, clipped), makes 2K batch-1 policy calls per colour, and has
no cap. Here candidate colours are evaluated M at a time in ONE policy call of 2M rows (each
candidate's recoloured image and the same with noise inside the region; K samples per row,
common random numbers within a pair), and the search takes the first colour, in draw order,
below tau. After ``max_candidates`` colours without success it stops and says so; it then
keeps the best colour tried or leaves the region unedited (``on_failure``).

M per call (``num_candidates``): ``"auto"`` (default) evaluates one candidate per call on a
CPU, where a batch of B rows costs about B rows, so stopping at the first passing colour
saves the rest; and ``AUTO_BATCH`` = 8 per call on an accelerator, where 16 rows cost about
as much as 2. An int fixes M on every device. M changes only the speed: candidate g's
colour, noise and policy noise come from its own key, ``fold_in(key, g)`` split into
(colour, noise, policy), and the pure sampler is vmapped over the candidates (pair g gets
``fn(params, k_policy_g, [recoloured_g, noised_g])``), so every M picks the same colour and
paints the same image for the same key. A host-side policy (no pure sampler) is called once
per batch of 2M rows with the batch's first policy key; its result depends on M unless its
sampling does not depend on the key.

Budget: at most ``max_rounds`` rounds of M colours (with ``"auto"``: rounds of
``AUTO_BATCH``, so the bound is the same on every device), ``RecolorConfig.max_candidates``.

Shading (``shading="keep"``, the ``byovla_shade`` variant): instead of one flat colour, each
pixel gets the colour times the region's local luminance ratio in the frame being edited
(``perturb.luminance_ratio``), so shadows on the region (the gripper's, a height cue) and
its shading survive while its colour and texture go. The search, the noise and Eq. 1 are
unchanged; only the fill differs.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import xla
from byovla_jax.editors.base import BACKGROUND_EDITORS as BACKGROUND_EDITORS
from byovla_jax.editors.base import BackgroundEditor
from byovla_jax.editors.inpaint import check_mask
from byovla_jax.editors.paint import candidate_batch, fill_colour, shade_of
from byovla_jax.padding import SEARCH_BUCKETS, check_buckets
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig, check_actions, paired_deltas, trim_horizon
from byovla_jax.validate import check_images

AUTO_BATCH = 8  # candidates per call on an accelerator; the round of "auto"'s budget


def auto_batch(backend: str | None = None) -> int:
    """M for ``num_candidates="auto"``: 1 on a CPU backend, ``AUTO_BATCH`` elsewhere."""
    return 1 if (backend or jax.default_backend()) == "cpu" else AUTO_BATCH


@dataclasses.dataclass(frozen=True)
class RecolorConfig:
    """Settings of the neutral-colour search.

    Attributes:
      num_candidates: M, colours evaluated per policy call (2M rows): an int, or "auto"
        (1 on a CPU, ``AUTO_BATCH`` on an accelerator; see the module docstring).
      max_rounds: rounds of M colours (of ``AUTO_BATCH`` with "auto") before giving up.
      base_range: inclusive range of the base grey level (release: any level).
      jitter: each channel is the base plus an integer in [-jitter, jitter], clipped.
      on_failure: "keep_best" (use the lowest-Delta colour tried) or "leave" (no edit).
      shading: "flat" (the paper: one colour) or "keep" (the colour times the region's
        local luminance ratio, ``perturb.luminance_ratio``).
      search_buckets: the sizes a batched round's searches are padded up to (one program
        each; beyond the last, exactly that many): speed only, up to float rounding.
    """

    num_candidates: int | Literal["auto"] = "auto"
    max_rounds: int = 4
    base_range: tuple[int, int] = (0, 254)
    jitter: int = 30
    on_failure: Literal["keep_best", "leave"] = "keep_best"
    shading: Literal["flat", "keep"] = "flat"
    search_buckets: tuple[int, ...] = SEARCH_BUCKETS

    def __post_init__(self):
        object.__setattr__(self, "search_buckets", check_buckets(self.search_buckets))
        m = self.num_candidates
        if m != "auto" and (isinstance(m, bool) or not isinstance(m, int) or m < 1):
            raise ValueError(f"num_candidates must be 'auto' or an int >= 1, got {m!r}")
        if self.max_rounds < 1:
            raise ValueError(f"max_rounds must be >= 1, got {self.max_rounds}")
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

    @property
    def max_candidates(self) -> int:
        """The most colours one search tries (the same on every device)."""
        per_round = AUTO_BATCH if self.num_candidates == "auto" else self.num_candidates
        return self.max_rounds * per_round

    def batch_size(self, backend: str | None = None) -> int:
        """M, the colours per policy call on ``backend`` (default: JAX's default backend)."""
        m = auto_batch(backend) if self.num_candidates == "auto" else self.num_candidates
        return min(m, self.max_candidates)


_DEFAULT_PROBE = ProbeConfig()


def draw_colours(key: jax.Array, num: int, config: RecolorConfig) -> jax.Array:
    """uint8[num, 3] neutral colours: a base grey level plus a per-channel jitter."""
    k_base, k_jitter = jax.random.split(key)
    lo, hi = config.base_range
    base = jax.random.randint(k_base, (num, 1), lo, hi + 1)
    jitter = jax.random.randint(k_jitter, (num, 3), -config.jitter, config.jitter + 1)
    return jnp.clip(base + jitter, 0, 255).astype(jnp.uint8)


def candidate_keys(key: jax.Array, start, num: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(colour, noise, policy) keys [num] of candidates start .. start + num - 1."""
    idx = jnp.asarray(start, jnp.int32) + jnp.arange(num, dtype=jnp.int32)
    ks = jax.vmap(lambda g: jax.random.split(jax.random.fold_in(key, g), 3))(idx)  # [num, 3]
    return ks[:, 0], ks[:, 1], ks[:, 2]


def candidate_colours(k_colour: jax.Array, config: RecolorConfig) -> jax.Array:
    """uint8[M, 3]: one neutral colour per candidate key."""
    return jax.vmap(lambda k: draw_colours(k, 1, config)[0])(k_colour)


def candidate_deltas(actions, probe: ProbeConfig) -> jax.Array:
    """f32[M]: Eq. 1 between each candidate's recoloured and noised rows, [M, 2, K, T, A];
    minus that to a third row, the recoloured frame again (no shared noise), if given."""
    m, n = actions.shape[:2]
    flat = trim_horizon(actions.reshape(n * m, *actions.shape[2:]), probe)
    rows, w = flat.reshape(m, n, *flat.shape[1:]), jnp.asarray(probe.weights, jnp.float32)
    deltas = paired_deltas(rows[:, 0], rows[:, 1], w)
    return deltas if n == 2 else deltas - paired_deltas(rows[:, 0], rows[:, 2], w)


def _candidates(key, start, image, mask, shade, size: int, recolor: RecolorConfig, noise_std):
    k_colour, k_noise, k_policy = candidate_keys(key, start, size)
    colours = candidate_colours(k_colour, recolor)  # [M, 3]
    pairs = candidate_batch(k_noise, image, mask, colours, noise_std, shade)  # [M, 2, H, W, 3]
    return colours, pairs, k_policy


def colour_round(
    fn,
    params,
    key,
    start,
    image,
    mask,
    shade,
    *,
    size: int,
    recolor: RecolorConfig,
    probe: ProbeConfig,
):
    """Candidates start .. start + size - 1 of one search: (colours uint8[M, 3], Deltas
    f32[M]). The candidates are painted in one small program, then ``pair_deltas`` runs the
    policy on their 2 M rows (each candidate's policy key), so a candidate's Delta does not
    depend on ``size`` or ``start``'s batch. ``start`` is traced."""
    colours, pairs, k_policy = _candidates_jit(
        key, start, image, mask, shade, size, recolor, probe.noise_std
    )
    return colours, pair_deltas(fn, params, k_policy, pairs, probe=probe)


_candidates_jit = jax.jit(_candidates, static_argnums=(5, 6, 7))
_shade_jit = xla.jit(shade_of, static_argnums=(2,))


def _host_round(policy, instruction, s: _Search, start: int, size, recolor, probe):
    """One round of search ``s`` on a host policy: one call (2 or 3 rows per colour)."""
    colours, pairs, k_policy = _candidates_jit(
        s.key, np.int32(start), s.image, s.mask, s.shade, size, recolor, probe.noise_std
    )
    pairs = np.asarray(pairs)  # [M, 2, H, W, 3]; without shared noise a third row: the floor
    rows = pairs if policy.shared_noise else np.concatenate([pairs, pairs[:, :1]], 1)
    images = rows.reshape(-1, *s.image.shape)
    actions = np.asarray(policy.sample_actions(k_policy[0], images, instruction, probe.num_samples))
    name = f"{type(policy).__name__}.sample_actions"
    check_actions(actions.shape, len(images), probe.num_samples, name)
    actions = jnp.asarray(actions, jnp.float32).reshape(rows.shape[:2] + actions.shape[1:])
    return colours, candidate_deltas(actions, probe)


def program_configs(recolor: RecolorConfig, probe: ProbeConfig):
    """(recolor, probe) as the search's jitted programs read them: the colours' range and
    jitter; K, the noise, Eq. 1's weights and horizon. Every other field is left at its
    default, so searches whose configs differ only elsewhere (the shading mode, the failure
    rule, the probe's group rows or background perturbation) share one compiled program."""
    return (
        RecolorConfig(base_range=recolor.base_range, jitter=recolor.jitter),
        ProbeConfig(
            num_samples=probe.num_samples,
            weights=probe.weights,
            noise_std=probe.noise_std,
            horizon=probe.horizon,
        ),
    )


@functools.partial(jax.jit, static_argnames=("size", "recolor", "noise_std"))
def _candidates_of_searches(keys, starts, images, masks, shades, *, size, recolor, noise_std):
    """``_candidates`` of J searches: colours uint8[J, M, 3], pairs uint8[J, M, 2, H, W, 3],
    policy keys [J, M]."""

    def one(key, start, image, mask, shade):
        return _candidates(key, start, image, mask, shade, size, recolor, noise_std)

    return jax.vmap(one)(keys, starts, images, masks, shades)


@functools.partial(xla.jit, static_argnames=("fn", "probe"))
def pair_deltas(fn, params, keys, pairs, *, probe: ProbeConfig):
    """f32[P]: Eq. 1 between the two images of each pair (uint8[P, 2, H, W, 3]), pair p's
    policy key ``keys[p]``. The policy's part of a batched round: it does not depend on how
    the pairs were painted (flat or shaded), so every search family shares its compile."""
    actions = jax.vmap(fn, in_axes=(None, 0, 0))(params, keys, pairs)  # [P, 2, K, T, A]
    check_actions(actions.shape[1:], 2, probe.num_samples, "the pure sampler")
    return candidate_deltas(actions, probe)


def colour_rounds(
    fn,
    params,
    keys,
    starts,
    images,
    masks,
    shades,
    *,
    size: int,
    recolor: RecolorConfig,
    probe: ProbeConfig,
):
    """``colour_round`` for J searches at once (keys [J], starts [J], images [J, H, W, 3],
    masks [J, H, W], shades [J, H, W] or None): (colours uint8[J, M, 3], Deltas f32[J, M]).
    The candidates are painted in one small program, then the policy sees all 2 J M rows in
    one call (``pair_deltas``). Search j's candidates are those of its own ``colour_round``
    (same keys), up to float rounding."""
    colours, pairs, k_policy = _candidates_of_searches(
        keys, starts, images, masks, shades, size=size, recolor=recolor, noise_std=probe.noise_std
    )
    j, m = pairs.shape[:2]
    flat_pairs, flat_keys = pairs.reshape(j * m, *pairs.shape[2:]), k_policy.reshape(j * m)
    return colours, pair_deltas(fn, params, flat_keys, flat_pairs, probe=probe).reshape(j, m)


@dataclasses.dataclass
class _Search:
    """One region's bounded search between rounds (``NeutralRecolor.search_batch``)."""

    key: jax.Array
    image: np.ndarray
    mask: np.ndarray
    tau: float
    shade: Any
    info: dict[str, Any]
    start: int = 0
    best_colour: Any = None
    best_delta: float = np.inf
    result: tuple[np.ndarray, dict[str, Any]] | None = None


class NeutralRecolor(BackgroundEditor):
    """The bounded colour search; ``__call__`` returns (image, info), ``search_batch`` runs
    several regions' searches together (one policy call per round for all of them).

    ``info`` (JSON-serialisable) holds: outcome ("passed", "kept_best", "left_unedited",
    "empty_mask"), edited, colour, delta, rounds (policy calls of M colours), candidates
    (colours evaluated), policy_calls, candidates_per_call (M), why.
    """

    def __init__(self, config: RecolorConfig = RecolorConfig()):
        self.config = config

    def fill(self, image: np.ndarray, mask: np.ndarray, colour, *, shading=None) -> np.ndarray:
        """Paints a colour found earlier (3 ints) into a new frame (uint8[H, W, 3]) in
        ``mask`` (bool[H, W]), as the search painted it: with this search's own shading
        (``shading`` is not used)."""
        del shading
        return fill_colour(image, mask, colour, self.config.shading)

    def batch_key(self) -> RecolorConfig:
        """Searches with equal settings share one ``search_batch`` call."""
        return self.config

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
        """One region's search: ``search_batch`` of one (see the class docstring)."""
        return self.search_batch([key], policy, [image], [mask], instruction, [tau], probe)[0]

    def search_batch(
        self, keys, policy: Policy, images, masks, instruction: str, taus, probe=_DEFAULT_PROBE
    ) -> list[tuple[np.ndarray, dict[str, Any]]]:
        """The searches of J regions (one per key, image, mask and tau) with one policy and
        instruction: round r evaluates the r-th M colours of every search still running in
        ONE policy call (padded to ``config.search_buckets``); one search alone runs
        ``colour_round``. Each result is what ``__call__`` gives for that region alone, up to
        float rounding of the batched call (about 1e-6 on a Delta)."""
        m, total = self.config.batch_size(), self.config.max_candidates
        searches = [self._begin(*job, m) for job in zip(keys, images, masks, taus, strict=True)]
        sampler = policy.pure_sampler(instruction, probe.num_samples)
        cfg, probe = program_configs(self.config, probe)
        for start in range(0, total, m):
            running = [s for s in searches if s.result is None]
            if not running:
                break
            size = min(m, total - start)
            rounds = self._round(policy, sampler, instruction, running, start, size, cfg, probe)
            for s, (colours, deltas) in zip(running, rounds, strict=True):
                self._update(s, np.asarray(colours), np.asarray(deltas, np.float64), size)
        return [s.result or self._no_colour_passed(s) for s in searches]

    def _round(self, policy, sampler, instruction, running, start, size, recolor, probe):
        """Round ``start`` of the running searches: [(colours, Deltas)] per search; one
        policy call for all of them (a pure sampler), else one host call per search."""
        if sampler is not None and len(running) > 1:
            return self._batched_round(sampler, running, start, size, recolor, probe)
        if sampler is not None:
            s = running[0]
            inputs = jax.device_put((np.int32(start), s.image, s.mask))  # explicitly
            out = colour_round(
                sampler.fn,
                sampler.params,
                s.key,
                *inputs,
                s.shade,
                size=size,
                recolor=recolor,
                probe=probe,
            )
            return [jax.device_get(out)]
        return [_host_round(policy, instruction, s, start, size, recolor, probe) for s in running]

    def _begin(self, key, image, mask, tau, m: int) -> _Search:
        image = np.asarray(check_images(image, name="image", batched=False))
        mask = check_mask(mask, image.shape)
        info: dict[str, Any] = {
            "colour": None,
            "delta": None,
            "rounds": 0,
            "candidates": 0,
            "policy_calls": 0,
            "candidates_per_call": m,
        }
        shading = self.config.shading
        shade = None
        if shading != "flat" and mask.any():
            shade = _shade_jit(*jax.device_put((image, mask)), shading)  # stays on the device
        s = _Search(key, image, mask, float(tau), shade, info)
        if not mask.any():
            s.result = image.copy(), _outcome(info, "empty_mask", False, "mask is empty")
        return s

    def _batched_round(self, sampler, running: list[_Search], start, size, recolor, probe):
        """One round of every running search in one call: [(colours, Deltas)] per search."""
        j = len(running)
        n = next((b for b in self.config.search_buckets if b >= j), j)
        pad = running + [running[0]] * (n - j)  # padding rows repeat search 0; dropped
        shades = None if pad[0].shade is None else jnp.stack([s.shade for s in pad])
        starts = np.full(n, start, np.int32)
        images, masks = np.stack([s.image for s in pad]), np.stack([s.mask for s in pad])
        # the frames and masks cross explicitly, the results back
        inputs = jax.device_put((starts, images, masks))
        keys = jnp.stack([s.key for s in pad])
        out = colour_rounds(
            sampler.fn,
            sampler.params,
            keys,
            *inputs,
            shades,
            size=size,
            recolor=recolor,
            probe=probe,
        )
        colours, deltas = jax.device_get(out)
        return [(colours[i], deltas[i]) for i in range(j)]

    def _update(self, s: _Search, colours, deltas, size: int) -> None:
        """Takes the first passing colour of a round, else remembers the best one."""
        info = s.info
        info["rounds"] += 1
        info["policy_calls"] += 1
        info["candidates"] += size
        finite = np.isfinite(deltas)
        passing = np.flatnonzero(finite & (deltas < s.tau))
        if passing.size:
            j = int(passing[0])
            info.update(colour=colours[j].tolist(), delta=float(deltas[j]))
            why = f"colour {colours[j].tolist()} has Delta {deltas[j]:.3g} < tau {s.tau:g}"
            why += f" (candidate {s.start + j + 1}, round {info['rounds']})"
            s.result = self.fill(s.image, s.mask, colours[j]), _outcome(info, "passed", True, why)
        elif finite.any() and deltas[finite].min() < s.best_delta:
            j = int(np.flatnonzero(finite)[np.argmin(deltas[finite])])
            s.best_colour, s.best_delta = colours[j], float(deltas[j])
        s.start += size

    def _no_colour_passed(self, s: _Search):
        """(image, info) after the budget ran out: the best colour kept, or none painted."""
        info, tau, best_colour, best_delta = s.info, s.tau, s.best_colour, s.best_delta
        tried = (
            f"no colour of {info['candidates']} tried in {info['rounds']} rounds "
            f"reached Delta < tau {tau:g}"
        )
        if self.config.on_failure == "keep_best" and best_colour is not None:
            info.update(colour=best_colour.tolist(), delta=best_delta)
            why = f"{tried}; kept the best, {best_colour.tolist()} with Delta {best_delta:.3g}"
            return self.fill(s.image, s.mask, best_colour), _outcome(info, "kept_best", True, why)
        if best_colour is None:
            tried += " (the policy returned non-finite actions for every candidate)"
        return s.image.copy(), _outcome(info, "left_unedited", False, f"{tried}; left unedited")


def _outcome(info: dict[str, Any], outcome: str, edited: bool, why: str) -> dict[str, Any]:
    return {**info, "outcome": outcome, "edited": edited, "why": why}


def neutral_search(**kwargs) -> NeutralRecolor:
    """The "neutral_search" editor: ``NeutralRecolor`` of ``RecolorConfig`` fields."""
    return NeutralRecolor(RecolorConfig(**kwargs))
