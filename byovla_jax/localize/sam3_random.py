"""Random SAM3 checkpoints (image and video) built offline from their configs, for tests and
benchmarks (no download, no real weights).

``save_random_sam3(folder, video=...)`` writes a folder that loads like a real checkpoint:
weights (``save_pretrained``), a character-level CLIP tokenizer and the processor settings
a real SAM3 checkpoint carries. ``base=True`` gives facebook/sam3's sizes (the default
``Sam3VideoConfig``: 1008 input, 32-layer ViT-L, 200 queries; ``vit_layers`` to shorten it).
"""

from __future__ import annotations

import json
import pathlib

WORDS = ["cup", "plate", "towel", "wall", "blue", "red", "disc", "sink", "carrot", "table"]


def tiny_tokenizer():
    """A character-level ``CLIPTokenizer`` for ``WORDS`` (no merges; transformers imported here).

    Its vocabulary: the start and end tokens, every letter of ``WORDS`` alone and word-final
    ("c", "c</w>"), then every word whole ("cup</w>").
    """
    import transformers as tf

    vocab = {"<|startoftext|>": 0, "<|endoftext|>": 1}
    for c in sorted(set("".join(WORDS))):
        vocab[c] = len(vocab)
        vocab[c + "</w>"] = len(vocab)
    for w in WORDS:
        vocab[w + "</w>"] = len(vocab)
    return tf.CLIPTokenizer(vocab=vocab, merges=[], unk_token="<|endoftext|>")


# The tiny models' widths. The tracker needs its width a multiple (> 1) of its hard-coded
# 64-wide memory.
_WIDTH, _HEADS, _PATCH = 128, 2, 14


def sam3_configs(image_size: int = 56, base: bool = False, vit_layers: int = 2) -> dict:
    """Keyword arguments of ``Sam3Config`` (``detector``) and ``Sam3TrackerVideoConfig``
    (``tracker``): tiny at ``image_size``, or (``base``) the library defaults, which are
    facebook/sam3's sizes, with ``vit_layers`` of its 32 ViT layers."""
    if base:
        globals_ = [i for i in (7, 15, 23, 31) if i < vit_layers] or [vit_layers - 1]
        backbone = {
            "model_type": "sam3_vit_model",
            "num_hidden_layers": vit_layers,
            "global_attn_indexes": globals_,
        }
        vision = {"model_type": "sam3_vision_model", "backbone_config": backbone}
        return {"detector": {"vision_config": vision}, "tracker": {}, "low_res_mask_size": 288}
    vision = _tiny_vision(image_size, vit_layers)
    return {
        "detector": _tiny_detector(vision),
        "tracker": _tiny_tracker(vision, image_size),
        "low_res_mask_size": 4 * (image_size // _PATCH),
    }


def _tiny_vision(image_size: int, vit_layers: int) -> dict:
    tokens = image_size // _PATCH
    return {
        "model_type": "sam3_vision_model",
        "backbone_config": {
            "model_type": "sam3_vit_model",
            "hidden_size": 32,
            "intermediate_size": 64,
            "num_hidden_layers": vit_layers,
            "num_attention_heads": 2,
            "image_size": image_size,
            "patch_size": _PATCH,
            "window_size": 2,
            "global_attn_indexes": [vit_layers - 1],
            "pretrain_image_size": 28,
        },
        "fpn_hidden_size": _WIDTH,
        "backbone_feature_sizes": [[4 * tokens] * 2, [2 * tokens] * 2, [tokens] * 2],
    }


def _tiny_detector(vision: dict) -> dict:
    small = {"hidden_size": _WIDTH, "num_attention_heads": _HEADS, "intermediate_size": 64}
    return {
        "vision_config": vision,
        "text_config": {
            "model_type": "clip_text_model",
            "vocab_size": 64,
            "hidden_size": 32,
            "intermediate_size": 64,
            "projection_dim": 32,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "max_position_embeddings": 32,
            "bos_token_id": 0,
            "eos_token_id": 1,
            "pad_token_id": 1,
        },
        "geometry_encoder_config": {"num_layers": 1, **small},
        "detr_encoder_config": {"num_layers": 1, **small},
        "detr_decoder_config": {"num_layers": 1, "num_queries": 8, **small},
        "mask_decoder_config": {"hidden_size": _WIDTH, "num_attention_heads": _HEADS},
    }


def _tiny_tracker(vision: dict, image_size: int) -> dict:
    tokens = image_size // _PATCH
    d = _WIDTH
    return {
        "vision_config": vision,
        "prompt_encoder_config": {
            "hidden_size": d,
            "image_size": image_size,
            "patch_size": _PATCH,
            "mask_input_channels": 4,
        },
        "mask_decoder_config": {
            "hidden_size": d,
            "num_attention_heads": _HEADS,
            "mlp_dim": 64,
            "num_hidden_layers": 1,
            "iou_head_hidden_dim": 16,
        },
        "image_size": image_size,
        "memory_attention_hidden_size": d,
        "memory_attention_num_layers": 1,
        "memory_attention_feed_forward_hidden_size": 64,
        "memory_attention_rope_feat_sizes": [tokens, tokens],
        "memory_encoder_hidden_size": d,
        "memory_encoder_output_channels": 64,  # the memory attention hard-codes 64
        "mask_downsampler_embed_dim": d,
        "memory_fuser_embed_dim": d,
        "memory_fuser_intermediate_dim": 64,
        # a short memory window keeps the bounded-memory test short
        "num_maskmem": 3,
        "max_object_pointers_in_encoder": 4,
    }


def set_tracker_presence(video_model, logit: float) -> None:
    """Makes the tracker's object-score head answer ``logit`` for every object and frame
    (> 0: "still there", < 0: "gone"), so random weights track, or lose, on demand."""
    import torch

    head = video_model.tracker_model.mask_decoder.pred_obj_score_head.proj_out
    with torch.no_grad():
        head.weight.zero_()
        head.bias.fill_(logit)


def save_random_sam3(
    folder,
    video: bool = True,
    image_size: int = 56,
    base: bool = False,
    vit_layers: int = 2,
    presence_logit: float | None = 10.0,
) -> pathlib.Path:
    """Builds a random SAM3 (``Sam3VideoModel`` or ``Sam3Model``) and saves it to ``folder``.

    ``presence_logit``: see ``set_tracker_presence`` (None leaves the random head)."""
    import torch
    import transformers as tf

    torch.manual_seed(0)
    folder = pathlib.Path(folder)
    c = sam3_configs(image_size, base, vit_layers)
    if video:
        model = tf.Sam3VideoModel(
            tf.Sam3VideoConfig(
                detector_config=c["detector"],
                tracker_config=c["tracker"],
                low_res_mask_size=c["low_res_mask_size"],
            )
        )
        if presence_logit is not None:
            set_tracker_presence(model, presence_logit)
    else:
        model = tf.Sam3Model(tf.Sam3Config(**c["detector"]))
    model.save_pretrained(folder)
    tiny_tokenizer().save_pretrained(folder)
    if base:
        image_size = 1008
    settings = {
        "image_processor": {
            "size": {"height": image_size, "width": image_size},
            "image_mean": [0.5] * 3,
            "image_std": [0.5] * 3,
            "mask_size": {"height": 4 * (image_size // 14), "width": 4 * (image_size // 14)},
        },
        "target_size": image_size,
    }
    (folder / "processor_config.json").write_text(json.dumps(settings))
    return folder
