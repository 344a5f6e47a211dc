"""Does the probe measure what matters? The counterfactual ("removal") effect of each distraction.

For the first frame of trial i in each distraction condition, every region that has a
counterfactual gets one: the same simulator state re-rendered without that object (its
``present`` flag cleared), or with the wall / counter in its nominal look. Its removal Delta
is Eq. 1 between K action chunks on the original frame and K on the counterfactual frame,
drawn with the probe's own policy key (common random numbers), so it differs from the
probe's Delta only in how the region is changed: removed instead of blurred or noised.
Regions without a counterfactual (the nominal wall and counter, the sink, the stove) are
probed as BYOVLA probes them but are not rows.

Per row: the probe's Delta (the key BYOVLA uses on that frame), the removal Delta, tau,
and GradCAM's selection on the same frame. ``summarize`` reports, per region kind and over
all rows: Spearman's rank correlation of the two Deltas, the agreement of the two decisions
at tau, and the precision / recall of the probe's, GradCAM's and BYOVLA\\Sens's selections
against "removal Delta >= tau" (the region matters).

    rows = removal_rows(octo_policy, config, ["objects", "background", "support"], [0, 1])
    summary = summarize(rows)
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from byovla_jax import probe, xla
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render, trials
from byovla_jax.kitchenette.oracle import irrelevant_labels, oracle_regions
from byovla_jax.probe import ProbeConfig
from byovla_jax.rng import named_key
from byovla_jax.selectors import SELECTORS
from byovla_jax.stats import selection_scores, spearman

DISTRACTION_CONDITIONS = ("objects", "background", "support")


def counterfactual(state: env.State, label: int) -> env.State | None:
    """``state`` without the region of ``label``: an object removed, a surface made nominal.

    None when the region has no counterfactual (a surface already in its nominal look, the
    sink, the stove).
    """
    if label >= cat.NUM_BACKGROUNDS:
        slot = label - cat.NUM_BACKGROUNDS
        return state._replace(present=state.present.at[slot].set(False))
    scene = state.scene
    if label == cat.WALL and int(scene.wall_variant) != protocol.NOMINAL_WALL:
        return state._replace(scene=scene._replace(wall_variant=jnp.int32(protocol.NOMINAL_WALL)))
    if label == cat.COUNTER and int(scene.counter_variant) != protocol.NOMINAL_COUNTER:
        return state._replace(
            scene=scene._replace(counter_variant=jnp.int32(protocol.NOMINAL_COUNTER))
        )
    return None


@functools.partial(jax.jit, static_argnums=(1,))
def _render(state, size):
    return render.render_with_labels(state, size)


@functools.partial(xla.jit, static_argnames=("fn", "config"))
def removal_deltas(fn, params, key, images, config: ProbeConfig):
    """f32[N - 1]: Eq. 1 between row 0 (original) and each counterfactual row of ``images``.

    The policy gets the probe's policy key for every row (``probe.probe_keys(key)[1]``).
    """
    _, k_policy = probe.probe_keys(key)
    actions = probe.trim_horizon(fn(params, k_policy, images), config)
    return probe.deltas_from_actions(actions, jnp.asarray(config.weights, jnp.float32))


def probe_key(root: jax.Array) -> jax.Array:
    """The key BYOVLA's probe gets on an episode's first frame in the evaluation
    (``Byovla.edit(fold_in(named_key(root, "edit"), 0))`` splits it into the probe's key)."""
    return jax.random.split(jax.random.fold_in(named_key(root, "edit"), 0))[0]


def frame_rows(policy, root, state, size: int, instruction: str, config) -> list[dict]:
    """The rows of one first frame (see the module docstring)."""
    image, labels = (np.asarray(x) for x in _render(state, size))
    host = jax.device_get(state)
    regions = oracle_regions(host, size, label_map=labels)
    if not regions:
        return []
    bc = ByovlaConfig.from_dict(config.byovla)
    pc = bc.probe
    key = probe_key(root)
    deltas = probe.run_probe(policy, key, image, regions, instruction, pc).deltas
    gradcam = {
        r.name: r.sensitive
        for r in SELECTORS.get("gradcam")(key, policy, image, regions, instruction, bc)
    }
    label_of = {name: label for label, name, _ in irrelevant_labels(host)}
    chosen, frames = [], [image]
    for region, delta in zip(regions, deltas.tolist(), strict=True):
        cf = counterfactual(state, label_of[region.name])
        if cf is not None:
            chosen.append((region, delta))
            frames.append(np.asarray(_render(cf, size)[0]))
    if not chosen:
        return []
    # Pad to the probe's bucket with copies of the original (Delta 0, dropped): one compile
    # per bucket, not per number of regions.
    rows = probe.bucket_size(len(chosen), pc.buckets) + 1
    frames += [image] * (rows - len(frames))
    sampler = policy.pure_sampler(instruction, pc.num_samples)
    removal = np.asarray(removal_deltas(sampler.fn, sampler.params, key, np.stack(frames), pc))
    out = []
    for (region, delta), rem in zip(chosen, removal.tolist(), strict=False):
        tau = bc.tau(region.kind)
        out.append(
            {
                "region": region.name,
                "kind": region.kind,
                "area": int(region.area),
                "probe_delta": float(delta),
                "removal_delta": float(rem),
                "tau": tau,
                "probe_selected": bool(delta >= tau),
                "removal_matters": bool(rem >= tau),
                "gradcam_selected": bool(gradcam[region.name]),
            }
        )
    return out


def removal_rows(octo_policy, config, conditions: Sequence[str], indices, progress=True):
    """Rows of every distraction condition's first frames for trials ``indices``
    (``trials.trial_state`` of ``config.split`` and ``config.seed``)."""
    size = octo_policy.image_size[0]
    conditions = [c for c in conditions if c in DISTRACTION_CONDITIONS]
    keys = trials.trial_keys(config.split, indices, config.seed)
    rows = []
    total = len(conditions) * len(indices)
    with tqdm(total=total, desc="removal analysis (first frames)", disable=not progress) as bar:
        for condition in conditions:
            for i, root in zip(indices, keys, strict=True):
                task = trials.trial_task(i)
                state = trials.trial_state(config.split, i, config.seed, condition)
                for r in frame_rows(octo_policy, root, state, size, cat.INSTRUCTIONS[task], config):
                    rows.append({"trial": int(i), "condition": condition, "task": task, **r})
                bar.update(1)
    return rows


def summarize(rows: Sequence[dict]) -> dict:
    """Per kind ("object", "background") and "all": n, Spearman's rho of probe vs removal
    Delta, and the probe's / GradCAM's / BYOVLA\\Sens's selection scores against "removal
    Delta >= tau" (``stats.selection_scores``: precision, recall, agreement). Rows with a
    non-finite Delta (the policy returned NaN) are left out."""
    rows = [r for r in rows if np.isfinite(r["probe_delta"]) and np.isfinite(r["removal_delta"])]
    groups = {"all": list(rows)}
    for r in rows:
        groups.setdefault(r["kind"], []).append(r)
    out = {}
    for name, group in groups.items():
        truth = [r["removal_matters"] for r in group]
        out[name] = {
            "n": len(group),
            "matters": int(sum(truth)),
            "spearman": spearman(
                [r["probe_delta"] for r in group], [r["removal_delta"] for r in group]
            ),
            "probe": selection_scores([r["probe_selected"] for r in group], truth),
            "gradcam": selection_scores([r["gradcam_selected"] for r in group], truth),
            "all_regions": selection_scores([True] * len(group), truth),
        }
    return out


def format_summary(summary: dict) -> str:
    """The summary as a Markdown table (one row per kind and selector)."""

    def pct(x):
        return "n/a" if x is None else f"{x:.0%}"

    lines = [
        "| regions | n | removal >= tau | Spearman (probe vs removal) | selector | precision | "
        "recall | agreement |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summary.items():
        rho = "n/a" if s["spearman"] is None else f"{s['spearman']:.2f}"
        for sel, label in (("probe", "probe"), ("gradcam", "GradCAM"), ("all_regions", "all")):
            sc = s[sel]
            lines.append(
                f"| {name} | {s['n']} | {s['matters']} | {rho} | {label} | {pct(sc['precision'])} "
                f"| {pct(sc['recall'])} | {pct(sc['agreement'])} |"
            )
    return "\n".join(lines)


def plot_scatter(rows: Sequence[dict], path) -> None:
    """Saves ``scatter_figure(rows)`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = scatter_figure(rows)
    fig.savefig(path, dpi=150)
    plt.close(fig)


def scatter_figure(rows: Sequence[dict]):
    """Probe Delta against removal Delta (log-log), one panel per region kind, tau marked."""
    import matplotlib.pyplot as plt

    kinds = [k for k in ("object", "background") if any(r["kind"] == k for r in rows)]
    fig, axes = plt.subplots(1, max(1, len(kinds)), figsize=(4.2 * max(1, len(kinds)), 3.8))
    axes = np.atleast_1d(axes)
    colours = {"objects": "#1f77b4", "background": "#d62728", "support": "#2ca02c"}
    floor = 1e-3  # mm: Deltas below are drawn on the floor of the log axes
    for ax, kind in zip(axes, kinds or ["object"], strict=False):
        group = [r for r in rows if r["kind"] == kind]
        for cond in colours:
            pts = [r for r in group if r["condition"] == cond]
            if not pts:
                continue
            x = np.maximum([r["probe_delta"] * 1000 for r in pts], floor)
            y = np.maximum([r["removal_delta"] * 1000 for r in pts], floor)
            ax.scatter(x, y, s=9, alpha=0.6, color=colours[cond], label=cond, linewidths=0)
        if group:
            tau = group[0]["tau"] * 1000
            ax.axvline(tau, color="grey", linestyle="--", linewidth=0.8)
            ax.axhline(tau, color="grey", linestyle="--", linewidth=0.8)
            ax.text(tau, floor, f" tau {tau:g} mm", fontsize=6, color="grey")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("probe Delta (mm)")
        ax.set_ylabel("removal Delta (mm)")
        ax.set_title(f"{kind} regions (n = {len(group)})", fontsize=9)
        top = max([10.0] + [max(r["probe_delta"], r["removal_delta"]) * 1000 for r in group])
        ax.plot([floor, top], [floor, top], color="black", linewidth=0.5, alpha=0.4)  # y = x
        ax.legend(fontsize=6, frameon=False)
    if not rows:
        axes[0].text(
            0.5, 0.5, "no removal rows in this run", ha="center", transform=axes[0].transAxes
        )
    fig.suptitle(
        "Does the probe measure what matters? (each dot: one region of a first frame)", fontsize=9
    )
    fig.tight_layout()
    return fig
