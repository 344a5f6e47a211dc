r"""Latency of GradCAM (one forward + one backward pass) against BYOVLA's probe and plain acting.

Builds a randomly initialised Octo with the transformer of a released size (the language
encoder is a tiny T5: it runs once per instruction, outside the gradient, and its cost
is the same for every method), wraps it as an ``OctoPolicy`` (primary camera, window 1,
256x256 as in the paper), and times on one frame, after a warm-up call that compiles:
  act       ``sample_actions``: K action chunks (the raw policy);
  probe     ``run_probe`` over R regions: R + 1 rows x K samples in one jitted call;
  gradcam   ``octo_gradcam``: the map, upsampled, blurred and thresholded.
Random weights time the same programs as trained ones. Writes timing.json and timing.png.
The command line is ``experiments/gradcam_timing.py``.
"""

from __future__ import annotations

import json
import pathlib
import statistics
import time

import jax
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import gradcam
from byovla_jax.probe import ProbeConfig, run_probe
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec
from byovla_jax.types import Region

CONFIGS = {"tiny": "octo-tiny", "small": "octo-small-1.5", "base": "octo-base-1.5"}
INSTRUCTION = "place the carrot on yellow plate"


def build_policy(size: str, image_size: int, seed: int):
    """The Octo of ``size`` (a key of ``CONFIGS``) with random weights of ``seed``, built by
    the factory (``octo_random``): primary camera at ``image_size`` pixels, a tiny T5, a
    one-id-per-word tokenizer, window 1, the gripper left normalised."""
    options = {
        "config": CONFIGS[size],
        "image_size": image_size,
        "seed": seed,
        "dataset": "bridge_dataset",
        "primary_only": True,
        "tiny_language": True,
        "tokenizer": "words",
    }
    return RunSpec(PartSpec("octo_random", options), byovla=None).create_policy().policy


def _time(fn, repeats: int) -> dict:
    """Seconds of ``fn()``: the first call (compiles) and the median of ``repeats`` more."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    warm = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        warm.append(time.perf_counter() - t0)
    return {"first_s": first, "median_s": statistics.median(warm), "all_s": warm}


def _boxes(rng: np.random.Generator, shape: tuple[int, ...], regions: int) -> list[Region]:
    """``regions`` object regions: 80x80 boxes at random places of an ``shape`` frame."""
    boxes = []
    for i in range(regions):
        m = np.zeros(shape[:2], bool)
        r, c = rng.integers(0, 400), rng.integers(0, 560)
        m[r : r + 80, c : c + 80] = True
        boxes.append(Region(f"object_{i}", "object", m))
    return boxes


def run(
    output_dir: pathlib.Path,
    size: str,
    image_size: int,
    regions: int,
    num_samples: int,
    repeats: int,
    seed: int,
) -> dict:
    """Times acting, BYOVLA's probe over ``regions`` boxes and GradCAM on one 480x640 frame
    (K = ``num_samples``); writes ``timing.json`` and ``timing.png`` to ``output_dir`` and
    returns what the JSON holds (medians and first calls in seconds)."""
    output_dir.mkdir(parents=True, exist_ok=True)
    policy = build_policy(size, image_size, seed)
    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)  # camera resolution
    boxes = _boxes(rng, frame.shape, regions)
    key = jax.random.key(seed)
    cfg = gradcam.GradCamConfig()
    probe_cfg = ProbeConfig(num_samples=num_samples)
    jobs = {
        "act": lambda: policy.sample_actions(key, frame[None], INSTRUCTION, num_samples),
        "probe": lambda: run_probe(policy, key, frame, boxes, INSTRUCTION, probe_cfg).deltas,
        "gradcam": lambda: gradcam.octo_gradcam(key, policy, frame, INSTRUCTION, cfg).score,
    }
    timings = {name: _time(fn, repeats) for name, fn in tqdm(jobs.items(), desc="methods")}
    oc = policy.model.octo_config
    result = {
        "device": str(jax.devices()[0]),
        "size": size,
        "image_size": image_size,
        "num_layers": oc.num_layers,
        "gradcam_layer": cfg.block(oc.num_layers),
        "regions": regions,
        "num_samples": num_samples,
        "repeats": repeats,
        "timings": timings,
    }
    (output_dir / "timing.json").write_text(json.dumps(result, indent=1))
    plot(result, output_dir / "timing.png")
    return result


def plot(result: dict, path: pathlib.Path) -> None:
    """A bar chart of the median latencies of ``result`` (``run``'s), saved at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["timings"])
    med = [1e3 * result["timings"][n]["median_s"] for n in names]
    fig, ax = plt.subplots(figsize=(5, 3.2))
    bars = ax.bar(names, med, color=["#7f7f7f", "#1f77b4", "#9467bd"][: len(names)])
    for b, n in zip(bars, names, strict=True):
        ax.annotate(
            f"{b.get_height():.0f} ms\n(first {result['timings'][n]['first_s']:.0f} s)",
            (b.get_x() + b.get_width() / 2, b.get_height()),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    ax.set_ylabel("median latency per frame (ms)")
    ax.set_title(
        f"Octo-{result['size']} ({result['image_size']}px), R={result['regions']}, "
        f"K={result['num_samples']}\n{result['device']}",
        fontsize=8,
    )
    ax.margins(y=0.25)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
