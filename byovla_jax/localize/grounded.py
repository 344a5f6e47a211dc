"""Step 1b: turn the VLM's names into pixel masks (Grounding DINO -> SAM2), every probed frame.

Data flow for one frame:

  image uint8[H, W, 3], names (objects + backgrounds, from ``vlm.Proposal``)
    -> Grounding DINO, all names in one text prompt ("blue cup. towel. wall.") and one call;
       box threshold 0.4 and text threshold 0.4 (``threshold`` / ``text_threshold`` in
       transformers 5; the matched words come back in ``text_labels``)
    -> ``assign_detections``: each detection is mapped back to one VLM name, even when the
       detector's phrase is partial ("cup" for "blue cup") or merges two names ("cup plate");
       ties are broken by the detector's own per-name token scores; near-identical boxes of
       one name are merged (NMS), separate instances stay separate regions ("cup", "cup #2")
    -> SAM2, every kept box as a box prompt in one call, one mask per box
    -> ``Region(name, kind, mask bool[H, W])``, kind from the list the name came from.
  Zero detections give zero regions.

``VlmGroundedLocalizer`` is the localizer protocol on top: the VLM once per episode
(``reset()`` starts a new one), segmentation on every frame it is asked about.

Torch and transformers are imported lazily, inside the model wrapper, so this module imports
without them. SAM2 pre/post-processing is done in the project (``sam_processing``: resize to
the model's square input, bilinear upsampling of the logits; here: ImageNet normalisation,
box rescaling) so torchvision is not required.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from byovla_jax.localize.base import Localizer
from byovla_jax.localize.detections import (  # re-exported
    Assignment,
    Detection,
    assign_detections,
    box_iou,
    box_mask,
    match_name,
    query_names,
    scale_boxes,
)
from byovla_jax.localize.sam_processing import square_pixels, upsample
from byovla_jax.localize.vlm import Proposal, VlmClient, VlmError
from byovla_jax.paths import hub_id_or_folder
from byovla_jax.types import Image, Region
from byovla_jax.validate import check_images, check_regions

__all__ = [
    "Assignment",
    "Detection",
    "assign_detections",
    "box_iou",
    "box_mask",
    "match_name",
    "query_names",
    "scale_boxes",
    "GroundedSegmenter",
    "VlmGroundedLocalizer",
    "select_device",
]

log = logging.getLogger(__name__)

DEFAULT_DETECTOR = "IDEA-Research/grounding-dino-tiny"
DEFAULT_SEGMENTER = "facebook/sam2.1-hiera-tiny"
BOX_THRESHOLD = 0.4
TEXT_THRESHOLD = 0.4
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


# --------------------------------------------------------------------------------------
# The models (torch, lazily)


def select_device(device: str | None = None) -> str:
    """``device`` if given, else "cuda" when available, else "mps", else "cpu"."""
    import torch

    if device is not None:
        return device
    if torch.cuda.is_available():
        return "cuda"
    if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
        return "mps"
    return "cpu"


def _image_processor_settings(path_or_id: str, **hub_kwargs) -> dict[str, Any]:
    """The checkpoint's saved image-processor settings ({} when it has none)."""
    from transformers.utils import cached_file

    for filename in ("preprocessor_config.json", "processor_config.json"):
        try:
            found = cached_file(
                path_or_id,
                filename,
                _raise_exceptions_for_missing_entries=False,
                _raise_exceptions_for_connection_errors=False,
                **hub_kwargs,
            )
        except OSError:
            found = None
        if found:
            with open(found) as f:
                data = json.load(f)
            return data.get("image_processor", data)
    return {}


class GroundedSegmenter:
    """Grounding DINO boxes for names, SAM2 masks for boxes.

    Args:
      detector: Grounding DINO checkpoint (hub id ``owner/name``, or a local folder as str
        or Path: absolute, relative to the current directory or ``~``) loadable with
        ``AutoModelForZeroShotObjectDetection`` and ``AutoProcessor``.
      segmenter: SAM2 checkpoint (hub id or local folder, as ``detector``) loadable with
        ``Sam2Model``.
      device: torch device; None picks CUDA, then MPS, then CPU.
      box_threshold, text_threshold: Grounding DINO thresholds (paper: 0.4 and 0.4).
      nms_iou: boxes of one name overlapping at least this much are one instance.
      mask_threshold: SAM2 logit threshold.
      empty_mask_fallback: when SAM2 returns an empty mask for a confident box, use the box
        itself as the region (True) or drop the region (False).
      local_files_only: never contact the hub.
    """

    def __init__(
        self,
        detector: str | os.PathLike = DEFAULT_DETECTOR,
        segmenter: str | os.PathLike = DEFAULT_SEGMENTER,
        *,
        device: str | None = None,
        box_threshold: float = BOX_THRESHOLD,
        text_threshold: float = TEXT_THRESHOLD,
        nms_iou: float = 0.7,
        mask_threshold: float = 0.0,
        empty_mask_fallback: bool = True,
        local_files_only: bool = False,
    ):
        for what, v in (("box_threshold", box_threshold), ("text_threshold", text_threshold)):
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{what} must be in [0, 1], got {v}")
        import torch
        from transformers import AutoModelForZeroShotObjectDetection, AutoProcessor, Sam2Model

        self._torch = torch
        self.device = select_device(device)
        self.box_threshold = float(box_threshold)
        self.text_threshold = float(text_threshold)
        self.nms_iou = float(nms_iou)
        self.mask_threshold = float(mask_threshold)
        self.empty_mask_fallback = bool(empty_mask_fallback)
        hub = {"local_files_only": local_files_only}
        detector = hub_id_or_folder(detector, "Grounding DINO model folder")
        segmenter = hub_id_or_folder(segmenter, "SAM2 model folder")

        self.det_processor = AutoProcessor.from_pretrained(detector, **hub)
        self.det_model = AutoModelForZeroShotObjectDetection.from_pretrained(detector, **hub)
        self.det_model.to(self.device).eval()
        self.sam_model = Sam2Model.from_pretrained(segmenter, **hub)
        self.sam_model.to(self.device).eval()

        settings = _image_processor_settings(segmenter, **hub)
        # preprocessor_config.json has "size"; a bare processor_config.json has "target_size".
        size = (settings.get("size") or {}).get("height") or settings.get("target_size")
        self.sam_size = int(size or self.sam_model.config.prompt_encoder_config.image_size)
        self.sam_mean = tuple(settings.get("image_mean") or IMAGENET_MEAN)
        self.sam_std = tuple(settings.get("image_std") or IMAGENET_STD)
        self.max_text_len = int(getattr(self.det_model.config, "max_text_len", 256))

    # -- detection -----------------------------------------------------------------------

    def _phrase_groups(self, names: Sequence[str]) -> list[list[int]]:
        """Splits the names into as few prompts as fit the detector's text length (one usually)."""
        tok = self.det_processor.tokenizer
        groups: list[list[int]] = [[]]
        for i in range(len(names)):
            trial = groups[-1] + [i]
            text = ". ".join(names[j] for j in trial) + "."
            if groups[-1] and len(tok(text)["input_ids"]) > self.max_text_len:
                groups.append([i])
            else:
                groups[-1] = trial
        return groups

    def detector_inputs(self, image: Image, phrases: Sequence[str]):
        """The processor's tensors for one image and one text prompt, on the device."""
        inputs = self.det_processor(
            images=[image],
            text=[list(phrases)],
            return_tensors="pt",
            input_data_format="channels_last",  # else a 3-pixel-high frame reads as CHW
        )
        return inputs.to(self.device)

    def detect(self, image: Image, names: Sequence[str]) -> list[Detection]:
        """Grounding DINO on one image with all names in one text prompt.

        Args:
          image: uint8[H, W, 3].
          names: cleaned phrases (no dots).
        Returns:
          Detections above both thresholds; ``name_scores`` indexes into ``names``.
        """
        torch = self._torch
        check_images(image, name="image", batched=False)
        bad = [n for n in names if not isinstance(n, str) or not n.strip() or "." in n]
        if bad:
            raise ValueError(f"names must be non-empty phrases without dots, got {bad!r}")
        if not names:
            return []
        h, w = image.shape[:2]
        out: list[Detection] = []
        for group in self._phrase_groups(names):
            phrases = [names[j] for j in group]
            inputs = self.detector_inputs(image, phrases)
            with torch.no_grad():
                outputs = self.det_model(**inputs)
            (result,) = self.det_processor.post_process_grounded_object_detection(
                outputs,
                inputs["input_ids"],
                threshold=self.box_threshold,
                text_threshold=self.text_threshold,
                target_sizes=[(h, w)],
            )
            scores_per_name = self._name_scores(outputs, inputs["input_ids"][0], len(phrases))
            boxes = result["boxes"].detach().float().cpu().numpy().reshape(-1, 4)
            scores = result["scores"].detach().float().cpu().numpy().reshape(-1)
            labels = list(result["text_labels"])
            if scores_per_name is not None and len(scores_per_name) != len(labels):
                scores_per_name = None
            for k, (box, score, label) in enumerate(zip(boxes, scores, labels, strict=True)):
                x0, x1 = np.clip([box[0], box[2]], 0, w)
                y0, y1 = np.clip([box[1], box[3]], 0, h)
                if x1 - x0 < 1 or y1 - y0 < 1:
                    continue
                per_name = [0.0] * len(names)
                if scores_per_name is not None:
                    for j, s in zip(group, scores_per_name[k], strict=True):
                        per_name[j] = float(s)
                box_xyxy = (float(x0), float(y0), float(x1), float(y1))
                named = tuple(per_name) if scores_per_name is not None else None
                out.append(Detection(str(label), float(score), box_xyxy, named))
        return out

    def _name_scores(self, outputs, input_ids, num_phrases: int) -> np.ndarray | None:
        """f32[kept, num_phrases]: per kept query, max token probability inside each phrase.

        Kept queries are chosen exactly as the post-processing does (max probability above
        the box threshold); phrases are the token runs between the "." separators.
        """
        torch = self._torch
        tok = self.det_processor.tokenizer
        dot = tok.convert_tokens_to_ids(".")
        # Unknown words still belong to their phrase; only the framing tokens are skipped.
        special = {tok.cls_token_id, tok.sep_token_id, tok.pad_token_id}
        probs = torch.sigmoid(outputs.logits[0]).float()  # [Q, max_text_len]
        probs = probs[probs.max(dim=-1).values > self.box_threshold]  # [kept, max_text_len]
        ids = input_ids.tolist()
        spans: list[list[int]] = [[]]
        for pos, t in enumerate(ids):
            if t == dot:
                spans.append([])
            elif t not in special and pos < probs.shape[-1]:
                spans[-1].append(pos)
        spans = [s for s in spans if s]
        if len(spans) != num_phrases:
            return None
        cols = [probs[:, s].max(dim=-1).values for s in spans]
        return torch.stack(cols, dim=-1).cpu().numpy() if cols else None

    # -- segmentation --------------------------------------------------------------------

    def segment(self, image: Image, boxes: np.ndarray) -> np.ndarray:
        """SAM2 with every box as a box prompt, in one call.

        Args:
          image: uint8[H, W, 3].
          boxes: f32[N, 4] (x0, y0, x1, y1) pixels.
        Returns:
          bool[N, H, W], one mask per box.
        """
        torch = self._torch
        check_images(image, name="image", batched=False)
        h, w = image.shape[:2]
        boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
        if len(boxes) == 0:
            return np.zeros((0, h, w), bool)
        s = self.sam_size
        dtype = next(self.sam_model.parameters()).dtype
        x = square_pixels(image, s, self.sam_mean, self.sam_std).to(self.device, dtype)
        prompts = torch.from_numpy(scale_boxes(boxes, (h, w), s))[None].to(self.device, dtype)
        with torch.no_grad():
            out = self.sam_model(pixel_values=x, input_boxes=prompts, multimask_output=False)
        logits = upsample(out.pred_masks[0, :, 0], (h, w))  # [N, H, W]
        return (logits > self.mask_threshold).cpu().numpy()

    # -- names -> regions ----------------------------------------------------------------

    def __call__(
        self, image: Image, objects: Sequence[str], backgrounds: Sequence[str]
    ) -> list[Region]:
        """Regions for the VLM's names on one frame (possibly none)."""
        check_images(image, name="image", batched=False)
        names = [n for n, _ in query_names(objects, backgrounds)]
        detections = self.detect(image, names)
        assigned = assign_detections(detections, objects, backgrounds, self.nms_iou)
        if not assigned:
            return []
        masks = self.segment(image, np.array([a.detection.box for a in assigned]))
        regions = []
        for a, mask in zip(assigned, masks, strict=True):
            if not mask.any():
                if not self.empty_mask_fallback:
                    log.info("dropping %r: SAM2 returned an empty mask", a.region_name)
                    continue
                mask = box_mask(a.detection.box, image.shape[:2])
            regions.append(Region(a.region_name, a.kind, mask))
        return regions


# --------------------------------------------------------------------------------------
# The localizer


Segmenter = Callable[[Image, Sequence[str], Sequence[str]], list[Region]]


class VlmGroundedLocalizer(Localizer):
    """VLM names once per episode, grounded masks on every frame it is asked about.

    Registered in ``LOCALIZERS`` as "vlm_grounded".

    Args:
      vlm: the VLM client (default: ``VlmClient()`` configured from the environment).
      segmenter: names -> regions per frame (default: ``GroundedSegmenter()``).
      on_vlm_error: "empty" (default): when the VLM fails, log it, note it in ``notes``, and
        return no regions for the rest of the episode, so the policy acts on unedited frames;
        "raise": re-raise the ``VlmError``.
      vlm_kwargs, segmenter_kwargs: arguments for the defaults (configs name them by string).

    The VLM is asked again when ``reset()`` starts a new episode or the instruction changes.
    Subclasses swap the segmentation stage by setting ``default_segmenter``.
    """

    default_segmenter: Callable[..., Segmenter] = GroundedSegmenter

    def __init__(
        self,
        vlm: VlmClient | None = None,
        segmenter: Segmenter | None = None,
        *,
        on_vlm_error: str = "empty",
        vlm_kwargs: dict[str, Any] | None = None,
        segmenter_kwargs: dict[str, Any] | None = None,
    ):
        if on_vlm_error not in ("empty", "raise"):
            raise ValueError(f"on_vlm_error must be 'empty' or 'raise', got {on_vlm_error!r}")
        self.vlm = vlm if vlm is not None else VlmClient(**(vlm_kwargs or {}))
        self.segmenter = (
            segmenter
            if segmenter is not None
            else self.default_segmenter(**(segmenter_kwargs or {}))
        )
        self.on_vlm_error = on_vlm_error
        self.proposal: Proposal | None = None
        self.notes: list[str] = []
        self._instruction: str | None = None

    def reset(self) -> None:
        """Starts an episode: forgets the proposal, the notes and the instruction."""
        self.proposal = None
        self.notes = []
        self._instruction = None

    def localize(self, image: Image, instruction: str) -> list[Region]:
        """Regions (bool[H, W] masks) of the VLM's names on one frame uint8[H, W, 3].

        The VLM is asked on the episode's first frame and when ``instruction`` changes; its names
        are segmented on every frame. [] when it named nothing, or failed with
        ``on_vlm_error="empty"`` (then ``notes`` says why).
        """
        check_images(image, name="image", batched=False)
        if self.proposal is None or instruction != self._instruction:
            self._instruction = instruction
            try:
                self.proposal = self.vlm.propose(image, instruction)
            except VlmError as e:
                if self.on_vlm_error == "raise":
                    raise
                note = f"VLM failed ({e}); no regions this episode, frames stay unedited"
                log.warning(note)
                self.notes.append(note)
                self.proposal = Proposal((), ())
        if self.proposal.empty:
            return []
        regions = self.segmenter(image, self.proposal.objects, self.proposal.backgrounds)
        return check_regions(regions, image.shape)
