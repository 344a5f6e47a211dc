"""A clean reference image of the workspace, aligned to the current frame and lit like it.

    Reference(image, occluded, name)          a clean view: uint8[H, W, 3], and bool[H, W]
                                              where it does not show the bare workspace
    load_references(paths) / save_reference(path, reference)     .npz (image, occluded,
                                              name), or a plain .npy / .png image
    align(reference, image, excluded, config) -> Alignment   ECC (OpenCV), accepted or
                                              refused with the reason
    warp(reference, alignment, shape)         -> (f32[H, W, 3], usable bool[H, W]) the
                                              reference in the frame's pixels
    colour_gain(warped, image, valid)         -> f32[3] per-channel gain (median ratio)

Alignment: ``cv2.findTransformECC`` with the frame as the template and the reference as the
input, started from the best whole-pixel translation within the allowed move
(``coarse_shift``, a correlation search); the pixels the frame's regions cover and those where the
reference is occluded (both grown by ``margin_px``, so a shift of that size stays covered)
are left out. The ECC correlation is invariant to a global gain and offset, so a change of
lighting does not spoil it. The acceptance check: ECC converged, its correlation is at
least ``min_correlation``, no frame corner moves more than ``max_shift_frac`` of the width,
and enough pixels (``min_valid_frac``) took part. A refused alignment says which test failed.

Colour: the frame's lighting is matched by a per-channel gain, the median of frame /
reference over the pixels both show (outside the regions, not occluded, not dark): a
change of brightness and tint is a per-channel factor on the camera's output (a gamma
curve keeps a factor a factor).
"""

from __future__ import annotations

import dataclasses
import pathlib
import re
from collections.abc import Iterable, Sequence
from typing import Literal

import cv2
import numpy as np

from byovla_jax.editors.inpaint import check_mask, dilate
from byovla_jax.validate import check_images

MOTIONS = {
    "translation": cv2.MOTION_TRANSLATION,
    "euclidean": cv2.MOTION_EUCLIDEAN,
    "affine": cv2.MOTION_AFFINE,
    "homography": cv2.MOTION_HOMOGRAPHY,
}
DARK = 12  # reference levels below this are left out of the gain (ratios of noise)


@dataclasses.dataclass(frozen=True, eq=False)
class Reference:
    """A clean view of the workspace (before the change).

    Attributes:
      image: uint8[H, W, 3], the frame's size and camera.
      occluded: bool[H, W], True where the view does not show the bare workspace (the
        robot, objects that belong to the scene); those pixels are never copied. None:
        nothing occluded.
      name: what the reports call it.
    """

    image: np.ndarray
    occluded: np.ndarray | None = None
    name: str = "reference"

    def __post_init__(self):
        image = np.asarray(check_images(self.image, name="reference image", batched=False))
        object.__setattr__(self, "image", image)
        if self.occluded is not None:
            object.__setattr__(self, "occluded", check_mask(self.occluded, image.shape))

    def occlusion(self) -> np.ndarray:
        """bool[H, W]: ``occluded``, all False when None."""
        if self.occluded is None:
            return np.zeros(self.image.shape[:2], bool)
        return self.occluded


def save_reference(path, reference: Reference) -> pathlib.Path:
    """Writes ``reference`` as an .npz (image, occluded, name) that ``load_references``
    reads; returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        path, image=reference.image, occluded=reference.occlusion(), name=reference.name
    )
    return path


def load_references(paths: Iterable[str | pathlib.Path | Reference]) -> list[Reference]:
    """The references of ``paths``: an .npz written by ``save_reference``, an .npy image,
    any image OpenCV reads (RGB order), or a ``Reference`` as it is."""
    out = []
    for p in paths:
        if isinstance(p, Reference):
            out.append(p)
            continue
        path = pathlib.Path(p).expanduser()
        if not path.is_file():
            raise FileNotFoundError(f"reference image {str(path)!r} does not exist")
        if path.suffix == ".npz":
            with np.load(path) as z:
                occluded = z["occluded"].astype(bool) if "occluded" in z else None
                name = str(z["name"]) if "name" in z else path.stem
                out.append(Reference(z["image"], occluded, name))
        elif path.suffix == ".npy":
            out.append(Reference(np.load(path), None, path.stem))
        else:
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError(f"OpenCV cannot read the reference image {str(path)!r}")
            out.append(Reference(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), None, path.stem))
    return out


@dataclasses.dataclass(frozen=True)
class AlignConfig:
    """The alignment and its acceptance check (see the module docstring).

    Attributes:
      motion: ECC's motion model: "translation", "euclidean", "affine" or "homography".
      min_correlation: the least ECC correlation of an accepted alignment.
      max_shift_frac: the most a frame corner may move, as a fraction of the width.
      min_valid_frac: the least fraction of the frame's pixels the alignment may use.
      margin_px: the regions and the reference's occluders are grown by this before they
        are left out of the alignment.
      iterations, eps: ECC's stopping rule; gauss: its Gaussian pre-filter (odd pixels).
    """

    motion: Literal["translation", "euclidean", "affine", "homography"] = "euclidean"
    min_correlation: float = 0.85
    max_shift_frac: float = 0.1
    min_valid_frac: float = 0.2
    margin_px: int = 2
    iterations: int = 100
    eps: float = 1e-6
    gauss: int = 3

    def __post_init__(self):
        if self.motion not in MOTIONS:
            raise ValueError(f"motion must be one of {sorted(MOTIONS)}, got {self.motion!r}")
        if not -1 <= self.min_correlation <= 1:
            raise ValueError(f"min_correlation must be in [-1, 1], got {self.min_correlation}")
        if not (0 < self.max_shift_frac < 1 and 0 < self.min_valid_frac < 1):
            raise ValueError("max_shift_frac and min_valid_frac must be in (0, 1)")


@dataclasses.dataclass(frozen=True)
class Alignment:
    """One reference's alignment to a frame.

    Attributes:
      accepted: whether it passed the check; why: the outcome in words.
      warp: f32[2, 3] (f32[3, 3] for a homography): frame pixel -> reference pixel.
      correlation: ECC's final correlation (nan when ECC failed).
      shift_px: the largest move of a frame corner, in pixels.
    """

    accepted: bool
    why: str
    warp: np.ndarray
    correlation: float
    shift_px: float

    def to_dict(self) -> dict:
        """JSON-ready: accepted, why, correlation, shift_px and the warp as lists."""
        return {
            "accepted": self.accepted,
            "why": self.why,
            "correlation": round(float(self.correlation), 4),
            "shift_px": round(float(self.shift_px), 3),
            "warp": np.round(self.warp, 4).tolist(),
        }


def _identity(motion: str) -> np.ndarray:
    return np.eye(3 if motion == "homography" else 2, 3, dtype=np.float32)


def _corner_shift(warp: np.ndarray, shape) -> float:
    h, w = shape[:2]
    corners = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1]], np.float64)
    moved = corners @ np.asarray(warp, np.float64).T
    if moved.shape[1] == 3:
        moved = moved[:, :2] / moved[:, 2:]
    return float(np.max(np.linalg.norm(moved - corners[:, :2], axis=1)))


def _grey(image: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2GRAY).astype(np.float32)


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a - a.mean(), b - b.mean()
    return float((a * b).sum() / max(np.sqrt((a * a).sum() * (b * b).sum()), 1e-9))


def coarse_shift(cur: np.ndarray, ref: np.ndarray, valid: np.ndarray, radius: int):
    """(dx, dy) integers in [-radius, radius] maximising the correlation of ``cur[y, x]``
    and ``ref[y + dy, x + dx]`` (f32[H, W] each) over the pixels ``valid`` in both: ECC's
    start, so a move of several pixels is not lost to a local optimum."""
    h, w = cur.shape
    best, arg = -np.inf, (0, 0)
    for dy in range(-radius, radius + 1):
        for dx in range(-radius, radius + 1):
            ys, xs = slice(max(0, -dy), min(h, h - dy)), slice(max(0, -dx), min(w, w - dx))
            yr, xr = slice(ys.start + dy, ys.stop + dy), slice(xs.start + dx, xs.stop + dx)
            both = valid[ys, xs] & valid[yr, xr]
            if both.sum() < 16:
                continue
            score = _ncc(cur[ys, xs][both], ref[yr, xr][both])
            if score > best:
                best, arg = score, (dx, dy)
    return arg


def align(
    reference: Reference, image: np.ndarray, excluded: np.ndarray, config: AlignConfig
) -> Alignment:
    """``reference`` aligned to ``image`` (uint8[H, W, 3]) by ECC, leaving out the pixels
    ``excluded`` (bool[H, W]: the frame's regions) and the reference's occluders; the
    acceptance check of the module docstring decides ``accepted``."""
    image = np.asarray(image)
    if reference.image.shape != image.shape:
        why = f"refused: reference {reference.image.shape} and frame {image.shape} differ"
        return Alignment(False, why, _identity(config.motion), float("nan"), float("nan"))
    left_out = dilate(excluded | reference.occlusion(), config.margin_px)
    valid = ~left_out
    warp = _identity(config.motion)
    if valid.mean() < config.min_valid_frac:
        why = f"refused: {valid.mean():.0%} of the frame left to align on"
        return Alignment(False, f"{why} (< {config.min_valid_frac:.0%})", warp, np.nan, 0.0)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, config.iterations, config.eps)
    cur, ref = _grey(image), _grey(reference.image)
    radius = int(np.ceil(config.max_shift_frac * image.shape[1]))
    warp[:2, 2] = coarse_shift(cur, ref, valid, radius)
    try:
        rho, warp = cv2.findTransformECC(
            cur,
            ref,
            warp,
            MOTIONS[config.motion],
            criteria,
            valid.astype(np.uint8),
            config.gauss,
        )
    except cv2.error as e:
        found = re.search(r"\(-?\d+:([^)]*)\)", str(e))
        why = f"refused: ECC did not converge ({found.group(1) if found else str(e)[-80:]})"
        return Alignment(False, why, _identity(config.motion), float("nan"), float("nan"))
    shift, limit = _corner_shift(warp, image.shape), config.max_shift_frac * image.shape[1]
    if not np.isfinite(rho) or rho < config.min_correlation:
        why = f"refused: ECC correlation {rho:.3f} < {config.min_correlation:g}"
        return Alignment(False, why, warp, float(rho), shift)
    if shift > limit:
        why = f"refused: a corner moves {shift:.1f} px > {limit:.1f} px"
        return Alignment(False, why, warp, float(rho), shift)
    why = f"aligned: ECC correlation {rho:.3f}, corners move <= {shift:.2f} px"
    return Alignment(True, why, warp, float(rho), shift)


def warp(reference: Reference, alignment: Alignment, shape) -> tuple[np.ndarray, np.ndarray]:
    """(f32[H, W, 3] the reference in the frame's pixels, bool[H, W] where it is usable:
    inside the reference and not occluded there)."""
    h, w = shape[:2]
    flags = cv2.WARP_INVERSE_MAP
    m = np.asarray(alignment.warp, np.float32)
    src = reference.image.astype(np.float32)
    inside = np.ones((h, w), np.uint8)
    seen = (~reference.occlusion()).astype(np.uint8)
    if m.shape[0] == 3:
        out = cv2.warpPerspective(src, m, (w, h), flags=cv2.INTER_LINEAR | flags)
        inside = cv2.warpPerspective(inside, m, (w, h), flags=cv2.INTER_NEAREST | flags)
        seen = cv2.warpPerspective(seen, m, (w, h), flags=cv2.INTER_NEAREST | flags)
    else:
        out = cv2.warpAffine(src, m, (w, h), flags=cv2.INTER_LINEAR | flags)
        inside = cv2.warpAffine(inside, m, (w, h), flags=cv2.INTER_NEAREST | flags)
        seen = cv2.warpAffine(seen, m, (w, h), flags=cv2.INTER_NEAREST | flags)
    # a bilinear sample next to an occluder or the border mixes it in: one pixel off
    usable = ~dilate(~(inside.astype(bool) & seen.astype(bool)), 1)
    return out, usable


def colour_gain(warped: np.ndarray, image: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """f32[3]: per channel, the median of ``image`` / ``warped`` over ``valid`` pixels
    (bool[H, W]) where the reference is not dark; ones when fewer than 16 such pixels."""
    ref = warped[valid]  # [N, 3]
    cur = np.asarray(image, np.float32)[valid]
    keep = np.all(ref >= DARK, axis=1)
    if keep.sum() < 16:
        return np.ones(3, np.float32)
    return np.median(cur[keep] / ref[keep], axis=0).astype(np.float32)


@dataclasses.dataclass(frozen=True, eq=False)
class Source:
    """One reference made ready for a frame: its alignment and, when accepted, its pixels.

    Attributes:
      reference, alignment: the reference and its alignment to the frame.
      image: f32[H, W, 3] the reference warped into the frame and colour-matched (None
        when the alignment was refused).
      usable: bool[H, W] where ``image`` may be copied (None when refused).
      gain: f32[3] the colour match's per-channel gain (ones when not matched).
    """

    reference: Reference
    alignment: Alignment
    image: np.ndarray | None
    usable: np.ndarray | None
    gain: np.ndarray

    def to_dict(self) -> dict:
        """JSON-ready: the reference's name, the alignment and the gain."""
        gain = [round(float(g), 4) for g in self.gain]
        return {"name": self.reference.name, **self.alignment.to_dict(), "gain": gain}


def sources(
    references: Sequence[Reference],
    image: np.ndarray,
    excluded: np.ndarray,
    config: AlignConfig,
    match_colours: bool = True,
) -> list[Source]:
    """Each reference aligned to ``image`` (uint8[H, W, 3]) leaving out ``excluded``
    (bool[H, W]); the accepted ones warped and (``match_colours``) lit like the frame."""
    out = []
    for ref in references:
        a = align(ref, image, excluded, config)
        if not a.accepted:
            out.append(Source(ref, a, None, None, np.ones(3, np.float32)))
            continue
        warped, usable = warp(ref, a, image.shape)
        gain = np.ones(3, np.float32)
        if match_colours:
            gain = colour_gain(warped, image, usable & ~dilate(excluded, config.margin_px))
        out.append(Source(ref, a, warped * gain, usable, gain))
    return out
