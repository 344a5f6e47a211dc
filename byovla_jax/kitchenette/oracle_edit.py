"""The simulator's oracle editor: a frame re-rendered without regions, from its own state.

A counterfactual of a region (``counterfactual``) is the same simulator state without it: an
object's ``present`` flag cleared, or the wall / counter in its nominal look
(``protocol.NOMINAL_WALL``, ``protocol.NOMINAL_COUNTER``). The nominal wall and counter, the
sink and the stove have none. The removal analysis (``removal.py``) measures the policy on
these counterfactuals; the oracle editor applies them, as a perfect editor would:

    OracleObjectEditor()(frame, union_mask)              -> frame without the masked objects
    OracleSurfaceEditor()(key, policy, frame, mask, instruction, tau=..., probe=...)
                                                        -> (frame with the surface nominal, info)

Both read the simulator state and label map the frame carries (``render.frame``,
``types.frame_info(frame)["state"]``; ``Byovla`` hands its editors the frame as the caller
passed it), render the counterfactual state at the frame's size, and paste the new render
into the pixels of the changed regions only (the removed objects' visible pixels, the
surface's pixels): the rest of the frame is the input's, bit for bit. The returned frame
carries the counterfactual state and the updated label map, so the surface editor, run after
the object editor, sees the objects already gone.

Which regions a mask means: an object slot is removed when at least half of its visible
pixels lie in the mask (the oracle localizer's masks are exactly its pixels); the task
object and its goal are never removed. A background mask means the surface that holds most
of its pixels. The surface editor's ``fill`` (what ``Byovla`` calls on the frames between
probes) re-renders the surface nominal on that frame; its ``colour`` argument is not used
(the info's ``colour`` is the nominal surface's base colour, for the report).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.editors.base import BackgroundEditor, ObjectEditor
from byovla_jax.editors.inpaint import check_mask
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render
from byovla_jax.kitchenette.oracle import frame_truth
from byovla_jax.types import annotate, frame_info
from byovla_jax.validate import check_images

NOMINAL = {cat.WALL: protocol.NOMINAL_WALL, cat.COUNTER: protocol.NOMINAL_COUNTER}


def _surface_field(label: int) -> str:
    return "wall_variant" if label == cat.WALL else "counter_variant"


def counterfactual(state: env.State, labels: int | Iterable[int]) -> env.State | None:
    """``state`` without the regions of ``labels``: objects removed, surfaces made nominal.

    None when no region of ``labels`` has a counterfactual (a surface already in its nominal
    look, the sink, the stove, an absent object).
    """
    labels = [labels] if isinstance(labels, (int, np.integer)) else list(labels)
    present, scene, changed = jnp.asarray(state.present), state.scene, False
    for label in labels:
        if label >= cat.NUM_BACKGROUNDS:
            slot = int(label) - cat.NUM_BACKGROUNDS
            changed |= bool(present[slot])
            present = present.at[slot].set(False)
        elif label in NOMINAL and int(getattr(scene, _surface_field(label))) != NOMINAL[label]:
            scene = scene._replace(**{_surface_field(label): jnp.int32(NOMINAL[label])})
            changed = True
    return state._replace(present=present, scene=scene) if changed else None


def _truth(image) -> tuple[env.State, np.ndarray]:
    """The frame's (host) state and its int[H, W] label map (rendered if not carried)."""
    state, labels = frame_truth(image)
    if image.shape[0] != image.shape[1]:
        raise ValueError(f"the simulator renders square frames; this one is {image.shape[:2]}")
    if labels is None:
        labels = np.asarray(render.labels(state, image.shape[0]))
    return state, labels


def _paste(image, labels: np.ndarray, new_state: env.State, changed: np.ndarray):
    """The frame with ``new_state``'s render in the pixels ``changed`` (bool[H, W]), carrying
    ``new_state`` and the updated label map."""
    new_image, new_labels = map(np.asarray, render.render_with_labels(new_state, image.shape[0]))
    out = np.where(changed[..., None], new_image, np.asarray(image))
    out_labels = np.where(changed, new_labels, labels)
    host = jax.device_get(new_state)
    return annotate(out, **{**frame_info(image), "state": host, "labels": out_labels})


def masked_slots(state: env.State, labels: np.ndarray, mask: np.ndarray) -> list[int]:
    """The object slots a mask covers: present, not the task pair, at least half of their
    visible pixels in ``mask``."""
    task = cat.TASKS[int(state.scene.task)]
    out = []
    for slot in np.flatnonzero(np.asarray(state.present)):
        if slot in (task.object_slot, task.goal_slot):
            continue
        visible = labels == cat.NUM_BACKGROUNDS + slot
        if visible.any() and 2 * (visible & mask).sum() >= visible.sum():
            out.append(int(slot))
    return out


class OracleObjectEditor(ObjectEditor):
    """An ``ObjectEditor``: the frame re-rendered without the objects the mask covers."""

    needs_frame_info = True  # reads the simulator state the frame carries (serving refuses it)

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        check_images(image, name="image", batched=False)
        mask = check_mask(mask, image.shape)
        state, labels = _truth(image)
        slots = masked_slots(state, labels, mask)
        if not slots:
            return image.copy()
        removed = [cat.NUM_BACKGROUNDS + s for s in slots]
        return _paste(image, labels, counterfactual(state, removed), np.isin(labels, removed))


class OracleSurfaceEditor(BackgroundEditor):
    """A background editor: the frame with the masked surface re-rendered in its nominal look.

    Same call as the neutral-colour search, ``(key, policy, image, mask, instruction, *, tau,
    probe) -> (image, info)``; the key, the policy and tau are not used (no search). ``info``:
    outcome ("passed": re-rendered, "unchanged": the surface is nominal already or has no
    nominal look, "empty_mask"), edited, colour (the nominal look's base colour, uint8),
    surface, why.
    """

    needs_frame_info = True  # reads the simulator state the frame carries (serving refuses it)

    def __call__(
        self, key, policy, image, mask, instruction: str, *, tau: float, probe: Any = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        del key, policy, instruction, tau, probe  # the oracle needs no search
        return self.edit(image, mask)

    def fill(self, image: np.ndarray, mask: np.ndarray, colour=None, *, shading=None) -> np.ndarray:
        """Between probes: the surface re-rendered nominal on this frame (``colour`` and
        ``shading`` unused)."""
        del colour, shading
        return self.edit(image, mask)[0]

    def edit(self, image: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        """(the frame with the surface under ``mask`` nominal, info)."""
        check_images(image, name="image", batched=False)
        mask = check_mask(mask, image.shape)
        state, labels = _truth(image)
        under = labels[mask]
        under = under[under < cat.NUM_BACKGROUNDS]
        info: dict[str, Any] = {"colour": None, "surface": None}
        if under.size == 0:
            why = "the mask holds no background pixel"
            return image.copy(), {**info, "outcome": "empty_mask", "edited": False, "why": why}
        surface = int(np.bincount(under, minlength=cat.NUM_BACKGROUNDS).argmax())
        name = render.label_names(state.scene)[surface]
        info["surface"] = cat.BACKGROUNDS[surface]
        new_state = counterfactual(state, surface)
        if new_state is None:
            why = f"{name} is in its nominal look already or has none; unchanged"
            return image.copy(), {**info, "outcome": "unchanged", "edited": False, "why": why}
        variants = cat.WALL_VARIANTS if surface == cat.WALL else cat.COUNTER_VARIANTS
        nominal = variants[NOMINAL[surface]]
        colour = [int(round(255 * c)) for c in nominal.rgb]
        why = f"{name} re-rendered as the nominal {nominal.name}"
        out = _paste(image, labels, new_state, labels == surface)
        return out, {**info, "colour": colour, "outcome": "passed", "edited": True, "why": why}


def oracle_editors() -> tuple[OracleObjectEditor, OracleSurfaceEditor]:
    """The (object editor, background editor) pair of the oracle-edit variants."""
    return OracleObjectEditor(), OracleSurfaceEditor()
