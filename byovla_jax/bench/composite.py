"""The composite mode's cost per frame against editing every frame (kitchenette frames).

    rows = run(CompositeBenchConfig(frames=12))     # [{editor, condition, mode, ms_per_frame}]

An episode's frames are a kitchenette trial's scene with the gripper moved a little each
frame (so the masks change under it); every task-irrelevant region is edited (selector
"all", the oracle localizer without noise), the probe on the first frame only. Timed: the
median wall time of ``Byovla.edit`` over the frames after the probe, with each object and
background editor, every frame edited (``composite=False``) or composited (``True``).
The policy (the analytic one) only serves the probe frame's colour search.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.align import save_reference
from byovla_jax.factory import create_localizer, create_policy
from byovla_jax.kitchenette import reference, trials, truth
from byovla_jax.probe import ProbeConfig

EDITORS = {
    "inpaint+recolour": ("opencv_telea", "neutral_search"),
    "reference": ("reference", "reference"),
}


@dataclasses.dataclass(frozen=True)
class CompositeBenchConfig:
    """Frames per episode, the conditions, the trial and the frame size."""

    frames: int = 12
    conditions: tuple[str, ...] = ("objects", "background")
    trial: int = 1
    size: int = 64


def _frames(condition: str, cfg: CompositeBenchConfig):
    state = trials.trial_state("screening", cfg.trial, 0, condition)
    out = []
    for t in range(cfg.frames):
        moved = state.gripper + jnp.asarray([0.004 * t, 0.006 * t, -0.003 * t])
        out.append(truth.frame(state._replace(gripper=moved, t=jnp.int32(t)), cfg.size))
    return out


def _config(editor: str, composite: bool, ref_path: str) -> ByovlaConfig:
    obj, bg = EDITORS[editor]
    options = {"references": (ref_path,)} if obj == "reference" else {}
    bg_options = options if bg == "reference" else {"max_rounds": 1}
    return ByovlaConfig(
        selector="all",
        probe=ProbeConfig(num_samples=2),
        object_editor={"name": obj, "options": options},
        background_editor={"name": bg, "options": bg_options},
        composite=composite,
    )


def _time(config: ByovlaConfig, frames) -> float:
    localizer = create_localizer("oracle", miss_prob=0.0, dilate_px=0, erode_px=0)
    robot = Byovla(create_policy("analytic").policy, localizer, config)
    times = []
    for t, frame in enumerate(frames):
        start = time.perf_counter()
        robot.edit(jax.random.key(t), frame, "put the object on the goal")
        times.append(time.perf_counter() - start)
    return 1000 * float(np.median(times[1:]))


def run(cfg: CompositeBenchConfig, output_dir: pathlib.Path | None = None) -> list[dict]:
    """The rows (editor, condition, mode, ms_per_frame); ``output_dir``: results.json."""
    out = pathlib.Path(output_dir or "outputs/bench_composite")
    ref_path = str(save_reference(out / "reference.npz", reference.reference(0, size=cfg.size)))
    rows = []
    for condition in cfg.conditions:
        frames = _frames(condition, cfg)
        for editor in EDITORS:
            for composite in (False, True):
                _time(_config(editor, composite, ref_path), frames[:2])  # warm: compiles
                ms = _time(_config(editor, composite, ref_path), frames)
                mode = "composite" if composite else "every frame"
                rows.append(
                    {"editor": editor, "condition": condition, "mode": mode, "ms_per_frame": ms}
                )
    (out / "results.json").write_text(
        json.dumps({"config": dataclasses.asdict(cfg), "rows": rows}, indent=1)
    )
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    lines = ["| editor | condition | mode | ms per frame |", "|---|---|---|---|"]
    lines += [
        f"| {r['editor']} | {r['condition']} | {r['mode']} | {r['ms_per_frame']:.2f} |"
        for r in rows
    ]
    return "\n".join(lines)
