"""SAM3 segmentation: mask/identity rules on hand-made masks, the post-processing against the
official processor's code, tiny random SAM3 image and video checkpoints through the loading
path (batched prompts, tracking a moving disc, loss and re-detection, bounded memory), the
localizer's episode logic, real weights when present."""

from __future__ import annotations

import json
import os
import pathlib
import sys
import types

import cv2
import numpy as np
import pytest
from chat_server import CountingVlm

from byovla_jax.localize import LOCALIZERS
from byovla_jax.localize.sam3 import (
    Sam3Segmenter,
    VlmSam3Localizer,
    assign_instances,
    instances,
    mask_iou,
    nms_masks,
)
from byovla_jax.localize.sam3_random import save_random_sam3, set_tracker_presence
from byovla_jax.localize.vlm import Proposal, VlmClient, VlmTimeoutError
from byovla_jax.types import Region

H, W = 37, 53  # frames are neither square nor the model's size


def disc(center, radius=6, shape=(H, W)) -> np.ndarray:
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    return (xs - center[0]) ** 2 + (ys - center[1]) ** 2 <= radius**2


def disc_clip(n=6) -> list[np.ndarray]:
    """A red disc moving right over a grey table, uint8[H, W, 3] frames."""
    frames = []
    for t in range(n):
        frame = np.full((H, W, 3), 120, np.uint8)
        frame[disc((10 + 5 * t, 18))] = (220, 30, 30)
        frames.append(frame)
    return frames


# -- masks and identities (numpy) ------------------------------------------------------


def test_mask_iou_and_nms():
    a, b, c = disc((10, 10)), disc((12, 10)), disc((40, 25))
    ious = mask_iou(np.stack([a, b]), np.stack([a, c, np.zeros_like(a)]))
    assert ious.shape == (2, 3)
    assert ious[0, 0] == pytest.approx(1.0) and ious[0, 1] == 0.0 and ious[1, 2] == 0.0
    assert 0.5 < ious[1, 0] < 1.0
    masks = np.stack([a, b, c])
    assert nms_masks([0.5, 0.9, 0.7], masks, 0.1) == [1, 2]  # b swallows a (same disc)
    assert nms_masks([0.5, 0.9, 0.7], masks, 1.0) == [1, 2, 0]  # 1 keeps all, by score
    assert nms_masks([], np.zeros((0, H, W), bool), 0.1) == []


def test_assign_instances_follows_two_moving_discs_of_one_name():
    # Two cups (prompt 0) and a plate (prompt 1); the cups move 3 px per frame.
    tracks = [disc((10, 10)), disc((40, 25)), disc((25, 10))]
    prompts = [0, 0, 1]
    dets = [disc((43, 25)), disc((13, 10)), disc((25, 11))]  # order shuffled
    assert assign_instances(prompts, np.stack(tracks), [False] * 3, [0, 0, 1], np.stack(dets)) == [
        1,
        0,
        2,
    ]
    # The plate is never matched to a cup track, however well it overlaps.
    assert assign_instances([0], np.stack([tracks[2]]), [False], [1], np.stack([dets[2]])) == [None]
    # A third cup is new; a lost cup is found again where it reappears, far from its last mask.
    out = assign_instances(
        prompts,
        np.stack(tracks),
        [False, True, False],
        [0, 0],
        np.stack([disc((13, 10)), disc((45, 5))]),
    )
    assert out == [0, 1]
    out = assign_instances(
        prompts, np.stack(tracks), [False] * 3, [0, 0], np.stack([disc((13, 10)), disc((45, 5))])
    )
    assert out == [0, None]
    assert assign_instances([], np.zeros((0, H, W), bool), [], [0], np.stack([dets[0]])) == [None]


# -- post-processing against the official processor --------------------------------------


class FakeOutputs:
    """The fields of ``Sam3ImageSegmentationOutput`` the post-processing reads."""

    def __init__(self, n=2, q=5, size=16, seed=0):
        import torch

        g = torch.Generator().manual_seed(seed)
        self.pred_logits = torch.randn(n, q, generator=g) * 3
        self.presence_logits = torch.randn(n, 1, generator=g) + 2
        self.pred_masks = torch.randn(n, q, size, size, generator=g) * 4
        xy = torch.rand(n, q, 2, generator=g) * 0.5
        self.pred_boxes = torch.cat([xy, xy + 0.1 + torch.rand(n, q, 2, generator=g) * 0.4], -1)

    def __getitem__(self, k):
        return getattr(self, k)


@pytest.fixture
def official_processor(monkeypatch):
    """``Sam3ImageProcessor`` importable without torchvision (only its NMS import needs it;
    the post-processing methods under test are pure torch)."""
    pytest.importorskip("torch")
    import transformers.image_processing_backends  # noqa: F401  (before the stand-in below)

    for name in ("torchvision", "torchvision.ops", "torchvision.ops.boxes"):
        if name not in sys.modules:
            monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    sys.modules["torchvision.ops.boxes"].batched_nms = None
    monkeypatch.delitem(
        sys.modules, "transformers.models.sam3.image_processing_sam3", raising=False
    )
    from transformers.models.sam3.image_processing_sam3 import Sam3ImageProcessor

    return Sam3ImageProcessor


def test_postprocessing_matches_the_official_processor(official_processor):
    out = FakeOutputs()
    ours = instances(out, (H, W), score_threshold=0.3, mask_threshold=0.5, nms_iou=1.0)
    ref = official_processor.post_process_instance_segmentation(
        None, out, threshold=0.3, mask_threshold=0.5, target_sizes=[(H, W)] * 2
    )
    for p, r in enumerate(ref):
        mine = sorted((d for d in ours if d.prompt == p), key=lambda d: -d.score)
        order = np.argsort(-r["scores"].numpy(), kind="stable")
        keep = [i for i in order if r["masks"][i].any()]  # we drop empty masks
        assert len(mine) == len(keep) > 0
        for d, i in zip(mine, keep, strict=True):
            assert d.score == pytest.approx(float(r["scores"][i]), rel=1e-6)
            np.testing.assert_array_equal(d.mask, r["masks"][i].numpy().astype(bool))
            np.testing.assert_allclose(d.box, r["boxes"][i].numpy(), rtol=1e-5, atol=1e-5)


def test_masks_come_back_where_they_were_on_the_square_input():
    # A mask over the right half of the model's square grid covers the right half of the
    # frame (the processor squashes the whole frame into the square; no padding).
    import torch

    out = FakeOutputs(n=1, q=1)
    out.pred_logits[:] = out.presence_logits[:] = 10.0
    out.pred_masks[:] = -10.0
    out.pred_masks[..., 8:] = 10.0
    (d,) = instances(out, (H, W), nms_iou=1.0)
    assert d.mask[:, : W // 2 - 1].sum() == 0 and d.mask[:, W // 2 + 1 :].all()
    out.pred_boxes[:] = torch.tensor([0.5, 0.0, 1.0, 1.0])
    (d,) = instances(out, (H, W), nms_iou=1.0)
    assert d.box == pytest.approx((W / 2, 0.0, W, H))


# -- tiny random checkpoints -------------------------------------------------------------


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    pytest.importorskip("torch")
    root = tmp_path_factory.mktemp("sam3")
    video = save_random_sam3(root / "video", video=True)
    return video, save_random_sam3(root / "image", video=False)


def segmenter(path, **kwargs) -> Sam3Segmenter:
    # Random weights: a score threshold of 0 keeps queries; NMS at IoU 0 keeps one instance
    # per prompt unless masks are disjoint.
    opts = dict(device="cpu", score_threshold=0.0, nms_iou=0.0, local_files_only=True)
    return Sam3Segmenter(str(path), **{**opts, **kwargs})


@pytest.fixture(scope="module")
def video_seg(checkpoints):
    return segmenter(checkpoints[0], redetect_every=3)


@pytest.fixture(scope="module")
def image_seg(checkpoints):
    return segmenter(checkpoints[1], redetect_every=1)


def test_tiny_checkpoints_load_with_their_settings(video_seg, image_seg):
    for seg in (video_seg, image_seg):
        assert seg.image_size == 56 and seg.mean == (0.5,) * 3 and seg.device == "cpu"
    assert video_seg.tracker is not None and video_seg.memory_frames == 4
    assert image_seg.tracker is None and type(image_seg.detector).__name__ == "Sam3Model"


def test_detect_batches_every_prompt_into_one_call(image_seg):
    import torch

    calls = []
    hook = image_seg.detector.detr_decoder.register_forward_hook(
        lambda mod, args, kwargs_out: calls.append(1)
    )
    frame = disc_clip(1)[0]
    image_seg.reset()
    image_seg.nms_iou = 1.0  # keep every query: several instances per prompt
    try:
        names = ["blue cup", "towel", "red disc"]
        image_seg.names = [(n, "object") for n in names]
        with torch.no_grad():
            vision = image_seg.detector.get_vision_features(pixel_values=image_seg.pixels(frame))
            dets = image_seg.detect(vision, (H, W))
    finally:
        hook.remove()
        image_seg.nms_iou = 0.0
        image_seg.reset()
    assert len(calls) == 1  # one decoder pass for all three prompts
    masks = np.stack([d.mask for d in dets])
    assert masks.dtype == np.bool_ and masks.shape == (len(dets), H, W) and len(dets) > 3
    assert {d.prompt for d in dets} == {0, 1, 2}
    assert all(0.0 <= d.score <= 1.0 for d in dets)


def test_names_map_back_by_prompt(image_seg):
    frame = disc_clip(1)[0]
    image_seg.reset()
    together = image_seg(frame, ["blue cup", "towel"], ["wall"])
    image_seg.reset()
    alone = image_seg(frame, ["towel"], [])
    image_seg.reset()
    assert [(r.name, r.kind) for r in together] == [
        ("blue cup", "object"),
        ("towel", "object"),
        ("wall", "background"),
    ]
    # The towel's mask does not depend on what else was asked: rows are prompts.
    np.testing.assert_array_equal(together[1].mask, alone[0].mask)
    for r in together:
        assert r.mask.shape == (H, W) and r.mask.dtype == np.bool_ and r.mask.any()


def test_duplicates_are_separate_regions(image_seg):
    image_seg.reset()
    image_seg.nms_iou = 1.0
    try:
        regions = image_seg(disc_clip(1)[0], ["red disc"], [])
    finally:
        image_seg.nms_iou = 0.0
        image_seg.reset()
    assert [r.name for r in regions] == ["red disc"] + [f"red disc #{k}" for k in range(2, 9)]


def test_tracking_a_moving_disc_keeps_identities(video_seg, image_seg):
    clip = disc_clip(7)
    video_seg.reset()
    image_seg.reset()
    steps, tracked, framewise = [], [], []
    for frame in clip:
        tracked.append(video_seg(frame, ["red disc"], ["table"]))
        steps.append(video_seg.last_step)
        framewise.append(image_seg(frame, ["red disc"], ["table"]))
    assert steps == ["detect", "track", "track", "detect", "track", "track", "detect"]
    for regions in tracked:  # one identity per object, through detection and tracking
        assert [(r.name, r.kind) for r in regions] == [
            ("red disc", "object"),
            ("table", "background"),
        ]
        assert all(r.mask.shape == (H, W) and r.mask.dtype == np.bool_ for r in regions)
        assert all(r.area > 0 for r in regions)
    # Where both detect (same detector weights), the masks are the frame-by-frame masks.
    for t in (0, 3, 6):
        assert [r.name for r in framewise[t]] == [r.name for r in tracked[t]]
        for a, b in zip(tracked[t], framewise[t], strict=True):
            np.testing.assert_array_equal(a.mask, b.mask)
    assert video_seg.drain_notes() == []


def test_a_lost_track_triggers_redetection_and_is_reported(video_seg):
    clip = disc_clip(5)
    video_seg.reset()
    video_seg(clip[0], ["red disc"], [])
    set_tracker_presence(video_seg.video_model, -10.0)  # the tracker now loses everything
    try:
        (r,) = video_seg(clip[1], ["red disc"], [])
        assert video_seg.last_step == "track+detect" and r.name == "red disc" and r.area > 0
        notes = video_seg.drain_notes()
        assert any("'red disc' lost by the tracker" in n for n in notes)
        assert any("found again" in n for n in notes)
        video_seg.score_threshold = 1.0  # and the detector finds nothing either
        (r,) = video_seg(clip[2], ["red disc"], [])
        assert video_seg.last_step == "track+detect"
        assert r.name == "red disc" and r.area == 0  # reported, not dropped
        assert any("reported with an empty mask" in n for n in video_seg.drain_notes())
        (r,) = video_seg(clip[3], ["red disc"], [])  # nothing left to track: look again
        assert video_seg.last_step == "detect" and r.area == 0
    finally:
        set_tracker_presence(video_seg.video_model, 10.0)
        video_seg.score_threshold = 0.0
    (r,) = video_seg(clip[4], ["red disc"], [])
    assert r.name == "red disc" and r.area > 0
    assert any("found again" in n for n in video_seg.drain_notes())
    video_seg.reset()


def test_zero_detections_give_no_region_and_a_note(checkpoints):
    seg = segmenter(checkpoints[1], redetect_every=1, score_threshold=1.0)
    assert seg(disc_clip(1)[0], ["red disc"], ["table"]) == []
    (note,) = seg.drain_notes()
    assert "found none of 'red disc', 'table'" in note


def test_tracker_memory_stays_bounded(checkpoints):
    seg = segmenter(checkpoints[0], redetect_every=0)  # detect once, then only track
    sizes = []
    for t in range(12):
        frame = np.roll(disc_clip(1)[0], t, axis=1)
        seg(frame, ["red disc"], [])
        sizes.append(seg.stored_frames())
    assert seg.last_step == "track"
    # window of 4 frames + the seed frame + the current frame, for one object
    assert max(sizes[6:]) == sizes[-1] <= 1 + 4 + 1 + 1
    short = segmenter(checkpoints[0], redetect_every=0, tracker_memory=1)
    for t in range(4):
        short(np.roll(disc_clip(1)[0], t, axis=1), ["red disc"], [])
    assert short.last_step == "track" and short.stored_frames() == 3  # frame, seed, last
    with pytest.raises(ValueError, match="tracker_memory"):
        segmenter(checkpoints[0], tracker_memory=3)


def test_bad_input_gives_clear_errors(checkpoints, image_seg):
    frame = disc_clip(1)[0]
    with pytest.raises(ValueError, match="no names to segment"):
        image_seg(frame, [], [])
    with pytest.raises(ValueError, match="no names to segment"):
        image_seg(frame, [" ", ""], [])
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        image_seg(frame[..., 0], ["cup"], [])
    with pytest.raises(ValueError, match="uint8"):
        image_seg(frame.astype(np.float32), ["cup"], [])
    with pytest.raises(ValueError, match="needs a SAM3 video checkpoint"):
        segmenter(checkpoints[1], redetect_every=5)
    with pytest.raises(ValueError, match="score_threshold"):
        segmenter(checkpoints[1], score_threshold=1.5)
    with pytest.raises(ValueError, match="mask_threshold"):
        segmenter(checkpoints[1], mask_threshold=1.0)
    with pytest.raises(ValueError, match="redetect_every"):
        segmenter(checkpoints[1], redetect_every=-1)
    from byovla_jax.paths import PathError

    with pytest.raises(PathError, match="SAM3 model folder"):
        Sam3Segmenter(str(checkpoints[1]) + "_missing", redetect_every=1)


def test_a_new_frame_size_or_new_names_start_a_new_episode(image_seg):
    image_seg.reset()
    image_seg(disc_clip(1)[0], ["red disc"], [])
    regions = image_seg(np.zeros((20, 30, 3), np.uint8), ["towel"], [])
    assert [r.name for r in regions] == ["towel"] and regions[0].mask.shape == (20, 30)
    assert image_seg.frame_index == 0
    image_seg.reset()


# -- the localizer -----------------------------------------------------------------------


def test_localizer_is_registered_and_tracks_one_episode(video_seg):
    vlm = CountingVlm(Proposal(("red disc",), ("table",)))
    loc = LOCALIZERS.create("vlm_sam3", vlm=vlm, segmenter=video_seg)
    assert isinstance(loc, VlmSam3Localizer)
    for frame in disc_clip(3):
        regions = loc.localize(frame, "put the carrot on the plate")
        assert [r.name for r in regions] == ["red disc", "table"]
        assert all(isinstance(r, Region) and r.mask.shape == (H, W) for r in regions)
    assert vlm.calls == 1 and video_seg.last_step == "track"
    loc.reset()
    assert video_seg.frame_index == -1 and loc.notes == []
    loc.localize(disc_clip(1)[0], "put the carrot on the plate")
    assert vlm.calls == 2 and video_seg.last_step == "detect"
    vlm.proposal = Proposal(("towel",), ())
    video_seg.score_threshold = 1.0
    try:  # a new task: names asked again, and new names detected afresh
        assert loc.localize(disc_clip(1)[0], "wipe the table") == []
    finally:
        video_seg.score_threshold = 0.0
    assert vlm.calls == 3 and any("found none" in n for n in loc.notes)
    loc.reset()


def test_localizer_vlm_failure_and_chat_server(video_seg):
    from chat_server import ChatServer, Reply

    frame = disc_clip(1)[0]
    loc = VlmSam3Localizer(vlm=CountingVlm(error=VlmTimeoutError("no answer")), segmenter=video_seg)
    assert loc.localize(frame, "x") == [] and "no answer" in loc.notes[0]
    with pytest.raises(ValueError, match="on_vlm_error"):
        VlmSam3Localizer(vlm=CountingVlm(), segmenter=video_seg, on_vlm_error="ignore")
    answer = json.dumps({"not_relevant_objects": ["red disc"], "not_relevant_backgrounds": []})
    with ChatServer([Reply(answer)]) as server:
        vlm = VlmClient("test-model", server.base_url, "sk-test", total_timeout_s=5.0)
        loc = VlmSam3Localizer(vlm=vlm, segmenter=video_seg)
        loc.reset()
        first = loc.localize(frame, "put carrot on plate")
        second = loc.localize(frame, "put carrot on plate")
    assert len(server.requests) == 1
    assert [r.name for r in first] == [r.name for r in second] == ["red disc"]
    loc.reset()


def test_scripts_accept_the_localizer_by_name(checkpoints):
    """``run_byovla`` (``build_localizer``) and the kitchenette evaluation build "vlm_sam3"
    from config options, like any registered localizer."""
    from byovla_jax.kitchenette import evaluation as kitchenette_eval
    from byovla_jax.runs.components import build_localizer
    from experiments.configs import kitchenette_eval as eval_config

    options = {
        "vlm_kwargs": {"model": "m", "base_url": "http://127.0.0.1:9/v1", "api_key": "sk-x"},
        "segmenter_kwargs": {
            "model": str(checkpoints[0]),
            "device": "cpu",
            "local_files_only": True,
        },
    }
    loc = build_localizer("vlm_sam3", options)
    assert isinstance(loc, VlmSam3Localizer) and loc.segmenter.redetect_every == 16
    config = eval_config.get_config("smoke")
    config.localizer.name = "vlm_sam3"
    config.localizer.options = options
    with pytest.raises(ValueError, match="byovla_support_relevant's localizer"):
        kitchenette_eval.validate(config)  # that method gives the oracle its counter
    config.methods = "vla,byovla,byovla_nosens"
    kitchenette_eval.validate(config)
    episode = kitchenette_eval.episode_localizer("byovla", config)
    assert isinstance(episode, VlmSam3Localizer)
    assert episode.segmenter.detector is loc.segmenter.detector  # weights loaded once
    config.localizer.options = {**options, "vlm_kwargs": None}
    with pytest.raises(ValueError, match="localizer PartSpec.name='vlm_sam3'.*no API key"):
        kitchenette_eval.validate(config)
    config.localizer.name = "sam4"
    with pytest.raises(ValueError, match="unknown localizer 'sam4'"):
        kitchenette_eval.validate(config)


@pytest.mark.slow  # a subprocess importing JAX and torch: about a minute on 2 busy cores
def test_run_byovla_cli_with_vlm_sam3(checkpoints, tmp_path):
    import subprocess

    from chat_server import ChatServer, Reply

    cv2.imwrite(str(tmp_path / "frame.png"), cv2.cvtColor(disc_clip(1)[0], cv2.COLOR_RGB2BGR))
    answer = json.dumps({"not_relevant_objects": ["red disc"], "not_relevant_backgrounds": []})
    repo = pathlib.Path(__file__).resolve().parents[2]
    with ChatServer([Reply(answer)]) as server:
        vlm_env = {
            "BYOVLA_VLM_BASE_URL": server.base_url,
            "BYOVLA_VLM_MODEL": "m",
            "BYOVLA_VLM_API_KEY": "sk-x",
        }
        proc = subprocess.run(
            [
                sys.executable,
                str(repo / "experiments" / "run_byovla.py"),
                f"--image={tmp_path / 'frame.png'}",
                "--instruction=put the carrot on the plate",
                f"--output_dir={tmp_path / 'out'}",
                f"--config={repo / 'experiments' / 'configs' / 'run_byovla.py'}:vlm_sam3",
                f"--config.localizer.options.segmenter_kwargs.model={checkpoints[0]}",
                "--config.localizer.options.segmenter_kwargs.score_threshold=0.0",
                "--config.localizer.options.segmenter_kwargs.local_files_only=True",
                "--config.byovla.selector.name=all",  # no probe compilation
                "--platform=cpu",
            ],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=repo,
            env={**os.environ, **vlm_env, "PYTHONPATH": str(repo), "JAX_PLATFORMS": "cpu"},
        )
    assert proc.returncode == 0, proc.stderr[-3000:]
    regions = json.loads((tmp_path / "out" / "report.json").read_text())["regions"]
    assert [r["name"] for r in regions] == ["red disc"] and regions[0]["edited"]


# -- real checkpoints ----------------------------------------------------------------------


@pytest.mark.weights
def test_real_sam3_on_a_bridge_frame():
    path = os.environ.get("BYOVLA_SAM3_PATH")
    if not path or not pathlib.Path(path).is_dir():
        pytest.skip("set BYOVLA_SAM3_PATH to a local SAM3 checkpoint folder (e.g. facebook/sam3)")
    from byovla_jax.localize import grounded

    seg = Sam3Segmenter(path, redetect_every=2, local_files_only=True)
    exemplar = pathlib.Path(grounded.__file__).parent / "exemplars" / "bridge_ep09.jpg"
    image = cv2.cvtColor(cv2.imread(str(exemplar)), cv2.COLOR_BGR2RGB)
    image = cv2.resize(image, (256, 256), interpolation=cv2.INTER_CUBIC)
    first = seg(image, ["carrot", "plate"], ["sink"])
    assert first, "the carrot, plate and sink of this frame should be found"
    shifted = np.roll(image, 4, axis=1)
    second = seg(shifted, ["carrot", "plate"], ["sink"])
    assert seg.last_step in ("track", "track+detect")
    assert [r.name for r in second] == [r.name for r in first]
    for r in first + second:
        assert r.mask.shape == (256, 256) and r.area < 256 * 256
