"""The TFDS feature spec (``features.json``) as flat, typed feature descriptions.

TFDS writes an RLDS episode as one ``tf.train.Example`` whose keys are the spec's paths
joined by "/": per-step features under ``steps/...`` (values of all steps concatenated)
and per-episode features under ``episode_metadata/...``. This module turns the nested
JSON spec into ``{"steps/observation/image_0": FeatureSpec(...), ...}`` so the decoder
knows each key's kind, dtype, shape and encoding.
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Literal

import numpy as np

FeatureKind = Literal["tensor", "image", "text"]

_CLASS_KINDS = {
    "Tensor": "tensor",
    "Scalar": "tensor",
    "Image": "image",
    "Text": "text",
}


@dataclasses.dataclass(frozen=True)
class FeatureSpec:
    """One leaf feature.

    Attributes:
      key: the flat key as stored in the Example ("steps/action").
      kind: "tensor" (numbers in a float/int64 list, or raw bytes), "image" (encoded
        image bytes) or "text" (UTF-8 bytes).
      dtype: numpy dtype name of the decoded value ("float32", "uint8", "bool", "str").
      shape: per-item shape (per step for step features); None for an unknown size.
      encoding: "none" | "bytes" | "zlib" for tensors, the image format for images.
      sequence: True for per-step features (under a TFDS Dataset/Sequence).
    """

    key: str
    kind: FeatureKind
    dtype: str
    shape: tuple[int | None, ...]
    encoding: str
    sequence: bool

    @property
    def size(self) -> int | None:
        """Number of elements per item, or None when a dimension is unknown."""
        if any(d is None for d in self.shape):
            return None
        return int(np.prod(self.shape, dtype=np.int64))


def _shape(node: dict[str, Any], where: str) -> tuple[int | None, ...]:
    dims = node.get("shape", {}).get("dimensions", [])
    out: list[int | None] = []
    for d in dims:
        try:
            v = int(d)
        except (TypeError, ValueError) as e:
            raise ValueError(f"features.json: {where}: bad dimension {d!r}") from e
        out.append(None if v < 0 else v)
    return tuple(out)


def _walk(node: dict[str, Any], prefix: str, sequence: bool, out: dict[str, FeatureSpec]):
    cls = node.get("pythonClassName", "").rsplit(".", 1)[-1]
    where = prefix or "<root>"
    if "featuresDict" in node:
        for name, child in node["featuresDict"].get("features", {}).items():
            _walk(child, f"{prefix}/{name}" if prefix else name, sequence, out)
    elif "sequence" in node:
        _walk(node["sequence"]["feature"], prefix, True, out)
    elif cls in _CLASS_KINDS:
        kind = _CLASS_KINDS[cls]
        if kind == "text":
            out[prefix] = FeatureSpec(prefix, "text", "str", (), "utf-8", sequence)
        elif kind == "image":
            img = node.get("image", {})
            out[prefix] = FeatureSpec(
                prefix,
                "image",
                img.get("dtype", "uint8"),
                _shape(img, where),
                img.get("encodingFormat", "png"),
                sequence,
            )
        else:
            t = node.get("tensor", {})
            dtype = t.get("dtype")
            if dtype is None:
                raise ValueError(f"features.json: {where}: tensor without a dtype")
            if dtype == "string":
                dtype = "str"
            out[prefix] = FeatureSpec(
                prefix, "tensor", dtype, _shape(t, where), t.get("encoding", "none"), sequence
            )
    else:
        raise ValueError(
            f"features.json: {where}: unsupported feature class {node.get('pythonClassName')!r} "
            f"(supported: FeaturesDict, Dataset/Sequence, {', '.join(sorted(_CLASS_KINDS))})"
        )


def parse_feature_spec(spec: dict[str, Any]) -> dict[str, FeatureSpec]:
    """Flattens a parsed features.json into ``{flat_key: FeatureSpec}`` (spec order)."""
    out: dict[str, FeatureSpec] = {}
    _walk(spec, "", False, out)
    if not out:
        raise ValueError("features.json describes no features")
    return out


def load_feature_spec(path: str | os.PathLike) -> dict[str, FeatureSpec]:
    """Reads and flattens a TFDS ``features.json``."""
    with open(path) as f:
        try:
            spec = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"{os.fspath(path)}: not valid JSON: {e}") from e
    try:
        return parse_feature_spec(spec)
    except ValueError as e:
        raise ValueError(f"{os.fspath(path)}: {e}") from e
