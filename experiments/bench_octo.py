"""Latency of Octo's transformer forward pass and of the policy's sample_actions.

Random weights (no checkpoint needed), float32, on whatever backend JAX picks. For each
size (octo-small-1.5, octo-base-1.5), window (1: the paper's setting, primary camera only;
2) and batch (1, and R+1 = 6 for a probe with 5 regions) it times:

* ``forward``: ``run_transformer`` (T5 + stems + transformer) on B frames;
* ``sample``: the policy's jitted sampler (transformer once per frame + K = 5 diffusion
  samples from the readout, un-normalised), images already at 256x256.

Reports the median over repeats (after one compile/warm-up call) and the implied GFLOP/s
from XLA's cost analysis of the compiled function.

    python experiments/bench_octo.py --out=bench_octo.json
    python experiments/bench_octo.py --sizes=octo-small-1.5 --repeats=3 --wrist
"""

from __future__ import annotations

import json
import pathlib
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
from absl import app, flags
from tqdm import tqdm

from byovla_jax.models.octo import OctoModel, get_config, make_example_batch
from byovla_jax.policies.octo import OctoPolicy

FLAGS = flags.FLAGS
flags.DEFINE_list("sizes", ["octo-small-1.5", "octo-base-1.5"], "Named Octo configs.")
flags.DEFINE_list("batches", ["1", "6"], "Batch sizes (R + 1 for a probe over R regions).")
flags.DEFINE_list("windows", ["1", "2"], "Observation windows.")
flags.DEFINE_integer("num_samples", 5, "K action samples per image.")
flags.DEFINE_integer("repeats", 5, "Timed calls per setting (median reported).")
flags.DEFINE_bool("wrist", False, "Also feed a (blank, padded) wrist camera.")
flags.DEFINE_string("out", "bench_octo.json", "JSON output path.")
flags.DEFINE_integer("seed", 0, "Seed for weights and inputs.")


def flops_of(compiled) -> float | None:
    """FLOPs from XLA's cost analysis (dict or list of dicts, by JAX version)."""
    try:
        ca = compiled.cost_analysis()
    except Exception:  # some backends do not implement it
        return None
    if isinstance(ca, (list, tuple)):
        ca = ca[0] if ca else {}
    f = (ca or {}).get("flops")
    return float(f) if f is not None and f > 0 else None


def time_call(fn, args, repeats: int) -> tuple[float, list[float]]:
    jax.block_until_ready(fn(*args))  # warm-up (compiled already)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def bench_size(name: str, key: jax.Array, rows: list[dict]) -> None:
    config = get_config(name)
    windows = [int(w) for w in FLAGS.windows]
    eb = make_example_batch(config, window=max(windows))
    stats = {
        "bench": {"action": {"mean": [0.0] * 7, "std": [1.0] * 7, "mask": [True] * 6 + [False]}}
    }
    model = OctoModel.from_config(config, eb, key, dataset_statistics=stats)
    rs = np.random.RandomState(FLAGS.seed)
    for w in windows:
        policy = OctoPolicy(
            model,
            tokenizer=lambda s: ([5, 6, 7, 1], [1, 1, 1, 1]),
            dataset="bench",
            window=w,
            use_wrist=FLAGS.wrist,
        )
        if w > 1:
            policy.observe(rs.randint(0, 256, (256, 256, 3)).astype(np.uint8))
        for b in [int(x) for x in FLAGS.batches]:
            images = jnp.asarray(rs.randint(0, 256, (b, 256, 256, 3)).astype(np.uint8))
            sampler = policy.pure_sampler("pick up the spoon", FLAGS.num_samples)
            sample = jax.jit(sampler.fn)
            sample_c = sample.lower(sampler.params, jax.random.key(0), images).compile()
            obs = {
                "image_primary": jnp.repeat(images[:, None], w, 1),
                "pad_mask_dict": {"image_primary": jnp.ones((b, w), bool)},
            }
            if FLAGS.wrist:
                obs["image_wrist"] = jnp.zeros((b, w, 128, 128, 3), jnp.uint8)
                obs["pad_mask_dict"]["image_wrist"] = jnp.zeros((b, w), bool)
            full = model.create_tasks(
                language={
                    "input_ids": np.tile([[5, 6, 7, 1] + [0] * 12], (b, 1)),
                    "attention_mask": np.tile([[1] * 4 + [0] * 12], (b, 1)),
                }
            )
            tasks = jax.tree.map(jnp.asarray, full)
            pad = jnp.ones((b, w), bool)
            fwd = jax.jit(lambda *a: model._run(*a))
            fwd_c = fwd.lower(model.params, obs, tasks, pad).compile()
            for what, c, args in (
                ("forward", fwd_c, (model.params, obs, tasks, pad)),
                ("sample", sample_c, (sampler.params, jax.random.key(1), images)),
            ):
                med, ts = time_call(c, args, FLAGS.repeats)
                fl = flops_of(c)
                row = {
                    "size": name,
                    "window": w,
                    "batch": b,
                    "what": what,
                    "num_samples": FLAGS.num_samples if what == "sample" else None,
                    "wrist": FLAGS.wrist,
                    "median_s": med,
                    "times_s": ts,
                    "gflop": None if fl is None else fl / 1e9,
                    "gflop_per_s": None if fl is None else fl / 1e9 / med,
                }
                rows.append(row)
                tqdm.write(
                    f"{name:15s} W={w} B={b} {what:8s} {med * 1e3:9.1f} ms  "
                    + (
                        ""
                        if fl is None
                        else f"{fl / 1e9:8.1f} GFLOP  {fl / 1e9 / med:7.1f} GFLOP/s"
                    )
                )


def main(argv):
    del argv
    key = jax.random.key(FLAGS.seed)
    rows: list[dict] = []
    for i, name in enumerate(tqdm(FLAGS.sizes, desc="sizes")):
        bench_size(name, jax.random.fold_in(key, i), rows)
    print("\n| size | W | B | what | median ms | GFLOP | GFLOP/s |\n|---|---|---|---|---|---|---|")
    for r in rows:
        g = "-" if r["gflop"] is None else f"{r['gflop']:.1f}"
        gs = "-" if r["gflop_per_s"] is None else f"{r['gflop_per_s']:.1f}"
        print(
            f"| {r['size']} | {r['window']} | {r['batch']} | {r['what']} | "
            f"{r['median_s'] * 1e3:.1f} | {g} | {gs} |"
        )
    out = {
        "device": str(jax.devices()[0]),
        "backend": jax.default_backend(),
        "jax": jax.__version__,
        "rows": rows,
    }
    pathlib.Path(FLAGS.out).write_text(json.dumps(out, indent=2))
    print(f"wrote {FLAGS.out}")


if __name__ == "__main__":
    app.run(main)
