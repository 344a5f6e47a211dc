"""Object removal by OpenCV inpainting (Telea's fast marching method or Navier-Stokes).

The mask is dilated first (default 10 px, the paper's setting) so that the object's soft
edge and shadow go with it. Registered in ``OBJECT_EDITORS`` as "opencv_telea" (default)
and "opencv_ns".
"""

from __future__ import annotations

from typing import Literal

import cv2
import numpy as np

from byovla_jax.validate import check_images

_METHODS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS}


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


class OpenCVInpainter:
    """Fills a mask from its surroundings with ``cv2.inpaint``.

    Args:
      method: "telea" or "ns".
      radius: inpainting neighbourhood radius in pixels (cv2's inpaintRadius).
      dilation: pixels the mask is grown by before inpainting.
    """

    def __init__(
        self, method: Literal["telea", "ns"] = "telea", radius: float = 3.0, dilation: int = 10
    ):
        if method not in _METHODS:
            raise ValueError(f"method must be one of {sorted(_METHODS)}, got {method!r}")
        if radius <= 0 or dilation < 0:
            raise ValueError(f"radius must be > 0 and dilation >= 0, got {radius}, {dilation}")
        self.method, self.radius, self.dilation = method, float(radius), int(dilation)

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        image = np.asarray(check_images(image, name="image", batched=False))
        mask = check_mask(mask, image.shape)
        if not mask.any():
            return image.copy()
        grown = dilate(mask, self.dilation).astype(np.uint8)
        return cv2.inpaint(np.ascontiguousarray(image), grown, self.radius, _METHODS[self.method])


def opencv_telea(radius: float = 3.0, dilation: int = 10) -> OpenCVInpainter:
    return OpenCVInpainter("telea", radius, dilation)


def opencv_ns(radius: float = 3.0, dilation: int = 10) -> OpenCVInpainter:
    return OpenCVInpainter("ns", radius, dilation)
