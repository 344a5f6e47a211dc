"""Step 1b with SAM3: the VLM's names as text prompts, instance masks tracked through the episode.

One model instead of Grounding DINO + SAM2 (``grounded.py``): SAM3 segments every instance of
a short noun phrase directly, and its tracker carries the masks from frame to frame.

Data flow, per frame of an episode (``Sam3Segmenter``):

  image uint8[H, W, 3], names (objects + backgrounds, from ``vlm.Proposal``)
    -> ``sam_processing.square_pixels``: the whole frame resized to the model's square
       input (1008 for facebook/sam3), mean/std 0.5, as ``Sam3ImageProcessor`` does
    -> the shared ViT, once per frame
  on a detect frame (the first, every ``redetect_every``-th, any frame a track is lost on):
    -> the detector with every name as its own text prompt, ALL names in ONE batched call
       (the frame's vision features broadcast over the N prompts; the text embeddings are
       computed once per episode); score = sigmoid(logit) * sigmoid(presence), kept above
       ``score_threshold``; masks of one prompt overlapping by IoU > ``nms_iou`` are one
       instance; mask = sigmoid, bilinear to [H, W], > ``mask_threshold``
       (``post_process_instance_segmentation``'s rule); boxes, where wanted, are the
       normalised xyxy times (W, H, W, H) (``sam3_instances.instances``)
    -> each instance keeps the name of the prompt it answered (no string matching);
       ``assign_instances`` continues the episode's tracks by mask IoU, so "cup" stays "cup";
       new instances are "cup #2", "cup #3" (``detections.instance_name``)
    -> the tracker is re-seeded with these masks
  on a track frame (all others):
    -> the SAM3 tracker (SAM2-style memory attention) propagates every tracked instance by
       one frame (``sam3_tracker.TrackerStream``), streaming: nothing is stored beyond the
       memory window (``num_maskmem`` / ``max_object_pointers_in_encoder``, or
       ``tracker_memory``), so memory stays bounded
    -> mask = bilinear on the logits to [H, W], > logit(``mask_threshold``)
       (``Sam3VideoProcessor.postprocess_outputs``' rule)
    -> a track whose object score or mask says "gone" is lost: the frame is re-detected at
       once (its vision features are reused); a track that detection does not find either
       stays in the output with an EMPTY mask and a note, until a later detection finds it.

``redetect_every=1`` detects on every frame (a SAM3 image checkpoint suffices; identities are
still carried by mask IoU); any other value needs a SAM3 video checkpoint (facebook/sam3 is
one: detector and tracker share its ViT).

``VlmSam3Localizer`` (registered as "vlm_sam3") is the localizer protocol on top, exactly as
``VlmGroundedLocalizer``: the VLM once per episode, segmentation on every frame.

Torch and transformers are imported lazily. The official SAM3 image processor imports
torchvision, which cannot sit beside the pinned CPU torch, so pre/post-processing is done
in the project (``tests/localize/test_sam3.py`` checks it against the processor's own code).
The checkpoint is loaded, and the segmenter's options checked, in ``sam3_loading.py``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from byovla_jax.localize.detections import instance_name, query_names
from byovla_jax.localize.grounded import (
    VlmGroundedLocalizer,
    _image_processor_settings,
    select_device,
)
from byovla_jax.localize.sam3_instances import (  # re-exported
    MASK_THRESHOLD,
    MATCH_IOU,
    NMS_IOU,
    SCORE_THRESHOLD,
    Sam3Detection,
    Track,
    assign_instances,
    instances,
    mask_iou,
    nms_masks,
)
from byovla_jax.localize.sam3_loading import check_options, load_sam3, tracker_memory_frames
from byovla_jax.localize.sam3_tracker import TrackerStream
from byovla_jax.localize.sam_processing import square_pixels, upsample
from byovla_jax.paths import hub_id_or_folder
from byovla_jax.types import Image, Region, RegionKind
from byovla_jax.validate import check_images

__all__ = [
    "Sam3Detection",
    "Sam3Segmenter",
    "Track",
    "VlmSam3Localizer",
    "assign_instances",
    "instances",
    "mask_iou",
    "nms_masks",
]

log = logging.getLogger(__name__)

DEFAULT_MODEL = "facebook/sam3"
# SAM3's documented defaults (transformers 5); the thresholds are in ``sam3_instances``.
REDETECT_EVERY = 16  # Sam3VideoConfig.recondition_every_nth_frame
TEXT_LENGTH = 32  # Sam3Processor pads every prompt to 32 tokens
SAM3_MEAN = (0.5, 0.5, 0.5)  # Sam3ImageProcessor: IMAGENET_STANDARD_MEAN / _STD
SAM3_STD = (0.5, 0.5, 0.5)


# --------------------------------------------------------------------------------------
# The segmenter


class Sam3Segmenter:
    """SAM3 instance masks for names, tracked through an episode.

    Args:
      model: SAM3 checkpoint, hub id or local folder: a video checkpoint (model_type
        "sam3_video", e.g. facebook/sam3: detector + tracker) or, with ``redetect_every=1``,
        an image one ("sam3").
      device: torch device; None picks CUDA, then MPS, then CPU.
      dtype: torch dtype name for the weights ("float32", "bfloat16", ...).
      score_threshold: keep detections with sigmoid(logit) * sigmoid(presence) above this.
      mask_threshold: mask probability threshold.
      nms_iou: same-prompt detections whose masks overlap by more are one instance
        (1 disables).
      match_iou: a detection continues a track of its name when their masks overlap by at
        least this.
      redetect_every: detect on every N-th frame of the episode and track in between;
        1: detect on every frame (no tracker); 0: detect only on the first frame and when a
        track is lost.
      redetect_on_loss: re-detect on the frame a track is lost (else it is reported lost
        until the next scheduled detection).
      tracker_memory: how many past frames the tracker attends to besides the detection it
        was seeded with (None: the model's ``num_maskmem - 1``, 6 for facebook/sam3). Each is
        another frame of tokens in every object's memory attention: the part of a track
        frame's cost that grows with the episode (the ViT is the larger, fixed part).
      local_files_only: never contact the hub.

    Segmenters of one checkpoint, device and dtype share the loaded weights.
    """

    def __init__(
        self,
        model: str = DEFAULT_MODEL,
        *,
        device: str | None = None,
        dtype: str = "float32",
        score_threshold: float = SCORE_THRESHOLD,
        mask_threshold: float = MASK_THRESHOLD,
        nms_iou: float = NMS_IOU,
        match_iou: float = MATCH_IOU,
        redetect_every: int = REDETECT_EVERY,
        redetect_on_loss: bool = True,
        tracker_memory: int | None = None,
        local_files_only: bool = False,
    ):
        check_options(score_threshold, mask_threshold, nms_iou, match_iou, redetect_every)
        import torch
        from transformers import AutoTokenizer

        self._torch = torch
        self.device = select_device(device)
        self.dtype = getattr(torch, dtype, None)
        if not isinstance(self.dtype, torch.dtype):
            raise ValueError(f"dtype must name a torch dtype, got {dtype!r}")
        self.score_threshold = float(score_threshold)
        self.mask_threshold = float(mask_threshold)
        self.nms_iou = float(nms_iou)
        self.match_iou = float(match_iou)
        self.redetect_every = int(redetect_every)
        self.redetect_on_loss = bool(redetect_on_loss)
        self.tracks_video = self.redetect_every != 1
        hub = {"local_files_only": local_files_only}
        # A hub id stays as it is; a local folder must exist and hold a config.json (a clear
        # PathError naming it, not a hub lookup of a mistyped path).
        model = hub_id_or_folder(model, "SAM3 model folder")
        self._load_model(model, dtype, local_files_only)
        self.memory_frames = tracker_memory_frames(self.tracker, tracker_memory)
        self.tokenizer = AutoTokenizer.from_pretrained(model, **hub)
        self._read_processor_settings(model, hub)
        self.reset()

    def _load_model(self, model: str, dtype: str, local_files_only: bool) -> None:
        """Sets ``video_model``, ``detector`` and ``tracker`` (None without tracking)."""
        from transformers import AutoConfig

        model_type = AutoConfig.from_pretrained(model, local_files_only=local_files_only).model_type
        if model_type not in ("sam3", "sam3_video"):
            raise ValueError(f"{model!r} is not a SAM3 checkpoint (model_type {model_type!r})")
        if self.tracks_video and model_type != "sam3_video":
            raise ValueError(
                f"{model!r} is a SAM3 image checkpoint; tracking needs a SAM3 video checkpoint "
                "(model_type 'sam3_video', e.g. facebook/sam3), or pass redetect_every=1"
            )
        loaded = load_sam3(model, self.tracks_video, self.device, dtype, local_files_only)
        self.video_model = loaded if self.tracks_video else None
        self.detector = loaded.detector_model if self.tracks_video else loaded
        self.tracker = loaded.tracker_model if self.tracks_video else None

    def _read_processor_settings(self, model: str, hub: dict) -> None:
        """Sets ``image_size``, ``mean`` and ``std`` from the checkpoint's processor settings."""
        settings = _image_processor_settings(model, **hub)
        size = (settings.get("size") or {}).get("height") or settings.get("target_size")
        model_size = int(self.detector.config.vision_config.image_size)
        self.image_size = int(size or model_size)
        if self.image_size != model_size:
            raise ValueError(
                f"{model!r}: processor size {self.image_size} != model image size {model_size}"
            )
        self.mean = tuple(settings.get("image_mean") or SAM3_MEAN)
        self.std = tuple(settings.get("image_std") or SAM3_STD)

    # -- episode state -------------------------------------------------------------------

    def reset(self) -> None:
        """Forgets the episode: the next frame is detected afresh."""
        self.names: list[tuple[str, RegionKind]] = []
        self.tracks: list[Track] = []
        self.notes: list[str] = []
        self.frame_index = -1  # frames seen this episode, minus one
        self.last_step = ""  # "detect", "track" or "track+detect" for the last frame
        self._shape: tuple[int, int] | None = None
        self._text = None  # (text embeddings, attention mask) of ``names``
        self._since_detect = 0
        self._stream = (  # the tracker between two detections
            TrackerStream(self.video_model, self.device, self.dtype, self.memory_frames)
            if self.tracks_video
            else None
        )

    def drain_notes(self) -> list[str]:
        """The notes since the last call (lost and re-found tracks, empty frames); clears them."""
        notes, self.notes = self.notes, []
        return notes

    # -- one frame -----------------------------------------------------------------------

    def __call__(
        self, image: Image, objects: Sequence[str], backgrounds: Sequence[str]
    ) -> list[Region]:
        """Regions for the VLM's names on the next frame of the episode.

        Every track of the episode is returned, in the order it was first found; a lost one
        with an empty mask. A change of names or of frame size starts a new episode.
        """
        check_images(image, name="image", batched=False)
        queried = query_names(objects, backgrounds)
        if not queried:
            raise ValueError(
                f"no names to segment: objects={list(objects)!r}, backgrounds={list(backgrounds)!r}"
            )
        if queried != self.names or image.shape[:2] != self._shape:
            notes = self.notes
            self.reset()
            self.notes = notes
            self.names, self._shape = queried, image.shape[:2]
        self.frame_index += 1
        torch = self._torch
        with torch.no_grad():
            pixels = self.pixels(image)
            vision = self.detector.get_vision_features(pixel_values=pixels)
            # Nothing left to track (none found yet, or every track lost): look again.
            due = not self.tracks_video or all(t.lost for t in self.tracks)
            if self.redetect_every > 0 and self._since_detect >= self.redetect_every:
                due = True
            step = "detect"
            if not due:
                step = "track"
                newly_lost = self._track(vision, pixels)
                if newly_lost and self.redetect_on_loss:
                    due, step = True, "track+detect"
            if due:
                self._detect_and_assign(vision, pixels)
        self.last_step = step
        self._since_detect += 1
        h, w = self._shape
        return [
            Region(t.name, t.kind, np.zeros((h, w), bool) if t.lost else t.mask)
            for t in self.tracks
        ]

    def pixels(self, image: Image):
        """The model input f32[1, 3, S, S] for one frame, on the device."""
        x = square_pixels(image, self.image_size, self.mean, self.std)
        return x.to(self.device, self.dtype)

    # -- detection -----------------------------------------------------------------------

    def _text_embeddings(self):
        if self._text is None:
            prompts = [n for n, _ in self.names]
            tokens = self.tokenizer(
                prompts,
                padding="max_length",
                max_length=TEXT_LENGTH,
                truncation=True,
                return_tensors="pt",
            ).to(self.device)
            embeds = self.detector.get_text_features(
                input_ids=tokens["input_ids"], attention_mask=tokens["attention_mask"]
            )
            self._text = (embeds, tokens["attention_mask"])
        return self._text

    def detect(self, vision, shape: tuple[int, int]) -> list[Sam3Detection]:
        """Every queried name as a text prompt, all in one batched detector call.

        Args:
          vision: the frame's ``get_vision_features`` output (batch 1).
          shape: the frame's (H, W).
        Returns:
          Detections above the score threshold, after per-prompt NMS, with non-empty masks;
          by prompt, then by score.
        """
        embeds, attention = self._text_embeddings()
        n = attention.shape[0]
        broadcast = type(vision)(
            last_hidden_state=vision.last_hidden_state.expand(n, -1, -1),
            fpn_hidden_states=tuple(f.expand(n, -1, -1, -1) for f in vision.fpn_hidden_states),
            fpn_position_encoding=tuple(
                p.expand(n, -1, -1, -1) for p in vision.fpn_position_encoding
            ),
        )
        out = self.detector(vision_embeds=broadcast, text_embeds=embeds, attention_mask=attention)
        return instances(
            out, shape, self.score_threshold, self.mask_threshold, self.nms_iou, self.names
        )

    def _detect_and_assign(self, vision, pixels) -> None:
        dets = self.detect(vision, self._shape)
        t = self.frame_index
        owner = assign_instances(
            [tr.prompt for tr in self.tracks],
            np.stack([tr.mask for tr in self.tracks]) if self.tracks else np.zeros((0, 1, 1)),
            [tr.lost for tr in self.tracks],
            [d.prompt for d in dets],
            np.stack([d.mask for d in dets]) if dets else np.zeros((0, 1, 1)),
            self.match_iou,
        )
        seen: dict[int, Sam3Detection] = {}
        for d, k in zip(dets, owner, strict=True):
            if k is None:
                name, kind = self.names[d.prompt]
                count = sum(tr.prompt == d.prompt for tr in self.tracks)
                self.tracks.append(
                    Track(instance_name(name, count + 1), d.prompt, kind, d.mask, d.score)
                )
                k = len(self.tracks) - 1
            else:
                tr = self.tracks[k]
                if tr.lost:
                    self.notes.append(f"frame {t}: {tr.name!r} found again")
                tr.mask, tr.score, tr.lost = d.mask, d.score, False
            seen[k] = d
        for k, tr in enumerate(self.tracks):
            if k not in seen and not tr.lost:
                tr.lost = True
                self.notes.append(
                    f"frame {t}: {tr.name!r} lost (detection did not find it); "
                    "reported with an empty mask"
                )
        if not dets:
            names = ", ".join(repr(n) for n, _ in self.names)
            self.notes.append(f"frame {t}: SAM3 found none of {names}")
        self._since_detect = 0
        if self._stream is not None:
            self._stream.seed(vision, pixels, {k: d.low_res for k, d in seen.items()})

    # -- tracking ------------------------------------------------------------------------

    def _track(self, vision, pixels) -> list[int]:
        """Propagates the tracked instances by one frame; returns the newly lost tracks."""
        stepped = self._stream.step(vision, pixels) if self._stream is not None else None
        if stepped is None:  # nothing tracked (none found, or all lost)
            return []
        logits, present = stepped
        cut = math.log(self.mask_threshold / (1.0 - self.mask_threshold))
        masks = (upsample(logits, self._shape) > cut).cpu().numpy()
        newly_lost = []
        for k, mask, here in zip(self._stream.ids, masks, present, strict=True):
            tr = self.tracks[k]
            if tr.lost:
                continue
            if here and mask.any():
                tr.mask = mask
            else:
                tr.lost = True
                newly_lost.append(k)
                self.notes.append(
                    f"frame {self.frame_index}: {tr.name!r} lost by the tracker; "
                    "reported with an empty mask until it is detected again"
                )
        return newly_lost

    def stored_frames(self) -> int:
        """How many per-frame entries the tracker holds (the memory check)."""
        return self._stream.stored_frames() if self._stream is not None else 0


# --------------------------------------------------------------------------------------
# The localizer


class VlmSam3Localizer(VlmGroundedLocalizer):
    """VLM names once per episode, SAM3 masks tracked through it.

    Registered in ``LOCALIZERS`` as "vlm_sam3". Arguments as ``VlmGroundedLocalizer``; the
    default segmenter is ``Sam3Segmenter(**segmenter_kwargs)``. ``reset()`` also starts a new
    tracking episode; the segmenter's notes (lost and re-found regions, frames where
    nothing was found) are added to ``notes``.
    """

    default_segmenter = Sam3Segmenter

    def reset(self) -> None:
        """Starts an episode: the VLM's (``VlmGroundedLocalizer.reset``) and the segmenter's."""
        super().reset()
        if hasattr(self.segmenter, "reset"):
            self.segmenter.reset()

    def localize(self, image: Image, instruction: str) -> list[Region]:
        """As ``VlmGroundedLocalizer.localize``; the segmenter's notes move to ``notes``."""
        regions = super().localize(image, instruction)
        if hasattr(self.segmenter, "drain_notes"):
            self.notes.extend(self.segmenter.drain_notes())
        return regions
