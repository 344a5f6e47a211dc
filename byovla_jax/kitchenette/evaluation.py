"""Closed-loop success rates of the raw policy and BYOVLA variants in the kitchenette.

    run(config, output_dir) -> list of {method, condition, successes, trials, rate, ci_low, ci_high}

For each condition (``nominal``, ``objects``: 5-7 catalogue distractors, ``background``:
a wall / counter variant) and each task, ``trials / 2`` episodes run as one batch: the
simulator is vmapped, and every ``action_horizon`` steps the B frames are rendered, each
episode's frame is edited by its own ``Byovla`` (oracle localizer, one per episode, since
BYOVLA keeps per-episode state), and the policy samples one chunk for all B edited frames
in one call (independent diffusion noise per episode). The chunk is executed open loop
(Octo's 4 actions). An episode stops at its first success or after ``max_steps``.

Every method sees the same scenes and the same policy noise (paired comparison): the
episode keys depend on (seed, condition, task) only.

Methods (``kitchenette_methods``): ``vla`` (raw policy), ``byovla`` (probe once, edit Delta >=
tau), ``byovla_nosens`` (edit every irrelevant region), ``byovla_full`` (probe every
``full_probe_every`` policy calls), ``gradcam`` (the "gradcam" selector), and the declared
variants ``byovla_tau_cal``, ``byovla_support_relevant``, ``byovla_shade``.

After the cells, the removal analysis (``kitchenette_removal``) compares each first frame's
probe Deltas with the counterfactual effect of removing each distraction.

Settings: ``experiments/configs/kitchenette_eval.py`` (``get_config()``; ``"smoke"`` for a
run of seconds). Outputs in ``output_dir``: ``results.json`` (cells + config),
``results.md`` (the table),
``success_rates.png`` (bar chart with 95% Wilson intervals), ``example_frames.png``
(original, per-region Delta, edited frame).
"""

from __future__ import annotations

import functools
import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import xla
from byovla_jax.byovla import Byovla
from byovla_jax.localize.base import LOCALIZERS
from byovla_jax.paths import PathError
from byovla_jax.rng import named_key
from byovla_jax.kitchenette import removal as kitchenette_removal
from byovla_jax.runs.components import build_localizer
from byovla_jax.kitchenette.methods import (
    METHOD_LABELS,
    available_methods,
    byovla_config,
    oracle_config,
)
from byovla_jax.kitchenette.report import (
    checkpoint_hash,
    example_record,
    git_commit,
    paired_tests,
    replot,
    write_outputs,
)
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render
from byovla_jax.kitchenette.oracle import OracleConfig, OracleLocalizer
from byovla_jax.stats import wilson_interval
from byovla_jax.factory import create_policy

__all__ = [
    "CONDITIONS",
    "METHOD_LABELS",
    "available_methods",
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
    localizer = config.get("localizer", "oracle")
    if localizer not in LOCALIZERS:
        raise ValueError(f"unknown localizer {localizer!r}; known: {', '.join(LOCALIZERS.names())}")
    _localizer_options(config)
    return methods, conditions


def _localizer_options(config) -> dict:
    text = config.get("localizer_options", "") or "{}"
    try:
        options = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"localizer_options is not JSON ({e}): {text!r}") from None
    if not isinstance(options, dict):
        raise ValueError(f"localizer_options must be a JSON object, got {text!r}")
    return options


def _episode_localizer(config, oracle_cfg: OracleConfig, size: int):
    """One episode's localizer: the oracle, or ``config.localizer`` built by name."""
    name = config.get("localizer", "oracle")
    if name == "oracle":
        return OracleLocalizer(oracle_cfg, size=size)
    return build_localizer(name, _localizer_options(config))


# --------------------------------------------------------------------------------------
# Batched simulation pieces (jitted once per batch shape)


@jax.jit
def _reset_batch(keys, scenes):
    return jax.vmap(env.reset)(keys, scenes)


@jax.jit
def _execute(states, chunks, done):
    """Executes chunks f32[B, T, 7] open loop; finished episodes stay frozen."""

    def body(carry, a):
        s, d = carry
        nxt = jax.vmap(env.step)(s, a)
        nxt = jax.tree.map(
            lambda new, old: jnp.where(d.reshape(d.shape + (1,) * (new.ndim - 1)), old, new), nxt, s
        )
        d = d | jax.vmap(env.success)(nxt)
        return (nxt, d), None

    (states, done), _ = jax.lax.scan(body, (states, done), jnp.moveaxis(chunks, 1, 0))
    return states, done


_render_batch = jax.jit(jax.vmap(render.render_with_labels, in_axes=(0, None)), static_argnums=1)


@functools.partial(jax.jit, static_argnums=(2,))
def _scenes(keys, tasks, condition: str):
    """Scenes of ``condition`` for the trials' root keys (paired: the base scene is the key's)."""
    return jax.vmap(lambda k, t: protocol.sample_scene(k, t, condition))(keys, tasks)


def trial_keys(split: str, indices, seed: int) -> jax.Array:
    """Root keys of trials ``indices``: the protocol's episode seeds of ``split``."""
    return protocol.episode_keys(split, indices, seed)


class Actor:
    """One policy call for B frames with independent diffusion noise per episode."""

    def __init__(self, octo_policy, instruction: str):
        sampler = octo_policy.pure_sampler(instruction, 1)
        self.params = sampler.params
        self._fn = _vmapped_sampler(sampler.fn)

    def __call__(self, keys, images: np.ndarray) -> np.ndarray:
        """keys [B]: one per episode (its outcome never depends on its batch)."""
        return np.asarray(self._fn(self.params, keys, jnp.asarray(images)))  # [B, T, A]


@functools.cache
def _vmapped_sampler(fn):
    """Row b gets its own key: ``fn(params, keys[b], images[b][None])``; cached per ``fn``."""
    return xla.jit(jax.vmap(lambda p, k, img: fn(p, k, img[None])[0, 0], in_axes=(None, 0, 0)))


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


def run_cell(
    octo_policy, method: str, condition: str, config, progress=None, example: dict | None = None
) -> tuple[int, int, list[dict]]:
    """Runs the trials of one method x condition (``trial_indices(config)``).

    Trial i is task ``i % 2`` with root key ``protocol.episode_keys(config.split, [i],
    config.seed)``: the same base scene in every condition and for every method, and its own
    policy and edit noise (streams of that key), so a trial's outcome does not depend on
    which other trials run beside it. Returns (successes, trials, per-episode records: trial,
    task, success, final distance of the task object from its goal in cm, and
    ``fallback_frames``: frames on which a BYOVLA stage failed and the policy acted on the
    unedited regions: ``ProbeReport.fallback``).
    """
    size = octo_policy.image_size[0] if hasattr(octo_policy, "image_size") else render.DEFAULT_SIZE
    horizon = octo_policy.model.octo_config.head.action_horizon
    n_calls = math.ceil(config.max_steps / horizon)
    indices = trial_indices(config)
    oracle_cfg = oracle_config(method, config)
    successes, episodes = 0, []
    for task in range(len(cat.TASKS)):
        idx = [i for i in indices if i % len(cat.TASKS) == task]
        n = len(idx)
        if n == 0:
            continue
        instruction = cat.INSTRUCTIONS[task]
        keys = trial_keys(config.split, idx, config.seed)
        states = _reset_batch(keys, _scenes(keys, jnp.full(n, task, jnp.int32), condition))
        policy_keys = jax.vmap(lambda k: named_key(k, "policy"))(keys)
        edit_keys = [named_key(k, "edit") for k in keys]
        actor = Actor(octo_policy, instruction)
        wrappers = None
        if method != "vla":
            wrappers = []
            for _ in range(n):
                loc = _episode_localizer(config, oracle_cfg, size)
                wrappers.append(
                    Byovla(octo_policy, loc, byovla_config(method, config))
                )
        done = jnp.zeros(n, bool)
        fallbacks = np.zeros(n, int)
        for q in range(n_calls):
            images, labels = map(np.asarray, _render_batch(states, size))
            frames = images
            if wrappers is not None:
                frames = images.copy()
                host_states = jax.device_get(states)
                for b, w in enumerate(wrappers):
                    if bool(done[b]):
                        continue
                    if isinstance(w.localizer, OracleLocalizer):
                        w.localizer.observe(
                            jax.tree.map(lambda x: x[b], host_states),  # noqa: B023
                            labels[b],
                        )
                    frames[b], report = w.edit(
                        jax.random.fold_in(edit_keys[b], q), images[b], instruction
                    )
                    fallbacks[b] += report.fallback is not None
                    if example is not None and not example and report.probed and q == 0:
                        example.update(
                            example_record(
                                method,
                                condition,
                                images[b],
                                frames[b],
                                report,
                                w.localizer,
                                instruction,
                            )
                        )
            call_keys = jax.vmap(lambda k: jax.random.fold_in(k, q))(policy_keys)  # noqa: B023
            chunks = actor(call_keys, frames)
            states, done = _execute(states, jnp.asarray(chunks), done)
            if progress is not None:
                progress.update(n)
            if bool(done.all()):  # every episode succeeded: skip the remaining calls
                if progress is not None:
                    progress.update(n * (n_calls - q - 1))
                break
        successes += int(np.asarray(done).sum())
        final = jax.device_get(states)
        o, g = cat.TASKS[task].object_slot, cat.TASKS[task].goal_slot
        dist = np.linalg.norm(final.obj_pos[:, o, :2] - final.obj_pos[:, g, :2], axis=-1)
        episodes += [
            {
                "trial": i,
                "task": task,
                "success": bool(d),
                "object_goal_cm": round(float(x) * 100, 3),
                "fallback_frames": int(f),
            }
            for i, d, x, f in zip(idx, np.asarray(done), dist, fallbacks, strict=True)
        ]
    episodes.sort(key=lambda e: e["trial"])
    return successes, len(indices), episodes


def run(config: ml_collections.ConfigDict, output_dir) -> list[dict]:
    """Evaluates every method x condition; writes table, JSON and figures to ``output_dir``.

    Args:
      config: the settings, ``experiments/configs/kitchenette_eval.py`` (``get_config``).
      output_dir: folder of results.json, results.md and the two figures.
    """
    methods, conditions = validate(config)
    workdir = pathlib.Path(output_dir)
    workdir.mkdir(parents=True, exist_ok=True)
    try:
        octo_policy = create_policy("kitchenette", config.checkpoint).policy  # CWD, ~, absolute
    except PathError as e:
        raise type(e)(f"config.checkpoint: {e}") from e
    horizon = octo_policy.model.octo_config.head.action_horizon
    total = len(methods) * len(conditions) * config.trials * math.ceil(config.max_steps / horizon)
    cells, episodes, example, t0 = [], {}, {}, time.time()
    with tqdm(total=total, desc="kitchenette episodes x policy calls") as bar:
        for condition in conditions:
            for method in methods:
                bar.set_postfix_str(f"{method}/{condition}")
                want_example = example if (condition != "nominal" or len(conditions) == 1) else None
                s, n, eps = run_cell(octo_policy, method, condition, config, bar, want_example)
                lo, hi = wilson_interval(s, n)
                cells.append(
                    {
                        "method": method,
                        "condition": condition,
                        "successes": s,
                        "trials": n,
                        "rate": s / n,
                        "ci_low": lo,
                        "ci_high": hi,
                        # Episodes where a stage failed and the policy saw unedited regions:
                        # a method row with many of these is measuring the raw policy.
                        "fallback_episodes": sum(e["fallback_frames"] > 0 for e in eps),
                    }
                )
                episodes[f"{method}/{condition}"] = eps
    removal = None
    if config.get("removal_analysis", True):
        rows = kitchenette_removal.removal_rows(
            octo_policy, config, conditions, trial_indices(config)
        )
        removal = {"rows": rows, "summary": kitchenette_removal.summarize(rows)}
    seconds = time.time() - t0
    repo = pathlib.Path(__file__).resolve().parents[2]
    results = {
        "results": cells,
        "paired_tests": paired_tests(episodes, methods, conditions),
        "config": config.to_dict(),
        "methods": methods,
        "conditions": conditions,
        "seconds": seconds,
        "code_commit": git_commit(repo),
        "protocol_commit": git_commit(repo, "byovla_jax/kitchenette/protocol.py"),
        "checkpoint_sha256": checkpoint_hash(config.checkpoint),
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
    table = write_outputs(results, workdir, example)
    print(table)
    for c in cells:
        if c["fallback_episodes"]:
            print(
                f"warning: {c['method']}/{c['condition']}: {c['fallback_episodes']} of "
                f"{c['trials']} episodes fell back to unedited frames (see the reports' notes)"
            )
    print(
        f"{len(methods) * len(conditions)} cells in {seconds:.0f} s; results in "
        f"{workdir / 'results.md'} and results.json, figures in "
        f"{workdir / 'success_rates.png'}, example_frames.png and delta_scatter.png"
    )
    return cells
