"""``Byovla``: Algorithm 1 around a policy, one episode at a time (a stateful facade).

Per frame (``algorithm`` is the step itself, for many episodes at once):

    localizer.localize(image)                 -> regions (task-irrelevant; names + masks)
    selector(key, policy, image, regions)     -> which regions to edit   [probe frames only]
        "probe": the visual sensitivity probe, Delta >= tau             (BYOVLA)
        "all":   every irrelevant region                                 (BYOVLA\\Sens)
    object_editor(image, union of selected object masks)                 (inpainting)
    background_editor(key, policy, image, mask, tau=...)                 (neutral colour search)
    policy.sample_actions(edited image)

A ``Byovla`` holds one episode's parts (``episode.Parts``) and its state
(``episode.EpisodeState``); ``edit`` and ``act`` run the core's batched step on that one
episode and keep the new state; ``reset`` starts a new episode. ``edit_batch`` and
``act_batch`` step many ``Byovla`` episodes together (one core call). The selectors and
their registry ``SELECTORS`` are in ``selectors.py``; the settings, ``ByovlaConfig``, in
``config.py`` (re-exported here).

The probe runs on the first frame of an episode (``probe_every=None``) or every N frames.
Between probes the decisions are cached by region name (and kind) and re-applied to each new
frame with that frame's masks from the localizer: selected objects are inpainted again,
selected backgrounds are painted the colour found at the probe. A region that was not
present at the last probe is left alone until the next one. Several regions with the same
name get unique names in order of appearance ("cup", "cup#2").

Editors see the frame as the caller passed it: the object editor gets it (an ``AnnotatedFrame``
keeps what it carries, e.g. a simulator's state), and each background editor gets what the
stage before returned, uncopied (``np.asanyarray``), so an editor may hand on a frame that
carries its own edit. The frame returned by ``edit`` is a plain ``np.ndarray``.

Safe fallback: invalid input (not a uint8 [H, W, 3] image, an empty instruction) raises
ValueError. A failure inside a stage (localizer, probe, editor) or a non-finite Delta does
not stop the robot: the affected regions stay unedited, the report says why, and
``report.fallback`` names the first stage that failed (``fallback_on_error=False``
re-raises instead).

Keys: ``edit`` splits its key into ``k_select`` (probe) and ``k_background`` (colour
search, one ``fold_in`` per region); ``act`` splits into ``k_edit`` and ``k_act``. With
``fold_in_step=True`` the key is first folded with the frame index, so a caller may pass
one episode key for every frame.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from byovla_jax import algorithm
from byovla_jax.config import ByovlaConfig, for_policy
from byovla_jax.editors.base import BackgroundEditor
from byovla_jax.episode import EpisodeState, ObjectEditorLike, Parts, make_parts
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.selection import Selector
from byovla_jax.selectors import SELECTORS
from byovla_jax.types import ProbeReport
from byovla_jax.validate import check_images, check_instruction

__all__ = ["SELECTORS", "Byovla", "ByovlaConfig", "act_batch", "edit_batch", "for_policy"]

_DEFAULT_CONFIG = ByovlaConfig()


class Byovla:
    """Algorithm 1 around ``policy`` for one episode at a time; see the module docstring.

    Args:
      policy: the VLA (any ``Policy``).
      localizer: finds task-irrelevant regions per frame.
      config: ``ByovlaConfig``: thresholds, the probe, and the selector and editors by name;
        for a deterministic policy the probe draws K = 1 sample.
      selector: a ready-made ``Selector`` instead of ``config.selector``.
      object_editor: a ready-made ``ObjectEditor`` (or any callable ``(image, mask) ->
        image``) instead of ``config.object_editor``.
      background_editor: a ready-made ``BackgroundEditor`` instead of
        ``config.background_editor``.
    """

    def __init__(
        self,
        policy: Policy,
        localizer: Localizer,
        config: ByovlaConfig = _DEFAULT_CONFIG,
        *,
        selector: Selector | None = None,
        object_editor: ObjectEditorLike | None = None,
        background_editor: BackgroundEditor | None = None,
    ):
        self._parts = make_parts(
            policy,
            localizer,
            config,
            selector=selector,
            object_editor=object_editor,
            background_editor=background_editor,
        )
        self.reset()

    @property
    def parts(self) -> Parts:
        """The episode's parts (policy, localizer, selector, editors, config)."""
        return self._parts

    @property
    def state(self) -> EpisodeState:
        """The episode's state after the last frame (read-only; frozen)."""
        return self._state

    @property
    def step(self) -> int:
        """The index of the next frame of the episode (0 after ``reset``)."""
        return self._state.step

    @property
    def policy(self) -> Policy:
        """The wrapped VLA."""
        return self._parts.policy

    @property
    def localizer(self) -> Localizer:
        """The episode's localizer."""
        return self._parts.localizer

    @property
    def config(self) -> ByovlaConfig:
        """The settings (``for_policy`` applied)."""
        return self._parts.config

    @property
    def selector(self) -> Selector:
        """The selector of probe frames."""
        return self._parts.selector

    @property
    def object_editor(self) -> ObjectEditorLike:
        """The object editor."""
        return self._parts.object_editor

    @property
    def background_editor(self) -> BackgroundEditor:
        """The background editor."""
        return self._parts.background_editor

    @property
    def deterministic(self) -> bool:
        """Whether the wrapped policy ignores its key (then the probe draws K = 1)."""
        return self._parts.policy.deterministic

    def reset(self) -> None:
        """Starts a new episode: a fresh state; the localizer and the policy reset."""
        self._state = EpisodeState()
        self._parts.reset()

    def edit(self, key: jax.Array, image, instruction: str) -> tuple[np.ndarray, ProbeReport]:
        """rho(o_t): the edited frame (uint8[H, W, 3]) and the report of this frame (advances
        the frame index); the one-episode case of ``algorithm.edit``."""
        check_images(image, name="image", batched=False)
        check_instruction(instruction)
        return edit_batch([self], [key], [image], [instruction])[0]

    def act(
        self, key: jax.Array, image, instruction: str, num_samples: int = 1
    ) -> tuple[np.ndarray, np.ndarray, ProbeReport]:
        """Edits the frame, then samples f32[K, T, A] actions from the policy on the edit; the
        one-episode case of ``algorithm.act``."""
        check_images(image, name="image", batched=False)
        check_instruction(instruction)
        return act_batch([self], [key], [image], [instruction], num_samples)[0]


def _distinct(wrappers: Sequence[Byovla]) -> None:
    if len({id(w) for w in wrappers}) != len(wrappers):
        raise ValueError("an episode appears twice in one step: each needs its own Byovla")


def edit_batch(
    wrappers: Sequence[Byovla],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
) -> list[tuple[np.ndarray, ProbeReport]]:
    """rho(o_t) of every episode (one ``Byovla`` each): (edited frame, report) each, in one
    ``algorithm.edit``; advances their states."""
    _distinct(wrappers)
    states, out = algorithm.edit(
        [w.parts for w in wrappers], [w.state for w in wrappers], keys, frames, instructions
    )
    for w, s in zip(wrappers, states, strict=True):
        w._state = s
    return out


def act_batch(
    wrappers: Sequence[Byovla],
    keys: Sequence[jax.Array],
    frames: Sequence[np.ndarray],
    instructions: Sequence[str],
    num_samples: int = 1,
) -> list[tuple[np.ndarray, np.ndarray, ProbeReport]]:
    """Every episode's step (one ``Byovla`` each): (actions f32[K, T, A], edited frame,
    report) each, in one ``algorithm.act``; advances their states. Episode b's key is
    split into its edit and act keys as ``Byovla.act`` does."""
    _distinct(wrappers)
    states, out = algorithm.act(
        [w.parts for w in wrappers],
        [w.state for w in wrappers],
        keys,
        frames,
        instructions,
        num_samples,
    )
    for w, s in zip(wrappers, states, strict=True):
        w._state = s
    return out
