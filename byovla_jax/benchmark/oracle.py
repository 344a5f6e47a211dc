"""The oracle's parts, registered like any other: "oracle" in each part registry.

    LOCALIZERS.create("oracle", miss_prob=0.1)        # the true regions the frame carries
    OBJECT_EDITORS.create("oracle")                   # a re-render without the masked objects
    BACKGROUND_EDITORS.create("oracle")               # a re-render with the surface nominal

A simulator's frame carries its oracle (``types.frame_info(frame)["oracle"]``, a
``FrameOracle``: the kitchenette's is ``kitchenette.truth.ORACLE``), which builds the
simulator's own parts from the same keyword options. These generic parts only hold the
options and hand every frame to the oracle its frame carries, so the registries (in the
library's low layers) never name a simulator, and a second simulator's frames bring their
own oracle. Each part sets ``needs_frame_info = True``: it reads what the frame carries (a
simulator's state and true regions), so it cannot run on frames that arrive over the
network (serving refuses such parts by that attribute).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from byovla_jax.editors.base import BackgroundEditor, ObjectEditor
from byovla_jax.localize.base import Localizer
from byovla_jax.types import Region, frame_info


@runtime_checkable
class FrameOracle(Protocol):
    """What a simulator's frames carry under ``"oracle"``: its oracle parts by kind, each
    built from keyword options (as the registries build parts)."""

    def localizer(self, **options) -> Any:
        """A localizer over the simulator's truth: ``localize(frame, instruction) ->
        list[Region]`` (true names and masks of the task-irrelevant regions) and ``reset``."""
        ...

    def object_editor(self, **options) -> Any:
        """An object editor: ``(frame uint8[H, W, 3], mask bool[H, W]) -> frame`` re-rendered
        without the objects the mask covers."""
        ...

    def background_editor(self, **options) -> Any:
        """A background editor (``(key, policy, frame, mask, instruction, *, tau, probe) ->
        (frame, info)`` and ``fill(frame, mask)``): the masked surface re-rendered nominal."""
        ...


def frame_oracle(image) -> FrameOracle:
    """The oracle a frame carries; ValueError for a frame that carries none."""
    oracle = frame_info(image).get("oracle")
    if oracle is None:
        raise ValueError(
            "the oracle reads the simulator truth the frame carries, and this frame carries "
            "none: give it a frame rendered by a simulator (e.g. kitchenette.truth.frame)"
        )
    return oracle


class _OracleSide:
    """A part built lazily by the oracle of the first frame it is given (then kept)."""

    needs_frame_info = True
    _kind = ""

    def __init__(self, **options):
        self.options = options
        self._part = None

    def bind(self, oracle: FrameOracle):
        """Builds the part from ``oracle`` now (once; later frames use it), e.g. to check
        the options against a simulator before its first frame. Returns the built part."""
        if self._part is None:
            self._part = getattr(oracle, self._kind)(**self.options)
            self._bound()
        return self._part

    def _bound(self) -> None:
        """Called once the part is built (the localizer replays its resets)."""

    def _built(self, image):
        return self._part if self._part is not None else self.bind(frame_oracle(image))


class OracleLocalizer(_OracleSide, Localizer):
    """The localizer "oracle": the regions the frame's simulator knows are task-irrelevant.

    ``options`` are the simulator oracle's (the kitchenette's: ``OracleConfig``'s fields).
    ``reset()`` before the first frame is replayed on the simulator's localizer when the
    first frame builds it, so the episodes count as if it had existed from the start.
    """

    _kind = "localizer"

    def __init__(self, **options):
        super().__init__(**options)
        self._resets = 0

    def _bound(self) -> None:
        for _ in range(self._resets):
            self._part.reset()

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The simulator oracle's regions of ``image`` (a frame carrying its truth)."""
        return self._built(image).localize(image, instruction)

    def reset(self) -> None:
        """Starts an episode (the simulator's localizer draws its per-episode misses)."""
        if self._part is None:
            self._resets += 1
        else:
            self._part.reset()


class OracleObjectEditor(_OracleSide, ObjectEditor):
    """The object editor "oracle": the frame re-rendered without the masked objects."""

    _kind = "object_editor"

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """uint8[H, W, 3]: ``image`` without the objects ``mask`` (bool[H, W]) covers."""
        return self._built(image)(image, mask)


class OracleBackgroundEditor(_OracleSide, BackgroundEditor):
    """The background editor "oracle": the masked surface re-rendered in its nominal look
    (no search: the key, the policy and tau are not used)."""

    _kind = "background_editor"

    def __call__(self, key, policy, image, mask, instruction: str, *, tau: float, probe=None):
        """(the frame with the surface under ``mask`` nominal, info) (see the simulator's)."""
        return self._built(image)(key, policy, image, mask, instruction, tau=tau, probe=probe)

    def fill(self, image: np.ndarray, mask: np.ndarray, colour=None, *, shading=None) -> np.ndarray:
        """Between probes: the surface re-rendered nominal on this frame (``shading`` is not
        used)."""
        del shading
        return self._built(image).fill(image, mask, colour)
