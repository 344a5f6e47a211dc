"""CRC32C and TFRecord framing: known vectors, both code paths, corruption reports."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from byovla_jax.data import crc as crc_mod
from byovla_jax.data.crc import crc32c, masked_crc32c
from byovla_jax.data.tfrecord import TFRecordError, frame_record, iter_records, write_records

SHARD = "bridge_dataset-train.tfrecord-00000-of-00001"

# RFC 3720 (iSCSI) appendix B.4 test vectors, plus the usual "123456789" check value.
VECTORS = [
    (b"123456789", 0xE3069283),
    (bytes(32), 0x8A9136AA),
    (b"\xff" * 32, 0x62A8AB43),
    (bytes(range(32)), 0x46DD794E),
    (bytes(range(31, -1, -1)), 0x113FDB5C),
    (b"", 0x0),
]


@pytest.mark.parametrize("data,want", VECTORS)
def test_crc32c_known_vectors_numpy_path(data, want):
    assert crc32c(data, use_extension=False) == want


@pytest.mark.parametrize("n", [4, 2047, 2048, 2049, 4097, 70001])
def test_chunked_numpy_path_matches_bytewise(n):
    data = np.random.default_rng(n).integers(0, 256, n, dtype=np.uint8).tobytes()
    bytewise = crc_mod._update_bytewise(0xFFFFFFFF, data) ^ 0xFFFFFFFF
    assert crc32c(data, use_extension=False) == bytewise
    assert crc32c(data) == bytewise  # the extension, when installed, agrees


def test_masked_crc_is_rotate_plus_delta():
    crc = 0xE3069283
    want = (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF
    assert masked_crc32c(b"123456789") == want == masked_crc32c(b"123456789", use_extension=False)


def test_roundtrip_write_read(tmp_path):
    payloads = [b"", b"a", os.urandom(5000), b"xyz" * 7]
    path = tmp_path / "x.tfrecord"
    assert write_records(path, payloads) == 4
    got = list(iter_records(path))
    assert [p for _, p in got] == payloads
    assert [o for o, _ in got] == [0, 16, 33, 5049]  # 16 bytes of framing per record
    # Resuming at a yielded offset continues from that record.
    assert [p for _, p in iter_records(path, start_offset=33)] == payloads[2:]


@pytest.fixture
def shard_copy(bridge_dir, tmp_path):
    src = bridge_dir / SHARD
    dst = tmp_path / src.name
    shutil.copyfile(src, dst)
    os.chmod(dst, 0o644)
    offsets = [o for o, _ in iter_records(dst)]
    return dst, offsets


def _flip(path, pos):
    with open(path, "r+b") as f:
        f.seek(pos)
        b = f.read(1)
        f.seek(pos)
        f.write(bytes([b[0] ^ 0x5A]))


def test_real_shard_has_25_crc_checked_records(shard_copy):
    path, offsets = shard_copy
    assert len(offsets) == 25
    assert offsets[0] == 0
    assert offsets[-1] + 16 + len(list(iter_records(path, start_offset=offsets[-1]))[0][1]) == (
        os.path.getsize(path)
    )


def test_corrupted_payload_names_file_and_offset(shard_copy):
    path, offsets = shard_copy
    _flip(path, offsets[3] + 12 + 1000)
    records = iter_records(path)
    for _ in range(3):
        next(records)  # records before the damage still read
    with pytest.raises(TFRecordError, match="payload CRC mismatch") as e:
        next(records)
    assert e.value.offset == offsets[3]
    assert str(path) in str(e.value) and f"byte offset {offsets[3]}" in str(e.value)


def test_corrupted_length_names_file_and_offset(shard_copy):
    path, offsets = shard_copy
    _flip(path, offsets[7] + 2)
    with pytest.raises(TFRecordError, match="length CRC mismatch") as e:
        list(iter_records(path))
    assert e.value.offset == offsets[7] and str(path) in str(e.value)


def test_bad_stored_crc_is_reported(shard_copy):
    path, offsets = shard_copy
    end_of_first = offsets[1] - 4  # the payload CRC of record 0
    _flip(path, end_of_first)
    with pytest.raises(TFRecordError, match="payload CRC mismatch") as e:
        next(iter_records(path))
    assert e.value.offset == 0


def test_truncated_file(shard_copy):
    path, offsets = shard_copy
    with open(path, "r+b") as f:
        f.truncate(offsets[24] + 500)
    with pytest.raises(TFRecordError, match="truncated record") as e:
        list(iter_records(path))
    assert e.value.offset == offsets[24]
    with open(path, "r+b") as f:
        f.truncate(offsets[24] + 5)
    with pytest.raises(TFRecordError, match="truncated header"):
        list(iter_records(path))


def test_frame_record_layout():
    framed = frame_record(b"hello")
    assert len(framed) == 8 + 4 + 5 + 4
    assert int.from_bytes(framed[:8], "little") == 5
    assert int.from_bytes(framed[8:12], "little") == masked_crc32c(framed[:8])
    assert framed[12:17] == b"hello"
    assert int.from_bytes(framed[17:], "little") == masked_crc32c(b"hello")
