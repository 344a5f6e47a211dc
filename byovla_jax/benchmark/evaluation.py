"""Closed-loop success rates of the raw policy and BYOVLA variants in the kitchenette.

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
name, ``LOCALIZERS.create(config.localizer.name, **localizer_options(method, config))``),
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

import dataclasses
import json
import math
import pathlib
import time
from collections.abc import Mapping

import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import batched
from byovla_jax.byovla import Byovla
from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import protocol, trials
from byovla_jax.kitchenette import removal as kitchenette_removal
from byovla_jax.kitchenette.episodes import EpisodeBatch
from byovla_jax.kitchenette.methods import (
    METHOD_LABELS,
    available_methods,
    byovla_config,
    editors,
    oracle_config,
)
from byovla_jax.kitchenette.oracle import LOCALIZERS, OracleConfig
from byovla_jax.kitchenette.report import (
    checkpoint_hash,
    git_commit,
    paired_tests,
    replot,
    write_outputs,
)
from byovla_jax.localize.base import Localizer
from byovla_jax.paths import PathError
from byovla_jax.stats import wilson_interval

__all__ = [
    "CONDITIONS",
    "METHOD_LABELS",
    "available_methods",
    "episode_localizer",
    "localizer_options",
    "run",
    "replot",
    "run_cell",
    "validate",
    "wilson_interval",
]

CONDITIONS = protocol.CONDITIONS
SPLITS = ("evaluation", "screening")

# The main job's results, and where a smoke run goes instead (never over the main results).
MAIN_OUTPUT_DIR = "outputs/kitchenette"
SMOKE_OUTPUT_DIR = "outputs/kitchenette_smoke"


def choose_output_dir(output_dir: str | None, smoke: bool) -> pathlib.Path:
    """The folder a run writes to: ``output_dir`` if given, else the main or smoke folder.

    Raises:
      ValueError: a smoke run was pointed at the main results folder.
    """
    if not output_dir:
        return pathlib.Path(SMOKE_OUTPUT_DIR if smoke else MAIN_OUTPUT_DIR)
    path = pathlib.Path(output_dir)
    if smoke and path.resolve() == pathlib.Path(MAIN_OUTPUT_DIR).resolve():
        raise ValueError(
            f"--smoke would overwrite the main results in {MAIN_OUTPUT_DIR}; leave --output_dir "
            f"out (smoke results go to {SMOKE_OUTPUT_DIR}) or give another folder"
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


def validate(config) -> tuple[list[str], list[str]]:
    """The run's (methods, conditions); ValueError naming the first bad setting."""
    methods = parse_list(config.methods, available_methods(), "method")
    conditions = parse_list(config.conditions, CONDITIONS, "condition")
    if not isinstance(config.trials, int) or config.trials < 1:
        raise ValueError(f"trials must be a positive int, got {config.trials!r}")
    if config.split not in SPLITS:
        raise ValueError(f"unknown split {config.split!r}; known: {', '.join(SPLITS)}")
    trial_indices(config)
    if config.max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {config.max_steps}")
    if config.full_probe_every < 1:
        raise ValueError(f"full_probe_every must be >= 1, got {config.full_probe_every}")
    kitchenette_removal.later_calls(
        1,
        config.get("removal_later_every", kitchenette_removal.LATER_EVERY),
        config.get("removal_later_frames", kitchenette_removal.LATER_FRAMES),
    )  # ValueError for bad settings of the removal analysis' later frames
    _check_localizer(config)
    for method in methods:
        localizer_options(method, config)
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


def localizer_options(method: str, config) -> dict:
    """The keyword options of ``method``'s episode localizers.

    ``config.localizer.options`` as given, except the options left None: those are the
    method's own settings of the same name (``methods.oracle_config``: the default options
    leave the oracle's ``relevant_surfaces`` to the method, ``byovla_support_relevant``
    treating the counter as relevant, and its ``seed`` to the run's seed).
    """
    options = config.localizer.get("options") or {}
    options = options.to_dict() if isinstance(options, ml_collections.ConfigDict) else dict(options)
    unset = [k for k, v in options.items() if v is None]
    if not unset:
        return options
    known = [f.name for f in dataclasses.fields(OracleConfig)]
    unknown = [k for k in unset if k not in known]
    if unknown:
        raise ValueError(
            f"config.localizer.options {', '.join(unknown)} left None, but a method sets only "
            f"{', '.join(known)}: give a value"
        )
    settings = oracle_config(method, config)
    return {**options, **{k: getattr(settings, k) for k in unset}}


def episode_localizer(method: str, config) -> Localizer:
    """A fresh localizer for one episode of ``method``, built by name like every localizer."""
    return LOCALIZERS.create(config.localizer.name, **localizer_options(method, config))


def _policy(config):
    """The config's policy (``config.checkpoint``: relative to the CWD, ~, or absolute)."""
    try:
        return create_policy("kitchenette", config.checkpoint).policy
    except PathError as e:
        raise type(e)(f"config.checkpoint: {e}") from e


def _wrapper(policy, method: str, config, localizer: Localizer) -> Byovla:
    """One episode's BYOVLA around ``policy`` for ``method`` (the oracle-edit variants with
    the oracle's editors, ``methods.editors``)."""
    return Byovla(policy, localizer, byovla_config(method, config), **editors(method))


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


def run_cell(
    octo_policy, method: str, condition: str, config, progress=None, example: dict | None = None
) -> tuple[int, int, list[dict]]:
    """Runs the trials of one method x condition (``trial_indices(config)``).

    Trial i is task ``i % 2`` starting from ``trials.trial_state(config.split, i,
    config.seed, condition)``: the same base scene in every condition and for every method,
    and its own policy and edit noise (streams of its root key), so a trial's outcome does
    not depend on which other trials run beside it. Returns (successes, trials, per-episode
    records sorted by trial: trial, task, success, final distance of the task object from
    its goal in cm, and ``fallback_frames``: frames on which a BYOVLA stage failed and the
    policy acted on the unedited regions: ``ProbeReport.fallback``). ``example``, when an
    empty dict, receives the cell's first probed first frame (``report.example_record``).
    """
    horizon = octo_policy.model.octo_config.head.action_horizon
    n_calls = math.ceil(config.max_steps / horizon)
    indices = trial_indices(config)
    episodes = []
    for task in range(len(cat.TASKS)):
        idx = [i for i in indices if trials.trial_task(i) == task]
        if not idx:
            continue
        wrappers = None
        if method != "vla":
            wrappers = [
                _wrapper(octo_policy, method, config, episode_localizer(method, config))
                for _ in idx
            ]
        batch = EpisodeBatch(
            octo_policy, config.split, config.seed, condition, idx, wrappers, method
        )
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


def _run_cells(octo_policy, config, methods, conditions) -> tuple[list, dict, dict]:
    """(cell rows, episodes by "method/condition", the example frame) of every cell."""
    horizon = octo_policy.model.octo_config.head.action_horizon
    total = len(methods) * len(conditions) * config.trials * math.ceil(config.max_steps / horizon)
    cells, episodes, example = [], {}, {}
    with tqdm(total=total, desc="kitchenette episodes x policy calls") as bar:
        for condition in conditions:
            for method in methods:
                bar.set_postfix_str(f"{method}/{condition}")
                want_example = example if (condition != "nominal" or len(conditions) == 1) else None
                s, n, eps = run_cell(octo_policy, method, condition, config, bar, want_example)
                cells.append(_cell_row(method, condition, s, n, eps))
                episodes[f"{method}/{condition}"] = eps
    return cells, episodes, example


def _removal(octo_policy, config, conditions) -> dict | None:
    """The removal analysis of the run's trials (None when ``config.removal_analysis`` is off)."""
    if not config.get("removal_analysis", True):
        return None
    rows = kitchenette_removal.removal_rows(octo_policy, config, conditions, trial_indices(config))
    return {"rows": rows, "summary": kitchenette_removal.summarize(rows)}


def _provenance(config) -> dict:
    repo = pathlib.Path(__file__).resolve().parents[2]
    return {
        "code_commit": git_commit(repo),
        "protocol_commit": git_commit(repo, "byovla_jax/kitchenette/protocol.py"),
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


def run(config: ml_collections.ConfigDict, output_dir) -> list[dict]:
    """Evaluates every method x condition; writes tables, JSON and figures to ``output_dir``.

    Args:
      config: the settings, ``experiments/configs/kitchenette_eval.py`` (``get_config``).
      output_dir: folder of results.json, results.md, example.npz and the three figures.
    """
    methods, conditions = validate(config)
    workdir = pathlib.Path(output_dir)
    workdir.mkdir(parents=True, exist_ok=True)
    octo_policy = _policy(config)
    t0 = time.time()
    # The methods probe the same first frames of the same paired trials with the same keys:
    # each such batch is computed once (the same bits as computing it again).
    with batched.reuse_identical_probes() as memo:
        cells, episodes, example = _run_cells(octo_policy, config, methods, conditions)
        removal = _removal(octo_policy, config, conditions)
    seconds = time.time() - t0
    print(f"{memo.hits} of {memo.calls} batched probe calls reused an identical earlier one")
    results = {
        "results": cells,
        "paired_tests": paired_tests(episodes, methods, conditions),
        "config": config.to_dict(),
        "methods": methods,
        "conditions": conditions,
        "seconds": seconds,
        **_provenance(config),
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
