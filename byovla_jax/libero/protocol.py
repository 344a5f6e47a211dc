"""The LIBERO benchmark's protocol: what the policy trains on, what it is tested on.

The prose version, with the screening figures and the record of every change made before
the freeze, is ``docs/libero.md``.

Status: FROZEN (this file's commit "LIBERO protocol frozen"; ``git log --
byovla_jax/libero/protocol.py``). No BYOVLA, BYOVLA\\Sens or GradCAM episode on the
shipped policy ran before it. The policy screened at 51% nominal success [41%, 61%] on
the screening split (``docs/libero.md``): above the 50% a table needs, below the 70% goal.
Changing anything here (the policy, a condition, the splits, ``TAU``, the trials) is a new
protocol, declared in its own commit before any evaluation-split episode of it.

* Policy: the small Octo of ``experiments/train_libero_policy.py``, trained on 500 scripted
  demonstrations of the 10 ``libero_object`` tasks (``experiments/libero_demos.py``), every
  one from a scene of LIBERO's own placement sampler (seeds 0-499 per task), never from a
  bundled initial state. It ships as ``libero/assets/libero_octo`` (v4: 96 px, 12,000
  steps, ``experiments/configs/train_libero.py``'s defaults).
* Conditions: ``nominal`` (``libero_object``); one held-out novel object added to the
  same tasks (``with_mug``: ``libero_object_with_mug``; ``with_yellow_book``:
  ``libero_object_with_yellow_book``; LIBERO has no ``libero_object_with_milk``, the
  object suite already has a milk carton); ``floor``: the nominal scene with the wooden
  floor drawn in a held-out plain colour (``FLOOR_RGBA``). The demonstrations never show a
  mug, a book or another floor.
* Trials: trial i is task ``i % 10`` of ``libero_object`` (in a distractor suite, the task
  with the same goal and placements, ``suites.matching_task``) started from bundled
  initial state ``SPLIT_STATES[split][i // 10]``: the same task and initial-state index in
  every condition, with the same instruction: the nominal task's (LIBERO-PRO's
  ``libero_object_with_mug`` words every task "pick the ..." where ``libero_object`` says
  "pick up the ...": a condition changes the scene, never the words). A distractor
  suite's state i is its own (LIBERO sampled it with the extra object), so the other
  objects do not stand exactly where they do in nominal state i: ``docs/libero.md`` gives
  the measured offsets.
* Splits of the 50 bundled initial states per task: ``calibration`` 0-4 (the thresholds),
  ``screening`` 5-14 (the raw policy's screening, development), ``evaluation`` 15-49 (the
  table only).
* Episode: ``SETTLE_STEPS`` still steps after the reset, then at most ``HORIZON`` control
  steps (the suite's standard 280); success is LIBERO's own goal check, at any step.
  Frames are the agentview camera at ``FRAME_SIZE`` pixels, upright; the policy
  area-averages them to its 96 px input.
* Keys: trial i of run ``seed`` in ``split`` has root key ``trial_root_key(split, seed,
  i)``; its policy and edit noise are streams of it (``benchmark.environment.trial_key``).
  The scene does not depend on the key (it is the bundled state).
"""

from __future__ import annotations

import jax

from byovla_jax.libero.env import SETTLE_STEPS
from byovla_jax.libero.suites import BASE_HORIZONS
from byovla_jax.libero.vector import Trial
from byovla_jax.rng import named_key

SUITE = "libero_object"
NUM_TASKS = 10
CONDITIONS = ("nominal", "with_mug", "with_yellow_book", "floor")
CONDITION_SUITES = {
    "nominal": SUITE,
    "with_mug": f"{SUITE}_with_mug",
    "with_yellow_book": f"{SUITE}_with_yellow_book",
    "floor": SUITE,
}
# The ``floor`` condition's held-out look: the wooden floor drawn untextured in a dark slate
# blue (RGBA in [0, 1]); the demonstrations only ever show the wooden floor.
FLOOR_RGBA = (0.20, 0.22, 0.30, 1.0)
HORIZON = BASE_HORIZONS[SUITE]  # control steps per episode, after the settle steps
FRAME_SIZE = 128  # agentview frames, pixels (the demonstrations' resolution)
SPLIT_STATES = {
    "calibration": range(0, 5),
    "screening": range(5, 15),
    "evaluation": range(15, 50),
}
# Methods and declared variants of the table (``benchmark.methods``), declared before any
# BYOVLA, BYOVLA\Sens or GradCAM episode on this policy.
METHODS = ("vla", "byovla", "byovla_nosens", "gradcam")
VARIANTS = {
    "byovla_shade": "BYOVLA whose background editor keeps the region's shading (the neutral "
    "colour times the local luminance ratio)",
    "byovla_plus_group": "BYOVLA with the group probe and its rule (selectors.py) and the "
    "shading-keeping background editor",
    "byovla_oracle_edit": "BYOVLA's probe and selection, each selected region edited by the "
    "simulator: an object's geoms hidden and the same state re-rendered, the floor re-rendered "
    "in its nominal look (every other surface is nominal already)",
    "byovla_nosens_oracle_edit": "every task-irrelevant region edited by the simulator as "
    "above (no probe): what perfect editing of everything gives",
}
# Thresholds (metres are not LIBERO's unit: actions are normalised OSC deltas), from the
# paper's rule (the third quartile of Delta per region kind, K = 5) on the first frames of
# the 50 calibration trials with the shipped policy: 250 object and 100 background regions
# (``python experiments/libero_calibrate.py``, ``experiments/results/libero_tau/``).
TAU: dict[str, float] | None = {"object": 0.02189, "background": 0.04325}
DEFAULT_TRIALS = 100  # paired trials per cell of the table (the evaluation split has 350)

__all__ = [
    "CONDITIONS",
    "DEFAULT_TRIALS",
    "METHODS",
    "TAU",
    "VARIANTS",
    "CONDITION_SUITES",
    "FLOOR_RGBA",
    "FRAME_SIZE",
    "HORIZON",
    "SETTLE_STEPS",
    "SPLIT_STATES",
    "SUITE",
    "split_trials",
    "trial_root_key",
    "trial_scene",
]


def split_trials(split: str) -> int:
    """The number of trials split ``split`` holds (10 tasks x its initial states)."""
    _check_split(split)
    return NUM_TASKS * len(SPLIT_STATES[split])


def _check_split(split: str) -> None:
    if split not in SPLIT_STATES:
        raise ValueError(f"unknown LIBERO split {split!r}; known: {', '.join(SPLIT_STATES)}")


def trial_task(trial: int) -> int:
    """The ``libero_object`` task of trial ``trial`` (``trial % 10``)."""
    return int(trial) % NUM_TASKS


def trial_scene(split: str, condition: str, trial: int, task_of=None) -> Trial:
    """The scene of trial ``trial`` of ``split`` in ``condition``: its suite, task and
    bundled initial state.

    Args:
      task_of: ``(suite, base_task) -> task`` mapping a ``libero_object`` task onto a
        distractor suite's (default ``suites.matching_task``, which reads the BDDL files).

    Raises:
      ValueError: an unknown split or condition, or a trial past the split's end.
    """
    _check_split(split)
    if condition not in CONDITIONS:
        raise ValueError(f"unknown LIBERO condition {condition!r}; known: {', '.join(CONDITIONS)}")
    n = split_trials(split)
    if not 0 <= int(trial) < n:
        raise ValueError(f"the {split} split has trials 0..{n - 1}, got {trial}")
    base = trial_task(trial)
    suite = CONDITION_SUITES[condition]
    if suite == SUITE:
        task = base
    else:
        if task_of is None:
            from byovla_jax.libero.suites import matching_task

            def task_of(other, t):
                return matching_task(SUITE, t, other)

        task = task_of(suite, base)
    floor = FLOOR_RGBA if condition == "floor" else None
    return Trial(suite, task, SPLIT_STATES[split][int(trial) // NUM_TASKS], floor=floor)


def trial_root_key(split: str, seed: int, trial: int) -> jax.Array:
    """The root key of trial ``trial`` of run ``seed`` in ``split``:
    ``fold_in(named_key(key(seed), "libero/" + split), trial)``."""
    _check_split(split)
    return jax.random.fold_in(named_key(jax.random.key(int(seed)), f"libero/{split}"), int(trial))
