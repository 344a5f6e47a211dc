"""Closed-loop success rates of the raw policy and BYOVLA variants in the kitchenette.

    run(config, workdir) -> list of {method, condition, successes, trials, rate, ci_low, ci_high}

For each condition (``nominal``, ``objects``: 5-7 catalogue distractors, ``background``:
a wall / counter variant) and each task, ``trials / 2`` episodes run as one batch: the
simulator is vmapped, and every ``action_horizon`` steps the B frames are rendered, each
episode's frame is edited by its own ``Byovla`` (oracle localizer, one per episode, since
BYOVLA keeps per-episode state), and the policy samples one chunk for all B edited frames
in one call (independent diffusion noise per episode). The chunk is executed open loop
(Octo's 4 actions). An episode stops at its first success or after ``max_steps``.

Every method sees the same scenes and the same policy noise (paired comparison): the
episode keys depend on (seed, condition, task) only.

Methods: ``vla`` (raw policy), ``byovla`` (probe once, edit Delta >= tau), ``byovla_nosens``
(edit every irrelevant region), ``byovla_full`` (probe every ``full_probe_every`` policy
calls), ``gradcam`` (the "gradcam" selector, when registered in ``SELECTORS``).

Outputs in ``workdir``: ``results.json`` (cells + config), ``results.md`` (the table),
``success_rates.png`` (bar chart with 95% Wilson intervals), ``example_frames.png``
(original, per-region Delta, edited frame).
"""

from __future__ import annotations

import functools
import importlib
import json
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
from tqdm.auto import tqdm

from byovla_jax.byovla import SELECTORS, Byovla, ByovlaConfig
from byovla_jax.data.components import build_localizer
from byovla_jax.localize import LOCALIZERS
from byovla_jax.localize.oracle import OracleConfig, OracleLocalizer
from byovla_jax.probe import ProbeConfig
from byovla_jax.sim import catalogue as cat
from byovla_jax.sim import env, render
from byovla_jax.sim import policy as sim_policy
from byovla_jax.stats import wilson_interval

CONDITIONS = ("nominal", "objects", "background")
BASE_METHODS = ("vla", "byovla", "byovla_nosens", "byovla_full")
METHOD_LABELS = {
    "vla": "Octo (raw)",
    "byovla": "BYOVLA",
    "byovla_nosens": "BYOVLA\\Sens",
    "byovla_full": "BYOVLA-Full",
    "gradcam": "GradCAM",
}


def available_methods() -> tuple[str, ...]:
    """The base methods, plus ``gradcam`` once a "gradcam" selector is registered."""
    try:  # the GradCAM selector registers itself on import, where it exists
        importlib.import_module("byovla_jax.gradcam")
    except ModuleNotFoundError:
        pass
    return BASE_METHODS + (("gradcam",) if "gradcam" in SELECTORS else ())


def get_config() -> ml_collections.ConfigDict:
    """Default evaluation (at least 50 trials per cell)."""
    c = ml_collections.ConfigDict()
    c.methods = ",".join(available_methods())
    c.conditions = ",".join(CONDITIONS)
    c.trials = 50  # per cell, split evenly over the two tasks
    c.seed = 0
    c.max_steps = 60
    c.checkpoint = str(sim_policy.SHIPPED_CHECKPOINT)
    c.tau_object = 0.002
    c.tau_background = 0.001
    c.num_samples = 5  # K of the probe
    c.full_probe_every = 4  # policy calls between probes of byovla_full
    c.object_editor = "opencv_telea"
    # "oracle" (the simulator's labels), or any localizer registered in LOCALIZERS by name,
    # e.g. "vlm_sam3" or "vlm_grounded" on the rendered frames, built per episode with
    # ``localizer_options``, a JSON object of constructor arguments (a VLM server and
    # checkpoints needed; see byovla_jax/localize/).
    c.localizer = "oracle"
    c.localizer_options = ""
    c.oracle_miss_prob = 0.0
    c.oracle_dilate_px = 0
    c.oracle_erode_px = 0
    c.example_size = 64
    return c


def smoke_config() -> ml_collections.ConfigDict:
    """A few short episodes per cell: exercises every method and output (test suite)."""
    c = get_config()
    c.trials = 2
    c.max_steps = 8
    c.num_samples = 2
    c.full_probe_every = 1
    return c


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
    if config.max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {config.max_steps}")
    if config.full_probe_every < 1:
        raise ValueError(f"full_probe_every must be >= 1, got {config.full_probe_every}")
    localizer = config.get("localizer", "oracle")
    if localizer != "grid" and localizer not in LOCALIZERS:
        known = ", ".join(sorted({"grid", *LOCALIZERS.names()}))
        raise ValueError(f"unknown localizer {localizer!r}; known: {known}")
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


@functools.partial(jax.jit, static_argnums=(1, 2, 3))
def _scenes(key, task: int, condition: str, n: int):
    keys = jax.random.split(key, n)
    return keys, jax.vmap(lambda k: env.sample_scene(k, task, condition))(keys)


class Actor:
    """One policy call for B frames with independent diffusion noise per episode."""

    def __init__(self, octo_policy, instruction: str):
        sampler = octo_policy.pure_sampler(instruction, 1)
        self.params = sampler.params
        self._fn = _vmapped_sampler(sampler.fn)

    def __call__(self, key, images: np.ndarray) -> np.ndarray:
        keys = jax.random.split(key, images.shape[0])
        return np.asarray(self._fn(self.params, keys, jnp.asarray(images)))  # [B, T, A]


@functools.cache
def _vmapped_sampler(fn):
    """Row b gets its own key: ``fn(params, keys[b], images[b][None])``; cached per ``fn``."""
    return jax.jit(jax.vmap(lambda p, k, img: fn(p, k, img[None])[0, 0], in_axes=(None, 0, 0)))


def _byovla_config(method: str, config) -> ByovlaConfig:
    selector = {
        "byovla": "probe",
        "byovla_full": "probe",
        "byovla_nosens": "all",
        "gradcam": "gradcam",
    }[method]
    return ByovlaConfig(
        tau_object=config.tau_object,
        tau_background=config.tau_background,
        selector=selector,
        probe_every=config.full_probe_every if method == "byovla_full" else None,
        probe=ProbeConfig(num_samples=config.num_samples),
    )


# ``Byovla._fail`` ends every stage-failure note with this phrase.
FALLBACK_NOTE = "acting on the unedited regions"


def run_cell(
    octo_policy, method: str, condition: str, config, progress=None, example: dict | None = None
) -> tuple[int, int, list[dict]]:
    """Runs ``config.trials`` episodes of one method x condition.

    Returns (successes, trials, per-episode records: task, success, final distance of the
    task object from its goal in cm, and ``fallback_frames``: frames on which a BYOVLA stage
    failed and the policy acted on the unedited regions, see ``Byovla._fail``).
    """
    size = octo_policy.image_size[0] if hasattr(octo_policy, "image_size") else render.DEFAULT_SIZE
    horizon = octo_policy.model.octo_config.head.action_horizon
    n_calls = math.ceil(config.max_steps / horizon)
    per_task = [
        config.trials // len(cat.TASKS) + (t < config.trials % len(cat.TASKS))
        for t in range(len(cat.TASKS))
    ]
    oracle_cfg = OracleConfig(
        miss_prob=config.oracle_miss_prob,
        dilate_px=config.oracle_dilate_px,
        erode_px=config.oracle_erode_px,
        seed=config.seed,
    )
    successes, episodes = 0, []
    root = jax.random.fold_in(jax.random.key(config.seed), CONDITIONS.index(condition))
    for task, n in enumerate(per_task):
        if n == 0:
            continue
        instruction = cat.INSTRUCTIONS[task]
        k_task = jax.random.fold_in(root, task)
        k_scene, k_act, k_edit = jax.random.split(k_task, 3)
        keys, scenes = _scenes(k_scene, task, condition, n)
        states = _reset_batch(keys, scenes)
        actor = Actor(octo_policy, instruction)
        wrappers = None
        if method != "vla":
            wrappers = []
            for _ in range(n):
                loc = _episode_localizer(config, oracle_cfg, size)
                wrappers.append(
                    Byovla(
                        octo_policy,
                        loc,
                        config.object_editor,
                        config=_byovla_config(method, config),
                    )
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
                        jax.random.fold_in(jax.random.fold_in(k_edit, b), q), images[b], instruction
                    )
                    fallbacks[b] += any(FALLBACK_NOTE in note for note in report.notes)
                    if example is not None and not example and report.probed and q == 0:
                        example.update(
                            _example(
                                method,
                                condition,
                                images[b],
                                frames[b],
                                report,
                                w.localizer,
                                instruction,
                            )
                        )
            chunks = actor(jax.random.fold_in(k_act, q), frames)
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
                "task": task,
                "success": bool(d),
                "object_goal_cm": round(float(x) * 100, 3),
                "fallback_frames": int(f),
            }
            for d, x, f in zip(np.asarray(done), dist, fallbacks, strict=True)
        ]
    return successes, config.trials, episodes


def _episode_localizer(config, oracle_cfg: OracleConfig, size: int):
    """One episode's localizer: the oracle, or ``config.localizer`` built by name."""
    name = config.get("localizer", "oracle")
    if name == "oracle":
        return OracleLocalizer(oracle_cfg, size=size)
    return build_localizer(name, _localizer_options(config))


def _example(method, condition, image, edited, report, localizer, instruction) -> dict:
    regions = {r.name: r for r in localizer.localize(image, instruction)}
    delta = np.full(image.shape[:2], np.nan, np.float32)
    items = []
    for r in report.regions:
        if r.name in regions and r.delta is not None:
            delta[regions[r.name].mask] = r.delta
            items.append(
                {"name": r.name, "kind": r.kind, "delta": r.delta, "tau": r.tau, "edited": r.edited}
            )
    return {
        "method": method,
        "condition": condition,
        "image": image,
        "edited": edited,
        "delta": delta,
        "regions": items,
        "instruction": instruction,
    }


# --------------------------------------------------------------------------------------
# Outputs


def format_table(cells: list[dict], methods, conditions) -> str:
    by = {(c["method"], c["condition"]): c for c in cells}
    head = "| method | " + " | ".join(conditions) + " |"
    lines = [head, "|" + "---|" * (len(conditions) + 1)]
    for m in methods:
        row = [
            f"{by[m, c]['rate']:.0%} [{by[m, c]['ci_low']:.0%}, {by[m, c]['ci_high']:.0%}] "
            f"({by[m, c]['successes']}/{by[m, c]['trials']})"
            for c in conditions
        ]
        lines.append(f"| {METHOD_LABELS.get(m, m)} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot_bars(cells, methods, conditions, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by = {(c["method"], c["condition"]): c for c in cells}
    colours = {
        "vla": "#9e9e9e",
        "byovla": "#1f77b4",
        "byovla_nosens": "#ff7f0e",
        "byovla_full": "#2ca02c",
        "gradcam": "#9467bd",
    }
    fig, ax = plt.subplots(figsize=(1.6 + 1.4 * len(conditions) * max(1, len(methods)) / 3, 3.2))
    width = 0.8 / len(methods)
    for i, m in enumerate(methods):
        x = np.arange(len(conditions)) + (i - (len(methods) - 1) / 2) * width
        rate = np.array([by[m, c]["rate"] for c in conditions]) * 100
        lo = rate - np.array([by[m, c]["ci_low"] for c in conditions]) * 100
        hi = np.array([by[m, c]["ci_high"] for c in conditions]) * 100 - rate
        ax.bar(
            x,
            rate,
            width * 0.95,
            yerr=[lo, hi],
            capsize=2,
            label=METHOD_LABELS.get(m, m),
            color=colours.get(m, None),
            edgecolor="black",
            linewidth=0.5,
        )
    ax.set_xticks(np.arange(len(conditions)))
    ax.set_xticklabels([c.capitalize() for c in conditions])
    ax.set_ylabel("Success rate (%)")
    ax.set_ylim(0, 105)
    n = sorted({c["trials"] for c in cells})
    ax.set_title(f"Kitchenette, {'/'.join(map(str, n))} trials per bar (95% Wilson CI)", fontsize=9)
    ax.spines[["top", "right"]].set_visible(False)
    ax.legend(fontsize=7, frameon=False, ncol=min(len(methods), 3))
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def plot_example(example: dict, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(9, 3.4))
    if not example:
        for a in axes:
            a.axis("off")
        axes[1].text(
            0.5,
            0.5,
            "no probed frame in this run\n(methods without a probe)",
            ha="center",
            va="center",
        )
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    axes[0].imshow(example["image"])
    axes[0].set_title("original", fontsize=9)
    im = axes[1].imshow(example["delta"] * 1000, cmap="magma")
    axes[1].set_title("per-region Delta (mm)", fontsize=9)
    fig.colorbar(im, ax=axes[1], fraction=0.046)
    axes[2].imshow(example["edited"])
    edited = [r["name"] for r in example["regions"] if r["edited"]]
    axes[2].set_title(f"edited ({', '.join(edited) or 'nothing'})", fontsize=7)
    for a in axes:
        a.axis("off")
    fig.suptitle(
        f"{METHOD_LABELS.get(example['method'])} / {example['condition']}: "
        f'"{example["instruction"]}"',
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def load_policy(checkpoint: str):
    """The kitchenette Octo through the project's policy adapter."""
    from byovla_jax.policies.octo import OctoPolicy

    return OctoPolicy(sim_policy.load_policy(checkpoint), dataset=sim_policy.DATASET_NAME)


def run(config: ml_collections.ConfigDict, workdir) -> list[dict]:
    """Evaluates every method x condition; writes table, JSON and figures to ``workdir``."""
    methods, conditions = validate(config)
    workdir = pathlib.Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    octo_policy = load_policy(config.checkpoint)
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
    seconds = time.time() - t0
    table = format_table(cells, methods, conditions)
    (workdir / "results.md").write_text(table + "\n")
    (workdir / "results.json").write_text(
        json.dumps(
            {
                "results": cells,
                "config": config.to_dict(),
                "seconds": seconds,
                "example_regions": example.get("regions", []),
                "episodes": episodes,
            },
            indent=1,
        )
    )
    plot_bars(cells, methods, conditions, workdir / "success_rates.png")
    plot_example(example, workdir / "example_frames.png")
    print(table)
    for c in cells:
        if c["fallback_episodes"]:
            print(
                f"warning: {c['method']}/{c['condition']}: {c['fallback_episodes']} of "
                f"{c['trials']} episodes fell back to unedited frames (see the reports' notes)"
            )
    print(f"{len(methods) * len(conditions)} cells in {seconds:.0f} s; outputs in {workdir}")
    return cells
