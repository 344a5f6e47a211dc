"""One feature's raw values decoded following its spec (``features.FeatureSpec``).

    decode_value  raw values (a bytes list or a float/int64 array from ``example_proto``) ->
                  the feature: an image (JPEG/PNG decoded with OpenCV), text, an encoded
                  tensor ("bytes" / "zlib") or numbers reshaped and cast to the spec; for a
                  per-step feature with a leading step axis
    count_steps   the number of steps a per-step feature's raw values imply
    as_list       raw values that must be a bytes list

Errors are ``ValueError`` naming what does not match; ``rlds.decode_episode`` adds the
feature's key, the shard and the record's byte offset.
"""

from __future__ import annotations

import zlib
from typing import Any

import cv2
import numpy as np

from byovla_jax.data.example_proto import FeatureValue
from byovla_jax.data.features import FeatureSpec


def as_list(raw: FeatureValue) -> list[bytes]:
    """``raw`` as a bytes list ([] when absent); ValueError for a float or int64 list."""
    if raw is None:
        return []
    if not isinstance(raw, list):
        raise ValueError(f"expected a bytes_list, found a {raw.dtype} list")
    return raw


def _numbers(raw: FeatureValue, spec: FeatureSpec) -> np.ndarray:
    if raw is None:
        return np.zeros(0, np.dtype(spec.dtype))
    if isinstance(raw, list):
        raise ValueError(f"expected numbers ({spec.dtype}), found a bytes_list")
    want = np.dtype(spec.dtype)
    if want.kind == "f" and raw.dtype.kind != "f":
        raise ValueError(f"expected a float_list for dtype {spec.dtype}, found an int64_list")
    if want.kind in "iub" and raw.dtype.kind == "f":
        raise ValueError(f"expected an int64_list for dtype {spec.dtype}, found a float_list")
    if want == np.bool_:
        return raw != 0
    return raw.astype(want)


def _tensor_from_bytes(blob: bytes, spec: FeatureSpec) -> np.ndarray:
    if spec.encoding == "zlib":
        blob = zlib.decompress(blob)
    elif spec.encoding != "bytes":
        raise ValueError(f"unsupported tensor encoding {spec.encoding!r}")
    arr = np.frombuffer(blob, dtype=np.dtype(spec.dtype))
    return arr.reshape([-1 if d is None else d for d in spec.shape])


def _decode_image(blob: bytes, spec: FeatureSpec, step: int) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"step {step}: {spec.encoding} image of {len(blob)} bytes does not decode")
    if img.ndim == 2:
        img = img[:, :, None]
    elif img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    for got, want in zip(img.shape, spec.shape, strict=False):
        if want is not None and got != want:
            raise ValueError(
                f"step {step}: image shape {img.shape} does not match spec {spec.shape}"
            )
    if img.dtype != np.dtype(spec.dtype):
        raise ValueError(f"step {step}: image dtype {img.dtype} does not match spec {spec.dtype}")
    return img


def count_steps(raw: FeatureValue, spec: FeatureSpec) -> int | None:
    """Number of steps a per-step feature implies, or None when it cannot say."""
    if spec.kind in ("image", "text") or spec.encoding in ("bytes", "zlib") or spec.dtype == "str":
        return len(as_list(raw))
    size = spec.size
    n = 0 if raw is None else len(raw)
    if size is None or size == 0:
        return None
    if n % size:
        raise ValueError(f"{n} values is not a whole number of steps of shape {spec.shape}")
    return n // size


def decode_value(raw: FeatureValue, spec: FeatureSpec, num_steps: int | None) -> Any:
    """Decodes one feature; ``num_steps`` is set for per-step features."""
    lead = () if num_steps is None else (num_steps,)
    if spec.kind == "image":
        blobs = as_list(raw)
        if num_steps is None:
            if len(blobs) != 1:
                raise ValueError(f"expected 1 image, found {len(blobs)}")
            return _decode_image(blobs[0], spec, 0)
        if not blobs:
            return np.zeros((0, *[d or 0 for d in spec.shape]), np.dtype(spec.dtype))
        return np.stack([_decode_image(b, spec, i) for i, b in enumerate(blobs)])
    if spec.kind == "text" or spec.dtype == "str":
        try:
            texts = [b.decode("utf-8") for b in as_list(raw)]
        except UnicodeDecodeError as e:
            raise ValueError(f"text is not UTF-8: {e}") from e
        if num_steps is None and not spec.shape:
            if len(texts) != 1:
                raise ValueError(f"expected 1 string, found {len(texts)}")
            return texts[0]
        dims = [-1 if d is None else d for d in spec.shape]
        return np.array(texts, dtype=object).reshape((*lead, *dims))
    if spec.encoding in ("bytes", "zlib"):
        blobs = as_list(raw)
        arrs = [_tensor_from_bytes(b, spec) for b in blobs]
        if num_steps is None:
            if len(arrs) != 1:
                raise ValueError(f"expected 1 encoded tensor, found {len(arrs)}")
            return arrs[0]
        return np.stack(arrs) if arrs else np.zeros((0,), np.dtype(spec.dtype))
    if spec.encoding != "none":
        raise ValueError(f"unsupported tensor encoding {spec.encoding!r}")
    arr = _numbers(raw, spec)
    shape = [-1 if d is None else d for d in spec.shape]
    if shape.count(-1) > 1:
        raise ValueError(f"cannot infer more than one unknown dimension in {spec.shape}")
    try:
        arr = arr.reshape((*lead, *shape))
    except ValueError as e:
        raise ValueError(f"{arr.size} values do not fit shape {(*lead, *spec.shape)}") from e
    if num_steps is None and arr.ndim == 0:
        return arr.item()
    return arr
