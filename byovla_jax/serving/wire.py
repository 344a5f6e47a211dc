"""The wire protocol of ``openpi-client``: msgpack-numpy frames over a websocket.

What the client (``openpi_client.websocket_client_policy.WebsocketClientPolicy``) does:

    connect (header ``Authorization: Api-Key <key>`` when it has a key)
    recv()  -> the server's metadata, one binary msgpack frame
    loop:   send(pack(observation dict)); recv() -> a binary frame: the reply dict,
                                                  or a TEXT frame: a server error
                                                  (the client raises RuntimeError)

Arrays travel as maps ``{b"__ndarray__": True, b"data": raw bytes, b"dtype": "<f4",
b"shape": [..]}`` and numpy scalars as ``{b"__npgeneric__": True, b"data": item, b"dtype":
..}`` (openpi's ``msgpack_numpy``). This module has its own codec for that format, so the
server does not depend on the client package, and it decodes defensively: a frame that is
not msgpack, not UTF-8, or carries a malformed array raises ``ProtocolError`` with a message
that is sent back as the error text frame.

Requests (after decoding): a control message ``{"__ctrl__": "episode_start" | "episode_end"
| ..., ...}`` (the newer openpi clients; answered with ``{"__ack__": name, ...}``) or an
observation, checked by :func:`parse_observation`:

    OBS_IMAGE ("observation/image")  uint8 [H, W, 3]            required (the key is a setting)
    PROMPT    ("prompt")             str (or UTF-8 bytes)        required, not empty, at most
                                     MAX_PROMPT_BYTES (4096) bytes in UTF-8
    REGIONS   ("regions")            list of {"name": str, "kind": "object"|"background",
                                     "mask": bool or uint8 0/1 [H, W]}   optional
    EPISODE_START ("episode_start")  bool: this observation starts a new episode
    SEED      ("seed")               int in [0, 2**31): the episode's seed (at its start only)
    RETURN_EDITED ("return_edited")  bool: the reply carries the edited frame

Any other key (``observation/state``, wrist cameras, ...) is kept, unchecked, in
``Observation.fields`` (a policy that forwards them to a server reads them; others ignore
them). Every input is bounded:
the frame (the server's ``max_frame_bytes``), the prompt (``MAX_PROMPT_BYTES``), the regions
(``MAX_REGIONS``, names of at most ``MAX_NAME_BYTES``), arrays (``MAX_ARRAY_NDIM``) and the
control message's name (``MAX_NAME_BYTES``).

An error text that contains ``UNAVAILABLE`` ("the policy is unavailable") says the policy
behind the server could not be reached and the episode did not advance: the robot may send
the same observation again (``serving.retry``); any other error text is final.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import msgpack
import numpy as np

from byovla_jax.types import REGION_KINDS, Region
from byovla_jax.validate import check_images

PROTOCOL_VERSION = 1
OBS_IMAGE = "observation/image"
PROMPT = "prompt"
REGIONS = "regions"
EPISODE_START = "episode_start"
SEED = "seed"
RETURN_EDITED = "return_edited"
CTRL = "__ctrl__"
ACK = "__ack__"
EPISODE_START_CTRL = "episode_start"
EPISODE_END_CTRL = "episode_end"
SEED_RANGE = (0, 2**31)
MAX_REGIONS = 256
MAX_PROMPT_BYTES = 4096  # an instruction is a sentence; the T5 tokenizer keeps 16-64 tokens
MAX_NAME_BYTES = 256  # a region's name, a control message's name
MAX_ARRAY_NDIM = 16
UNAVAILABLE = "the policy is unavailable"  # in an error text: resend the observation later
_RESERVED = (PROMPT, REGIONS, EPISODE_START, SEED, RETURN_EDITED)  # not forwarded
_ARRAY_KINDS = "biuf"  # bool, signed, unsigned, float: nothing that can carry objects


class ProtocolError(ValueError):
    """A request the server cannot use; ``str(err)`` is the text frame sent back."""


# --------------------------------------------------------------------------------------
# Codec (openpi's msgpack_numpy format)


def _pack_default(obj):
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in _ARRAY_KINDS:
            raise TypeError(f"cannot send an array of dtype {obj.dtype}")
        return {
            b"__ndarray__": True,
            b"data": np.ascontiguousarray(obj).tobytes(),
            b"dtype": obj.dtype.str,
            b"shape": list(obj.shape),
        }
    if isinstance(obj, np.generic):
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    raise TypeError(f"cannot send a {type(obj).__name__}")


def pack(obj: Any) -> bytes:
    """msgpack bytes that ``openpi_client.msgpack_numpy.unpackb`` decodes."""
    return msgpack.packb(obj, default=_pack_default)


def _dtype(value) -> np.dtype:
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    if not isinstance(value, str):
        raise ProtocolError(f"array dtype must be a string, got {type(value).__name__}")
    try:
        dt = np.dtype(value)
    except (TypeError, ValueError) as e:
        raise ProtocolError(f"array dtype {value!r} is not a numpy dtype") from e
    if dt.kind not in _ARRAY_KINDS or dt.fields is not None or dt.subdtype is not None:
        raise ProtocolError(f"array dtype {value!r} is not allowed (bool, int, uint, float only)")
    return dt


def _object_hook(obj: dict):
    if b"__ndarray__" in obj:
        dt = _dtype(obj.get(b"dtype"))
        shape, data = obj.get(b"shape"), obj.get(b"data")
        if not isinstance(shape, (list, tuple)) or len(shape) > MAX_ARRAY_NDIM:
            raise ProtocolError(f"array shape must be a list of at most {MAX_ARRAY_NDIM} ints")
        if not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape):
            raise ProtocolError(f"array shape must hold non-negative ints, got {shape!r}")
        if not isinstance(data, bytes):
            raise ProtocolError("array data must be raw bytes")
        want = math.prod(shape) * dt.itemsize
        if len(data) != want:
            raise ProtocolError(
                f"array of shape {list(shape)} and dtype {dt.str} needs {want} bytes, "
                f"the frame has {len(data)}"
            )
        return np.frombuffer(data, dtype=dt).reshape(shape)
    if b"__npgeneric__" in obj:
        dt = _dtype(obj.get(b"dtype"))
        try:
            return dt.type(obj.get(b"data"))
        except (TypeError, ValueError, OverflowError) as e:
            raise ProtocolError(f"numpy scalar of dtype {dt.str} is malformed: {e}") from e
    return obj


def unpack(frame: bytes) -> Any:
    """Decodes one binary frame; raises ``ProtocolError`` for anything malformed."""
    try:
        return msgpack.unpackb(frame, object_hook=_object_hook, raw=False, strict_map_key=True)
    except ProtocolError:
        raise
    except UnicodeDecodeError as e:
        raise ProtocolError(f"the frame holds a string that is not valid UTF-8 ({e})") from e
    except Exception as e:  # noqa: BLE001 - msgpack raises many types on garbage
        raise ProtocolError(
            f"the frame is not valid msgpack ({type(e).__name__}: {e}); send "
            "openpi_client.msgpack_numpy.packb(dict)"
        ) from e


def decode_request(frame: bytes | str, max_frame_bytes: int) -> dict:
    """A websocket message -> the request map (observation or control message)."""
    if isinstance(frame, str):
        raise ProtocolError(
            "expected a binary msgpack frame, got a text frame; send "
            "openpi_client.msgpack_numpy.packb(dict)"
        )
    if len(frame) > max_frame_bytes:
        raise ProtocolError(
            f"the frame has {len(frame)} bytes, more than this server's limit of "
            f"{max_frame_bytes} (metadata 'max_frame_bytes'); send smaller images or masks"
        )
    request = unpack(frame)
    if not isinstance(request, dict):
        raise ProtocolError(f"expected a msgpack map (dict), got {type(request).__name__}")
    bad = [k for k in request if not isinstance(k, str)]
    if bad:
        raise ProtocolError(f"map keys must be strings, got {bad[0]!r}")
    return request


# --------------------------------------------------------------------------------------
# Observations


@dataclasses.dataclass
class Observation:
    """A validated observation."""

    image: np.ndarray  # uint8 [H, W, 3]
    prompt: str
    regions: list[Region] | None  # None: the client sent no regions
    episode_start: bool = False
    seed: int | None = None
    return_edited: bool = False
    fields: dict[str, Any] = dataclasses.field(default_factory=dict)  # the other keys


def _text(value, key: str, limit: int = MAX_NAME_BYTES) -> str:
    size = len(value) if isinstance(value, bytes) else None
    if isinstance(value, str):
        size = len(value.encode("utf-8", "surrogatepass"))
    if size is not None and size > limit:
        raise ProtocolError(
            f"{key!r} has {size} bytes (UTF-8), more than this server's limit of {limit}"
        )
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ProtocolError(f"{key!r} is not valid UTF-8 ({e})") from e
    if not isinstance(value, str):
        raise ProtocolError(f"{key!r} must be a UTF-8 string, got {type(value).__name__}")
    return value


def _flag(request: Mapping, key: str) -> bool:
    value = request.get(key, False)
    if not isinstance(value, (bool, np.bool_)):
        raise ProtocolError(f"{key!r} must be a bool, got {type(value).__name__}")
    return bool(value)


def parse_seed(value, key: str = SEED) -> int | None:
    """The request's seed field as an int in ``SEED_RANGE``, or None when it is absent;
    ProtocolError for a bool, a non-integer or a value out of range."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ProtocolError(f"{key!r} must be an int, got {type(value).__name__}")
    lo, hi = SEED_RANGE
    if not lo <= int(value) < hi:
        raise ProtocolError(f"{key!r} must be in [{lo}, {hi}), got {int(value)}")
    return int(value)


def parse_regions(value, image_shape: tuple[int, ...]) -> list[Region]:
    """The client's regions: a list of {"name", "kind", "mask"} maps matching the image."""
    if not isinstance(value, (list, tuple)):
        raise ProtocolError(
            f"{REGIONS!r} must be a list of {{'name', 'kind', 'mask'}} maps, "
            f"got {type(value).__name__}"
        )
    if len(value) > MAX_REGIONS:
        raise ProtocolError(f"{REGIONS!r} has {len(value)} entries, at most {MAX_REGIONS}")
    h, w = image_shape[:2]
    out = []
    for i, item in enumerate(value):
        where = f"{REGIONS}[{i}]"
        if not isinstance(item, dict):
            raise ProtocolError(f"{where} must be a map, got {type(item).__name__}")
        missing = [k for k in ("name", "kind", "mask") if k not in item]
        if missing:
            raise ProtocolError(f"{where} lacks {missing} (needs 'name', 'kind', 'mask')")
        name = _text(item["name"], f"{where}.name")
        if not name:
            raise ProtocolError(f"{where}.name is empty")
        kind = _text(item["kind"], f"{where}.kind")
        if kind not in REGION_KINDS:
            raise ProtocolError(f"{where}.kind must be one of {REGION_KINDS}, got {kind!r}")
        mask = item["mask"]
        if not isinstance(mask, np.ndarray) or mask.shape != (h, w):
            got = f"shape {mask.shape}" if isinstance(mask, np.ndarray) else type(mask).__name__
            raise ProtocolError(f"{where}.mask must be an array [H, W] = [{h}, {w}], got {got}")
        if mask.dtype == np.uint8:
            if mask.size and mask.max() > 1:
                raise ProtocolError(f"{where}.mask is uint8 but not 0/1")
            mask = mask.astype(bool)
        elif mask.dtype != np.bool_:
            raise ProtocolError(f"{where}.mask must be bool (or uint8 0/1), got {mask.dtype}")
        out.append(Region(name, kind, mask))
    return out


def parse_observation(request: Mapping, image_key: str = OBS_IMAGE) -> Observation:
    """Checks one observation map; raises ``ProtocolError`` naming the first problem."""
    for key in (image_key, PROMPT):
        if key not in request:
            have = ", ".join(sorted(map(repr, request))) or "none"
            raise ProtocolError(
                f"missing key {key!r} (the observation needs {image_key!r}: uint8 [H, W, 3] "
                f"and {PROMPT!r}: the instruction); keys sent: {have}"
            )
    image = request[image_key]
    if not isinstance(image, np.ndarray):
        raise ProtocolError(f"{image_key!r} must be a numpy array, got {type(image).__name__}")
    try:
        check_images(image, name=repr(image_key), batched=False)
    except ValueError as e:
        raise ProtocolError(str(e)) from e
    prompt = _text(request[PROMPT], PROMPT, MAX_PROMPT_BYTES)
    if not prompt.strip():
        raise ProtocolError(f"{PROMPT!r} is empty")
    regions = None
    if request.get(REGIONS) is not None:
        regions = parse_regions(request[REGIONS], image.shape)
    return Observation(
        image=image,
        prompt=prompt,
        regions=regions,
        episode_start=_flag(request, EPISODE_START),
        seed=parse_seed(request.get(SEED)),
        return_edited=_flag(request, RETURN_EDITED),
        fields={k: v for k, v in request.items() if k not in (image_key, *_RESERVED)},
    )


def regions_to_wire(regions) -> list[dict]:
    """Regions as the observation's ``regions`` entry (what a robot that localizes sends)."""
    return [{"name": r.name, "kind": r.kind, "mask": np.asarray(r.mask, bool)} for r in regions]
