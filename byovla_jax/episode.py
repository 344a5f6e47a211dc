"""What Algorithm 1 keeps per episode: its parts (``Parts``) and its state (``EpisodeState``).

    Parts          the policy, localizer, selector, object editor, background editor and
                   config of one episode (``make_parts`` builds them from a config)
    EpisodeState   frozen: the frame index, the decisions of the last probe by (name, kind)
                   with the step and the colour found, the step of the last probe, the
                   last frame's report (and, compositing, the last probe's edit)
    Decision       one region's decision at a probe

The step core (``algorithm``) takes both and returns new states; it never changes the
state it is given. The parts may keep state of their own (a localizer's names for the
episode, a policy's frame history): ``Parts.reset`` clears it at an episode's start.
"""

from __future__ import annotations

import dataclasses
import types
from collections.abc import Callable, Mapping

import numpy as np

from byovla_jax.config import ByovlaConfig, for_policy
from byovla_jax.editors.base import OBJECT_EDITORS, BackgroundEditor, ObjectEditor
from byovla_jax.editors.recolor import BACKGROUND_EDITORS
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.selection import Selector
from byovla_jax.selectors import make_selector
from byovla_jax.types import ProbeReport, RegionResult

ObjectEditorLike = ObjectEditor | Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclasses.dataclass(frozen=True)
class Decision:
    """One region's decision at a probe, re-applied until the next one.

    Attributes:
      result: the selector's ``RegionResult`` as decided at the probe.
      step: the frame index of the probe.
      colour: the background colour the editor reported (3 ints), or None.
    """

    result: RegionResult
    step: int
    colour: list[int] | None = None


@dataclasses.dataclass(frozen=True, eq=False)
class EpisodeState:
    """One episode's state between frames (frozen; a step returns a new one).

    Attributes:
      step: the index of the episode's next frame (0 at its start).
      decisions: the last probe's ``Decision`` per region, keyed by (name, kind); read-only.
      probed_at: the frame index of the last probe, None before the first.
      report: the last frame's ``ProbeReport`` (None at the start).
      clean: with ``ByovlaConfig.composite``, the last probe frame's edit (uint8[H, W, 3]),
        composited into the frames until the next probe; None otherwise.
    """

    step: int = 0
    decisions: Mapping[tuple[str, str], Decision] = dataclasses.field(
        default_factory=lambda: types.MappingProxyType({})
    )
    probed_at: int | None = None
    report: ProbeReport | None = None
    clean: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "decisions", types.MappingProxyType(dict(self.decisions)))

    def probe_due(self, config: ByovlaConfig) -> bool:
        """Whether the next frame is a probe frame: the first, or ``probe_every`` frames on."""
        if self.probed_at is None:
            return True
        every = config.probe_every
        return every is not None and self.step - self.probed_at >= every


@dataclasses.dataclass(frozen=True, eq=False)
class Parts:
    """The parts of one episode of Algorithm 1 (``make_parts`` builds and checks them).

    Attributes:
      policy: the VLA.
      localizer: finds the frame's task-irrelevant regions.
      selector: decides which to edit on a probe frame.
      object_editor: removes the selected objects (one call, the union of their masks).
      background_editor: edits the selected backgrounds (a search on a probe frame, the
        colour found re-painted between probes).
      config: the thresholds, the probe and its schedule (``for_policy`` applied).
    """

    policy: Policy
    localizer: Localizer
    selector: Selector
    object_editor: ObjectEditorLike
    background_editor: BackgroundEditor
    config: ByovlaConfig

    def reset(self) -> None:
        """The start of an episode: resets the localizer and the policy."""
        self.localizer.reset()
        self.policy.reset()


def make_parts(
    policy: Policy,
    localizer: Localizer,
    config: ByovlaConfig,
    *,
    selector: Selector | None = None,
    object_editor: ObjectEditorLike | None = None,
    background_editor: BackgroundEditor | None = None,
) -> Parts:
    """The ``Parts`` of an episode: the parts ``config`` names (built here, so a bad option
    fails now, not at the first probe), or the ready-made ones given; for a deterministic
    policy the probe draws K = 1 sample (``for_policy``). ValueError on a wrong type."""
    if not isinstance(policy, Policy):
        raise ValueError(f"policy must be a Policy, got {type(policy).__name__}")
    if not isinstance(config, ByovlaConfig):
        raise ValueError(
            f"config must be a ByovlaConfig, got {type(config).__name__} (editors are "
            "named in the config, or passed as object_editor= / background_editor=)"
        )
    config = for_policy(config, policy)
    if object_editor is None:
        object_editor = config.object_editor.create(OBJECT_EDITORS)
    if background_editor is None:
        background_editor = config.background_editor.create(BACKGROUND_EDITORS)
    if not isinstance(background_editor, BackgroundEditor):
        raise ValueError(
            f"background_editor must be an editors.base.BackgroundEditor, got "
            f"{type(background_editor).__name__} (FunctionBackgroundEditor wraps a function)"
        )
    if selector is None:
        selector = make_selector(config.selector)
    if not isinstance(selector, Selector):
        raise ValueError(
            f"selector must be a selection.Selector, got {type(selector).__name__} "
            "(FunctionSelector wraps a function)"
        )
    return Parts(policy, localizer, selector, object_editor, background_editor, config)
