"""What a kitchenette frame carries: its state, its label map and the kitchenette's oracle.

    frame = truth.frame(state, 64)                 # one unbatched state's camera image
    frames = truth.frames(states, images, labels)  # a rendered batch, one frame per state
    frame_info(frame)  # {"state": host State, "labels": int[H, W], "oracle": ORACLE}

``ORACLE`` is the kitchenette's ``benchmark.oracle.FrameOracle``: the registered oracle
parts ("oracle" in ``LOCALIZERS``, ``OBJECT_EDITORS``, ``BACKGROUND_EDITORS``) find it on
the frame and build from it the kitchenette's own (``oracle.OracleLocalizer``,
``oracle_edit.OracleObjectEditor``, ``oracle_edit.OracleSurfaceEditor``), which read the
state and label map the frame carries.
"""

from __future__ import annotations

import jax
import numpy as np

from byovla_jax.kitchenette import env, oracle, oracle_edit, render
from byovla_jax.types import AnnotatedFrame, annotate


class KitchenetteOracle:
    """The kitchenette's oracle parts by kind, from keyword options (a ``FrameOracle``)."""

    def localizer(self, **options) -> oracle.OracleLocalizer:
        """The oracle localizer (``options``: ``OracleConfig``'s fields)."""
        return oracle.OracleLocalizer(**options)

    def object_editor(self, **options) -> oracle_edit.OracleObjectEditor:
        """The oracle object editor (it takes no options)."""
        _no_options("object editor", options)
        return oracle_edit.OracleObjectEditor()

    def background_editor(self, **options) -> oracle_edit.OracleSurfaceEditor:
        """The oracle surface editor (it takes no options)."""
        _no_options("background editor", options)
        return oracle_edit.OracleSurfaceEditor()


def _no_options(what: str, options: dict) -> None:
    if options:
        raise ValueError(f"the kitchenette's oracle {what} takes no options, got {options}")


ORACLE = KitchenetteOracle()


def frame(state: env.State, size: int = render.DEFAULT_SIZE) -> AnnotatedFrame:
    """The camera image of one unbatched state, carrying that state, its label map and the
    kitchenette's oracle (``frame_info(f)["state"]``, ``["labels"]``, ``["oracle"]``)."""
    image, label_map = render.render_with_labels(state, size)
    host = jax.device_get(state)
    return annotate(np.asarray(image), state=host, labels=np.asarray(label_map), oracle=ORACLE)


def frames(states: env.State, images, label_maps) -> list[AnnotatedFrame]:
    """The frames of a batch already rendered (images uint8[B, H, W, 3], label maps
    int[B, H, W] of ``states``, a State of [B] arrays), each carrying its own state."""
    host = jax.device_get(states)
    images, label_maps = np.asarray(images), np.asarray(label_maps)
    return [
        annotate(images[b], state=render.unbatch(host, b), labels=label_maps[b], oracle=ORACLE)
        for b in range(len(images))
    ]
