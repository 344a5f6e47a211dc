"""One streaming SAM3 tracker session: seeded with masks on a detect frame, then propagated
one frame at a time, keeping only what its memory attention will read again.

``Sam3VideoModel`` bundles the detector, the tracker (a SAM2-style video model without its
own ViT) and ``tracker_neck``; the frame's ViT output from the detector is turned into the
tracker's features (``get_vision_features_for_tracker``) and handed to the session's cache,
so the ViT runs once per frame whatever happens on it. torch / transformers are imported
lazily.
"""

from __future__ import annotations


class TrackerStream:
    """The tracker's state between two detections.

    Args:
      video_model: a loaded ``Sam3VideoModel``.
      device, dtype: where the session keeps its tensors.
      memory_frames: after frame t, outputs of frames before ``t - memory_frames`` are
        dropped (the seed frame stays): the window of past frames the tracker reads is
        ``memory_frames + 1``.
    """

    def __init__(self, video_model, device, dtype, memory_frames: int):
        self.video_model = video_model
        self.tracker = video_model.tracker_model
        self.device, self.dtype = device, dtype
        self.memory_frames = int(memory_frames)
        self.session = None
        self.ids: list[int] = []  # the caller's id of each tracked object, in session order
        self.frame = -1  # the session's index of the last frame

    def seed(self, vision, pixels, masks: dict) -> None:
        """Starts afresh with ``masks`` ({id: bool torch [h', w'] at the model's mask
        resolution}) as the objects of this frame; no masks: nothing is tracked."""
        from transformers.models.sam3_tracker_video.modeling_sam3_tracker_video import (
            Sam3TrackerVideoInferenceSession,
        )

        self.session, self.ids, self.frame = None, [], -1
        if not masks:
            return
        session = Sam3TrackerVideoInferenceSession(
            inference_device=self.device,
            inference_state_device=self.device,
            video_storage_device=self.device,
            dtype=self.dtype,
        )
        self._cache_features(session, 0, vision)
        for k in sorted(masks):
            session.add_mask_inputs(session.obj_id_to_idx(k), 0, masks[k][None, None])
        session.obj_with_new_inputs = sorted(masks)
        self.tracker(inference_session=session, frame_idx=0, frame=pixels[0], run_mem_encoder=True)
        self.session, self.ids, self.frame = session, sorted(masks), 0

    def step(self, vision, pixels):
        """Propagates every object by one frame.

        Returns:
          (mask logits f32[K, h', w'] on the model's square grid, object-present bool[K]),
          in the order of ``ids``; None when nothing is tracked.
        """
        if self.session is None:
            return None
        s = self.frame + 1
        self._cache_features(self.session, s, vision)
        out = self.tracker(
            inference_session=self.session, frame_idx=s, frame=pixels[0], run_mem_encoder=True
        )
        self.frame = s
        self._prune(s)
        logits = out.pred_masks.float().reshape(len(self.ids), *out.pred_masks.shape[-2:])
        present = (out.object_score_logits.float().reshape(-1) > 0).tolist()
        return logits, present

    def _cache_features(self, session, frame: int, vision) -> None:
        feats, pos = self.video_model.get_vision_features_for_tracker(vision_embeds=vision)
        session.cache.cache_vision_features(
            frame, {"vision_feats": feats, "vision_pos_embeds": pos}
        )

    def _prune(self, frame: int) -> None:
        """Drops what the tracker will not read again, so a long episode needs bounded memory:
        stored frames before ``frame`` and outputs older than the memory window."""
        session, oldest = self.session, frame - self.memory_frames
        for f in [f for f in session.processed_frames if f < frame]:
            del session.processed_frames[f]
        for per_obj in (session.output_dict_per_obj, session.frames_tracked_per_obj):
            for store in per_obj.values():
                tables = store.values() if "cond_frame_outputs" in store else [store]
                for table in tables:
                    for f in [f for f in table if 0 < f < oldest]:
                        del table[f]

    def stored_frames(self) -> int:
        """How many per-frame entries the session holds (the memory check)."""
        if self.session is None:
            return 0
        n = len(self.session.processed_frames)
        for store in self.session.output_dict_per_obj.values():
            n += sum(len(t) for t in store.values())
        return n
