"""The reference editor: a region filled from a clean view of the workspace taken before.

    OBJECT_EDITORS.create("reference", references=("setup.npz",), fallback="opencv_telea")
    BACKGROUND_EDITORS.create("reference", references=("setup.npz",),
                              fallback={"name": "neutral_search", "options": {...}})

Where a distraction covers a fixed workspace that was seen before the change (a frame of
the policy's training data without clutter, or one taken at setup), the best fill of its
region is what was there. Per frame the editor aligns every reference to the frame
(``align.align``: ECC, with the regions and the reference's occluders left out; an
alignment that fails its check is refused and says why), matches its colours to the
frame's lighting outside the regions (``align.colour_gain``), and copies the aligned,
matched pixels into each region, the best-correlated reference first. The pixels no
accepted reference shows (occluded there, outside it after the warp, or every alignment
refused) go to the fallback: the configured editor (OpenCV inpainting for objects, the
neutral-colour search for backgrounds), so the reference never makes an edit worse than
the editor it replaces.

What it assumes: the camera sees the same workspace as in the reference, up to a small
move (``AlignConfig.max_shift_frac`` of the width, 10 % by default: a few pixels at 64 px)
and a change of lighting. A camera that moved further, or a scene whose fixed parts
changed, fails the check; the whole region then goes to the fallback, and the report says
so. The references come from ``references`` (files, ``align.load_references``), or, when
none are given, from the frame itself (``types.frame_info(frame)["references"]``, a
sequence of ``align.Reference``), in which case the editor ``needs_frame_info``.

The report (per region, JSON-ready): pixels, from_reference, to_fallback, each
reference's alignment (accepted, why, correlation, shift_px, warp, gain), and why. The
object editor gives it through ``ObjectEditor.edit_regions`` (the step puts it in the
region's ``extra["editor"]``); the background editor in its ``info`` (``extra["recolor"]``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from byovla_jax.editors.align import AlignConfig, Reference, Source, load_references, sources
from byovla_jax.editors.base import OBJECT_EDITORS, BackgroundEditor, ObjectEditor
from byovla_jax.editors.inpaint import DILATION_FRAC, FrameScale, check_mask, dilate
from byovla_jax.editors.recolor import BACKGROUND_EDITORS, RecolorConfig
from byovla_jax.settings import PartSpec
from byovla_jax.types import frame_info
from byovla_jax.validate import check_images

_DEFAULT_ALIGN = AlignConfig()


def _default_search() -> dict[str, Any]:
    return {"name": "neutral_search", "options": dataclasses.asdict(RecolorConfig())}


class ReferenceFill:
    """The part both editors share: references, alignment, colour match, the copy.

    Args:
      references: files (``align.load_references``) or ``Reference``s; empty: the frame's.
      align: the alignment and its acceptance check.
      match_colours: match the reference to the frame's lighting (False: copy as it is).
      dilation: the pixels a region is grown by before the fill (None: ``dilation_frac``
        of the width); dilation_frac: a fraction of the width (None with ``dilation``
        None: no growth).
    """

    def __init__(
        self,
        references: Sequence[str | Reference] = (),
        align: AlignConfig = _DEFAULT_ALIGN,
        match_colours: bool = True,
        dilation: int | None = None,
        dilation_frac: float | None = None,
    ):
        self.references = load_references(references)
        self.align, self.match_colours = align, bool(match_colours)
        self.dilation = (
            None
            if dilation is None and dilation_frac is None
            else FrameScale("dilation", dilation, dilation_frac, DILATION_FRAC, 0)
        )

    def references_for(self, image) -> list[Reference]:
        """The references given, else the ones ``image`` carries (ValueError if none)."""
        if self.references:
            return self.references
        carried = list(frame_info(image).get("references") or ())
        if not carried:
            raise ValueError(
                "the reference editor has no reference: give references= (files) or a frame "
                "carrying frame_info(frame)['references']"
            )
        return carried

    def __call__(
        self, image: np.ndarray, masks: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, list[np.ndarray], list[dict[str, Any]]]:
        """(``image`` (uint8[H, W, 3]) with each mask filled from the references where they
        show it, the rest of each mask bool[H, W] (for the fallback), the report per mask)."""
        references = self.references_for(image)  # before asarray drops what it carries
        image = np.asarray(check_images(image, name="image", batched=False))
        grow = 0 if self.dilation is None else int(self.dilation.at(image.shape[1]))
        grown = [dilate(check_mask(m, image.shape), grow) for m in masks]
        excluded = np.logical_or.reduce(grown) if grown else np.zeros(image.shape[:2], bool)
        found = sources(references, image, excluded, self.align, self.match_colours)
        ready = sorted((s for s in found if s.image is not None), key=_by_correlation)
        out, rests, reports = image.copy(), [], []
        for mask in grown:
            rest, by_name = mask.copy(), {}
            for s in ready:
                take = rest & s.usable
                out[take] = np.clip(np.round(s.image[take]), 0, 255).astype(np.uint8)
                by_name[s.reference.name] = int(take.sum())
                rest &= ~take
            rests.append(rest)
            reports.append(_report(mask, rest, by_name, found))
        return out, rests, reports


def _by_correlation(s: Source) -> float:
    return -s.alignment.correlation


def _report(mask, rest, by_name: dict[str, int], found: list[Source]) -> dict[str, Any]:
    pixels, left = int(mask.sum()), int(rest.sum())
    copied = pixels - left
    if not any(s.alignment.accepted for s in found):
        why = "every reference refused (" + "; ".join(s.alignment.why for s in found) + ")"
    else:
        why = f"{copied} of {pixels} px from the reference"
        why += f", {left} px (occluded or outside it) to the fallback" if left else ""
    return {
        "editor": "reference",
        "pixels": pixels,
        "from_reference": copied,
        "by_reference": by_name,
        "to_fallback": left,
        "references": [s.to_dict() for s in found],
        "why": why,
    }


def _spec(value, default) -> PartSpec:
    return PartSpec.of(default if value is None else value, "fallback")


def _align_config(options: Mapping[str, Any]) -> AlignConfig:
    return AlignConfig(**dict(options))


class ReferenceObjectEditor(ObjectEditor):
    """Objects removed by the reference's pixels; the fallback object editor where no
    reference shows them (the module docstring).

    Args:
      references: reference files or ``Reference``s (empty: the frame's own).
      fallback: an ``OBJECT_EDITORS`` name or {name, options} (the configured editor).
      align: ``AlignConfig``'s fields (motion, min_correlation, max_shift_frac, ...).
      match_colours: match the reference to the frame's lighting.
      dilation, dilation_frac: the mask's growth as in ``OpenCVInpainter`` (default: the
        paper's 10 px at 640 px, so an object's soft edge goes too).
    """

    def __init__(
        self,
        references: Sequence[str | Reference] = (),
        fallback: str | Mapping | None = None,
        *,
        align: Mapping[str, Any] | None = None,
        match_colours: bool = True,
        dilation: int | None = None,
        dilation_frac: float | None = None,
    ):
        frac = DILATION_FRAC if dilation is None and dilation_frac is None else dilation_frac
        self.reference_fill = ReferenceFill(
            references, _align_config(align or {}), match_colours, dilation, frac
        )
        self.fallback_spec = _spec(fallback, "opencv_telea")
        self.fallback = self.fallback_spec.create(OBJECT_EDITORS)
        self.needs_frame_info = not self.reference_fill.references or bool(
            getattr(self.fallback, "needs_frame_info", False)
        )

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """``image`` (uint8[H, W, 3]) with the objects under ``mask`` (bool[H, W]) removed."""
        return self.edit_regions(image, [mask])[0]

    def edit_regions(self, image, masks):
        """(the frame with every mask's objects removed, the report per mask): the
        reference's pixels, then one fallback call on the union of what is left."""
        out, rests, reports = self.reference_fill(image, masks)
        rest = np.logical_or.reduce(rests) if rests else None
        if rest is not None and rest.any():
            out = np.asarray(self.fallback(out, rest))
        for r in reports:
            r["fallback"] = self.fallback_spec.name if r["to_fallback"] else None
        return out, reports


class ReferenceBackgroundEditor(BackgroundEditor):
    """Backgrounds restored from the reference's pixels; the fallback background editor
    (a search on a probe frame, its colour between probes) where no reference shows them.

    Args:
      references: reference files or ``Reference``s (empty: the frame's own).
      fallback: a ``BACKGROUND_EDITORS`` name or {name, options} (default: the
        neutral-colour search with ``RecolorConfig``'s defaults).
      align, match_colours: as ``ReferenceObjectEditor``'s.
      dilation, dilation_frac: the region's growth (default none: a surface's mask is
        its own pixels, and growing it would copy over its neighbours).

    ``info`` is the region's report plus outcome ("passed": every pixel from the
    reference; "fallback": some or all went to the fallback, whose info is under
    ``fallback_info``), edited, and colour: the fallback's colour, or the mean colour
    copied when the reference filled it all (``fill`` re-copies the reference on the
    frames between probes and paints the rest that colour).
    """

    def __init__(
        self,
        references: Sequence[str | Reference] = (),
        fallback: str | Mapping | None = None,
        *,
        align: Mapping[str, Any] | None = None,
        match_colours: bool = True,
        dilation: int | None = None,
        dilation_frac: float | None = None,
    ):
        self.reference_fill = ReferenceFill(
            references, _align_config(align or {}), match_colours, dilation, dilation_frac
        )
        self.fallback_spec = _spec(fallback, _default_search())
        self.fallback = self.fallback_spec.create(BACKGROUND_EDITORS)
        self.needs_frame_info = not self.reference_fill.references or bool(
            self.fallback.needs_frame_info
        )

    def __call__(self, key, policy, image, mask, instruction, *, tau, probe):
        """(the frame with the region restored, info): the reference, then the fallback's
        own call on what is left."""
        out, (rest,), (info,) = self.reference_fill(image, [mask])
        if not rest.any():
            colour = [int(c) for c in np.round(out[mask].mean(0))] if mask.any() else None
            edited = info["from_reference"] > 0
            return out, {**info, "outcome": "passed", "edited": edited, "colour": colour}
        out, sub = self.fallback(key, policy, out, rest, instruction, tau=tau, probe=probe)
        info = {**info, "fallback": self.fallback_spec.name, "fallback_info": sub}
        info["why"] += f"; fallback: {sub.get('why', 'edited')}"
        colour = sub.get("colour") if sub.get("edited", True) else None
        edited = info["from_reference"] > 0 or bool(sub.get("edited", True))
        return out, {**info, "outcome": "fallback", "edited": edited, "colour": colour}

    def fill(self, image, mask, colour, *, shading="flat") -> np.ndarray:
        """Between probes: the reference copied again on this frame, and what it does not
        show painted ``colour`` by the fallback's ``fill`` (left as it is when None)."""
        out, (rest,), _ = self.reference_fill(image, [mask])
        if rest.any() and colour is not None:
            out = np.asarray(self.fallback.fill(out, rest, colour, shading=shading))
        return out
