"""Closed-loop success rates of the raw policy and BYOVLA variants in a simulator.

    run(config, output_dir, simulator, removal_rows) -> list of cells (below)

The simulator (a ``benchmark.environment.Simulator``; the kitchenette's is
``kitchenette.environment.KITCHENETTE``, run by ``kitchenette.evaluation.run``) gives the
conditions, the splits and the batches of trials; everything else here is the benchmark's.
What follows describes the kitchenette's run.


    run(config, output_dir) -> list of {method, condition, successes, trials, rate, ci_low,
                                        ci_high, fallback_episodes}

A cell is one method x condition (``nominal``, ``objects``: 9-10 held-out distractors,
``background``: a held-out wall, ``support``: a held-out counter; ``protocol.py``) over the
run's trials (``config.trials``, 100 by default, or ``config.trial_indices``). Trial i is
task ``i % 2`` and starts from ``trials.trial_states`` (the protocol's seeds of
``config.split``). Each task's trials of a cell run as one batch (``_EpisodeBatch``; half
the trials each with the default, even count): the simulator is vmapped, and every
``action_horizon`` steps the B frames are rendered (each frame carries its simulator state,
which the oracle localizer reads), each running episode's frame is edited by its own
``Byovla`` (one per episode, since BYOVLA keeps per-episode state; its localizer built by
name, ``localizer_spec(method, config)``; a method's parts are one ``RunSpec``, ``run_spec``),
and the policy samples one chunk for all B frames in one call (independent diffusion noise
per episode). The chunk is executed open loop (Octo's 4 actions). An episode stops at its
first success or after ``max_steps``.

Every method sees the same scenes and the same policy noise (paired comparison): a trial's
keys are streams of its root key, so its outcome depends on (split, seed, condition, trial)
only, not on the other trials beside it. So several methods probe the same first frames
with the same keys (``byovla``, ``byovla_full``, ``byovla_tau_cal``, ``byovla_shade``,
``byovla_oracle_edit``; ``byovla_plus`` and ``byovla_plus_recolour``): the run computes
each such batch once (``batched.reuse_identical_probes``, the same bits as computing it
again) and prints how many it reused.

Methods (``methods.py``): ``vla`` (raw policy), ``byovla`` (probe once, edit Delta >=
tau), ``byovla_nosens`` (edit every irrelevant region), ``byovla_full`` (probe every
``full_probe_every`` policy calls), ``gradcam`` (the "gradcam" selector), and the declared
variants ``byovla_tau_cal``, ``byovla_support_relevant``, ``byovla_shade``, and the
diagnostic ``byovla_oracle_edit`` and ``byovla_nosens_oracle_edit`` (the simulator's
oracle editor on BYOVLA's selection, and on every region).

After the cells, the removal analysis (``removal.py``) compares the probe Deltas of each
first frame, and of later frames of the raw policy's episodes, with the counterfactual
effect of removing each distraction (and all object distractions together).

Settings: ``experiments/configs/kitchenette_eval.py`` (``get_config()``; ``"smoke"`` for a
run of seconds). Outputs in ``output_dir``: ``results.json`` (cells, episodes, removal rows,
config), ``results.md`` (the tables), ``success_rates.png`` (bar chart with 95% Wilson
intervals), ``example_frames.png`` (original, per-region Delta, edited frame),
``delta_scatter.png`` (probe against removal Delta), ``removal_sets_frames.png`` (later
frames and object sets) and ``example.npz``.
"""

from __future__ import annotations

import json
import math
import pathlib
import time
from collections.abc import Mapping

import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import batched
from byovla_jax.benchmark import removal as benchmark_removal
from byovla_jax.benchmark.cells import CellStore
from byovla_jax.benchmark.environment import Simulator, frame_size
from byovla_jax.benchmark.episodes import EpisodeBatch
from byovla_jax.benchmark.methods import (
    METHOD_LABELS,
    available_methods,
    byovla_config,
    localizer_spec,
)
from byovla_jax.benchmark.oracle import OracleLocalizer
from byovla_jax.benchmark.report import (
    checkpoint_hash,
    git_commit,
    paired_tests,
    replot,
    write_outputs,
)
from byovla_jax.byovla import Byovla
from byovla_jax.factory import create_localizer
from byovla_jax.localize.base import LOCALIZERS, Localizer
from byovla_jax.paths import PathError
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec
from byovla_jax.stats import wilson_interval

__all__ = [
    "METHOD_LABELS",
    "available_methods",
    "episode_localizer",
    "run",
    "replot",
    "run_cell",
    "validate",
    "wilson_interval",
]


def choose_output_dir(
    output_dir: str | None, smoke: bool, main: str, smoke_dir: str
) -> pathlib.Path:
    """The folder a run writes to: ``output_dir`` if given, else ``main`` or ``smoke_dir``.

    Raises:
      ValueError: a smoke run was pointed at the main results folder.
    """
    if not output_dir:
        return pathlib.Path(smoke_dir if smoke else main)
    path = pathlib.Path(output_dir)
    if smoke and path.resolve() == pathlib.Path(main).resolve():
        raise ValueError(
            f"--smoke would overwrite the main results in {main}; leave --output_dir "
            f"out (smoke results go to {smoke_dir}) or give another folder"
        )
    return path


def parse_list(value, known: tuple[str, ...], what: str) -> list[str]:
    """The distinct known names of a comma-separated string (or a sequence) of names."""
    items = [v.strip() for v in (value.split(",") if isinstance(value, str) else value)]
    items = [v for v in items if v]
    if not items:
        raise ValueError(f"no {what} given; choose from {', '.join(known)}")
    for v in items:
        if v not in known:
            hint = (
                f" ({what} 'gradcam' needs the 'gradcam' selector registered)"
                if v == "gradcam"
                else ""
            )
            raise ValueError(f"unknown {what} {v!r}; known: {', '.join(known)}{hint}")
    if len(set(items)) != len(items):
        raise ValueError(f"repeated {what} in {items}")
    return items


def validate(config, simulator: Simulator) -> tuple[list[str], list[str]]:
    """The run's (methods, conditions); ValueError naming the first bad setting."""
    known = tuple(m for m in available_methods() if m in simulator.methods)
    methods = parse_list(config.methods, known, "method")
    conditions = parse_list(config.conditions, simulator.conditions, "condition")
    if not isinstance(config.trials, int) or config.trials < 1:
        raise ValueError(f"trials must be a positive int, got {config.trials!r}")
    if config.split not in simulator.splits:
        raise ValueError(f"unknown split {config.split!r}; known: {', '.join(simulator.splits)}")
    trial_indices(config)
    if config.max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {config.max_steps}")
    if config.full_probe_every < 1:
        raise ValueError(f"full_probe_every must be >= 1, got {config.full_probe_every}")
    benchmark_removal.later_calls(
        1,
        config.get("removal_later_every", benchmark_removal.LATER_EVERY),
        config.get("removal_later_frames", benchmark_removal.LATER_FRAMES),
    )  # ValueError for bad settings of the removal analysis' later frames
    _check_localizer(config)
    for method in methods:  # built as each episode builds its own (bad options fail here)
        try:
            localizer = episode_localizer(method, config)
            if isinstance(localizer, OracleLocalizer):  # checked against the simulator's
                localizer.bind(simulator.oracle)  # oracle: bad oracle options fail here
        except (TypeError, ValueError) as e:
            raise ValueError(
                f"{method}'s localizer {localizer_spec(method, config)}: {e}"
            ) from None
    return methods, conditions


def _is_mapping(x) -> bool:
    return isinstance(x, (Mapping, ml_collections.ConfigDict))


def _check_localizer(config) -> None:
    localizer = config.get("localizer")
    if not _is_mapping(localizer) or "name" not in localizer:
        raise ValueError(
            "config.localizer must be {name, options} (e.g. name 'oracle', options its "
            f"keyword arguments), got {localizer!r}"
        )
    if localizer["name"] not in LOCALIZERS:
        raise ValueError(
            f"unknown localizer {localizer['name']!r}; known: {', '.join(LOCALIZERS.names())}"
        )
    options = localizer.get("options")
    if options is not None and not _is_mapping(options):
        raise ValueError(f"config.localizer.options must be a mapping, got {options!r}")


def episode_localizer(method: str, config) -> Localizer:
    """A fresh localizer for one episode of ``method``, built by name like every localizer
    (``methods.localizer_spec``: the config's with the method's options)."""
    spec = localizer_spec(method, config)
    return create_localizer(spec.name, **spec.kwargs)


def run_spec(method: str, config, simulator: Simulator) -> RunSpec:
    """The parts of ``method``'s episodes as one ``RunSpec``: the simulator's policy from
    ``config.checkpoint``, the config's localizer with the method's options
    (``methods.localizer_spec``) and the method's BYOVLA settings (None for the raw policy,
    "vla")."""
    settings = None if method == "vla" else byovla_config(method, config, simulator.calibrated_tau)
    policy = PartSpec(simulator.name, {"path": str(config.checkpoint)})
    return RunSpec(policy, localizer_spec(method, config), settings)


def _policy(config, simulator: Simulator):
    """The config's policy (``config.checkpoint``: relative to the CWD, ~, or absolute),
    built once for every method from the raw policy's spec."""
    try:
        return run_spec("vla", config, simulator).create_policy().policy
    except PathError as e:
        raise type(e)(f"config.checkpoint: {e}") from e


def _wrapper(policy, method: str, config, simulator: Simulator) -> Byovla:
    """One episode's BYOVLA around ``policy`` for ``method``: its run spec's parts, with a
    fresh localizer."""
    return run_spec(method, config, simulator).create_byovla(policy)


def trial_indices(config) -> list[int]:
    """The trials a run covers: ``config.trial_indices`` ("3,17") when given, else 0..trials-1."""
    chosen = config.get("trial_indices") or ""
    if isinstance(chosen, str):
        chosen = [c for c in (v.strip() for v in chosen.split(",")) if c]
    try:
        idx = [int(i) for i in chosen] if chosen else list(range(config.trials))
    except ValueError:
        raise ValueError(f"trial_indices must be comma-separated ints, got {chosen!r}") from None
    if len(set(idx)) != len(idx) or min(idx) < 0:
        raise ValueError(f"trial_indices must be distinct non-negative ints, got {idx}")
    return idx


# --------------------------------------------------------------------------------------
# One cell


def horizon(policy) -> int:
    """The actions a policy's chunk executes open loop (Octo's action horizon)."""
    return policy.model.octo_config.head.action_horizon


def _batches(simulator: Simulator, indices) -> list[list[int]]:
    """The run's trials grouped into the simulator's batches (``batch_of``), in order."""
    groups: dict = {}
    for i in indices:
        groups.setdefault(simulator.batch_of(i), []).append(i)
    return [groups[g] for g in sorted(groups)]


def run_cell(
    policy,
    method: str,
    condition: str,
    config,
    simulator: Simulator,
    progress=None,
    example: dict | None = None,
) -> tuple[int, int, list[dict]]:
    """Runs the trials of one method x condition (``trial_indices(config)``).

    Trial i starts from the simulator's reset of trial i of ``config.split`` and
    ``config.seed`` in ``condition`` (the kitchenette: ``trials.trial_state``): the same base
    scene in every condition and for every method, and its own policy and edit noise
    (streams of its root key), so a trial's outcome does not depend on which other trials
    run beside it. Returns (successes, trials, per-episode records sorted by trial: the
    environment's record, e.g. trial, task, success, final distance of the task object from
    its goal in cm, and ``fallback_frames``: frames on which a BYOVLA stage failed and the
    policy acted on the unedited regions: ``ProbeReport.fallback``). ``example``, when an
    empty dict, receives the cell's first probed first frame (``report.example_record``).
    """
    n_calls = math.ceil(config.max_steps / horizon(policy))
    indices = trial_indices(config)
    size = frame_size(simulator, policy)
    episodes = []
    for idx in _batches(simulator, indices):
        environment = simulator.environment(config.split, config.seed, condition, idx, size)
        wrappers = None
        if method != "vla":
            wrappers = [_wrapper(policy, method, config, simulator) for _ in idx]
        batch = EpisodeBatch(policy, environment, wrappers, method, condition)
        episodes += batch.run(n_calls, progress, example)
    episodes.sort(key=lambda e: e["trial"])
    return sum(e["success"] for e in episodes), len(indices), episodes


# --------------------------------------------------------------------------------------
# The run


def _cell_row(method: str, condition: str, successes: int, n: int, episodes) -> dict:
    lo, hi = wilson_interval(successes, n)
    return {
        "method": method,
        "condition": condition,
        "successes": successes,
        "trials": n,
        "rate": successes / n,
        "ci_low": lo,
        "ci_high": hi,
        # Episodes where a stage failed and the policy saw unedited regions:
        # a method row with many of these is measuring the raw policy.
        "fallback_episodes": sum(e["fallback_frames"] > 0 for e in episodes),
    }


def _run_cells(
    policy, config, methods, conditions, simulator, store: CellStore
) -> tuple[list, dict, dict]:
    """(cell rows, episodes by "method/condition", the example frame) of every cell; each
    finished cell is saved in ``store``, and with ``config.resume`` a saved one is reused."""
    calls = math.ceil(config.max_steps / horizon(policy))
    per_cell = len(trial_indices(config)) * calls
    cells, episodes, example = [], {}, {}
    resumed = 0
    with tqdm(
        total=len(methods) * len(conditions) * per_cell,
        desc=f"{simulator.name} episodes x policy calls",
    ) as bar:
        for condition in conditions:
            for method in methods:
                bar.set_postfix_str(f"{method}/{condition}")
                saved = store.load(method, condition) if config.get("resume", False) else None
                if saved is not None:
                    row, eps = saved
                    resumed += 1
                    bar.update(per_cell)
                else:
                    want = example if (condition != "nominal" or len(conditions) == 1) else None
                    s, n, eps = run_cell(policy, method, condition, config, simulator, bar, want)
                    row = _cell_row(method, condition, s, n, eps)
                    store.save(method, condition, row, eps)
                cells.append(row)
                episodes[f"{method}/{condition}"] = eps
    if resumed:
        print(f"resumed {resumed} saved cells of {len(cells)} ({store.folder})")
    return cells, episodes, example


def _removal(policy, config, conditions, removal_rows) -> dict | None:
    """The removal analysis of the run's trials (None when ``config.removal_analysis`` is
    off or the simulator has none)."""
    if removal_rows is None or not config.get("removal_analysis", True):
        return None
    rows = removal_rows(policy, config, conditions, trial_indices(config))
    return {"rows": rows, "summary": benchmark_removal.summarize(rows)}


def _provenance(config, simulator: Simulator) -> dict:
    """The code's and the protocol's commits and the checkpoint's hash."""
    repo = pathlib.Path(__file__).resolve().parents[2]
    return {
        "code_commit": git_commit(repo),
        "protocol_commit": git_commit(repo, simulator.protocol_file),
        "checkpoint_sha256": checkpoint_hash(config.checkpoint),
    }


def _print_summary(cells, workdir: pathlib.Path, seconds: float) -> None:
    for c in cells:
        if c["fallback_episodes"]:
            print(
                f"warning: {c['method']}/{c['condition']}: {c['fallback_episodes']} of "
                f"{c['trials']} episodes fell back to unedited frames (see the reports' notes)"
            )
    print(
        f"{len(cells)} cells in {seconds:.0f} s; results in "
        f"{workdir / 'results.md'} and results.json, figures in "
        f"{workdir / 'success_rates.png'}, example_frames.png, delta_scatter.png and "
        "removal_sets_frames.png (with the removal analysis)"
    )


def run(
    config: ml_collections.ConfigDict, output_dir, simulator: Simulator, removal_rows=None
) -> list[dict]:
    """Evaluates every method x condition; writes tables, JSON and figures to ``output_dir``.

    Args:
      config: the settings, ``experiments/configs/kitchenette_eval.py`` (``get_config``).
      output_dir: folder of results.json, results.md, example.npz and the three figures.
      simulator: the benchmark's simulator (``benchmark.environment.Simulator``).
      removal_rows: the simulator's removal analysis, ``(policy, config, conditions,
        trials) -> rows`` (``benchmark.removal``), or None.
    """
    methods, conditions = validate(config, simulator)
    workdir = pathlib.Path(output_dir)
    workdir.mkdir(parents=True, exist_ok=True)
    octo_policy = _policy(config, simulator)
    t0 = time.time()
    # The methods probe the same first frames of the same paired trials with the same keys:
    # each such batch is computed once (the same bits as computing it again).
    with batched.reuse_identical_probes() as memo:
        store = CellStore(workdir, config)
        cells, episodes, example = _run_cells(
            octo_policy, config, methods, conditions, simulator, store
        )
        removal = _removal(octo_policy, config, conditions, removal_rows)
    seconds = time.time() - t0
    print(f"{memo.hits} of {memo.calls} batched probe calls reused an identical earlier one")
    results = {
        "results": cells,
        "paired_tests": paired_tests(episodes, methods, conditions),
        "config": config.to_dict(),
        "methods": methods,
        "conditions": conditions,
        "seconds": seconds,
        **_provenance(config, simulator),
        "example_regions": example.get("regions", []),
        "example_method": example.get("method"),
        "example_condition": example.get("condition"),
        "example_instruction": example.get("instruction"),
        "episodes": episodes,
        "removal": removal,
    }
    (workdir / "results.json").write_text(json.dumps(results, indent=1))
    if example:
        np.savez_compressed(
            workdir / "example.npz", **{k: example[k] for k in ("image", "edited", "delta")}
        )
    print(write_outputs(results, workdir, example))
    _print_summary(cells, workdir, seconds)
    return cells
