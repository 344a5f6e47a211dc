"""SAM3 detections and the identities of instances through an episode.

``instances`` turns one batched ``Sam3Model`` output (row p = prompt p) into detections by
the rules of ``Sam3ImageProcessor.post_process_instance_segmentation``; ``nms_masks`` merges
same-prompt duplicates; ``assign_instances`` says which earlier track each detection
continues (mask IoU, same prompt only), so a region keeps its name from frame to frame.
Numpy, and torch inside ``instances`` only.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from typing import Any

import numpy as np

from byovla_jax.localize.sam_processing import upsample
from byovla_jax.types import RegionKind

log = logging.getLogger(__name__)

# SAM3's documented defaults (transformers 5):
SCORE_THRESHOLD = 0.5  # SAM3 docs examples; Sam3VideoConfig.score_threshold_detection
MASK_THRESHOLD = 0.5  # post_process_instance_segmentation(mask_threshold=0.5), on the probability
NMS_IOU = 0.1  # Sam3VideoConfig.det_nms_thresh: same-prompt masks overlapping more are one
MATCH_IOU = 0.1  # Sam3VideoConfig.assoc_iou_thresh: a detection continues a track above this


def mask_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """f32[N, M] IoU between bool[N, H, W] and bool[M, H, W] masks (0 where both are empty)."""
    a2 = np.asarray(a, bool).reshape(len(a), -1).astype(np.float32)
    b2 = np.asarray(b, bool).reshape(len(b), -1).astype(np.float32)
    inter = a2 @ b2.T
    union = a2.sum(1)[:, None] + b2.sum(1)[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1.0), 0.0).astype(np.float32)


def nms_masks(scores: Sequence[float], masks: np.ndarray, iou: float) -> list[int]:
    """Indices kept by greedy mask NMS, best score first: a mask overlapping a kept one by
    IoU > ``iou`` is the same instance and dropped (``iou >= 1`` keeps every mask)."""
    order = sorted(range(len(scores)), key=lambda i: -float(scores[i]))
    if iou >= 1.0 or len(order) < 2:
        return order
    ious = mask_iou(masks, masks)
    kept: list[int] = []
    for i in order:
        if all(ious[i, k] <= iou for k in kept):
            kept.append(i)
    return kept


def assign_instances(
    track_prompts: Sequence[int],
    track_masks: np.ndarray,
    track_lost: Sequence[bool],
    det_prompts: Sequence[int],
    det_masks: np.ndarray,
    min_iou: float = MATCH_IOU,
) -> list[int | None]:
    """Which track each detection continues (None: a new instance).

    Only a track of the same prompt can be continued. Pairs go by descending mask IoU
    (>= ``min_iou``) against the tracks' last-seen masks; then every lost track still free
    takes the best remaining detection of its prompt (an object found again after it had
    moved while out of sight). Each track continues at most one detection.
    """
    n_det = len(det_prompts)
    out: list[int | None] = [None] * n_det
    if n_det == 0 or len(track_prompts) == 0:
        return out
    ious = mask_iou(det_masks, track_masks)
    pairs = sorted(
        (
            (-float(ious[d, t]), d, t)
            for d in range(n_det)
            for t in range(len(track_prompts))
            if det_prompts[d] == track_prompts[t] and ious[d, t] >= min_iou
        ),
    )
    used: set[int] = set()
    for _, d, t in pairs:
        if out[d] is None and t not in used:
            out[d] = t
            used.add(t)
    for t, lost in enumerate(track_lost):
        if not lost or t in used:
            continue
        free = [d for d in range(n_det) if out[d] is None and det_prompts[d] == track_prompts[t]]
        if free:
            best = max(free, key=lambda d: (float(ious[d, t]), -d))  # noqa: B023
            out[best] = t
            used.add(t)
    return out


@dataclasses.dataclass
class Track:
    """One instance through the episode.

    Attributes:
      name: its region name ("cup", "cup #2"); never changes.
      prompt: index of the queried name it answers.
      kind: "object" or "background".
      mask: bool[H, W], the last mask it was seen with.
      score: detection score when it was last detected.
      lost: True while it is out of sight (reported with an empty mask).
    """

    name: str
    prompt: int
    kind: RegionKind
    mask: np.ndarray
    score: float
    lost: bool = False


@dataclasses.dataclass(frozen=True)
class Sam3Detection:
    """One SAM3 instance on a frame (``instances``), before it is matched to a track."""

    prompt: int  # index into the queried names (the batch row it came from)
    score: float  # sigmoid(logit) * sigmoid(presence)
    mask: np.ndarray  # bool[H, W]
    box: tuple[float, float, float, float]  # (x0, y0, x1, y1) pixels of the frame
    low_res: Any  # bool torch [h', w'], the model-resolution mask (seeds the tracker)


def instances(
    outputs,
    shape: tuple[int, int],
    score_threshold: float = SCORE_THRESHOLD,
    mask_threshold: float = MASK_THRESHOLD,
    nms_iou: float = NMS_IOU,
    names: Sequence[Any] | None = None,
) -> list[Sam3Detection]:
    """Detections from one batched ``Sam3Model`` output, row p answering prompt p.

    The rules of ``Sam3ImageProcessor.post_process_instance_segmentation``: score =
    sigmoid(pred_logits) * sigmoid(presence_logits), kept above ``score_threshold``; masks:
    sigmoid, bilinear (align_corners=False) from the model's square mask grid to the frame's
    [H, W], then > ``mask_threshold``; boxes: normalised xyxy times (W, H, W, H). Then, per
    prompt, greedy mask NMS (``nms_masks``) at model resolution, and empty masks dropped.
    By prompt, then by score.
    """
    import torch

    h, w = shape
    scores = outputs.pred_logits.float().sigmoid() * outputs.presence_logits.float().sigmoid()
    probs = outputs.pred_masks.float().sigmoid()  # [N, Q, h', w']
    boxes = outputs.pred_boxes.float() * torch.tensor([w, h, w, h], dtype=torch.float32)
    found: list[Sam3Detection] = []
    for p in range(scores.shape[0]):
        idx = torch.nonzero(scores[p] > score_threshold).flatten().tolist()
        if not idx:
            continue
        low = (probs[p, idx] > mask_threshold).cpu().numpy()
        keep = [idx[k] for k in nms_masks(scores[p, idx].tolist(), low, nms_iou)]
        full = (upsample(probs[p, keep], shape) > mask_threshold).cpu().numpy()
        for q, mask in zip(keep, full, strict=True):
            if not mask.any():
                log.info("dropping an empty mask of prompt %r", names[p] if names else p)
                continue
            box = tuple(float(v) for v in boxes[p, q].cpu())
            low_res = probs[p, q] > mask_threshold
            found.append(Sam3Detection(p, float(scores[p, q]), mask, box, low_res))
    return found
