r"""Probe performance: the project's batched probe against the release's schedule and the limit.

Measured in one run, on one machine, per model (Octo-Small / Octo-Base sized with random
weights, primary camera only, window 1 or ``window`` frames with a full history shared by
every row, as on a robot mid-episode; or the analytic policy for a quick check):

  limit      R + 1 plain forward passes of the model, one batch (Octo: the transformer on
             the instruction's precomputed T5 output, as the probe feeds it: the encoder
             depends only on the instruction and runs once per instruction, outside every
             probe; analytic: its sampler with one sample)
  limit_t5   Octo only: the same R + 1 passes with the T5 encoder run inside on every row
             (the released model's plain forward pass on token ids)
  probe      ``probe.run_probe``: perturbation + R + 1 rows x K samples + Eq. 1, one jit
  release    the authors' schedule with the same model code: the original and then every
             region as a separate call on a batch of K identical images (one sample per
             row, each row its own noise), Delta on the host; token ids in, so T5 runs
             inside every call on all K rows, as in the release
  colours    background colour search, time per colour tried: one candidate per call
             (``colours``, M = 1: what "auto" runs on a CPU, stopping at the first passing
             colour), M candidates in one call of 2M rows (``colours_batched``: "auto" on an
             accelerator), and the release's 2K batch-1 calls per colour
  step       a full BYOVLA step (``Byovla.act``: probe + OpenCV inpainting + the colour
             search with the default ``RecolorConfig`` + the final act, one sample), every
             region edited, with its time per stage (``bench/probe_step.py``); the search's
             tau is ``search_tau`` (default inf: the first colour passes)
  probe_transformer, probe_perturb, probe_head   the probe's pieces at R = K = 5 (Octo
             only): its own transformer pass on the R + 1 rows (the sampler's: the
             instruction's tokens, and the history's with a window, go through once for all
             rows, ``shared_prefix``, so it costs less than the limit), the jitted
             perturbation of the R + 1 rows, and the diffusion head
             alone (20 denoising steps for the K samples of the R + 1 rows, on given
             readout tokens, un-normalisation included); the summary's ``probe_breakdown_s``
             puts them beside the limit and leaves the rest (Eq. 1, dispatch) as ``rest``
  matmul     an f32 2048^3 matmul (XLA's defaults): the machine's dense rate in the same
             run; the limit's GFLOP/s use XLA's FLOP count of the compiled limit
             (``limit_gflops``). The model programs use ``byovla_jax.xla``'s options, as a
             user's do (``machine.compiler_options``; ``BYOVLA_XLA_DEFAULTS=1``: XLA's own)

Every figure is the median of ``--repeats`` runs after ``--warmup`` runs; the first call of
each measurement is reported separately as ``first_s`` (compilation + one run). The target
ratios come three ways: of the medians (``ratios``), of the fastest runs
(``ratios_of_minima``), and paired by round (``ratios_paired``: the median of each timed
round's ratio, robust to a machine whose speed drifts between rounds). The probe
also records how many new traces each measurement caused, to show that changing R within
a padding bucket does not recompile. Results: ``results.json`` (reloadable), a printed ratio
table, ``probe_times.png``.

    python experiments/bench_probe.py --models octo-small --grid full \
        --output_dir outputs/bench_small
    python experiments/bench_probe.py --models octo-base --grid cross \
        --output_dir outputs/bench_base
    python experiments/bench_probe.py --models analytic --regions 1,3,5,8 --samples 1,5,10
    python experiments/bench_probe.py --models octo-small --regions 5 --samples 5 \
        --grid cross --release target --window 2 --output_dir outputs/bench_small_w2

The command line is ``experiments/bench_probe.py``; the models (``BenchModel``, the analytic
and Octo builders) are in ``byovla_jax/bench/probe_models.py``; the summary, table and figure
are in ``byovla_jax/bench/probe_report.py``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import pathlib
import statistics
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from byovla_jax import probe
from byovla_jax.bench.probe_models import INSTRUCTION, BenchModel, build_model
from byovla_jax.bench.probe_release import release_colour, release_probe
from byovla_jax.bench.probe_report import TARGET_K, TARGET_R, plot, print_table, summarise
from byovla_jax.bench.probe_step import machine, matmul_fn, stage_medians, timed_step
from byovla_jax.editors.recolor import RecolorConfig, colour_round
from byovla_jax.types import Region


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """The probe benchmark's settings (the flags of ``experiments/bench_probe.py``): the
    models, the region counts R and sample counts K to time, the grid and release variants,
    the colour search's candidates and threshold, repeats, image size, seed and window."""

    models: tuple[str, ...] = ("octo-small",)
    regions: tuple[int, ...] = (1, 3, 5, 8)
    samples: tuple[int, ...] = (1, 5, 10)
    grid: str = "full"
    release: str = "cross"
    candidates: int = 8
    search_tau: float = float("inf")
    repeats: int = 3
    warmup: int = 1
    image_size: int = 256
    seed: int = 0
    window: int = 1


# ----------------------------------------------------------------------------- scene


def bench_scene(num_regions: int, size: int, seed: int) -> tuple[np.ndarray, list[Region]]:
    """A textured frame with R regions: objects (discs) and backgrounds (bands), alternating."""
    rng = np.random.default_rng(seed)
    image = rng.integers(0, 256, (size, size, 3), dtype=np.uint8)
    yy, xx = np.mgrid[0:size, 0:size]
    regions = []
    for i in range(num_regions):
        if i % 2 == 0:
            cy, cx = rng.integers(size // 8, size - size // 8, 2)
            mask = (yy - cy) ** 2 + (xx - cx) ** 2 <= (size // 10) ** 2
            regions.append(Region(f"object{i}", "object", mask))
        else:
            top = int(rng.integers(0, size - size // 6))
            mask = (yy >= top) & (yy < top + size // 6)
            regions.append(Region(f"background{i}", "background", mask))
    return image, regions


# ----------------------------------------------------------------------------- timing


def _block(x):
    return jax.tree.map(lambda a: np.asarray(a) if isinstance(a, jax.Array) else a, x)


def time_round_robin(
    items: list[tuple[dict[str, Any], Callable[[], Any]]], warmup: int, repeats: int, desc: str
) -> int:
    """Times every item: the first call (compile + run) alone, then ``warmup`` untimed rounds
    and ``repeats`` timed rounds over all items in turn, so that load changes on a shared
    machine fall on every item alike. Fills first_s, times_s, median_s, min_s, new_traces
    (probe traces during the item's first call). Returns the probe traces during the timed
    rounds (0: nothing recompiled after the first calls)."""
    for rec, fn in tqdm(items, desc=f"{desc}: first calls"):
        before = probe.trace_counts().get("probe", 0)
        t0 = time.perf_counter()
        _block(fn())
        rec["first_s"] = time.perf_counter() - t0
        rec["new_traces"] = probe.trace_counts().get("probe", 0) - before
        rec["times_s"] = []
    for _ in range(warmup):
        for _, fn in items:
            _block(fn())
    before = probe.trace_counts().get("probe", 0)
    for _ in tqdm(range(repeats), desc=f"{desc}: timed rounds"):
        for rec, fn in items:
            t0 = time.perf_counter()
            _block(fn())
            rec["times_s"].append(time.perf_counter() - t0)
    for rec, _ in items:
        rec["median_s"] = statistics.median(rec["times_s"])
        rec["min_s"] = min(rec["times_s"])
    return probe.trace_counts().get("probe", 0) - before


def _grid(cfg: BenchConfig, kind: str) -> list[tuple[int, int]]:
    if kind == "target":
        return [(TARGET_R, TARGET_K)]
    if kind == "full":
        return [(r, k) for k in cfg.samples for r in cfg.regions]
    pairs = [(r, TARGET_K if TARGET_K in cfg.samples else cfg.samples[0]) for r in cfg.regions]
    r0 = TARGET_R if TARGET_R in cfg.regions else cfg.regions[0]
    return list(dict.fromkeys(pairs + [(r0, k) for k in cfg.samples]))


Measure = tuple[str, int | None, int | None]  # (what, R, K)


def _measures(model: BenchModel, cfg: BenchConfig) -> list[Measure]:
    """The measurements of one model, in the order they are built and timed."""
    work = [("matmul", None, None)] + [("limit", r, None) for r in cfg.regions]
    if model.forward_t5 is not None:
        work += [("limit_t5", r, None) for r in cfg.regions]
    work += [("probe", r, k) for r, k in _grid(cfg, cfg.grid)]
    work += [("release", r, k) for r, k in _grid(cfg, cfg.release)]
    k_col = TARGET_K if TARGET_K in cfg.samples else cfg.samples[0]
    r_step = TARGET_R if TARGET_R in cfg.regions else cfg.regions[0]
    if model.head is not None:
        work += [("probe_perturb", r_step, k_col), ("probe_head", r_step, k_col)]
    if model.forward_shared is not None:
        work += [("probe_transformer", r_step, k_col)]
    work += [("colours", None, k_col), ("colours_batched", None, k_col)]
    work += [("release_colours", None, k_col), ("step", r_step, k_col)]
    return work


@dataclasses.dataclass
class _Bench:
    """What the measurements of one model share: the scene, the key, the step's records."""

    model: BenchModel
    cfg: BenchConfig
    key: jax.Array
    image: np.ndarray
    all_regions: list[Region]
    stages: list[dict[str, float]] = dataclasses.field(default_factory=list)
    infos: list[list[dict[str, Any]]] = dataclasses.field(default_factory=list)

    def regions(self, r: int | None) -> list[Region]:
        return self.all_regions[:r] if r else self.all_regions

    def rows(self, r: int) -> jax.Array:
        """The frame repeated on R + 1 rows (the probe's batch)."""
        return jnp.asarray(np.broadcast_to(self.image, (r + 1, *self.image.shape)))


# Each builder: (bench, record, R, K) -> the function to time; it may add fields to the record.


def _matmul(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    fn, rec["flops"] = matmul_fn(b.cfg.seed)
    return fn


def _limit(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    batch = b.rows(r)
    if rec["measure"] == "limit_t5":
        return lambda: b.model.forward_t5(batch)
    if b.model.limit_flops is not None:
        rec["flops"] = b.model.limit_flops(batch)
    return lambda: b.model.forward(batch)


def _probe(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    pcfg = probe.ProbeConfig(num_samples=k)
    regions = b.regions(r)
    rec["batch_rows"] = pcfg.rows(probe.bucket_size(r, pcfg.buckets))

    def fn():
        return probe.run_probe(b.model.policy, b.key, b.image, regions, INSTRUCTION, pcfg).deltas

    return fn


def _probe_perturb(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    pcfg = probe.ProbeConfig(num_samples=k)
    img, masks, is_object = probe.prepare_masks(b.image, b.regions(r), pcfg)
    k_perturb = probe.probe_keys(b.key)[0]
    return functools.partial(
        probe.perturb_regions_jit, k_perturb, img, masks, is_object, config=pcfg
    )


def _probe_transformer(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    return functools.partial(b.model.forward_shared, b.rows(r))


def _probe_head(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    return b.model.head(k, probe.probe_keys(b.key)[1], b.rows(r))


def _release(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    pcfg = probe.ProbeConfig(num_samples=k)
    rec["batch_rows"] = (r + 1) * k
    return functools.partial(release_probe, b.model, b.key, b.image, b.regions(r), k, pcfg)


def _colours(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    what = rec["measure"]
    m = b.cfg.candidates if what == "colours_batched" else 1
    pcfg, rcfg = probe.ProbeConfig(num_samples=k), RecolorConfig(num_candidates=m)
    if len(b.all_regions) > 1:
        mask = next(x.mask for x in b.all_regions if x.kind == "background")
    else:
        mask = b.all_regions[0].mask
    rec["colours_per_call"] = m
    if what == "release_colours":
        return functools.partial(release_colour, b.model, b.key, b.image, mask, k, pcfg, rcfg)
    sampler = b.model.policy.pure_sampler(INSTRUCTION, k)
    return functools.partial(_colour_round, sampler, b.key, b.image, mask, rcfg, pcfg)


def _step(b: _Bench, rec: dict[str, Any], r, k) -> Callable[[], Any]:
    rcfg = RecolorConfig()
    rec.update(
        search_tau=b.cfg.search_tau,
        candidates_per_call=rcfg.batch_size(),
        max_candidates=rcfg.max_candidates,
    )
    return timed_step(
        b.model.policy,
        b.regions(r),
        b.key,
        b.image,
        INSTRUCTION,
        k,
        rcfg,
        b.cfg.search_tau,
        b.stages,
        b.infos,
    )


_BUILDERS: dict[str, Callable[[_Bench, dict[str, Any], Any, Any], Callable[[], Any]]] = {
    "matmul": _matmul,
    "limit": _limit,
    "limit_t5": _limit,
    "probe": _probe,
    "probe_perturb": _probe_perturb,
    "probe_transformer": _probe_transformer,
    "probe_head": _probe_head,
    "release": _release,
    "colours": _colours,
    "colours_batched": _colours,
    "release_colours": _colours,
    "step": _step,
}


def bench_model(model: BenchModel, cfg: BenchConfig) -> list[dict[str, Any]]:
    """Times every measurement of ``model`` (round robin); one record per measurement."""
    image, all_regions = bench_scene(max(cfg.regions), cfg.image_size, cfg.seed)
    b = _Bench(model, cfg, jax.random.key(cfg.seed), image, all_regions)
    items = []
    for what, r, k in _measures(model, cfg):
        rec: dict[str, Any] = {"model": model.name, "measure": what, "R": r, "K": k}
        items.append((rec, _BUILDERS[what](b, rec, r, k)))
    retraces = time_round_robin(items, cfg.warmup, cfg.repeats, model.name)
    records = [rec for rec, _ in items]
    for rec in records:
        rec["retraces_in_timed_rounds"] = retraces
        if "colours_per_call" in rec:
            rec["per_colour_s"] = rec["median_s"] / rec["colours_per_call"]
        if rec.get("flops"):
            rec["gflops"] = rec["flops"] / rec["median_s"] / 1e9
        if rec["measure"] == "step":
            rec["stages_s"] = stage_medians(b.stages, cfg.repeats)
            rec["colours_tried"] = [i["candidates"] for i in b.infos[-1]]
            rec["search_outcomes"] = [i["outcome"] for i in b.infos[-1]]
    return records


def _colour_round(sampler, key, image, mask, rcfg: RecolorConfig, pcfg: probe.ProbeConfig):
    """One round of the colour search (``rcfg.batch_size()`` candidates) on ``mask``."""
    return colour_round(
        sampler.fn,
        sampler.params,
        key,
        np.int32(0),
        image,
        mask,
        None,
        size=rcfg.batch_size(),
        recolor=rcfg,
        probe=pcfg,
    )


def run(cfg: BenchConfig, output_dir: pathlib.Path) -> dict[str, Any]:
    """Builds each model of ``cfg``, times every measurement, writes ``results.json`` and
    ``probe_times.png`` into ``output_dir``, prints the table; returns what the JSON holds."""
    output_dir.mkdir(parents=True, exist_ok=True)
    records = []
    build = {}
    for name in cfg.models:
        t0 = time.perf_counter()
        model = build_model(name, cfg.image_size, cfg.seed, cfg.window)
        build[name] = {"build_s": time.perf_counter() - t0, "params_m": model.params_m}
        records += bench_model(model, cfg)
    summary = summarise(records)
    result = {
        "config": dataclasses.asdict(cfg),
        "machine": machine(),
        "models": build,
        "records": records,
        "summary": summary,
    }
    (output_dir / "results.json").write_text(json.dumps(result, indent=1, default=float))
    plot(records, output_dir / "probe_times.png")
    print_table(summary)
    return result
