"""Streaming RLDS episodes from TFDS TFRecord shards, without TensorFlow.

Data flow:

    dataset_info.json -> shard file names     features.json -> {key: FeatureSpec}
    shard --iter_records (framing + CRC32C)--> payload bytes
          --parse_example (protobuf wire format)--> {key: bytes list | float/int64 array}
          --decode_episode (spec-driven: reshape, cast, JPEG/PNG decode with OpenCV)--> Episode

Per-step features (``steps/...``) come out as arrays with a leading step axis
(``episode.steps["observation/image_0"]``: uint8[T, H, W, 3]); per-episode features
(``episode_metadata/...``) as Python scalars, strings or arrays in ``episode.metadata``.
Decoding errors name the shard and the record's byte offset. Each feature's values are
decoded by ``values.decode_value``; this module holds the episode around them and the
stream over the shards.
"""

from __future__ import annotations

import dataclasses
import difflib
import glob
import json
import os
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from byovla_jax.data.example_proto import (
    FeatureValue,
    ProtoDecodeError,
    is_sequence_example,
    parse_example,
    parse_sequence_example,
)
from byovla_jax.data.features import FeatureSpec, load_feature_spec
from byovla_jax.data.tfrecord import TFRecordError, iter_records
from byovla_jax.data.values import as_list, count_steps, decode_value

_STEP_PREFIX = "steps/"
_EPISODE_PREFIX = "episode_metadata/"
_DEFAULT_TEMPLATE = "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}"


class EpisodeDecodeError(TFRecordError):
    """A record whose framing is fine but whose content does not match the feature spec."""


@dataclasses.dataclass
class Episode:
    """One decoded RLDS episode.

    Attributes:
      steps: per-step features by name relative to ``steps/`` (leading axis T).
      metadata: per-episode features by name relative to ``episode_metadata/``.
      source: the shard file it came from.
      offset: byte offset of its record in that shard.
      index: position of the episode in the split (over all shards, from 0).
    """

    steps: dict[str, Any]
    metadata: dict[str, Any]
    source: str
    offset: int
    index: int

    @property
    def num_steps(self) -> int:
        """Steps in the episode: the leading length of the first per-step feature (0 with none)."""
        for v in self.steps.values():
            return len(v)
        return 0

    @property
    def instruction(self) -> str:
        """The first non-empty per-step language instruction ("" when there is none)."""
        texts = self.steps.get("language_instruction")
        if texts is None:
            return ""
        for t in texts:
            if t:
                return str(t)
        return ""


def _relative(key: str) -> str:
    for p in (_STEP_PREFIX, _EPISODE_PREFIX):
        if key.startswith(p):
            return key[len(p) :]
    return key


def _flatten_sequence_example(
    buf: bytes, spec: dict[str, FeatureSpec]
) -> tuple[dict[str, FeatureValue], dict[str, int]]:
    """SequenceExample -> flat ``{key: concatenated values}`` plus steps per key."""
    context, lists = parse_sequence_example(buf)
    by_rel = {_relative(k): k for k in spec}
    flat: dict[str, FeatureValue] = dict(context)
    steps: dict[str, int] = {}
    for name, feats in lists.items():
        key = name if name in spec else by_rel.get(name, name)
        steps[key] = len(feats)
        if any(isinstance(f, list) for f in feats):
            flat[key] = [b for f in feats for b in as_list(f)]
        else:
            arrs = [f for f in feats if f is not None]
            flat[key] = np.concatenate(arrs) if arrs else None
    return flat, steps


def _num_steps(
    flat: dict[str, FeatureValue],
    list_steps: dict[str, int],
    spec: dict[str, FeatureSpec],
    wanted: Sequence[str],
    source: str,
    offset: int,
) -> int | None:
    """The episode's number of steps, on which every wanted per-step feature must agree
    (None: no wanted feature is per-step)."""
    counts: dict[str, int] = {}
    for k in wanted:
        s = spec[k]
        if not s.sequence:
            continue
        try:
            n = list_steps.get(k, count_steps(flat[k], s))
        except ValueError as e:
            raise EpisodeDecodeError(source, offset, f"feature {k!r}: {e}") from e
        if n is not None:
            counts[k] = n
    if len(set(counts.values())) > 1:
        raise EpisodeDecodeError(
            source, offset, f"per-step features disagree on the number of steps: {counts}"
        )
    num_steps = next(iter(counts.values()), None)
    if num_steps is None and any(spec[k].sequence for k in wanted):
        raise EpisodeDecodeError(source, offset, "cannot tell the number of steps from the spec")
    return num_steps


def decode_episode(
    payload: bytes,
    spec: dict[str, FeatureSpec],
    *,
    keys: Sequence[str] | None = None,
    source: str = "<bytes>",
    offset: int = 0,
    index: int = 0,
) -> Episode:
    """Decodes one serialized episode (Example or SequenceExample) following ``spec``.

    Args:
      payload: the record's bytes.
      spec: ``load_feature_spec(features.json)``.
      keys: flat keys to decode (default: all in the spec); others are not decoded.
      source, offset, index: where the record came from, for the Episode and errors.

    Raises:
      EpisodeDecodeError: malformed protobuf, a missing key, or values that do not match
        the spec (names the key, the file and the byte offset).
    """
    wanted = list(spec) if keys is None else list(keys)
    try:
        if is_sequence_example(payload):
            flat, list_steps = _flatten_sequence_example(payload, spec)
        else:
            flat, list_steps = parse_example(payload), {}
    except ProtoDecodeError as e:
        raise EpisodeDecodeError(source, offset, str(e)) from e

    missing = [k for k in wanted if k not in flat]
    if missing:
        raise EpisodeDecodeError(
            source, offset, f"features {missing} not in the record (it has: {sorted(flat)})"
        )

    num_steps = _num_steps(flat, list_steps, spec, wanted, source, offset)

    steps: dict[str, Any] = {}
    metadata: dict[str, Any] = {}
    for k in wanted:
        s = spec[k]
        try:
            value = decode_value(flat[k], s, num_steps if s.sequence else None)
        except ValueError as e:
            raise EpisodeDecodeError(source, offset, f"feature {k!r}: {e}") from e
        (steps if s.sequence else metadata)[_relative(k)] = value
    return Episode(steps=steps, metadata=metadata, source=source, offset=offset, index=index)


def _resolve_version_dir(data_dir: str) -> str:
    if os.path.isfile(os.path.join(data_dir, "features.json")):
        return data_dir
    subdirs = sorted(
        (
            d
            for d in os.listdir(data_dir)
            if os.path.isfile(os.path.join(data_dir, d, "features.json"))
        ),
        key=lambda v: tuple(int(p) if p.isdigit() else 0 for p in v.split(".")),
    )
    if not subdirs:
        raise FileNotFoundError(
            f"{data_dir}: no features.json here or in a version subfolder (e.g. {data_dir}/1.0.0/)"
        )
    return os.path.join(data_dir, subdirs[-1])


class RLDSDataset:
    """A TFDS-built RLDS split, read as a stream of ``Episode`` (no TensorFlow).

    Args:
      data_dir: the version folder holding ``features.json`` (e.g. ``.../bridge_debug/1.0.0``)
        or the dataset folder above it (the highest version is used).
      split: split name ("train", "val", ...).
      keys: features to decode, flat ("steps/action") or relative ("action",
        "observation/image_0", "file_path"); default all.
      verify: check TFRecord CRCs.

    Example:
      for ep in RLDSDataset(".../bridge_debug", keys=["observation/image_0",
                                                       "language_instruction"]):
          first_frame = ep.steps["observation/image_0"][0]    # uint8[64, 64, 3]
    """

    def __init__(
        self,
        data_dir: str | os.PathLike,
        split: str = "train",
        *,
        keys: Sequence[str] | None = None,
        verify: bool = True,
    ):
        self.data_dir = _resolve_version_dir(os.fspath(data_dir))
        self.split = split
        self.verify = verify
        self.features = load_feature_spec(os.path.join(self.data_dir, "features.json"))
        self.info = self._load_info()
        self.name = self.info.get("name") or os.path.basename(os.path.dirname(self.data_dir))
        self.keys = self._resolve_keys(keys)
        self.shard_paths, self.shard_lengths = self._find_shards()

    def _load_info(self) -> dict[str, Any]:
        path = os.path.join(self.data_dir, "dataset_info.json")
        if not os.path.isfile(path):
            return {}
        with open(path) as f:
            return json.load(f)

    def _resolve_keys(self, keys: Sequence[str] | None) -> list[str]:
        if keys is None:
            return list(self.features)
        by_rel: dict[str, str] = {}
        for k in self.features:
            by_rel.setdefault(_relative(k), k)
        out = []
        for k in keys:
            if k in self.features:
                out.append(k)
            elif k in by_rel:
                out.append(by_rel[k])
            else:
                close = difflib.get_close_matches(k, list(self.features) + list(by_rel), n=3)
                hint = f"; did you mean {close}?" if close else ""
                raise ValueError(f"unknown feature {k!r} in {self.data_dir}/features.json{hint}")
        return out

    def _find_shards(self) -> tuple[list[str], list[int] | None]:
        splits = {s["name"]: s for s in self.info.get("splits", [])}
        if self.split in splits:
            s = splits[self.split]
            lengths = [int(n) for n in s.get("shardLengths", [])]
            template = s.get("filepathTemplate", _DEFAULT_TEMPLATE)
            fmt = self.info.get("fileFormat", "tfrecord")
            paths = []
            for i in range(len(lengths)):
                fname = (
                    template.replace("{DATASET}", self.name)
                    .replace("{SPLIT}", self.split)
                    .replace("{FILEFORMAT}", fmt)
                    .replace("{SHARD_X_OF_Y}", f"{i:05d}-of-{len(lengths):05d}")
                )
                paths.append(os.path.join(self.data_dir, fname))
            absent = [p for p in paths if not os.path.isfile(p)]
            if absent:
                raise FileNotFoundError(
                    f"split {self.split!r}: dataset_info.json lists {len(paths)} shard(s) but "
                    f"{len(absent)} are missing, e.g. {absent[0]}"
                )
            return paths, lengths
        if splits:
            raise ValueError(
                f"unknown split {self.split!r} in {self.data_dir} (known: {sorted(splits)})"
            )
        paths = sorted(glob.glob(os.path.join(self.data_dir, f"*-{self.split}.tfrecord*")))
        if not paths:
            raise FileNotFoundError(
                f"no TFRecord shards for split {self.split!r} in {self.data_dir}"
            )
        return paths, None

    @property
    def num_episodes(self) -> int | None:
        """Episodes in the split according to dataset_info.json (None when unknown)."""
        return None if self.shard_lengths is None else sum(self.shard_lengths)

    def episodes(
        self,
        *,
        start: int = 0,
        stop: int | None = None,
        shard_index: int = 0,
        num_shards: int = 1,
    ) -> Iterator[Episode]:
        """Streams episodes ``start <= index < stop`` with ``index % num_shards == shard_index``.

        The last two let several hosts split a dataset (``jax.process_index()``,
        ``jax.process_count()``). Records outside the selection are framed and
        CRC-checked but not decoded.
        """
        if not 0 <= shard_index < num_shards:
            raise ValueError(f"shard_index must be in [0, {num_shards}), got {shard_index}")
        index = 0
        for s, path in enumerate(self.shard_paths):
            n_in_shard = 0
            for offset, payload in iter_records(path, verify=self.verify):
                n_in_shard += 1
                if stop is not None and index >= stop:
                    return
                if index >= start and index % num_shards == shard_index:
                    yield decode_episode(
                        payload,
                        self.features,
                        keys=self.keys,
                        source=path,
                        offset=offset,
                        index=index,
                    )
                index += 1
            if self.shard_lengths is not None and n_in_shard != self.shard_lengths[s]:
                raise TFRecordError(
                    path,
                    os.path.getsize(path),
                    f"shard holds {n_in_shard} records but dataset_info.json says "
                    f"{self.shard_lengths[s]}; the shard is truncated or the wrong file",
                )

    def __iter__(self) -> Iterator[Episode]:
        return self.episodes()
