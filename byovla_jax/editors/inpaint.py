"""Object removal by OpenCV inpainting (Telea's fast marching method or Navier-Stokes).

Every pixel quantity is relative to the frame: the mask is dilated first by the paper's
10 px at 640 px width (``DILATION_FRAC`` = 10/640 of the width), so that the object's soft
edge and shadow go with it, and cv2's inpainting radius is the paper's 3 px at 640 px
(``RADIUS_FRAC`` = 3/640). On a frame of width W the pixels are
``scaled_pixels(frac, W) = max(1, floor(frac * W + 0.5))`` (rounded half up, at least one
pixel): 10 and 3 px at 640 px, 4 and 1 px at 256 px, 1 and 1 px at 64 px. An explicit
``dilation=`` / ``radius=`` in pixels overrides the fraction on every frame. Registered in
``OBJECT_EDITORS`` as "opencv_telea" (default) and "opencv_ns".
"""

from __future__ import annotations

import math
from typing import Literal

import cv2
import numpy as np

from byovla_jax.editors.base import ObjectEditor
from byovla_jax.validate import check_images

_METHODS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}
PAPER_WIDTH = 640  # the paper's camera frames (640 x 480)
DILATION_FRAC = 10 / PAPER_WIDTH  # the paper's 10 px mask dilation
RADIUS_FRAC = 3 / PAPER_WIDTH  # cv2's inpaintRadius, 3 px in the authors' release


def check_mask(mask, image_shape, name: str = "mask") -> np.ndarray:
    """A bool[H, W] mask matching the image, or ValueError."""
    mask = np.asarray(mask)
    if mask.dtype != np.bool_:
        raise ValueError(f"{name} must be boolean, got dtype {mask.dtype}")
    if mask.shape != tuple(image_shape[:2]):
        raise ValueError(
            f"{name} shape {mask.shape} does not match image [H, W] = {tuple(image_shape[:2])}"
        )
    return mask


def dilate(mask: np.ndarray, pixels: int) -> np.ndarray:
    """Grows a bool mask by ``pixels`` in every direction (elliptical structuring element)."""
    if pixels <= 0:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * pixels + 1, 2 * pixels + 1))
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def scaled_pixels(frac: float, width: int) -> int:
    """``frac`` of a frame ``width`` in whole pixels: ``max(1, floor(frac * width + 0.5))``."""
    return max(1, math.floor(frac * width + 0.5))


class FrameScale:
    """A pixel size given either as a fraction of the frame's width or in pixels.

    Args:
      what: the option's name, for errors ("dilation").
      pixels: an explicit size in pixels (every frame), or None to use ``frac``.
      frac: the size as a fraction of the width (None: ``default_frac``).
      default_frac: the paper's value at 640 px.
      minimum: the smallest allowed explicit ``pixels`` (0 for a dilation, > 0 a radius).
    """

    def __init__(self, what: str, pixels, frac, default_frac: float, minimum: float):
        if pixels is not None and frac is not None:
            raise ValueError(
                f"give {what} (pixels) or {what}_frac (a fraction of the frame's width), "
                f"not both; got {what}={pixels!r}, {what}_frac={frac!r}"
            )
        if pixels is not None and (isinstance(pixels, bool) or not pixels >= minimum):
            raise ValueError(f"{what} must be a number of pixels >= {minimum}, got {pixels!r}")
        if frac is not None and (isinstance(frac, bool) or not 0 < frac < 1):
            raise ValueError(f"{what}_frac must be in (0, 1) of the width, got {frac!r}")
        self.what, self.pixels = what, pixels
        self.frac = None if pixels is not None else (default_frac if frac is None else frac)

    def at(self, width: int) -> float:
        """The size in pixels on a frame of ``width`` pixels."""
        return self.pixels if self.pixels is not None else scaled_pixels(self.frac, width)

    def describe(self) -> str:
        """The size as its option reads ("dilation=3 px", "dilation_frac=0.0156 of the width")."""
        if self.pixels is not None:
            return f"{self.what}={self.pixels} px"
        return f"{self.what}_frac={self.frac:.6g} of the width"


class OpenCVInpainter(ObjectEditor):
    """Fills a mask from its surroundings with ``cv2.inpaint``.

    Args:
      method: "telea" or "ns".
      radius: inpainting neighbourhood radius in pixels (cv2's inpaintRadius) on every
        frame; None (default): ``radius_frac`` of the frame's width.
      dilation: pixels the mask is grown by before inpainting on every frame; None
        (default): ``dilation_frac`` of the frame's width.
      radius_frac, dilation_frac: the sizes as fractions of the width (None: the paper's
        ``RADIUS_FRAC`` = 3/640 and ``DILATION_FRAC`` = 10/640); give a fraction or pixels.
    """

    def __init__(
        self,
        method: Literal["telea", "ns"] = "telea",
        radius: float | None = None,
        dilation: int | None = None,
        *,
        radius_frac: float | None = None,
        dilation_frac: float | None = None,
    ):
        if method not in _METHODS:
            raise ValueError(f"method must be one of {sorted(_METHODS)}, got {method!r}")
        if dilation is not None and not isinstance(dilation, (int, np.integer)):
            raise ValueError(f"dilation must be an int number of pixels, got {dilation!r}")
        self.method = method
        self.radius_scale = FrameScale("radius", radius, radius_frac, RADIUS_FRAC, 1e-9)
        self.dilation_scale = FrameScale("dilation", dilation, dilation_frac, DILATION_FRAC, 0)

    @property
    def radius(self) -> float | None:
        """The explicit radius in pixels (None: a fraction of the width)."""
        return None if self.radius_scale.pixels is None else float(self.radius_scale.pixels)

    @property
    def dilation(self) -> int | None:
        """The explicit dilation in pixels (None: a fraction of the width)."""
        return None if self.dilation_scale.pixels is None else int(self.dilation_scale.pixels)

    def pixels(self, width: int) -> tuple[float, int]:
        """(radius, dilation) in pixels on a frame ``width`` pixels wide."""
        return float(self.radius_scale.at(width)), int(self.dilation_scale.at(width))

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """A copy of ``image`` (uint8[H, W, 3]) with ``mask`` (bool[H, W]), grown by the
        dilation, inpainted by ``cv2.inpaint``."""
        image = np.asarray(check_images(image, name="image", batched=False))
        mask = check_mask(mask, image.shape)
        if not mask.any():
            return image.copy()
        radius, dilation = self.pixels(image.shape[1])
        grown = dilate(mask, dilation).astype(np.uint8)
        return cv2.inpaint(np.ascontiguousarray(image), grown, radius, _METHODS[self.method])


def _factory(method: Literal["telea", "ns"]):
    """The registry's builder of one OpenCV method: ``(radius, dilation, *, radius_frac,
    dilation_frac) -> OpenCVInpainter`` (pixels, or fractions of the width)."""

    def build(
        radius: float | None = None,
        dilation: int | None = None,
        radius_frac: float | None = None,
        dilation_frac: float | None = None,
    ) -> OpenCVInpainter:
        return OpenCVInpainter(
            method, radius, dilation, radius_frac=radius_frac, dilation_frac=dilation_frac
        )

    build.__name__ = build.__qualname__ = f"opencv_{method}"
    return build


opencv_telea = _factory("telea")
opencv_ns = _factory("ns")
