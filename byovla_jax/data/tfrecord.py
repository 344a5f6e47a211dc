"""TFRecord framing, read as a stream and written, with masked CRC32C checks.

A TFRecord file is a sequence of records, each

    uint64 length (little endian) | uint32 masked_crc32c(length bytes)
    | payload (length bytes)      | uint32 masked_crc32c(payload)

Every error names the file and the byte offset of the record (and of the bad field) so
a broken shard can be located with ``dd``/``xxd``.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterable, Iterator
from typing import BinaryIO

from byovla_jax.data.crc import masked_crc32c

_HEADER = struct.Struct("<QI")
_FOOTER = struct.Struct("<I")
# A length above this is treated as corruption rather than an allocation request.
MAX_RECORD_BYTES = 1 << 31


class TFRecordError(ValueError):
    """A malformed or corrupted TFRecord file; ``path`` and ``offset`` locate the record."""

    def __init__(self, path: str, offset: int, message: str):
        super().__init__(f"{path}: record at byte offset {offset}: {message}")
        self.path = path
        self.offset = offset


def _read_exact(f: BinaryIO, n: int) -> bytes:
    out = f.read(n)
    if len(out) == n:
        return out
    parts = [out]
    got = len(out)
    while got < n:
        more = f.read(n - got)
        if not more:
            break
        parts.append(more)
        got += len(more)
    return b"".join(parts)


def iter_records(
    path: str | os.PathLike, *, verify: bool = True, start_offset: int = 0
) -> Iterator[tuple[int, bytes]]:
    """Yields ``(byte_offset, payload)`` for each record of a TFRecord file, streaming.

    Args:
      path: the file (uncompressed TFRecord).
      verify: check both masked CRC32Cs (length and payload) of every record.
      start_offset: byte offset of the first record to read (a record boundary, as
        yielded earlier), for resuming inside a large shard.

    Raises:
      TFRecordError: truncated header or payload, implausible length, or CRC mismatch,
        with the file and the record's byte offset in the message.
    """
    path = os.fspath(path)
    with open(path, "rb", buffering=1 << 20) as f:
        f.seek(start_offset)
        offset = start_offset
        while True:
            header = _read_exact(f, _HEADER.size)
            if not header:
                return
            if len(header) < _HEADER.size:
                raise TFRecordError(
                    path, offset, f"truncated header: {len(header)} of {_HEADER.size} bytes"
                )
            length, length_crc = _HEADER.unpack(header)
            if verify and masked_crc32c(header[:8]) != length_crc:
                raise TFRecordError(
                    path,
                    offset,
                    f"length CRC mismatch at byte {offset + 8} (stored {length_crc:#010x}, "
                    f"computed {masked_crc32c(header[:8]):#010x}); the file is corrupted",
                )
            if length > MAX_RECORD_BYTES:
                raise TFRecordError(path, offset, f"implausible record length {length}")
            payload = _read_exact(f, length)
            footer = _read_exact(f, _FOOTER.size)
            if len(payload) < length or len(footer) < _FOOTER.size:
                raise TFRecordError(
                    path,
                    offset,
                    f"truncated record: header says {length} payload bytes, file ends "
                    f"after {len(payload)} (+{len(footer)} CRC bytes)",
                )
            if verify:
                (data_crc,) = _FOOTER.unpack(footer)
                computed = masked_crc32c(payload)
                if computed != data_crc:
                    raise TFRecordError(
                        path,
                        offset,
                        f"payload CRC mismatch (payload bytes {offset + 12}.."
                        f"{offset + 12 + length}, stored {data_crc:#010x}, computed "
                        f"{computed:#010x}); the file is corrupted",
                    )
            yield offset, payload
            offset += _HEADER.size + length + _FOOTER.size


def frame_record(payload: bytes) -> bytes:
    """One framed record (header, payload, footer) for ``payload``."""
    length = struct.pack("<Q", len(payload))
    return (
        length
        + struct.pack("<I", masked_crc32c(length))
        + payload
        + struct.pack("<I", masked_crc32c(payload))
    )


def write_records(path: str | os.PathLike, payloads: Iterable[bytes]) -> int:
    """Writes payloads as a TFRecord file; returns the number of records written."""
    n = 0
    with open(path, "wb") as f:
        for p in payloads:
            f.write(frame_record(bytes(p)))
            n += 1
    return n
