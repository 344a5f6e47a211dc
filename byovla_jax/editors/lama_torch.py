"""Object removal with LaMa (big-lama as a TorchScript file), the paper's object editor.

Registered in ``OBJECT_EDITORS`` as "lama" (in place of the OpenCV default):
``OBJECT_EDITORS.create("lama", path="big-lama.pt")``, or with the path in the
``BYOVLA_LAMA_PATH`` environment variable. The weights are not shipped; bring your own
TorchScript export of big-lama.

Data flow of one call, ``editor(image uint8[H, W, 3], mask bool[H, W]) -> uint8[H, W, 3]``::

    mask -> dilated by the paper's 10 px at 640 px width, scaled to the frame's width
            (``inpaint.DILATION_FRAC``, as the OpenCV editor), so soft edges and shadows go too
    image -> f32[1, 3, H, W] in [0, 1]; mask -> f32[1, 1, H, W] in {0, 1}
    both padded (symmetric, bottom/right) to multiples of 8   # [1, C, H8, W8]
    module(image, mask) -> f32[1, 3, H8, W8] in [0, 1]        # the TorchScript contract
    cropped to [H, W], rounded to uint8, pasted inside the dilated mask only

The TorchScript module must take ``(image f32[1, 3, H, W] in [0, 1] RGB, mask f32[1, 1, H, W]
with 1 = fill)`` at any H, W that are multiples of 8 and return ``f32[1, 3, H, W]`` in [0, 1]
RGB (the un-masked image goes in; the module masks it itself, as the common big-lama
exports do). It runs at the frame's own resolution, and is loaded once per editor.

Torch is imported lazily (on first construction), so importing this module, e.g. to
fill the registry, does not import torch.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

import numpy as np

from byovla_jax import paths
from byovla_jax.editors.base import ObjectEditor
from byovla_jax.editors.inpaint import DILATION_FRAC, FrameScale, check_mask, dilate
from byovla_jax.validate import check_images

LAMA_PATH_ENV = "BYOVLA_LAMA_PATH"
_GET_LAMA = "The weights are not shipped: export big-lama with torch.jit.trace/script"
PAD_MULTIPLE = 8


def pad_to_multiple(x: np.ndarray, multiple: int = PAD_MULTIPLE) -> np.ndarray:
    """Pad the last two axes (H, W) at the bottom/right, mirroring, up to a multiple."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % multiple, (-w) % multiple
    if ph == 0 and pw == 0:
        return x
    pad = [(0, 0)] * (x.ndim - 2) + [(0, ph), (0, pw)]
    return np.pad(x, pad, mode="symmetric")


class LamaEditor(ObjectEditor):
    """An ``ObjectEditor`` running a big-lama TorchScript module.

    Args:
      path: the TorchScript file (``torch.jit.save`` / ``torch.jit.trace`` export); str or
        Path, absolute, relative to the current directory or ``~``.
      device: torch device; default CUDA when available, else CPU.
      dilation: pixels the mask is grown by before filling, on every frame; None (default):
        ``dilation_frac`` of the frame's width.
      dilation_frac: the dilation as a fraction of the width (None: the paper's 10 px at
        640 px, ``inpaint.DILATION_FRAC``; ``inpaint.scaled_pixels`` rounds it per frame).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        device: Any = None,
        dilation: int | None = None,
        dilation_frac: float | None = None,
    ):
        import torch

        if dilation is not None and not isinstance(dilation, (int, np.integer)):
            raise ValueError(f"dilation must be an int number of pixels, got {dilation!r}")
        self.dilation_scale = FrameScale("dilation", dilation, dilation_frac, DILATION_FRAC, 0)
        self.path = paths.checked_file(path, "LaMa TorchScript file", hint=_GET_LAMA)
        if device is None:
            device = "cuda" if torch.cuda.is_available() else "cpu"
        self.device = torch.device(device)
        try:
            with warnings.catch_warnings():  # big-lama ships as TorchScript (deprecated in 2.13)
                warnings.filterwarnings("ignore", "`torch.jit", DeprecationWarning)
                self.module = torch.jit.load(str(self.path), map_location=self.device)
        except Exception as e:
            raise ValueError(
                f"{self.path} is not a loadable TorchScript file ({type(e).__name__}: {e}); "
                "export big-lama with torch.jit.trace/script"
            ) from e
        self.module.eval()

    @property
    def dilation(self) -> int | None:
        """The explicit dilation in pixels (None: a fraction of the width)."""
        p = self.dilation_scale.pixels
        return None if p is None else int(p)

    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """A copy of ``image`` (uint8[H, W, 3]) with ``mask`` (bool[H, W]), grown by the
        dilation, filled in by LaMa (padded to a multiple of 8 and cropped back)."""
        import torch

        image = np.asarray(check_images(image, name="image", batched=False))  # [H, W, 3]
        mask = check_mask(mask, image.shape)  # [H, W]
        if not mask.any():
            return image.copy()
        grown = dilate(mask, int(self.dilation_scale.at(image.shape[1])))
        h, w = mask.shape
        img = pad_to_multiple(image.transpose(2, 0, 1).astype(np.float32) / 255.0)  # [3, H8, W8]
        msk = pad_to_multiple(grown[None].astype(np.float32))  # [1, H8, W8]
        with torch.inference_mode():
            out = self.module(
                torch.from_numpy(img)[None].to(self.device),
                torch.from_numpy(msk)[None].to(self.device),
            )
        want = (1, 3, *img.shape[1:])
        if not isinstance(out, torch.Tensor) or tuple(out.shape) != want:
            got = tuple(out.shape) if isinstance(out, torch.Tensor) else type(out).__name__
            raise ValueError(
                f"LaMa module returned {got}; expected a tensor of shape {want} "
                "(image f32[1,3,H,W] in [0,1], mask f32[1,1,H,W] -> f32[1,3,H,W])"
            )
        filled = out[0, :, :h, :w].float().clamp(0.0, 1.0).mul(255.0).round().to(torch.uint8)
        filled = filled.permute(1, 2, 0).cpu().numpy()  # [H, W, 3]
        return np.where(grown[..., None], filled, image)


def lama(
    path: str | os.PathLike | None = None,
    device: Any = None,
    dilation: int | None = None,
    dilation_frac: float | None = None,
) -> LamaEditor:
    """The LaMa editor; ``path`` defaults to the ``BYOVLA_LAMA_PATH`` environment variable."""
    path = path if path is not None else os.environ.get(LAMA_PATH_ENV)
    if not path:
        raise ValueError(
            f"the 'lama' editor needs a big-lama TorchScript file: pass path= or set "
            f"{LAMA_PATH_ENV}"
        )
    return LamaEditor(path, device=device, dilation=dilation, dilation_frac=dilation_frac)
