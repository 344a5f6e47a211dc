"""Grounded segmentation: name matching on hand-made detections, tiny random Grounding DINO and
SAM2 through the checkpoint-loading path, the episode logic of the localizer, real weights
when present."""

from __future__ import annotations

import json
import os
import pathlib
import re

import cv2
import numpy as np
import pytest
from chat_server import CountingVlm

from byovla_jax.localize import LOCALIZERS, grounded
from byovla_jax.localize.grounded import (
    Detection,
    VlmGroundedLocalizer,
    assign_detections,
    box_iou,
    box_mask,
    match_name,
)
from byovla_jax.localize.vlm import Proposal, VlmClient, VlmTimeoutError
from byovla_jax.types import Region

# -- name matching and duplicates (no torch) ----------------------------------------------

NAMES = ["blue cup", "green plate", "towel", "yellow tiles"]


@pytest.mark.parametrize(
    "label, expected",
    [
        ("blue cup", 0),  # exact
        ("cup", 0),  # partial
        ("cups", 0),  # plural
        ("plate", 1),
        ("yellow tiles [SEP]", 3),  # special tokens ignored
        ("blue cup. green plate.", 0),  # merged: first named wins without scores
        ("green plate blue cup", 1),
        ("towel green", 2),  # towel fully covered beats half of green plate
        ("chair", None),
        ("", None),
        ("[SEP]", None),
    ],
)
def test_match_name(label, expected):
    assert match_name(label, NAMES) == expected


def test_merged_label_uses_detector_scores():
    scores = (0.45, 0.9, 0.1, 0.0)
    assert match_name("blue cup green plate", NAMES, scores) == 1
    # Scores only break ties between equally good string matches; equal scores fall back
    # to the word order.
    assert match_name("towel", NAMES, scores) == 2
    assert match_name("green plate blue cup", NAMES, (0.5, 0.5, 0.0, 0.0)) == 1


def box(x0, y0, x1, y1):
    return (float(x0), float(y0), float(x1), float(y1))


def test_assign_keeps_instances_and_merges_duplicate_boxes():
    dets = [
        Detection("cup", 0.6, box(0, 0, 10, 10)),
        Detection("blue cup", 0.9, box(50, 50, 60, 60)),  # second instance, higher score
        Detection("cup", 0.5, box(0, 0, 10, 11)),  # same instance as the first (IoU ~0.91)
        Detection("yellow tiles", 0.7, box(0, 20, 64, 64)),
        Detection("lamp", 0.99, box(0, 0, 5, 5)),  # not a VLM name
    ]
    out = assign_detections(dets, ["blue cup", "towel"], ["yellow tiles"])
    assert [(a.region_name, a.kind, a.detection.score) for a in out] == [
        ("blue cup", "object", 0.9),
        ("blue cup #2", "object", 0.6),
        ("yellow tiles", "background", 0.7),
    ]


def test_assign_zero_detections_and_kind_from_list():
    assert assign_detections([], ["cup"], ["wall"]) == []
    (a,) = assign_detections([Detection("wall", 0.5, box(0, 0, 3, 3))], ["Cup"], ["wall", "cup"])
    assert a.kind == "background"
    (a,) = assign_detections([Detection("cup", 0.5, box(0, 0, 3, 3))], ["Cup"], ["cup"])
    assert a.kind == "object" and a.name == "cup"  # in both lists: an object


def test_box_scaling_matches_the_sam2_processor():
    pytest.importorskip("torch")
    import torch
    from transformers.models.sam2.processing_sam2 import Sam2Processor

    boxes = np.array([[1, 2, 30, 20], [0, 0, 53, 37]], np.float32)
    # The processor's own coordinate rule (its method needs no processor state).
    ref = Sam2Processor._normalize_coordinates(
        None, 64, torch.from_numpy(boxes), (37, 53), is_bounding_box=True
    )
    np.testing.assert_allclose(grounded.scale_boxes(boxes, (37, 53), 64), ref.numpy(), rtol=1e-6)
    np.testing.assert_allclose(grounded.scale_boxes(boxes, (37, 53), 64)[1], [0, 0, 64, 64])


def test_box_helpers():
    assert box_iou(box(0, 0, 2, 2), box(1, 1, 3, 3)) == pytest.approx(1 / 7)
    assert box_iou(box(0, 0, 0, 0), box(0, 0, 0, 0)) == 0.0
    m = box_mask(box(1, 0, 3, 2), (3, 4))
    np.testing.assert_array_equal(m, [[0, 1, 1, 0], [0, 1, 1, 0], [0, 0, 0, 0]])


# -- tiny random models, saved and loaded like real checkpoints ---------------------------

VOCAB = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "blue", "cup", "green", "plate"]
VOCAB += ["towel", "wall", "yellow", "tiles", "carrot", "sink", "##s"]


@pytest.fixture(scope="module")
def tiny_checkpoints(tmp_path_factory):
    """Grounding DINO and SAM2 with tiny random configs, saved as checkpoint folders."""
    torch = pytest.importorskip("torch")
    import transformers as tf

    torch.manual_seed(0)
    root = tmp_path_factory.mktemp("tiny_models")
    tokenizer = tf.BertTokenizer(vocab={w: i for i, w in enumerate(VOCAB)}, do_lower_case=True)
    image_processor = tf.GroundingDinoImageProcessorPil(
        size={"shortest_edge": 64, "longest_edge": 96}
    )
    gd = tf.GroundingDinoForObjectDetection(
        tf.GroundingDinoConfig(
            backbone_config=tf.SwinConfig(
                image_size=64,
                patch_size=4,
                embed_dim=8,
                depths=[1, 1, 1, 1],
                num_heads=[1, 1, 1, 1],
                window_size=2,
                out_indices=[2, 3, 4],
            ),
            text_config=tf.BertConfig(
                vocab_size=len(VOCAB),
                hidden_size=16,
                num_hidden_layers=1,
                num_attention_heads=2,
                intermediate_size=16,
                max_position_embeddings=64,
            ),
            num_queries=11,
            encoder_layers=1,
            decoder_layers=2,
            encoder_ffn_dim=16,
            decoder_ffn_dim=16,
            encoder_attention_heads=2,
            decoder_attention_heads=2,
            d_model=32,  # GroupNorm(32, d_model) needs a multiple of 32
            encoder_n_points=1,
            decoder_n_points=1,
            max_text_len=32,
        )
    )
    gd.save_pretrained(root / "gdino")
    tf.GroundingDinoProcessor(image_processor=image_processor, tokenizer=tokenizer).save_pretrained(
        root / "gdino"
    )
    sam = tf.Sam2Model(
        tf.Sam2Config(
            vision_config=tf.Sam2VisionConfig(
                backbone_config=tf.Sam2HieraDetConfig(
                    hidden_size=8,
                    num_attention_heads=1,
                    image_size=[64, 64],
                    blocks_per_stage=[1, 1, 2, 1],
                    embed_dim_per_stage=[8, 16, 24, 32],
                    num_attention_heads_per_stage=[1, 1, 1, 1],
                    window_size_per_stage=[4, 4, 2, 2],
                    global_attention_blocks=[3],
                    window_positional_embedding_background_size=[2, 2],
                ),
                backbone_channel_list=[32, 24, 16, 8],
                backbone_feature_sizes=[[16, 16], [8, 8], [4, 4]],
                fpn_hidden_size=32,
            ),
            prompt_encoder_config=tf.Sam2PromptEncoderConfig(
                hidden_size=32, image_size=64, patch_size=16, mask_input_channels=4
            ),
            mask_decoder_config=tf.Sam2MaskDecoderConfig(
                hidden_size=32,
                mlp_dim=16,
                num_hidden_layers=1,
                num_attention_heads=2,
                iou_head_hidden_dim=16,
            ),
        )
    )
    sam.save_pretrained(root / "sam2")
    # The image-processor settings a real SAM2 checkpoint carries (read without torchvision).
    settings = {
        "size": {"height": 64, "width": 64},
        "image_mean": [0.5] * 3,
        "image_std": [0.25] * 3,
    }
    (root / "sam2" / "preprocessor_config.json").write_text(json.dumps(settings))
    return root / "gdino", root / "sam2"


@pytest.fixture(scope="module")
def tiny_segmenter(tiny_checkpoints):
    gdino, sam2 = tiny_checkpoints
    # Thresholds 0 so random weights still produce detections.
    return grounded.GroundedSegmenter(
        str(gdino),
        str(sam2),
        device="cpu",
        box_threshold=0.0,
        text_threshold=0.0,
        local_files_only=True,
    )


def test_model_folders_by_relative_and_home_paths(tiny_checkpoints, monkeypatch):
    gdino, sam2 = tiny_checkpoints
    monkeypatch.chdir(gdino.parent)
    monkeypatch.setenv("HOME", str(sam2.parent))
    seg = grounded.GroundedSegmenter(
        pathlib.Path("gdino"), "~/sam2/", device="cpu", local_files_only=True
    )
    assert seg.sam_size == 64 and seg.sam_mean == (0.5, 0.5, 0.5)  # sam2's settings were read
    # Wrong local targets fail before any model loads, naming the folder.
    with pytest.raises(
        FileNotFoundError, match=r"SAM2 model folder .*sam2-large \(given as './sam2-large'\)"
    ):
        grounded.GroundedSegmenter("gdino", "./sam2-large", local_files_only=True)
    with pytest.raises(
        NotADirectoryError, match=r"gdino/config.json'\) is a file, expected a folder; did you"
    ):
        grounded.GroundedSegmenter("gdino/config.json", "sam2", local_files_only=True)
    with pytest.raises(
        FileNotFoundError,
        match=rf"{re.escape(str(gdino.parent))} \(given as './'\) is not a Grounding DINO "
        "model folder: it has no config.json",
    ):
        grounded.GroundedSegmenter("./", "sam2", local_files_only=True)


@pytest.fixture
def frame():
    rng = np.random.default_rng(1)
    return rng.integers(0, 256, size=(37, 53, 3), dtype=np.uint8)


def test_tiny_models_load_and_read_settings(tiny_segmenter):
    assert tiny_segmenter.sam_size == 64
    assert tiny_segmenter.sam_mean == (0.5, 0.5, 0.5) and tiny_segmenter.sam_std == (0.25,) * 3
    assert tiny_segmenter.box_threshold == 0.0 and tiny_segmenter.device == "cpu"


def test_tiny_detect_returns_boxes_with_name_scores(tiny_segmenter, frame):
    names = ["blue cup", "towel", "yellow tiles"]
    dets = tiny_segmenter.detect(frame, names)
    assert 0 < len(dets) <= 11  # at most one per query
    for d in dets:
        x0, y0, x1, y1 = d.box
        assert 0 <= x0 < x1 <= 53 and 0 <= y0 < y1 <= 37
        assert d.name_scores is not None and len(d.name_scores) == len(names)
        assert all(0.0 <= s <= 1.0 for s in d.name_scores)


def test_tiny_detect_reads_images_as_channels_last(tiny_segmenter):
    flat = np.zeros((3, 50, 3), np.uint8)  # 3 rows: ambiguous for a CHW/HWC guesser
    pixels = tiny_segmenter.detector_inputs(flat, ["blue cup"])["pixel_values"]
    assert pixels.shape[0] == 1 and pixels.shape[2] < pixels.shape[3]  # wide stays wide
    dets = tiny_segmenter.detect(flat, ["blue cup"])
    assert dets and all(d.box[3] <= 3 and d.box[2] <= 50 for d in dets)
    regions = tiny_segmenter(flat, ["blue cup"], [])
    assert all(r.mask.shape == (3, 50) for r in regions)


def test_detect_rejects_phrases_that_break_the_prompt(tiny_segmenter, frame):
    with pytest.raises(ValueError, match="without dots"):
        tiny_segmenter.detect(frame, ["cup. plate"])
    with pytest.raises(ValueError, match="without dots"):
        tiny_segmenter.detect(frame, ["cup", " "])


def test_tiny_segment_one_mask_per_box(tiny_segmenter, frame):
    boxes = np.array([[1, 2, 30, 20], [10, 10, 50, 36], [0, 0, 53, 37]], np.float32)
    masks = tiny_segmenter.segment(frame, boxes)
    assert masks.shape == (3, 37, 53) and masks.dtype == np.bool_
    assert tiny_segmenter.segment(frame, np.zeros((0, 4))).shape == (0, 37, 53)


def test_tiny_full_path_gives_regions(tiny_segmenter, frame):
    regions = tiny_segmenter(frame, ["blue cup", "towel"], ["yellow tiles"])
    assert regions, "thresholds of 0 keep every query, so some names must be grounded"
    kinds = {"blue cup": "object", "towel": "object", "yellow tiles": "background"}
    for r in regions:
        assert r.mask.shape == (37, 53) and r.mask.dtype == np.bool_ and r.mask.any()
        assert r.kind == kinds[r.name.split(" #")[0]]


def test_no_names_and_high_thresholds_give_no_regions(tiny_checkpoints, tiny_segmenter, frame):
    assert tiny_segmenter(frame, [], []) == []
    gdino, sam2 = tiny_checkpoints
    strict = grounded.GroundedSegmenter(
        str(gdino), str(sam2), device="cpu", box_threshold=1.0, local_files_only=True
    )
    assert strict(frame, ["blue cup"], ["wall"]) == []


def test_name_scores_read_each_phrase_tokens(tiny_segmenter):
    import torch

    tok = tiny_segmenter.det_processor.tokenizer
    ids = tok("blue cup. towel.", return_tensors="pt")["input_ids"][0]
    # [CLS] blue cup . towel . [SEP]
    assert tok.convert_ids_to_tokens(ids.tolist())[1:6] == ["blue", "cup", ".", "towel", "."]
    logits = torch.full((1, 2, 32), -20.0)
    logits[0, 0, 2] = np.log(0.9 / 0.1)  # query 0: "cup" at p = 0.9
    logits[0, 1, 4] = np.log(0.8 / 0.2)  # query 1: "towel" at p = 0.8
    logits[0, 1, 1] = np.log(0.3 / 0.7)  # and "blue" at p = 0.3
    outputs = type("Out", (), {"logits": logits})()
    scores = tiny_segmenter._name_scores(outputs, ids, num_phrases=2)
    np.testing.assert_allclose(scores, [[0.9, 0.0], [0.3, 0.8]], atol=1e-6)
    # A merged label goes to the phrase the detector scored highest.
    names = ["blue cup", "towel"]
    assert match_name("blue cup towel", names, tuple(scores[0])) == 0
    assert match_name("cup towel", names, tuple(scores[1])) == 1


def test_long_name_lists_are_split_to_fit_the_detector(tiny_segmenter, frame):
    names = [
        f"{c} {o}" for c in ("blue", "green", "yellow", "carrot") for o in ("cup", "plate", "towel")
    ]
    groups = tiny_segmenter._phrase_groups(names)
    assert len(groups) > 1 and sorted(i for g in groups for i in g) == list(range(len(names)))
    dets = tiny_segmenter.detect(frame, names)
    assert all(len(d.name_scores) == len(names) for d in dets)


def test_device_selection(tiny_checkpoints, frame):
    import torch

    assert grounded.select_device("cpu") == "cpu"
    mps = torch.backends.mps.is_available()
    assert grounded.select_device() == (
        "cuda" if torch.cuda.is_available() else "mps" if mps else "cpu"
    )
    if not torch.cuda.is_available():
        pytest.skip("no CUDA device for torch on this machine")
    gdino, sam2 = tiny_checkpoints
    seg = grounded.GroundedSegmenter(
        str(gdino), str(sam2), box_threshold=0.0, text_threshold=0.0, local_files_only=True
    )
    assert seg.device == "cuda" and next(seg.sam_model.parameters()).is_cuda
    regions = seg(frame, ["blue cup"], ["wall"])
    assert regions and all(r.mask.shape == (37, 53) for r in regions)


# -- the localizer's episode logic --------------------------------------------------------


def test_localizer_asks_vlm_once_per_episode(tiny_segmenter, frame):
    vlm = CountingVlm(Proposal(("blue cup",), ("wall",)))
    loc = LOCALIZERS.create("vlm_grounded", vlm=vlm, segmenter=tiny_segmenter)
    for _ in range(3):
        regions = loc.localize(frame, "put carrot on plate")
        assert all(isinstance(r, Region) and r.mask.shape == (37, 53) for r in regions)
    assert vlm.calls == 1
    loc.localize(frame, "wipe the table")  # a new task needs new names
    assert vlm.calls == 2
    loc.reset()
    loc.localize(frame, "wipe the table")
    assert vlm.calls == 3


def test_localizer_vlm_failure_is_a_safe_fallback(tiny_segmenter, frame):
    vlm = CountingVlm(error=VlmTimeoutError("server did not answer in time"))
    loc = VlmGroundedLocalizer(vlm=vlm, segmenter=tiny_segmenter)
    assert loc.localize(frame, "put carrot on plate") == []
    assert loc.localize(frame, "put carrot on plate") == []
    assert vlm.calls == 1  # not re-asked every frame
    assert "did not answer" in loc.notes[0]
    strict = VlmGroundedLocalizer(vlm=vlm, segmenter=tiny_segmenter, on_vlm_error="raise")
    with pytest.raises(VlmTimeoutError):
        strict.localize(frame, "put carrot on plate")


def test_localizer_end_to_end_with_chat_server(tiny_segmenter, frame):
    from chat_server import ChatServer, Reply

    answer = json.dumps(
        {"not_relevant_objects": ["towel", "blue cup"], "not_relevant_backgrounds": ["wall"]}
    )
    with ChatServer([Reply(answer)]) as server:
        vlm = VlmClient("test-model", server.base_url, "sk-test", total_timeout_s=5.0)
        loc = VlmGroundedLocalizer(vlm=vlm, segmenter=tiny_segmenter)
        first = loc.localize(frame, "put carrot on plate")
        second = loc.localize(frame[::-1].copy(), "put carrot on plate")
    assert len(server.requests) == 1
    assert loc.proposal == Proposal(("towel", "blue cup"), ("wall",))
    for regions in (first, second):
        assert {r.name.split(" #")[0] for r in regions} <= {"towel", "blue cup", "wall"}


def test_localizer_rejects_bad_images(tiny_segmenter):
    loc = VlmGroundedLocalizer(vlm=CountingVlm(Proposal((), ())), segmenter=tiny_segmenter)
    with pytest.raises(ValueError):
        loc.localize(np.zeros((8, 8), np.uint8), "x")


# -- real checkpoints ----------------------------------------------------------------------


@pytest.mark.weights
def test_real_checkpoints_on_a_bridge_frame():
    gdino = os.environ.get("BYOVLA_GROUNDING_DINO_PATH")
    sam2 = os.environ.get("BYOVLA_SAM2_PATH")
    if not gdino or not sam2 or not (pathlib.Path(gdino).is_dir() and pathlib.Path(sam2).is_dir()):
        pytest.skip(
            "set BYOVLA_GROUNDING_DINO_PATH and BYOVLA_SAM2_PATH to local Grounding DINO and "
            "SAM2 checkpoint folders (e.g. grounding-dino-tiny, sam2.1-hiera-tiny)"
        )
    seg = grounded.GroundedSegmenter(gdino, sam2, local_files_only=True)
    path = pathlib.Path(grounded.__file__).parent / "exemplars" / "bridge_ep09.jpg"
    image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    image = cv2.resize(image, (256, 256), interpolation=cv2.INTER_CUBIC)
    regions = seg(image, ["carrot", "plate"], ["sink"])
    assert regions, "the carrot, plate and sink of this frame should be found"
    for r in regions:
        assert r.mask.shape == (256, 256) and 0 < r.area < 256 * 256


def test_modules_import_without_torch_transformers_or_openai():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for m in ('torch', 'transformers', 'openai'): sys.modules[m] = None\n"
        "from byovla_jax.localize import LOCALIZERS, grounded, sam3, sam3_random, vlm\n"
        "assert 'vlm_grounded' in LOCALIZERS and 'vlm_sam3' in LOCALIZERS\n"
    )
    repo = pathlib.Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(repo)}
    subprocess.run([sys.executable, "-c", code], check=True, cwd=repo, env=env, timeout=60)
