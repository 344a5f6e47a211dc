"""How close a distractor suite's bundled initial states are to the nominal suite's.

    offsets = state_offsets(nominal_env, other_env)   # {object key: metres [N]}

Trial i runs bundled initial state i of its task in every condition (``protocol``), but a
distractor suite's states are its own: LIBERO sampled them with the extra object present.
For each object both scenes have (by BDDL instance, e.g. ``alphabet_soup_1``), this is the
distance between its positions in state i of the two suites, for every state i, read from
the flattened states without stepping (``mj_forward``).
"""

from __future__ import annotations

import numpy as np

from byovla_jax.libero.env import LiberoEnv
from byovla_jax.libero.suites import init_states


def object_positions(env: LiberoEnv, state: np.ndarray) -> dict[str, np.ndarray]:
    """{object key: float64[3] world position (metres) of its root body} in ``state``."""
    env.sim.set_state_from_flattened(np.asarray(state, np.float64))
    env.sim.forward()
    out = {}
    for info in env.region_infos:
        if info.kind != "object":
            continue
        body = env.sim.model.body_name2id(f"{info.key}_main")
        out[info.key] = np.array(env.sim.data.body_xpos[body], np.float64)
    return out


def state_offsets(nominal: LiberoEnv, other: LiberoEnv) -> dict[str, np.ndarray]:
    """{object key: float64[N]}: per shared object, its distance (metres) between bundled
    state i of ``nominal``'s task and state i of ``other``'s, i < N (the fewer states)."""
    a = init_states(nominal.task.suite, nominal.task.task_id)
    b = init_states(other.task.suite, other.task.task_id)
    n = min(len(a), len(b))
    pos_a = [object_positions(nominal, s) for s in a[:n]]
    pos_b = [object_positions(other, s) for s in b[:n]]
    shared = sorted(set(pos_a[0]) & set(pos_b[0]))
    return {
        k: np.array([np.linalg.norm(pa[k] - pb[k]) for pa, pb in zip(pos_a, pos_b, strict=True)])
        for k in shared
    }


def summary(offsets: list[dict[str, np.ndarray]]) -> dict[str, float]:
    """Median, 90th percentile and maximum offset (cm) over every object and state of the
    tasks' ``state_offsets``, the share of (object, state) pairs that moved more than 1 mm,
    and the share of (task, state) pairs whose shared objects all lie within 1 cm."""
    flat = np.concatenate([v for o in offsets for v in o.values()]) * 100
    worst = np.concatenate([np.max(np.stack(list(o.values())), axis=0) for o in offsets]) * 100
    return {
        "median_cm": float(np.median(flat)),
        "p90_cm": float(np.percentile(flat, 90)),
        "max_cm": float(flat.max()),
        "moved_over_1mm": float(np.mean(flat > 0.1)),  # share of (object, state) pairs
        "all_within_1cm": float(np.mean(worst <= 1.0)),
        "objects_x_states": int(flat.size),
    }
