"""The codec speaks openpi_client.msgpack_numpy both ways; observation checks."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from openpi_client import msgpack_numpy

from byovla_jax.serving import wire
from byovla_jax.serving.wire import ProtocolError


def test_codec_round_trips_with_openpi_client():
    obj = {
        "observation/image": np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3),
        "mask": np.eye(3, dtype=bool),
        "actions": np.linspace(-1, 1, 28, dtype=np.float32).reshape(4, 7),
        "scalar": np.float32(0.25),
        "prompt": "pick up the spoon",
        "nested": [{"x": np.int64(3)}, None, 1.5],
    }
    for decoded in (
        msgpack_numpy.unpackb(wire.pack(obj)),
        wire.unpack(msgpack_numpy.packb(obj)),
    ):
        assert decoded.keys() == obj.keys()
        for k in ("observation/image", "mask", "actions"):
            assert decoded[k].dtype == obj[k].dtype
            np.testing.assert_array_equal(decoded[k], obj[k])
        assert decoded["scalar"] == obj["scalar"] and decoded["scalar"].dtype == np.float32
        assert decoded["prompt"] == obj["prompt"]
        assert decoded["nested"][0]["x"] == 3


def _array_frame(**fields):
    arr = {b"__ndarray__": True, b"data": b"\0" * 12, b"dtype": "|u1", b"shape": [2, 2, 3]}
    arr.update({k.encode(): v for k, v in fields.items()})
    return msgpack.packb({"observation/image": arr, "prompt": "x"})


@pytest.mark.parametrize(
    "frame, message",
    [
        (b"\xc1\x00", "not valid msgpack"),
        (msgpack.packb([1, 2]), "expected a msgpack map"),
        (msgpack.packb({1: 2}), "not valid msgpack"),
        (b"\x81\xa6prompt\xa2\xff\xfe", "not valid UTF-8"),
        (_array_frame(data=b"\0" * 5), "needs 12 bytes"),
        (_array_frame(dtype="|O"), "not allowed"),
        (_array_frame(dtype="no such dtype"), "not a numpy dtype"),
        (_array_frame(shape=[2, -2, 3]), "non-negative ints"),
        ("a text frame", "expected a binary msgpack frame"),
        (b"\x80" + b"\0" * 2000, "more than this server's limit of 1000"),
    ],
    ids=[
        "not-msgpack",
        "not-a-map",
        "int-key",
        "bad-utf8",
        "short-array",
        "object-dtype",
        "bad-dtype",
        "bad-shape",
        "text-frame",
        "oversize",
    ],
)
def test_decode_refuses_malformed_frames(frame, message):
    with pytest.raises(ProtocolError, match=message):
        wire.decode_request(frame, max_frame_bytes=1000)


def test_parse_observation_reads_regions_and_flags():
    image = np.zeros((4, 5, 3), np.uint8)
    mask = np.zeros((4, 5), np.uint8)
    mask[1, 2] = 1
    obs = wire.parse_observation(
        {
            "observation/image": image,
            "prompt": b"wipe",
            "regions": [{"name": "cup", "kind": "object", "mask": mask}],
            "episode_start": True,
            "seed": 7,
            "observation/state": np.zeros(7),  # other keys are ignored
        }
    )
    assert obs.prompt == "wipe" and obs.episode_start and obs.seed == 7
    assert [(r.name, r.kind, r.area) for r in obs.regions] == [("cup", "object", 1)]
    assert wire.parse_observation({"observation/image": image, "prompt": "x"}).regions is None


def test_every_text_input_is_bounded():
    image = np.zeros((4, 5, 3), np.uint8)
    limit = wire.MAX_PROMPT_BYTES
    ok = wire.parse_observation({"observation/image": image, "prompt": "é" * (limit // 2)})
    assert len(ok.prompt.encode()) == limit  # the limit itself is accepted
    for prompt in ("x" * 2**20, "é" * (limit // 2 + 1), b"x" * (limit + 1)):
        with pytest.raises(ProtocolError, match=f"'prompt' has .* limit of {limit}"):
            wire.parse_observation({"observation/image": image, "prompt": prompt})
    mask = np.ones((4, 5), bool)
    long_name = [{"name": "c" * (wire.MAX_NAME_BYTES + 1), "kind": "object", "mask": mask}]
    with pytest.raises(ProtocolError, match=r"regions\[0\]\.name' has 257 bytes"):
        wire.parse_observation({"observation/image": image, "prompt": "x", "regions": long_name})
