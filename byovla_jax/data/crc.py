"""CRC32C (Castagnoli), as TFRecord framing uses it, plus TFRecord's "masked" form.

The C extension ``google_crc32c`` is used when it is installed. Otherwise a numpy
implementation runs: the message is cut into M equal chunks that are hashed side by side
(one vectorised table lookup per byte column), and the chunk CRCs are joined with a
precomputed "append L zero bytes" operator, which works because a CRC register without
its initial value and final XOR is linear over GF(2). A CRC32C of a 100 kB record takes
about a millisecond this way, against a tenth of a second byte by byte in Python.
"""

from __future__ import annotations

import functools

import numpy as np

try:  # The fast path; optional.
    import google_crc32c as _google_crc32c
except ImportError:  # pragma: no cover - depends on the environment
    _google_crc32c = None

_POLY = 0x82F63B78  # CRC32C, reflected
_MASK_DELTA = 0xA282EAD8
_U32 = 0xFFFFFFFF
# Messages shorter than this are hashed byte by byte (vectorising does not pay off).
_SMALL = 2048


def _make_table() -> np.ndarray:
    table = np.arange(256, dtype=np.uint32)
    for _ in range(8):
        table = np.where(table & 1, (table >> 1) ^ np.uint32(_POLY), table >> 1).astype(np.uint32)
    return table


_TABLE = _make_table()  # uint32[256]
_TABLE_LIST = [int(x) for x in _TABLE]


def _update_bytewise(state: int, data: bytes) -> int:
    table = _TABLE_LIST
    for b in data:
        state = table[(state ^ b) & 0xFF] ^ (state >> 8)
    return state


@functools.lru_cache(maxsize=32)
def _zeros_operator(length: int) -> tuple[tuple[int, ...], ...]:
    """Byte tables for the linear map "feed `length` zero bytes" on a 32-bit register.

    Returns four 256-entry tables T0..T3 with Z(s) = T0[s & 255] ^ T1[s >> 8 & 255] ^ ...
    """
    basis = (np.uint32(1) << np.arange(32, dtype=np.uint32)).astype(np.uint32)  # [32]
    for _ in range(length):
        basis = _TABLE[basis & 0xFF] ^ (basis >> 8)
    tables = []
    bits = (np.arange(256)[:, None] >> np.arange(8)[None, :]) & 1  # [256, 8]
    for k in range(4):
        cols = basis[8 * k : 8 * k + 8]  # images of the 8 basis bits of byte k
        picked = np.where(bits.astype(bool), cols[None, :], np.uint32(0))  # [256, 8]
        tables.append(tuple(int(x) for x in np.bitwise_xor.reduce(picked, axis=1)))
    return tuple(tables)


def _crc32c_numpy(data: bytes) -> int:
    n = len(data)
    if n < _SMALL:
        return _update_bytewise(_U32, data) ^ _U32
    # An initial register of all ones equals a zero register with the first 4 bytes
    # complemented, so every chunk can start from zero and the join stays linear.
    arr = np.frombuffer(data, dtype=np.uint8).copy()
    arr[:4] ^= 0xFF
    chunk = 1 << max(6, (int(np.sqrt(n)) - 1).bit_length())  # about sqrt(n), a power of 2
    m = -(-n // chunk)
    # Leading zero bytes leave a zero register unchanged: pad at the front.
    padded = np.zeros(m * chunk, dtype=np.uint8)
    padded[m * chunk - n :] = arr
    cols = padded.reshape(m, chunk).T.astype(np.uint32)  # [chunk, m]
    state = np.zeros(m, dtype=np.uint32)
    for col in cols:
        state = _TABLE[(state ^ col) & 0xFF] ^ (state >> 8)
    t0, t1, t2, t3 = _zeros_operator(chunk)
    s = 0
    for c in state.tolist():
        s = t0[s & 0xFF] ^ t1[(s >> 8) & 0xFF] ^ t2[(s >> 16) & 0xFF] ^ t3[s >> 24] ^ c
    return s ^ _U32


def crc32c(data: bytes | bytearray | memoryview, *, use_extension: bool = True) -> int:
    """CRC32C of ``data`` as an unsigned 32-bit int (crc32c(b"123456789") == 0xE3069283).

    Args:
      data: the bytes to hash.
      use_extension: use ``google_crc32c`` when installed (False forces the numpy path).
    """
    data = bytes(data)
    if use_extension and _google_crc32c is not None:
        return int(_google_crc32c.value(data))
    return _crc32c_numpy(data)


def masked_crc32c(data: bytes | bytearray | memoryview, *, use_extension: bool = True) -> int:
    """TFRecord's masked CRC: rotate right by 15 bits and add a constant (mod 2**32)."""
    crc = crc32c(data, use_extension=use_extension)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & _U32
