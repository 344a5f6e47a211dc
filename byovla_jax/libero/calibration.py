"""LIBERO's thresholds by the paper's rule: the third quartile of Delta per region kind.

    rows = calibration_rows(policy, seed=0)     # one row per region of each first frame
    tau = quartile_tau(rows)                    # {"object": ..., "background": ..., "n": ...}

The frames are the first frames (after the settle steps) of the calibration split's trials
in the nominal condition (``protocol.SPLIT_STATES["calibration"]``: 5 bundled states x 10
tasks), each probed as BYOVLA's first probe of that trial would be: the oracle's
task-irrelevant regions (objects and the floor, table and walls), the evaluation's probe
settings and the trial's own probe key (``benchmark.removal.probe_key``). Paper metres do
not carry over: LIBERO's actions are normalised OSC deltas, not a WidowX's end-effector
displacements.
"""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from byovla_jax import batched
from byovla_jax.benchmark.removal import probe_key
from byovla_jax.libero import protocol
from byovla_jax.libero.environment import OracleLocalizer
from byovla_jax.probe import ProbeConfig

QUANTILE = 0.75  # the paper's rule: the third quartile of the calibration Deltas


def calibration_rows(
    policy, simulator, seed: int = 0, config: ProbeConfig | None = None, progress: bool = True
) -> list[dict]:
    """Per region of every calibration trial's first frame: trial, task, region name, kind
    and Delta (Eq. 1, the probe's units: the policy's actions)."""
    config = config or ProbeConfig()
    n = protocol.split_trials("calibration")
    localizer = OracleLocalizer(include_backgrounds=True)
    rows = []
    trials = list(range(n))
    batches = [trials[i : i + protocol.NUM_TASKS] for i in range(0, n, protocol.NUM_TASKS)]
    for batch in tqdm(batches, desc="calibration frames (10 per batch)", disable=not progress):
        env = simulator.environment("calibration", seed, "nominal", batch, protocol.FRAME_SIZE)
        frames = env.frames(env.render())
        regions = [localizer.localize(f, t) for f, t in zip(frames, env.instructions, strict=True)]
        keys = [probe_key(root, 0) for root in env.root_keys]
        results = batched.run_probe_batch(policy, keys, frames, regions, env.instructions, config)
        for i, rs, res in zip(batch, regions, results, strict=True):
            for r, d in zip(rs, np.asarray(res.deltas), strict=True):
                task = protocol.trial_task(i)
                rows.append(dict(trial=i, task=task, region=r.name, kind=r.kind, delta=float(d)))
    return rows


def quartile_tau(rows: list[dict], q: float = QUANTILE) -> dict:
    """{"object", "background"}: the ``q`` quantile of the rows' Deltas per region kind, and
    ``n``: the number of regions of each kind."""
    out: dict = {"n": {}}
    for kind in ("object", "background"):
        deltas = np.asarray([r["delta"] for r in rows if r["kind"] == kind], np.float64)
        if not deltas.size:
            raise ValueError(f"no {kind} regions among the calibration rows")
        out[kind] = float(np.quantile(deltas, q))
        out["n"][kind] = int(deltas.size)
    return out
