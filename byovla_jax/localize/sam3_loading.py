"""Setting up a ``Sam3Segmenter`` (``sam3.py``): the checkpoint and the segmenter's options.

    load_sam3              ``Sam3VideoModel`` or ``Sam3Model`` from a checkpoint, once per
                           process (torch and transformers imported on the first call)
    check_options          the segmenter's thresholds and detection schedule checked
    tracker_memory_frames  how many past frames a tracker session keeps
"""

from __future__ import annotations

import functools


@functools.cache
def load_sam3(model: str, video: bool, device: str, dtype: str, local_files_only: bool):
    """``Sam3VideoModel`` (video) or ``Sam3Model``, on ``device`` in eval mode; loaded once
    per process, so the per-episode segmenters of a batched evaluation share the weights."""
    import torch
    from transformers import Sam3Model, Sam3VideoModel

    cls = Sam3VideoModel if video else Sam3Model
    loaded = cls.from_pretrained(
        model, dtype=getattr(torch, dtype), local_files_only=local_files_only
    )
    return loaded.to(device).eval()


def check_options(score_threshold, mask_threshold, nms_iou, match_iou, redetect_every) -> None:
    """ValueError unless the ``Sam3Segmenter`` options are in range.

    ``score_threshold``, ``nms_iou`` and ``match_iou`` in [0, 1], ``mask_threshold`` in
    (0, 1), ``redetect_every`` an int >= 0 (not a bool); ``Sam3Segmenter`` says what each means.
    """
    if not 0.0 <= score_threshold <= 1.0:
        raise ValueError(f"score_threshold must be in [0, 1], got {score_threshold}")
    if not 0.0 < mask_threshold < 1.0:
        raise ValueError(f"mask_threshold must be in (0, 1), got {mask_threshold}")
    for what, v in (("nms_iou", nms_iou), ("match_iou", match_iou)):
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{what} must be in [0, 1], got {v}")
    if isinstance(redetect_every, bool) or not isinstance(redetect_every, int):
        raise ValueError(f"redetect_every must be an int >= 0, got {redetect_every!r}")
    if redetect_every < 0:
        raise ValueError(f"redetect_every must be >= 0, got {redetect_every}")


def tracker_memory_frames(tracker, tracker_memory: int | None) -> int:
    """Past frames a tracker session keeps after each track frame, minus 1 (0: no tracker)."""
    if tracker is None:
        return 0
    cfg = tracker.config
    if tracker_memory is None:
        return max(cfg.num_maskmem, cfg.max_object_pointers_in_encoder)
    if not 0 <= tracker_memory < cfg.num_maskmem:
        raise ValueError(
            f"tracker_memory must be in [0, {cfg.num_maskmem - 1}], got {tracker_memory}"
        )
    return int(tracker_memory) - 1
