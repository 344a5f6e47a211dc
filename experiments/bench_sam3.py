"""Per-frame time of SAM3 detection vs tracking, random weights (no checkpoint needed);
what is timed is described in ``byovla_jax/bench/sam3.py``.

    python experiments/bench_sam3.py --output_dir=outputs/bench_sam3 --threads=1
    python experiments/bench_sam3.py --sizes=base --frames=4 --tracker_memory=1
"""

from __future__ import annotations

import pathlib

from absl import app, flags

from byovla_jax.bench.sam3 import Sam3BenchConfig, run
from byovla_jax.runs import cli

_D = Sam3BenchConfig()
_SIZES = flags.DEFINE_list("sizes", list(_D.sizes), "tiny and/or base")
_PROMPTS = flags.DEFINE_list("prompts", list(_D.prompts), "Names (one batched call).")
_FRAMES = flags.DEFINE_integer("frames", _D.frames, "Frames per size (the first: warm-up).")
_REDETECT = flags.DEFINE_integer("redetect_every", _D.redetect_every, "Detect every N frames.")
_VIT_LAYERS = flags.DEFINE_integer("base_vit_layers", _D.base_vit_layers, "Base ViT layers.")
_MEMORY = flags.DEFINE_integer("tracker_memory", -1, "Past frames tracked (-1: the model's).")
_THREADS = flags.DEFINE_integer("threads", _D.threads, "torch threads (0: torch's default).")
_DEVICE = flags.DEFINE_string("device", _D.device, "torch device.")
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/bench_sam3", "Folder of bench_sam3.json.")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cfg = Sam3BenchConfig(
        sizes=tuple(_SIZES.value),
        prompts=tuple(_PROMPTS.value),
        frames=_FRAMES.value,
        redetect_every=_REDETECT.value,
        base_vit_layers=_VIT_LAYERS.value,
        tracker_memory=None if _MEMORY.value < 0 else _MEMORY.value,
        threads=_THREADS.value,
        device=_DEVICE.value,
    )
    try:
        run(cfg, pathlib.Path(_OUTPUT_DIR.value))
    except ValueError as e:
        raise app.UsageError(str(e)) from None


if __name__ == "__main__":
    cli.run(main)
