"""The RLDS reader on the real BridgeV2 slice and on small synthetic datasets."""

from __future__ import annotations

import json
import os
import shutil

import cv2
import numpy as np
import pytest

from byovla_jax.data import (
    EpisodeDecodeError,
    RLDSDataset,
    TFRecordError,
    encode_example,
    encode_sequence_example,
    iter_records,
    write_records,
)

BRIDGE_INSTRUCTIONS = {
    "put carrot on plate",
    "flip pot upright which is in sink",
    "put cup from counter or drying rack into sink",
    "turn lever vertical to front",
}


@pytest.fixture(scope="module")
def episodes(bridge_dir):
    return list(RLDSDataset(bridge_dir.parent))


def test_all_25_episodes_with_steps_instructions_images_actions(episodes, bridge_dir):
    assert len(episodes) == 25
    assert [e.index for e in episodes] == list(range(25))
    assert {e.instruction for e in episodes} == BRIDGE_INSTRUCTIONS
    assert sum(e.instruction == "put carrot on plate" for e in episodes) == 8
    for e in episodes:
        t = e.num_steps
        assert t == 10  # the debug slice keeps 10 steps per episode
        for cam in range(4):
            img = e.steps[f"observation/image_{cam}"]
            assert img.shape == (t, 64, 64, 3) and img.dtype == np.uint8
        assert e.steps["action"].shape == (t, 7) and e.steps["action"].dtype == np.float32
        assert e.steps["observation/state"].shape == (t, 7)
        assert e.steps["language_embedding"].shape == (t, 512)
        assert e.steps["is_first"].dtype == np.bool_
        np.testing.assert_array_equal(e.steps["is_first"], np.arange(t) == 0)
        assert set(e.steps["language_instruction"]) == {e.instruction}
        assert np.isfinite(e.steps["action"]).all()
        assert ((e.steps["action"][:, 6] >= 0) & (e.steps["action"][:, 6] <= 1)).all()  # gripper
        assert e.metadata["file_path"].endswith(".npy")
        assert isinstance(e.metadata["episode_id"], int)
        assert e.source.endswith("tfrecord-00000-of-00001")
    assert episodes[4].instruction == "put carrot on plate"
    assert episodes[0].metadata["episode_id"] == 5


def test_values_match_the_raw_record_bytes(episodes):
    """Independent of the decoder: actions are a packed float run in the record, and
    image_0 of step 0 is the first JPEG after its key."""
    e = episodes[3]
    ((_, payload),) = list(iter_records(e.source, start_offset=e.offset))[:1]
    assert e.steps["action"].astype("<f4").tobytes() in payload
    assert e.steps["observation/state"].astype("<f4").tobytes() in payload
    key = payload.index(b"steps/observation/image_0")
    start = payload.index(b"\xff\xd8\xff", key)
    end = payload.index(b"\xff\xd9", start) + 2
    bgr = cv2.imdecode(np.frombuffer(payload[start:end], np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(e.steps["observation/image_0"][0], bgr[:, :, ::-1])


def test_key_selection_and_unknown_key(bridge_dir):
    ds = RLDSDataset(bridge_dir, keys=["observation/image_0", "steps/action", "episode_id"])
    ep = next(iter(ds))
    assert set(ep.steps) == {"observation/image_0", "action"}
    assert set(ep.metadata) == {"episode_id"}
    with pytest.raises(ValueError, match="did you mean"):
        RLDSDataset(bridge_dir, keys=["observation/image0"])


def test_streaming_selection_and_host_striding(bridge_dir):
    ds = RLDSDataset(bridge_dir, keys=["language_instruction"])
    assert [e.index for e in ds.episodes(start=5, stop=9)] == [5, 6, 7, 8]
    parts = [[e.index for e in ds.episodes(shard_index=i, num_shards=3)] for i in range(3)]
    assert sorted(sum(parts, [])) == list(range(25)) and parts[1][:3] == [1, 4, 7]
    with pytest.raises(ValueError, match="shard_index"):
        next(ds.episodes(shard_index=3, num_shards=3))


def test_listed_but_missing_split_is_a_clear_error(bridge_dir):
    with pytest.raises(FileNotFoundError, match="missing"):
        RLDSDataset(bridge_dir, split="val")  # dataset_info lists it; the slice omits it
    with pytest.raises(ValueError, match="unknown split"):
        RLDSDataset(bridge_dir, split="test")


def _copy_dataset(bridge_dir, tmp_path):
    dst = tmp_path / "1.0.0"
    shutil.copytree(bridge_dir, dst)
    for p in dst.iterdir():
        os.chmod(p, 0o644)
    return dst, next(dst.glob("*.tfrecord-*"))


def test_corrupted_shard_error_names_file_and_offset(bridge_dir, tmp_path):
    dst, shard = _copy_dataset(bridge_dir, tmp_path)
    offsets = [o for o, _ in iter_records(shard)]
    with open(shard, "r+b") as f:
        f.seek(offsets[11] + 12 + 5000)
        b = f.read(1)
        f.seek(-1, 1)
        f.write(bytes([b[0] ^ 1]))
    ds = RLDSDataset(dst, keys=["language_instruction"])
    with pytest.raises(TFRecordError, match="CRC mismatch") as e:
        list(ds)
    assert str(shard) in str(e.value) and f"byte offset {offsets[11]}" in str(e.value)


def test_broken_protobuf_without_crc_check_names_file_and_offset(bridge_dir, tmp_path):
    dst, shard = _copy_dataset(bridge_dir, tmp_path)
    offsets = [o for o, _ in iter_records(shard)]
    with open(shard, "r+b") as f:
        f.seek(offsets[2] + 12)  # first byte of the payload: the Example's first tag
        f.write(b"\x0f")
    ds = RLDSDataset(dst, keys=["language_instruction"], verify=False)
    with pytest.raises(EpisodeDecodeError, match="wire type 7") as e:
        list(ds)
    assert e.value.offset == offsets[2] and str(shard) in str(e.value)


def test_shard_with_fewer_records_than_dataset_info(bridge_dir, tmp_path):
    dst, shard = _copy_dataset(bridge_dir, tmp_path)
    payloads = [p for _, p in iter_records(shard)][:24]
    write_records(shard, payloads)
    with pytest.raises(TFRecordError, match="holds 24 records but dataset_info.json says 25"):
        list(RLDSDataset(dst, keys=["episode_id"]))


def _spec(features):
    return {"featuresDict": {"features": features}}


def _step_spec(features):
    return {
        "pythonClassName": "tensorflow_datasets.core.features.dataset_feature.Dataset",
        "sequence": {"feature": _spec(features), "length": "-1"},
    }


def _tensor(shape, dtype, cls="tensor_feature.Tensor", encoding="none"):
    return {
        "pythonClassName": f"tensorflow_datasets.core.features.{cls}",
        "tensor": {
            "shape": {"dimensions": [str(d) for d in shape]},
            "dtype": dtype,
            "encoding": encoding,
        },
    }


def _image(shape, fmt="png"):
    return {
        "pythonClassName": "tensorflow_datasets.core.features.image_feature.Image",
        "image": {
            "shape": {"dimensions": [str(d) for d in shape]},
            "dtype": "uint8",
            "encodingFormat": fmt,
        },
    }


TEXT = {"pythonClassName": "tensorflow_datasets.core.features.text_feature.Text", "text": {}}


def _synthetic(tmp_path, sequence: bool, steps=(3, 5)):
    """A tiny odd-sized RLDS dataset (5x7 PNG frames, 3-D actions, int16 bytes tensors)."""
    spec = _spec(
        {
            "steps": _step_spec(
                {
                    "observation": _spec({"rgb": _image((5, 7, 3))}),
                    "action": _tensor((3,), "float32"),
                    "flag": _tensor((), "bool", cls="scalar.Scalar"),
                    "raw": _tensor((2,), "int16", encoding="bytes"),
                    "language_instruction": TEXT,
                }
            ),
            "episode_metadata": _spec({"episode_id": _tensor((), "int32", cls="scalar.Scalar")}),
        }
    )
    d = tmp_path / "toy" / "0.1.0"
    d.mkdir(parents=True)
    (d / "features.json").write_text(json.dumps(spec))
    rng = np.random.default_rng(0)
    truth, payloads = [], []
    for i, t in enumerate(steps):
        rgb = rng.integers(0, 256, (t, 5, 7, 3), dtype=np.uint8)
        action = rng.normal(size=(t, 3)).astype(np.float32)
        flag = np.arange(t) % 2 == 0
        raw = rng.integers(-500, 500, (t, 2)).astype(np.int16)
        text = [f"task {i}"] * t
        pngs = [cv2.imencode(".png", im[:, :, ::-1])[1].tobytes() for im in rgb]
        truth.append((rgb, action, flag, raw, text, i + 100))
        if sequence:
            lists = {
                "steps/observation/rgb": [[p] for p in pngs],
                "steps/action": list(action),
                "steps/flag": [np.array([f], np.int64) for f in flag],
                "steps/raw": [[r.tobytes()] for r in raw],
                "steps/language_instruction": [[s] for s in text],
            }
            payloads.append(
                encode_sequence_example({"episode_metadata/episode_id": np.array([i + 100])}, lists)
            )
        else:
            payloads.append(
                encode_example(
                    {
                        "steps/observation/rgb": pngs,
                        "steps/action": action,
                        "steps/flag": flag.astype(np.int64),
                        "steps/raw": [r.tobytes() for r in raw],
                        "steps/language_instruction": text,
                        "episode_metadata/episode_id": np.array([i + 100]),
                    }
                )
            )
    write_records(d / "toy-train.tfrecord-00000-of-00001", payloads)
    return d, truth


@pytest.mark.parametrize("sequence", [False, True], ids=["Example", "SequenceExample"])
def test_synthetic_dataset_without_dataset_info(tmp_path, sequence):
    d, truth = _synthetic(tmp_path, sequence)
    eps = list(RLDSDataset(d.parent))  # version folder found; shards found by glob
    assert len(eps) == len(truth)
    for ep, (rgb, action, flag, raw, text, eid) in zip(eps, truth, strict=True):
        assert ep.num_steps == len(rgb)
        np.testing.assert_array_equal(ep.steps["observation/rgb"], rgb)
        np.testing.assert_array_equal(ep.steps["action"], action)
        np.testing.assert_array_equal(ep.steps["flag"], flag)
        np.testing.assert_array_equal(ep.steps["raw"], raw)
        assert ep.steps["raw"].dtype == np.int16
        assert list(ep.steps["language_instruction"]) == text
        assert ep.metadata["episode_id"] == eid


def test_values_that_do_not_fit_the_spec(tmp_path):
    d, _ = _synthetic(tmp_path, sequence=False, steps=(3,))
    bad = encode_example(
        {
            "steps/observation/rgb": [b"not an image"] * 3,
            "steps/action": np.zeros(9, np.float32),
            "steps/flag": np.zeros(3, np.int64),
            "steps/raw": [bytes(4)] * 3,
            "steps/language_instruction": ["x"] * 3,
            "episode_metadata/episode_id": np.array([1]),
        }
    )
    shard = d / "toy-train.tfrecord-00000-of-00001"
    write_records(shard, [bad])
    with pytest.raises(EpisodeDecodeError, match="'steps/observation/rgb'.*does not decode") as e:
        list(RLDSDataset(d))
    assert "byte offset 0" in str(e.value)
    wrong_steps = encode_example({"steps/action": np.zeros(10, np.float32)})
    write_records(shard, [wrong_steps])
    with pytest.raises(EpisodeDecodeError, match="not a whole number of steps"):
        list(RLDSDataset(d, keys=["action"]))
    write_records(shard, [encode_example({"steps/flag": np.zeros(3, np.int64)})])
    with pytest.raises(EpisodeDecodeError, match=r"\['steps/action'\] not in the record"):
        list(RLDSDataset(d, keys=["action", "flag"]))
