"""The kitchenette's reference views: a clean workspace from ANOTHER scene.

    reference(index=0)                        an ``align.Reference`` at 64 px
    reference(index=0, light=(0.9, 1.0, 1.0, 1.0, 0.3), shift_px=(3, -2))
    save_reference(path, reference(...))      a file the "reference" editors read

The reference editor (``editors.reference``) fills a region from a view of the workspace
taken before the change. The trial's own scene without the distraction would be the oracle
(``oracle_edit``); a fair reference is a different scene: by default episode ``index`` of
the TRAINING split, in the nominal look with no clutter (``protocol.sample_scene``'s
"nominal"), with its own lighting, texture seed and camera noise, its task object and goal
where that episode put them, and the gripper at its start. Those, and everything that is
not a background surface, are the reference's ``occluded`` pixels (never copied: the
fallback editor fills them).

``light`` replaces the scene's lighting (brightness, tint r, g, b, light azimuth, texture
seed: ``env.State.light``) for a reference taken under another light; ``shift_px`` moves
the image (dx, dy pixels) as a camera moved by a few pixels would (the renderer's camera is
fixed, so the move is a translation of the image; the pixels it brings in from outside are
occluded).

``REFERENCE_FILE`` is the committed reference of kitchenette v4's table
(``config.references`` of ``eval_config.get_config("v4")``): ``reference(0)`` (training
episode 0, task 0, nominal, no clutter, 64 px) as ``save_reference`` writes it (image,
occluded, name; about 12 KB), re-made by ``python -m byovla_jax.kitchenette.reference``
(``write_reference_file``); a test checks that it equals what this code makes.
"""

from __future__ import annotations

import pathlib

import cv2
import jax.numpy as jnp
import numpy as np

from byovla_jax.editors.align import Reference, save_reference
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import protocol, render, trials

__all__ = [
    "REFERENCE_FILE",
    "reference",
    "reference_state",
    "save_reference",
    "write_reference_file",
]

REFERENCE_FILE = pathlib.Path(__file__).resolve().parent / "assets" / "reference_train0.npz"


def reference_state(index: int = 0, split: str = "train", task: int | None = None):
    """The state at reset of a clean scene: episode ``index`` of ``split`` (run 0) in the
    nominal look with no clutter; ``task`` None: the trial's (``index % 2``)."""
    seed = protocol.episode_seed(split, index)
    return trials.root_state(seed, trials.trial_task(index) if task is None else task, "nominal")


def _shifted(image: np.ndarray, occluded: np.ndarray, dx: float, dy: float):
    h, w = occluded.shape
    m = np.float32([[1, 0, dx], [0, 1, dy]])
    out = cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    seen = cv2.warpAffine((~occluded).astype(np.uint8), m, (w, h), flags=cv2.INTER_NEAREST)
    return out, ~seen.astype(bool)


def reference(
    index: int = 0,
    *,
    split: str = "train",
    task: int | None = None,
    size: int = render.DEFAULT_SIZE,
    light=None,
    shift_px: tuple[float, float] = (0.0, 0.0),
) -> Reference:
    """The reference view of ``reference_state(index, split, task)`` at ``size`` px.

    Args:
      index, split, task: the clean scene (``reference_state``).
      size: the frame side in pixels (the evaluation's 64).
      light: None (the scene's own lighting) or 6 floats replacing ``env.State.light``.
      shift_px: (dx, dy) pixels the view is moved by (a camera moved a little).
    """
    state = reference_state(index, split, task)
    if light is not None:
        state = state._replace(light=jnp.asarray(light, jnp.float32))
    image, labels = map(np.asarray, render.render_with_labels(state, size))
    occluded = labels >= cat.NUM_BACKGROUNDS  # the task pair and the gripper
    if any(shift_px):
        image, occluded = _shifted(image, occluded, *map(float, shift_px))
    name = f"{split} {index} (nominal, no clutter)"
    if light is not None or any(shift_px):
        name += f", light {list(np.round(np.asarray(light), 3)) if light is not None else 'own'}"
        name += f", shift {tuple(shift_px)} px"
    return Reference(image, occluded, name)


def write_reference_file(path=REFERENCE_FILE) -> pathlib.Path:
    """Writes ``reference(0)`` (the committed ``REFERENCE_FILE``) to ``path``; returns it."""
    return save_reference(path, reference(0))


if __name__ == "__main__":
    print(f"wrote {write_reference_file()}")
