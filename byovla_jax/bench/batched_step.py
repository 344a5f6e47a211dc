"""The batched BYOVLA step against one episode at a time: BYOVLA steps per second for B episodes.

For each B of ``sizes``: the first frames of B kitchenette scenes (``split``, ``condition``),
each episode with its own ``Byovla`` around the shipped kitchenette Octo and the oracle
localizer (every region of its frame), probed on every call (``probe_every=1``), edited and
acted on. One timed run steps all B episodes once:

    batched   one ``step.act_batch`` call (the probes of all B in one policy call, the
              colour searches in one per round, the acts in one)
    loop      each episode's own ``Byovla.act``, one after another (what serving one robot
              after another costs)

Each figure is the median of ``repeats`` runs after one untimed warm-up run (compilation),
with the same keys every run. ``run`` writes ``results.json`` (reloadable: config, machine,
records) and ``batched_step.png`` to its folder and prints the table.

    run(StepBenchConfig(sizes=(1, 4, 16)), pathlib.Path("outputs/bench_batched_step"))
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import statistics
import time
from typing import Any

import jax

from byovla_jax.bench.probe_step import machine
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import protocol, render, trials, truth
from byovla_jax.probe import ProbeConfig
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec
from byovla_jax.step import act_batch


@dataclasses.dataclass(frozen=True)
class StepBenchConfig:
    """What the batched-step benchmark runs (see the module docstring)."""

    sizes: tuple[int, ...] = (1, 4, 16, 64)
    split: str = "screening"  # the scenes' seeds: never the evaluation split's
    condition: str = "objects"
    num_samples: int = 5  # K of the probe
    repeats: int = 3
    seed: int = 0

    def __post_init__(self):
        if not self.sizes or min(self.sizes) < 1:
            raise ValueError(f"sizes must be positive episode counts, got {self.sizes}")
        if self.condition not in protocol.CONDITIONS:
            raise ValueError(f"unknown condition {self.condition!r}; known: {protocol.CONDITIONS}")
        if self.repeats < 1 or self.num_samples < 1:
            raise ValueError("repeats and num_samples must be >= 1")


def bench_spec(cfg: StepBenchConfig) -> RunSpec:
    """The benchmark's parts: the shipped kitchenette policy, the simulator's oracle and
    BYOVLA at the protocol's thresholds, probing every step with K = ``cfg.num_samples``."""
    config = ByovlaConfig(
        tau_object=protocol.TAU_OBJECT,
        tau_background=protocol.TAU_BACKGROUND,
        probe_every=1,
        probe=ProbeConfig(num_samples=cfg.num_samples),
    )
    return RunSpec(PartSpec("kitchenette"), PartSpec("oracle"), config)


def _episodes(policy, cfg: StepBenchConfig, b: int):
    """(wrappers, keys, frames, instructions) of B episodes: trials 0..B-1 of the split."""
    idx = list(range(b))
    states = trials.trial_states(cfg.split, idx, cfg.seed, cfg.condition)
    images, labels = jax.device_get(render.render_batch(states, render.DEFAULT_SIZE))
    frames = truth.frames(states, images, labels)
    spec = bench_spec(cfg)
    wrappers = [spec.create_byovla(policy) for _ in idx]
    keys = [jax.random.key(cfg.seed * 1_000_003 + i) for i in idx]
    return wrappers, keys, frames, [cat.INSTRUCTIONS[trials.trial_task(i)] for i in idx]


def _median_seconds(fn, repeats: int) -> float:
    fn()  # warm-up: compilation
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_size(policy, cfg: StepBenchConfig, b: int) -> dict[str, Any]:
    """One row: B episodes stepped once, batched and in a loop."""
    wrappers, keys, frames, texts = _episodes(policy, cfg, b)

    def batched():
        return act_batch(wrappers, keys, frames, texts, 1)

    def loop():
        return [w.act(k, f, t, 1) for w, k, f, t in zip(wrappers, keys, frames, texts, strict=True)]

    t_batched = _median_seconds(batched, cfg.repeats)
    t_loop = _median_seconds(loop, cfg.repeats)
    regions = [len(r.regions) for _, _, r in batched()]
    return {
        "episodes": b,
        "regions_mean": sum(regions) / b,
        "batched_s": t_batched,
        "loop_s": t_loop,
        "batched_steps_per_s": b / t_batched,
        "loop_steps_per_s": b / t_loop,
        "speedup": t_loop / t_batched,
    }


def plot(records: list[dict[str, Any]], path: pathlib.Path) -> None:
    """BYOVLA steps per second against B (batched and one at a time), saved at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = [r["episodes"] for r in records]
    fig, ax = plt.subplots(figsize=(4.5, 3.2))
    ax.plot(b, [r["batched_steps_per_s"] for r in records], "o-", label="batched (act_batch)")
    ax.plot(b, [r["loop_steps_per_s"] for r in records], "s--", label="one episode at a time")
    ax.set_xscale("log", base=2)
    ax.set_xlabel("episodes stepped together (B)")
    ax.set_ylabel("BYOVLA steps / s (probe every step)")
    ax.set_title(f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}", fontsize=8)
    ax.legend(fontsize=7, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def format_table(records: list[dict[str, Any]]) -> str:
    """The records as a Markdown table (B, regions, seconds, steps per second, speed-up)."""
    lines = [
        "| B | regions / frame | batched s | loop s | batched steps/s | loop steps/s | speedup |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in records:
        lines.append(
            f"| {r['episodes']} | {r['regions_mean']:.1f} | {r['batched_s']:.3f} | "
            f"{r['loop_s']:.3f} | {r['batched_steps_per_s']:.1f} | {r['loop_steps_per_s']:.1f} "
            f"| {r['speedup']:.2f}x |"
        )
    return "\n".join(lines)


def run(cfg: StepBenchConfig, output_dir: pathlib.Path) -> dict[str, Any]:
    """Every size of ``cfg``; writes results.json and batched_step.png; returns the result."""
    output_dir.mkdir(parents=True, exist_ok=True)
    policy = bench_spec(cfg).create_policy().policy
    records = []
    for b in cfg.sizes:
        records.append(bench_size(policy, cfg, b))
        print(format_table(records[-1:]).splitlines()[-1], flush=True)
    result = {"config": dataclasses.asdict(cfg), "machine": machine(), "records": records}
    (output_dir / "results.json").write_text(json.dumps(result, indent=1))
    plot(records, output_dir / "batched_step.png")
    print(format_table(records))
    return result
