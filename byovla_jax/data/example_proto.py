"""Protobuf wire-format decoding (and encoding) of ``tf.train.Example``/``SequenceExample``.

Only the handful of messages TFDS writes are needed, so they are decoded by hand:

    Example         { Features features = 1; }
    SequenceExample { Features context = 1; FeatureLists feature_lists = 2; }
    Features        { map<string, Feature> feature = 1; }       (entry: key = 1, value = 2)
    FeatureLists    { map<string, FeatureList> feature_list = 1; }
    FeatureList     { repeated Feature feature = 1; }
    Feature         { oneof { BytesList bytes_list = 1; FloatList float_list = 2;
                              Int64List int64_list = 3; } }
    BytesList { repeated bytes value = 1; }  FloatList { repeated float value = 1; }
    Int64List { repeated int64 value = 1; }

A decoded feature is a ``list[bytes]`` (bytes_list), a float32 array (float_list), an
int64 array (int64_list) or ``None`` (a Feature with no kind set). Packed and unpacked
repeated scalars are both accepted; packed varints are decoded with numpy.
"""

from __future__ import annotations

import numpy as np

FeatureValue = list[bytes] | np.ndarray | None

_VARINT, _FIXED64, _LEN, _FIXED32 = 0, 1, 2, 5


class ProtoDecodeError(ValueError):
    """Malformed protobuf bytes; ``position`` is the byte position inside the payload."""

    def __init__(self, position: int, message: str):
        super().__init__(f"protobuf decode error at payload byte {position}: {message}")
        self.position = position


def _varint(buf: bytes, pos: int, end: int) -> tuple[int, int]:
    result = 0
    shift = 0
    start = pos
    while True:
        if pos >= end:
            raise ProtoDecodeError(start, "truncated varint")
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if b < 0x80:
            return result, pos
        shift += 7
        if shift >= 70:
            raise ProtoDecodeError(start, "varint longer than 10 bytes")


def _fields(buf: bytes, pos: int, end: int):
    """Yields (field_number, wire_type, value, value_start); LEN values are (start, stop)."""
    while pos < end:
        tag_pos = pos
        tag, pos = _varint(buf, pos, end)
        field, wire = tag >> 3, tag & 7
        if field == 0:
            raise ProtoDecodeError(tag_pos, "field number 0")
        if wire == _VARINT:
            value, pos = _varint(buf, pos, end)
            yield field, wire, value, tag_pos
        elif wire == _LEN:
            n, pos = _varint(buf, pos, end)
            if pos + n > end:
                raise ProtoDecodeError(
                    tag_pos, f"field {field}: length {n} runs past the end of its message"
                )
            yield field, wire, (pos, pos + n), tag_pos
            pos += n
        elif wire == _FIXED32:
            if pos + 4 > end:
                raise ProtoDecodeError(tag_pos, f"field {field}: truncated fixed32")
            yield field, wire, (pos, pos + 4), tag_pos
            pos += 4
        elif wire == _FIXED64:
            if pos + 8 > end:
                raise ProtoDecodeError(tag_pos, f"field {field}: truncated fixed64")
            yield field, wire, (pos, pos + 8), tag_pos
            pos += 8
        else:
            raise ProtoDecodeError(tag_pos, f"field {field}: unsupported wire type {wire}")


def _packed_varints(buf: bytes, start: int, stop: int) -> np.ndarray:
    """Decodes a packed run of varints into int64 (two's complement, as int64 fields are)."""
    b = np.frombuffer(buf, dtype=np.uint8, count=stop - start, offset=start)
    if b.size == 0:
        return np.zeros(0, np.int64)
    if b[-1] & 0x80:
        raise ProtoDecodeError(stop - 1, "truncated packed varint")
    last = b < 0x80  # True on the final byte of each value
    starts = np.concatenate([[0], np.flatnonzero(last)[:-1] + 1])
    if np.any(np.diff(np.concatenate([starts, [b.size]])) > 10):
        raise ProtoDecodeError(start, "varint longer than 10 bytes")
    value_of_byte = np.cumsum(np.concatenate([[0], last[:-1]]))
    shift = (np.arange(b.size) - starts[value_of_byte]) * 7
    groups = (b & 0x7F).astype(np.uint64) << shift.astype(np.uint64)
    return np.add.reduceat(groups, starts).view(np.int64)


def _bytes_list(buf: bytes, start: int, stop: int) -> list[bytes]:
    out = []
    for field, wire, value, _ in _fields(buf, start, stop):
        if field == 1 and wire == _LEN:
            out.append(buf[value[0] : value[1]])
    return out


def _float_list(buf: bytes, start: int, stop: int) -> np.ndarray:
    parts = []
    for field, wire, value, pos in _fields(buf, start, stop):
        if field != 1:
            continue
        if wire == _LEN:
            a, z = value
            if (z - a) % 4:
                raise ProtoDecodeError(pos, f"packed floats of {z - a} bytes (not a multiple of 4)")
            parts.append(np.frombuffer(buf, dtype="<f4", count=(z - a) // 4, offset=a))
        elif wire == _FIXED32:
            parts.append(np.frombuffer(buf, dtype="<f4", count=1, offset=value[0]))
        else:
            raise ProtoDecodeError(pos, f"FloatList value with wire type {wire}")
    if not parts:
        return np.zeros(0, np.float32)
    return np.concatenate(parts).astype(np.float32)


def _int64_list(buf: bytes, start: int, stop: int) -> np.ndarray:
    parts = []
    for field, wire, value, pos in _fields(buf, start, stop):
        if field != 1:
            continue
        if wire == _LEN:
            parts.append(_packed_varints(buf, *value))
        elif wire == _VARINT:
            parts.append(np.array([value], np.uint64).view(np.int64))
        else:
            raise ProtoDecodeError(pos, f"Int64List value with wire type {wire}")
    if not parts:
        return np.zeros(0, np.int64)
    return np.concatenate(parts)


def _feature(buf: bytes, start: int, stop: int) -> FeatureValue:
    value: FeatureValue = None
    for field, wire, span, pos in _fields(buf, start, stop):
        if wire != _LEN:
            raise ProtoDecodeError(pos, f"Feature field {field} with wire type {wire}")
        if field == 1:
            value = _bytes_list(buf, *span)
        elif field == 2:
            value = _float_list(buf, *span)
        elif field == 3:
            value = _int64_list(buf, *span)
    return value


def _map_entry(buf: bytes, start: int, stop: int) -> tuple[str, tuple[int, int] | None]:
    key = ""
    value = None
    for field, wire, span, pos in _fields(buf, start, stop):
        if wire != _LEN:
            raise ProtoDecodeError(pos, f"map entry field {field} with wire type {wire}")
        if field == 1:
            try:
                key = buf[span[0] : span[1]].decode("utf-8")
            except UnicodeDecodeError as e:
                raise ProtoDecodeError(span[0], "feature name is not UTF-8") from e
        elif field == 2:
            value = span
    return key, value


def _features(buf: bytes, start: int, stop: int) -> dict[str, FeatureValue]:
    out: dict[str, FeatureValue] = {}
    for field, wire, span, _ in _fields(buf, start, stop):
        if field == 1 and wire == _LEN:
            key, value = _map_entry(buf, *span)
            out[key] = None if value is None else _feature(buf, *value)
    return out


def _feature_lists(buf: bytes, start: int, stop: int) -> dict[str, list[FeatureValue]]:
    out: dict[str, list[FeatureValue]] = {}
    for field, wire, span, _ in _fields(buf, start, stop):
        if field == 1 and wire == _LEN:
            key, value = _map_entry(buf, *span)
            feats: list[FeatureValue] = []
            if value is not None:
                for f2, w2, s2, _ in _fields(buf, *value):
                    if f2 == 1 and w2 == _LEN:
                        feats.append(_feature(buf, *s2))
            out[key] = feats
    return out


def parse_example(buf: bytes) -> dict[str, FeatureValue]:
    """Decodes a serialized ``tf.train.Example`` into ``{name: feature value}``."""
    out: dict[str, FeatureValue] = {}
    for field, wire, span, pos in _fields(buf, 0, len(buf)):
        if field == 1 and wire == _LEN:
            out.update(_features(buf, *span))
        elif field == 2:
            raise ProtoDecodeError(
                pos, "field 2 present: this is a SequenceExample, not an Example"
            )
    return out


def parse_sequence_example(
    buf: bytes,
) -> tuple[dict[str, FeatureValue], dict[str, list[FeatureValue]]]:
    """Decodes a serialized ``tf.train.SequenceExample`` into (context, feature_lists)."""
    context: dict[str, FeatureValue] = {}
    lists: dict[str, list[FeatureValue]] = {}
    for field, wire, span, _ in _fields(buf, 0, len(buf)):
        if field == 1 and wire == _LEN:
            context.update(_features(buf, *span))
        elif field == 2 and wire == _LEN:
            lists.update(_feature_lists(buf, *span))
    return context, lists


def is_sequence_example(buf: bytes) -> bool:
    """True when the top-level message has field 2 (feature_lists), i.e. a SequenceExample."""
    return any(field == 2 for field, *_ in _fields(buf, 0, len(buf)))


# ----------------------------------------------------------------------------- encoding


def _enc_varint(n: int) -> bytes:
    n &= (1 << 64) - 1
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)


def _enc_len(field: int, payload: bytes) -> bytes:
    return _enc_varint(field << 3 | _LEN) + _enc_varint(len(payload)) + payload


def encode_feature(value: FeatureValue) -> bytes:
    """Serializes one Feature (list of bytes/str, float array, int array, or None)."""
    if value is None:
        return b""
    if isinstance(value, (list, tuple)) and all(isinstance(v, (bytes, str)) for v in value):
        items = [v.encode("utf-8") if isinstance(v, str) else v for v in value]
        return _enc_len(1, b"".join(_enc_len(1, v) for v in items))
    arr = np.asarray(value)
    if arr.dtype.kind == "f":
        return _enc_len(2, _enc_len(1, arr.astype("<f4").ravel().tobytes()))
    if arr.dtype.kind in "iub":
        packed = b"".join(_enc_varint(int(v)) for v in arr.astype(np.int64).ravel())
        return _enc_len(3, _enc_len(1, packed))
    raise ValueError(f"cannot encode a feature of dtype {arr.dtype}")


def _enc_features(features: dict[str, FeatureValue]) -> bytes:
    return b"".join(
        _enc_len(1, _enc_len(1, k.encode("utf-8")) + _enc_len(2, encode_feature(v)))
        for k, v in features.items()
    )


def encode_example(features: dict[str, FeatureValue]) -> bytes:
    """Serializes a ``tf.train.Example`` (packed scalars, map entries in dict order)."""
    return _enc_len(1, _enc_features(features))


def encode_sequence_example(
    context: dict[str, FeatureValue], feature_lists: dict[str, list[FeatureValue]]
) -> bytes:
    """Serializes a ``tf.train.SequenceExample``."""
    lists = b"".join(
        _enc_len(
            1,
            _enc_len(1, k.encode("utf-8"))
            + _enc_len(2, b"".join(_enc_len(1, encode_feature(f)) for f in feats)),
        )
        for k, feats in feature_lists.items()
    )
    return _enc_len(1, _enc_features(context)) + _enc_len(2, lists)
