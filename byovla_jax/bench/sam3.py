"""Per-frame time of SAM3 detection vs tracking (``vlm_sam3``'s segmenter), random weights.

For each size (``tiny``: the test checkpoint; ``base``: facebook/sam3's architecture, the
default ``Sam3VideoConfig``, 1008x1008 input, ``base_vit_layers`` of its 32 ViT layers) a
random checkpoint is saved and loaded through ``Sam3Segmenter`` like a real one, then a
short clip (a disc moving over a table, 256x256) runs with ``prompts`` as the names:

* ``detect``: a frame where the detector runs (all prompts in one batched call), a
  scheduled re-detection (every ``redetect_every`` frames);
* ``track``: a frame where only the tracker propagates the instances;
* ``vision``: the shared ViT alone on one frame (part of both).

Random weights score at random, so the score threshold is 0 and mask NMS at IoU 0 keeps
about one instance per prompt (``regions_per_frame`` says how many were tracked). Reports
wall-clock medians and minima (after the first frame; the minimum is the least disturbed by
other load) and the median CPU time of this process, to ``bench_sam3.json``.

The command line is ``experiments/bench_sam3.py``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import platform
import statistics
import tempfile
import time

import numpy as np

SIZES = ("tiny", "base")


@dataclasses.dataclass(frozen=True)
class Sam3BenchConfig:
    """The SAM3 benchmark's settings: model sizes, prompts, frames per size, how often the
    detector runs again, the ViT depth, the tracker's memory, torch threads and device."""

    sizes: tuple[str, ...] = SIZES
    prompts: tuple[str, ...] = ("red disc", "cup", "towel")  # first: object, rest: backgrounds
    frames: int = 7  # per size; the first is a warm-up
    redetect_every: int = 3
    base_vit_layers: int = 32  # 32: facebook/sam3's ViT
    tracker_memory: int | None = None  # past frames the tracker reads (None: the model's)
    threads: int = 0  # torch threads (0: torch's default)
    device: str = "cpu"


def clip(n: int, size: int = 256) -> list[np.ndarray]:
    """A red disc moving right over a grey table, uint8[size, size, 3] frames."""
    ys, xs = np.mgrid[:size, :size]
    frames = []
    for t in range(n):
        frame = np.full((size, size, 3), 120, np.uint8)
        frame[(xs - 60 - 12 * t) ** 2 + (ys - 128) ** 2 <= 30**2] = (220, 30, 30)
        frames.append(frame)
    return frames


def _summary(out: dict, key: str, wall: list[float], cpu: list[float]) -> None:
    out[f"{key}_ms_median"] = round(1000 * statistics.median(wall), 1) if wall else None
    out[f"{key}_ms_min"] = round(1000 * min(wall), 1) if wall else None
    out[f"{key}_cpu_ms_median"] = round(1000 * statistics.median(cpu), 1) if cpu else None
    out[f"{key}_ms_all"] = [round(1000 * x, 1) for x in wall]


def bench_size(name: str, folder: pathlib.Path, cfg: Sam3BenchConfig) -> dict:
    """Times detection and tracking of one random-weight SAM3 size saved under ``folder``;
    returns its timings (milliseconds) and settings."""
    import torch

    from byovla_jax.localize.sam3 import Sam3Segmenter
    from byovla_jax.localize.sam3_random import save_random_sam3

    t0 = time.perf_counter()
    save_random_sam3(folder, video=True, base=name == "base", vit_layers=cfg.base_vit_layers)
    built_s = time.perf_counter() - t0
    seg = Sam3Segmenter(
        str(folder),
        device=cfg.device,
        score_threshold=0.0,
        nms_iou=0.0,
        redetect_every=cfg.redetect_every,
        tracker_memory=cfg.tracker_memory,
        local_files_only=True,
    )
    loaded_s = time.perf_counter() - t0 - built_s
    wall: dict[str, list[float]] = {"detect": [], "track": [], "vision": []}
    cpu: dict[str, list[float]] = {"detect": [], "track": [], "vision": []}
    frames = clip(cfg.frames)
    counts = []
    for i, frame in enumerate(frames):
        t, c = time.perf_counter(), time.process_time()
        regions = seg(frame, cfg.prompts[:1], cfg.prompts[1:])
        dt, dc = time.perf_counter() - t, time.process_time() - c
        counts.append(len(regions))
        if i > 0:
            step = "detect" if seg.last_step == "detect" else "track"
            wall[step].append(dt)
            cpu[step].append(dc)
        print(f"{name} frame {i}: {seg.last_step} {dt * 1000:.0f} ms, {len(regions)} regions")
    with torch.no_grad():
        pixels = seg.pixels(frames[0])
        for _ in range(2):
            t, c = time.perf_counter(), time.process_time()
            seg.detector.get_vision_features(pixel_values=pixels)
            wall["vision"].append(time.perf_counter() - t)
            cpu["vision"].append(time.process_time() - c)
    out = {
        "size": name,
        "params": sum(p.numel() for p in seg.video_model.parameters()),
        "image_size": seg.image_size,
        "frame_hw": list(frames[0].shape[:2]),
        "prompts": len(cfg.prompts),
        "regions_per_frame": counts,
        "build_s": round(built_s, 2),
        "load_s": round(loaded_s, 2),
    }
    for k in wall:
        _summary(out, k, wall[k], cpu[k])
    for unit in ("ms", "cpu_ms"):
        vision = out[f"vision_{unit}_median"]
        for k in ("detect", "track"):
            if vision and out[f"{k}_{unit}_median"]:  # the part that is not the shared ViT
                out[f"{k}_heads_{unit}"] = round(out[f"{k}_{unit}_median"] - vision, 1)
    return out


def run(cfg: Sam3BenchConfig, output_dir: pathlib.Path) -> dict:
    """Times every size; writes ``bench_sam3.json`` and returns its contents."""
    import torch

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in cfg.sizes:
            if name not in SIZES:
                raise ValueError(f"unknown size {name!r}; choose from {', '.join(SIZES)}")
            results.append(bench_size(name, pathlib.Path(tmp) / name, cfg))
    report = {
        "what": "per-frame ms of Sam3Segmenter, detect vs track frames, random weights",
        "torch_threads": torch.get_num_threads(),
        "machine": platform.processor() or platform.machine(),
        "config": dataclasses.asdict(cfg),
        "results": results,
    }
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / "bench_sam3.json"
    path.write_text(json.dumps(report, indent=1))
    print(f"wrote {path}")
    return report
