"""Latency of Octo's transformer forward pass and of the policy's sample_actions.

Random weights (no checkpoint needed: the factory's ``octo_random``), float32, on whatever
backend JAX picks. For each size (octo-small-1.5, octo-base-1.5), window (1: the paper's
setting, primary camera only; 2) and batch (1, and R+1 = 6 for a probe with 5 regions) it times:

* ``forward``: ``run_transformer`` (T5 + stems + transformer) on B frames;
* ``sample``: the policy's jitted sampler (transformer once per frame + K = 5 diffusion
  samples from the readout, un-normalised), images already at 256x256.

Reports the median over repeats (after one compile/warm-up call) and the implied GFLOP/s
from XLA's cost analysis of the compiled function.

The command line is ``experiments/bench_octo.py``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from byovla_jax import xla
from byovla_jax.models.octo import OctoModel
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec


@dataclasses.dataclass(frozen=True)
class OctoBenchConfig:
    """The Octo latency benchmark's settings: the config names, batches, windows, K, timed
    repeats, the wrist camera and the seed of the random weights."""

    sizes: tuple[str, ...] = ("octo-small-1.5", "octo-base-1.5")
    batches: tuple[int, ...] = (1, 6)  # R + 1 for a probe over R regions
    windows: tuple[int, ...] = (1, 2)
    num_samples: int = 5
    repeats: int = 5
    wrist: bool = False  # also feed a (blank, padded) wrist camera
    seed: int = 0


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
    """(median, every) seconds of ``repeats`` calls of ``fn(*args)`` after one warm-up."""
    jax.block_until_ready(fn(*args))  # warm-up (compiled already)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts


def bench_size(name: str, seed: int, rows: list[dict], cfg: OctoBenchConfig) -> None:
    """Appends the timing rows of one named Octo config (random weights of ``seed``) to
    ``rows``: for each window and batch, the transformer forward and the policy's sampler."""
    rs = np.random.RandomState(cfg.seed)
    for w in [int(x) for x in cfg.windows]:
        spec = PartSpec(
            "octo_random",
            {"config": name, "window": w, "seed": seed, "dataset": "bench", "use_wrist": cfg.wrist},
        )
        policy = RunSpec(spec, byovla=None).create_policy().policy
        if w > 1:
            policy.observe(rs.randint(0, 256, (256, 256, 3)).astype(np.uint8))
        for b in [int(x) for x in cfg.batches]:
            images = jnp.asarray(rs.randint(0, 256, (b, 256, 256, 3)).astype(np.uint8))
            _time_both(policy, name, w, b, images, rows, cfg)


def _time_both(policy, name: str, w: int, b: int, images, rows: list[dict], cfg) -> None:
    """Times the transformer forward and the policy's sampler on ``images`` uint8[B, 256,
    256, 3]; appends one row for each."""
    model = policy.model
    sampler = policy.pure_sampler("pick up the spoon", cfg.num_samples)
    sample = xla.jit(sampler.fn)
    sample_c = sample.lower(sampler.params, jax.random.key(0), images).compile()
    obs, tasks, pad = _forward_inputs(model, images, w, cfg.wrist)
    fwd = xla.jit(  # the transformer alone, its input checks run while tracing
        lambda params, o, t, p: model.run_transformer(o, t, p, params=params)
    )
    fwd_c = fwd.lower(model.params, obs, tasks, pad).compile()
    for what, c, args in (
        ("forward", fwd_c, (model.params, obs, tasks, pad)),
        ("sample", sample_c, (sampler.params, jax.random.key(1), images)),
    ):
        med, ts = time_call(c, args, cfg.repeats)
        rows.append(_row(name, w, b, what, cfg, med, ts, flops_of(c)))


def _forward_inputs(model: OctoModel, images: jax.Array, w: int, wrist: bool):
    """(observations, tasks, timestep pad mask) of B frames repeated over a window of w."""
    b = images.shape[0]
    obs = {
        "image_primary": jnp.repeat(images[:, None], w, 1),
        "pad_mask_dict": {"image_primary": jnp.ones((b, w), bool)},
    }
    if wrist:
        obs["image_wrist"] = jnp.zeros((b, w, 128, 128, 3), jnp.uint8)
        obs["pad_mask_dict"]["image_wrist"] = jnp.zeros((b, w), bool)
    full = model.create_tasks(
        language={
            "input_ids": np.tile([[5, 6, 7, 1] + [0] * 12], (b, 1)),
            "attention_mask": np.tile([[1] * 4 + [0] * 12], (b, 1)),
        }
    )
    return obs, jax.tree.map(jnp.asarray, full), jnp.ones((b, w), bool)


def _row(name, w, b, what, cfg: OctoBenchConfig, med, ts, fl) -> dict:
    """One timing row (printed as it is made)."""
    gflop = None if fl is None else fl / 1e9
    row = {
        "size": name,
        "window": w,
        "batch": b,
        "what": what,
        "num_samples": cfg.num_samples if what == "sample" else None,
        "wrist": cfg.wrist,
        "median_s": med,
        "times_s": ts,
        "gflop": gflop,
        "gflop_per_s": None if fl is None else fl / 1e9 / med,
    }
    rate = "" if fl is None else f"{gflop:8.1f} GFLOP  {fl / 1e9 / med:7.1f} GFLOP/s"
    tqdm.write(f"{name:15s} W={w} B={b} {what:8s} {med * 1e3:9.1f} ms  " + rate)
    return row


def run(cfg: OctoBenchConfig, output_dir: pathlib.Path) -> dict:
    """Times every size x window x batch; prints a table, writes ``bench_octo.json``."""
    rows: list[dict] = []
    for i, name in enumerate(tqdm(cfg.sizes, desc="sizes")):
        bench_size(name, cfg.seed + i, rows, cfg)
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
        "config": dataclasses.asdict(cfg),
        "rows": rows,
    }
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / "bench_octo.json"
    path.write_text(json.dumps(out, indent=2))
    print(f"wrote {path}")
    return out
