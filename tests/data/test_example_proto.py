"""Protobuf wire-format decoding of tf.train.Example / SequenceExample."""

from __future__ import annotations

import numpy as np
import pytest

from byovla_jax.data.example_proto import (
    ProtoDecodeError,
    encode_example,
    encode_sequence_example,
    is_sequence_example,
    parse_example,
    parse_sequence_example,
)
from byovla_jax.data.tfrecord import iter_records

SHARD = "bridge_dataset-train.tfrecord-00000-of-00001"


def test_hand_written_example_bytes():
    # Example{features{feature{key:"a" value{int64_list{value:[1, -2, 300]}}}}}, unpacked
    # int64s and an unpacked float, written out by hand from the wire-format rules.
    int64_list = (
        b"\x08\x01" + b"\x08" + b"\xfe\xff\xff\xff\xff\xff\xff\xff\xff\x01" + b"\x08\xac\x02"
    )
    feature = b"\x1a" + bytes([len(int64_list)]) + int64_list
    entry = b"\x0a\x01a" + b"\x12" + bytes([len(feature)]) + feature
    float_list = b"\x0d" + np.float32(1.5).tobytes()  # field 1, wire type 5
    feature2 = b"\x12" + bytes([len(float_list)]) + float_list
    entry2 = b"\x0a\x01b" + b"\x12" + bytes([len(feature2)]) + feature2
    features = b"\x0a" + bytes([len(entry)]) + entry + b"\x0a" + bytes([len(entry2)]) + entry2
    buf = b"\x0a" + bytes([len(features)]) + features
    got = parse_example(buf)
    np.testing.assert_array_equal(got["a"], [1, -2, 300])
    assert got["a"].dtype == np.int64
    np.testing.assert_array_equal(got["b"], [1.5])


def test_packed_roundtrip_with_negative_and_large_ints():
    feats = {
        "ints": np.array([0, 1, -1, 127, 128, 2**40, -(2**63), 2**63 - 1], np.int64),
        "floats": np.array([0.5, -3.25, 1e-30], np.float32),
        "bytes": [b"", b"\x00\xff", "héllo"],
        "empty": None,
    }
    got = parse_example(encode_example(feats))
    np.testing.assert_array_equal(got["ints"], feats["ints"])
    np.testing.assert_array_equal(got["floats"], feats["floats"])
    assert got["bytes"] == [b"", b"\x00\xff", "héllo".encode()]
    assert got["empty"] is None


def test_sequence_example_roundtrip():
    context = {"id": np.array([7])}
    lists = {"x": [np.array([1.0, 2.0], np.float32), np.array([3.0, 4.0], np.float32)]}
    buf = encode_sequence_example(context, lists)
    assert is_sequence_example(buf) and not is_sequence_example(encode_example(context))
    ctx, fl = parse_sequence_example(buf)
    np.testing.assert_array_equal(ctx["id"], [7])
    assert len(fl["x"]) == 2
    np.testing.assert_array_equal(fl["x"][1], [3.0, 4.0])
    with pytest.raises(ProtoDecodeError, match="SequenceExample"):
        parse_example(buf)


@pytest.mark.parametrize(
    "buf,msg",
    [
        (b"\x0a\x05\x0a\x01", "runs past the end"),
        (b"\x0f", "wire type 7"),
        (b"\x0a\x80", "truncated varint"),
        (b"\x00\x00", "field number 0"),
    ],
)
def test_malformed_bytes_raise_with_position(buf, msg):
    with pytest.raises(ProtoDecodeError, match=msg) as e:
        parse_example(buf)
    assert "payload byte" in str(e.value)


def test_real_records_reencode_byte_identically(bridge_dir):
    """Decoding then encoding reproduces every real record exactly: nothing is lost."""
    path = bridge_dir / SHARD
    n = 0
    for _, payload in iter_records(path):
        assert encode_example(parse_example(payload)) == payload
        n += 1
    assert n == 25
