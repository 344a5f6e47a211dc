"""Writing RLDS episodes in the TFDS layout that ``rlds.RLDSDataset`` reads (no TensorFlow).

    specs (features.FeatureSpec per flat key) --features_json--> features.json
    episode {key: values} --encode_episode--> one tf.train.Example (TFDS's flat layout:
        per-step values of all steps concatenated under ``steps/...``; images PNG or JPEG
        encoded with OpenCV, one per step; text as UTF-8 bytes)
    ShardedWriter: shard i -> ``{name}-{split}.tfrecord-{i:05d}-of-{n:05d}``, written to a
        temporary file and renamed, so a shard on disk is whole; ``done(i)`` lets a
        collection skip finished shards after a restart; ``finish()`` writes
        dataset_info.json (the shard lengths) once every shard is there.

Until ``finish()`` the reader still finds the written shards by name (without
dataset_info.json it globs ``*-{split}.tfrecord*``).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import cv2
import numpy as np

from byovla_jax.data.example_proto import encode_example
from byovla_jax.data.features import FeatureSpec
from byovla_jax.data.tfrecord import TFRecordError, iter_records, write_records

_TFDS = "tensorflow_datasets.core.features."
_CLASSES = {
    "dict": _TFDS + "features_dict.FeaturesDict",
    "sequence": _TFDS + "dataset_feature.Dataset",
    "tensor": _TFDS + "tensor_feature.Tensor",
    "scalar": _TFDS + "scalar.Scalar",
    "image": _TFDS + "image_feature.Image",
    "text": _TFDS + "text_feature.Text",
}


def _leaf(spec: FeatureSpec) -> dict[str, Any]:
    dims = {"dimensions": [str(-1 if d is None else d) for d in spec.shape]}
    if spec.kind == "text":
        return {"pythonClassName": _CLASSES["text"], "text": {}}
    if spec.kind == "image":
        image = {"shape": dims, "dtype": spec.dtype, "encodingFormat": spec.encoding}
        return {"pythonClassName": _CLASSES["image"], "image": image}
    cls = _CLASSES["scalar" if not spec.shape else "tensor"]
    dtype = "string" if spec.dtype == "str" else spec.dtype
    shape = {} if not spec.shape else dims
    tensor = {"shape": shape, "dtype": dtype, "encoding": spec.encoding}
    return {"pythonClassName": cls, "tensor": tensor}


def _insert(tree: dict[str, Any], path: Sequence[str], leaf: dict[str, Any]) -> None:
    node = tree
    for part in path[:-1]:
        node = node.setdefault(part, {})
    node[path[-1]] = leaf


def _to_json(tree: dict[str, Any]) -> dict[str, Any]:
    features = {k: v if "pythonClassName" in v else _to_json(v) for k, v in tree.items()}
    return {"pythonClassName": _CLASSES["dict"], "featuresDict": {"features": features}}


def features_json(specs: Iterable[FeatureSpec]) -> dict[str, Any]:
    """The TFDS ``features.json`` describing ``specs`` (``features.parse_feature_spec``'s inverse).

    Per-step specs (``sequence=True``) must have keys under ``steps/``; the others are
    per-episode (``episode_metadata/...``).
    """
    steps: dict[str, Any] = {}
    rest: dict[str, Any] = {}
    for spec in specs:
        parts = spec.key.split("/")
        if spec.sequence != (parts[0] == "steps"):
            raise ValueError(f"{spec.key}: per-step features live under steps/, others outside")
        if spec.sequence:
            _insert(steps, parts[1:], _leaf(spec))
        else:
            _insert(rest, parts, _leaf(spec))
    out = _to_json(rest)
    if steps:
        sequence = {"feature": _to_json(steps), "length": "-1"}
        out["featuresDict"]["features"]["steps"] = {
            "pythonClassName": _CLASSES["sequence"],
            "sequence": sequence,
        }
    return out


def _encode_image(image: np.ndarray, encoding: str) -> bytes:
    img = np.ascontiguousarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode("." + {"jpeg": "jpg"}.get(encoding, encoding), img)
    if not ok:
        raise ValueError(f"OpenCV could not encode an image of shape {image.shape} as {encoding}")
    return buf.tobytes()


def _encode_value(value: Any, spec: FeatureSpec) -> Any:
    if spec.kind == "image":
        images = value if spec.sequence else [value]
        return [_encode_image(im, spec.encoding) for im in images]
    if spec.kind == "text" or spec.dtype == "str":
        texts = list(value) if spec.sequence else [value]
        return [str(t).encode("utf-8") for t in texts]
    arr = np.asarray(value, np.dtype(spec.dtype))
    want = tuple(-1 if d is None else d for d in spec.shape)
    lead = (len(arr),) if spec.sequence else ()
    if spec.size is not None and arr.shape != (*lead, *want):
        raise ValueError(f"{spec.key}: shape {arr.shape}, spec wants {(*lead, *spec.shape)}")
    return arr.astype(np.float32) if arr.dtype.kind == "f" else arr.astype(np.int64)


def encode_episode(episode: Mapping[str, Any], specs: Mapping[str, FeatureSpec]) -> bytes:
    """One episode as a serialized ``tf.train.Example`` in TFDS's RLDS layout.

    Args:
      episode: values by flat key, every key of ``specs``: per-step ones with a leading
        step axis (images uint8[T, H, W, C], text a list of T strings).
      specs: the dataset's feature specs by flat key.

    Raises:
      ValueError: a missing or unknown key, or a value that does not fit its spec.
    """
    missing = sorted(set(specs) - set(episode))
    extra = sorted(set(episode) - set(specs))
    if missing or extra:
        raise ValueError(f"episode keys do not match the spec: missing {missing}, unknown {extra}")
    steps = {len(episode[k]) for k, s in specs.items() if s.sequence}
    if len(steps) > 1:
        raise ValueError(f"per-step features disagree on the number of steps: {sorted(steps)}")
    return encode_example({k: _encode_value(episode[k], s) for k, s in specs.items()})


class ShardedWriter:
    """A TFDS dataset folder written shard by shard, resumable.

    Args:
      data_dir: the version folder (``.../libero_object_expert/1.0.0``); created.
      name: the dataset's name (the shards' prefix).
      specs: the feature specs (written to features.json on creation).
      num_shards: shards the split will have.
      split: the split's name.
    """

    def __init__(
        self,
        data_dir: str | os.PathLike,
        name: str,
        specs: Sequence[FeatureSpec],
        num_shards: int,
        split: str = "train",
    ):
        self.data_dir = os.fspath(data_dir)
        self.name, self.split, self.num_shards = name, split, int(num_shards)
        self.specs = {s.key: s for s in specs}
        os.makedirs(self.data_dir, exist_ok=True)
        path = os.path.join(self.data_dir, "features.json")
        text = json.dumps(features_json(specs), indent=1)
        if os.path.isfile(path):
            with open(path) as f:
                if json.load(f) != json.loads(text):
                    raise ValueError(f"{path} describes other features; use a fresh folder")
        else:
            with open(path, "w") as f:
                f.write(text)

    def shard_path(self, index: int) -> str:
        """The file of shard ``index``."""
        stem = f"{self.name}-{self.split}.tfrecord-{index:05d}-of-{self.num_shards:05d}"
        return os.path.join(self.data_dir, stem)

    def done(self, index: int) -> bool:
        """Shard ``index`` is on disk and whole (every record's CRCs check)."""
        path = self.shard_path(index)
        if not os.path.isfile(path):
            return False
        try:
            for _ in iter_records(path):
                pass
        except TFRecordError:
            return False
        return True

    def write(self, index: int, episodes: Iterable[Mapping[str, Any]]) -> int:
        """Writes shard ``index`` (to a temporary file, then renamed); returns its length."""
        if not 0 <= index < self.num_shards:
            raise ValueError(f"shard index {index} out of range [0, {self.num_shards})")
        path = self.shard_path(index)
        payloads = (encode_episode(e, self.specs) for e in episodes)
        n = write_records(path + ".tmp", payloads)
        os.replace(path + ".tmp", path)
        return n

    def finish(self) -> dict[str, Any]:
        """Writes dataset_info.json once every shard is done; returns its content."""
        absent = [i for i in range(self.num_shards) if not self.done(i)]
        if absent:
            raise ValueError(f"{len(absent)} shard(s) not written yet, e.g. {absent[:5]}")
        paths = [self.shard_path(i) for i in range(self.num_shards)]
        lengths = [sum(1 for _ in iter_records(p)) for p in paths]
        split = {
            "name": self.split,
            "filepathTemplate": "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}",
            "shardLengths": [str(n) for n in lengths],
            "numBytes": str(sum(os.path.getsize(p) for p in paths)),
        }
        info = {
            "name": self.name,
            "fileFormat": "tfrecord",
            "version": os.path.basename(os.path.normpath(self.data_dir)),
            "splits": [split],
        }
        with open(os.path.join(self.data_dir, "dataset_info.json"), "w") as f:
            json.dump(info, f, indent=1)
        return info
