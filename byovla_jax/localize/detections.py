"""Detections -> VLM names, in pure Python / numpy (no models): step 1b's bookkeeping.

Each Grounding DINO detection is mapped back to one VLM name (``assign_detections``), even
when the detector's phrase is partial ("cup" for "blue cup") or merges two names; ties go
to the detector's own per-name token scores; near-identical boxes of one name are merged.
"""

from __future__ import annotations

import dataclasses
import logging
import re
from collections.abc import Sequence

import numpy as np

from byovla_jax.localize.vlm import clean_name
from byovla_jax.types import RegionKind

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Detection:
    """One detector box.

    Attributes:
      label: the detector's words for it (``text_labels``), possibly partial or merged.
      score: box confidence.
      box: (x0, y0, x1, y1) in pixels of the input image.
      name_scores: per queried name, the detector's highest token probability inside that
        name's words (None when unknown); breaks ties in the name matching.
    """

    label: str
    score: float
    box: tuple[float, float, float, float]
    name_scores: tuple[float, ...] | None = None


@dataclasses.dataclass(frozen=True)
class Assignment:
    """A detection matched to one VLM name (``assign_detections``): one region to segment.

    Attributes:
      region_name: the VLM name, with " #k" for its k-th instance (k >= 2).
      name: the VLM name it matched.
      kind: "object" or "background": the list that name came from.
      detection: the detector's box.
    """

    region_name: str
    name: str
    kind: RegionKind
    detection: Detection


def _words(text: str) -> list[str]:
    """Lower-case word stems, without the tokenizer's special tokens."""
    text = re.sub(r"\[(cls|sep|pad|unk|mask)\]", " ", text.lower())
    words = re.findall(r"[a-z0-9]+", text)
    return [w[:-1] if len(w) > 3 and w.endswith("s") and not w.endswith("ss") else w for w in words]


def match_name(
    label: str, names: Sequence[str], name_scores: Sequence[float] | None = None
) -> int | None:
    """Index of the name a detector label refers to, or None when it shares no word with any.

    A name wins by the share of its own words the label contains, then by the share of the
    label it explains; remaining ties (a label merging several names, or a partial label
    fitting several) go to the name the detector scored highest, else the name whose words
    come first in the label.
    """
    label_words = _words(label)
    if not label_words:
        return None
    best: list[tuple[tuple[float, float], int]] = []
    for i, name in enumerate(names):
        name_words = _words(name)
        shared = set(name_words) & set(label_words)
        if not shared:
            continue
        key = (len(shared) / len(set(name_words)), len(shared) / len(set(label_words)))
        best.append((key, i))
    if not best:
        return None
    top = max(k for k, _ in best)
    tied = [i for k, i in best if k == top]
    if len(tied) == 1:
        return tied[0]

    def first_position(i: int) -> int:
        name_words = set(_words(names[i]))
        return min(p for p, w in enumerate(label_words) if w in name_words)

    use_scores = name_scores is not None and len(name_scores) == len(names)
    return min(tied, key=lambda i: (-name_scores[i] if use_scores else 0.0, first_position(i), i))


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two (x0, y0, x1, y1) boxes (0 when both are empty)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def query_names(objects: Sequence[str], backgrounds: Sequence[str]) -> list[tuple[str, RegionKind]]:
    """The names to ground, cleaned and de-duplicated; a name in both lists counts as object."""
    out: list[tuple[str, RegionKind]] = []
    seen: set[str] = set()
    for names, kind in ((objects, "object"), (backgrounds, "background")):
        for raw in names:
            name = clean_name(raw)
            if name and name not in seen:
                seen.add(name)
                out.append((name, kind))
    return out


def assign_detections(
    detections: Sequence[Detection],
    objects: Sequence[str],
    backgrounds: Sequence[str],
    nms_iou: float = 0.7,
) -> list[Assignment]:
    """Maps detections to VLM names; one assignment per distinct instance.

    Detections of one name whose boxes overlap by IoU >= ``nms_iou`` are one instance (the
    higher score is kept); other detections of that name are further instances, named
    "name #2", "name #3", ... in order of score. Unmatched detections are dropped.
    Assignments come in the order of the names, then by score.
    """
    queried = query_names(objects, backgrounds)
    names = [n for n, _ in queried]
    per_name: dict[int, list[Detection]] = {}
    for det in sorted(detections, key=lambda d: -d.score):
        i = match_name(det.label, names, det.name_scores)
        if i is None:
            log.info("dropping detection %r: matches none of %s", det.label, names)
            continue
        kept = per_name.setdefault(i, [])
        if all(box_iou(det.box, k.box) < nms_iou for k in kept):
            kept.append(det)
    out = []
    for i, (name, kind) in enumerate(queried):
        for k, det in enumerate(per_name.get(i, [])):
            out.append(Assignment(instance_name(name, k + 1), name, kind, det))
    return out


def instance_name(name: str, k: int) -> str:
    """The region name of the k-th instance (k >= 1) of a VLM name: "cup", "cup #2", ..."""
    return name if k == 1 else f"{name} #{k}"


def box_mask(box: Sequence[float], shape: tuple[int, int]) -> np.ndarray:
    """bool[H, W], True inside the box (pixel centres inside [x0, x1) x [y0, y1))."""
    h, w = shape
    ys = np.arange(h)[:, None] + 0.5
    xs = np.arange(w)[None, :] + 0.5
    return (xs >= box[0]) & (xs < box[2]) & (ys >= box[1]) & (ys < box[3])


def scale_boxes(boxes: np.ndarray, image_hw: tuple[int, int], size: int) -> np.ndarray:
    """f32[N, 4] pixel boxes of an [H, W] image -> boxes on the segmenter's [size, size] input."""
    h, w = image_hw
    scale = np.array([size / w, size / h, size / w, size / h], np.float32)
    return np.asarray(boxes, np.float32).reshape(-1, 4) * scale
