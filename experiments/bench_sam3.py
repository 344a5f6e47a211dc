"""Per-frame time of SAM3 detection vs tracking (``vlm_sam3``'s segmenter), random weights.

For each size (``tiny``: the test checkpoint; ``base``: facebook/sam3's architecture, the
default ``Sam3VideoConfig``, 1008x1008 input, ``--base_vit_layers`` of its 32 ViT layers)
a random checkpoint is saved and loaded through ``Sam3Segmenter`` like a real one, then a
short clip (a disc moving over a table, 256x256) runs with ``--prompts`` names:

* ``detect``: a frame where the detector runs (all prompts in one batched call), the
  first of the episode or a scheduled re-detection;
* ``track``: a frame where only the tracker propagates the instances;
* ``vision``: the shared ViT alone on one frame (part of both).

Random weights score at random, so the score threshold is 0 and mask NMS at IoU 0 keeps
about one instance per prompt (``regions_per_frame`` says how many were tracked).
Reports wall-clock medians and minima (after one warm-up frame; the minimum is the least
disturbed by other load) and the median CPU time of this process, to a JSON file.

    python experiments/bench_sam3.py --out=bench_sam3.json
    python experiments/bench_sam3.py --sizes=base --base_vit_layers=32 --frames=4
"""

from __future__ import annotations

import json
import pathlib
import platform
import statistics
import tempfile
import time

import numpy as np
from absl import app, flags

FLAGS = flags.FLAGS
flags.DEFINE_list("sizes", ["tiny", "base"], "tiny and/or base")
flags.DEFINE_list("prompts", ["red disc", "cup", "towel"], "Names queried (one batched call).")
flags.DEFINE_integer("frames", 7, "Frames per size (the first is a warm-up).")
flags.DEFINE_integer("redetect_every", 3, "Detect every N-th frame, track in between.")
flags.DEFINE_integer("base_vit_layers", 32, "ViT layers of the base-sized model (32 real).")
flags.DEFINE_integer("tracker_memory", -1, "Past frames the tracker attends to (-1: the model's).")
flags.DEFINE_integer("threads", 0, "torch threads (0: torch's default).")
flags.DEFINE_string("device", "cpu", "torch device.")
flags.DEFINE_string("out", "bench_sam3.json", "JSON output path.")


def clip(n: int, size: int = 256) -> list[np.ndarray]:
    ys, xs = np.mgrid[:size, :size]
    frames = []
    for t in range(n):
        frame = np.full((size, size, 3), 120, np.uint8)
        frame[(xs - 60 - 12 * t) ** 2 + (ys - 128) ** 2 <= 30**2] = (220, 30, 30)
        frames.append(frame)
    return frames


def bench_size(name: str, folder: pathlib.Path) -> dict:
    import torch

    from byovla_jax.localize.sam3 import Sam3Segmenter
    from byovla_jax.localize.sam3_random import save_random_sam3

    t0 = time.perf_counter()
    base = name == "base"
    save_random_sam3(folder, video=True, base=base, vit_layers=FLAGS.base_vit_layers)
    built_s = time.perf_counter() - t0
    seg = Sam3Segmenter(
        str(folder),
        device=FLAGS.device,
        score_threshold=0.0,
        nms_iou=0.0,
        redetect_every=FLAGS.redetect_every,
        tracker_memory=None if FLAGS.tracker_memory < 0 else FLAGS.tracker_memory,
        local_files_only=True,
    )
    loaded_s = time.perf_counter() - t0 - built_s
    params = sum(p.numel() for p in seg.video_model.parameters())
    times: dict[str, list[float]] = {"detect": [], "track": [], "vision": []}
    cpu: dict[str, list[float]] = {"detect": [], "track": [], "vision": []}
    frames = clip(FLAGS.frames)
    objects = FLAGS.prompts[:1]
    backgrounds = FLAGS.prompts[1:]
    counts = []
    for i, frame in enumerate(frames):
        t, c = time.perf_counter(), time.process_time()
        regions = seg(frame, objects, backgrounds)
        dt, dc = time.perf_counter() - t, time.process_time() - c
        counts.append(len(regions))
        if i > 0:
            step = "detect" if seg.last_step == "detect" else "track"
            times[step].append(dt)
            cpu[step].append(dc)
        print(f"{name} frame {i}: {seg.last_step} {dt * 1000:.0f} ms, {len(regions)} regions")
    with torch.no_grad():
        pixels = seg.pixels(frames[0])
        for _ in range(2):
            t, c = time.perf_counter(), time.process_time()
            seg.detector.get_vision_features(pixel_values=pixels)
            times["vision"].append(time.perf_counter() - t)
            cpu["vision"].append(time.process_time() - c)
    out = {
        "size": name,
        "params": params,
        "image_size": seg.image_size,
        "frame_hw": list(frames[0].shape[:2]),
        "prompts": len(FLAGS.prompts),
        "regions_per_frame": counts,
        "build_s": round(built_s, 2),
        "load_s": round(loaded_s, 2),
    }
    for k, v in times.items():
        out[f"{k}_ms_median"] = round(1000 * statistics.median(v), 1) if v else None
        out[f"{k}_ms_min"] = round(1000 * min(v), 1) if v else None  # least disturbed
        c = cpu[k]  # CPU seconds of this process (all threads): less sensitive to other load
        out[f"{k}_cpu_ms_median"] = round(1000 * statistics.median(c), 1) if c else None
        out[f"{k}_ms_all"] = [round(1000 * x, 1) for x in v]
    for unit in ("ms", "cpu_ms"):
        vision = out[f"vision_{unit}_median"]
        for k in ("detect", "track"):
            if vision and out[f"{k}_{unit}_median"]:  # the part that is not the shared ViT
                out[f"{k}_heads_{unit}"] = round(out[f"{k}_{unit}_median"] - vision, 1)
    return out


def main(argv):
    del argv
    import torch

    if FLAGS.threads:
        torch.set_num_threads(FLAGS.threads)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in FLAGS.sizes:
            if name not in ("tiny", "base"):
                raise app.UsageError(f"unknown size {name!r}; choose tiny, base")
            results.append(bench_size(name, pathlib.Path(tmp) / name))
    report = {
        "what": "per-frame ms of Sam3Segmenter, detect vs track frames, random weights",
        "device": FLAGS.device,
        "torch_threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "frames": FLAGS.frames,
        "redetect_every": FLAGS.redetect_every,
        "base_vit_layers": FLAGS.base_vit_layers,
        "tracker_memory": FLAGS.tracker_memory,
        "results": results,
    }
    pathlib.Path(FLAGS.out).parent.mkdir(parents=True, exist_ok=True)
    pathlib.Path(FLAGS.out).write_text(json.dumps(report, indent=1))
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    app.run(main)
