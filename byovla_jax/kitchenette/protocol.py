"""The kitchenette benchmark's protocol: what the policy trains on, what it is tested on.

The prose version, with the record of every change made after screening, is
``docs/kitchenette.md``. The setting follows the paper's: a policy pretrained on broad,
method-agnostic data does its task competently and is brittle to distractions it never
saw in that form; BYOVLA is then asked to restore it.

* Training distribution (``training_scene``): the nominal look or any of the training
  walls and counters (plain, tiled, panelled, stone, wood, marble, coloured), lighting and
  task-object poses as ``env.reset`` jitters them, and 0-3 clutter objects from the
  training catalogue (``catalogue.TRAIN_CLUTTER``).
* Held-out test distractions (``sample_scene``), never rendered in training:
  ``objects``: 9-10 of the paper's distractor kinds; ``background``: a dark wall (black
  paint, dark slate tiles; the paper's yellow tiles and brown bricks were screened out, see
  ``CHANGES``), on the wall only; ``support``: the counter the task happens on changed to
  a held-out look (a separate condition, not ``background``).
  ``nominal``: the nominal look with no clutter. For the localizer the counter stays a
  task-irrelevant background, as in the paper's own few-shot exemplars.
* Pairing: trial i has one base scene (task-object pose, lighting, camera noise, policy
  noise) in every condition; a condition only adds its distraction.
* Disjoint seed ranges for training, threshold calibration, screening and evaluation.
* Success: the task object released on (plate) / in (pot) its goal within ``HORIZON``
  steps (``env.success``). Thresholds: ``TAU_OBJECT`` = 2 mm, ``TAU_BACKGROUND`` = 1 mm.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env
from byovla_jax.rng import named_key, named_keys

CONDITIONS = ("nominal", "objects", "background", "support")
HORIZON = 60  # control steps per evaluation episode
TAU_OBJECT = 0.002  # metres of weighted action change (Eq. 1)
TAU_BACKGROUND = 0.001

NOMINAL_WALL = cat.WALL_VARIANTS.index(
    next(s for s in cat.WALL_VARIANTS if s.name == "white tiled wall")
)
NOMINAL_COUNTER = 0


def _variant_ids(variants, names) -> tuple[int, ...]:
    by_name = {s.name: i for i, s in enumerate(variants)}
    return tuple(by_name[n] for n in names)


# Held-out test distractions (the paper's): never produced by ``training_scene``.
# (Screening changed the first protocol's 5-7 objects off the path and its yellow tiles /
# brown bricks walls: see ``CHANGES``.)
TEST_OBJECT_SLOTS: tuple[int, ...] = cat.PAPER_DISTRACTOR_SLOTS
TEST_OBJECT_COUNT = (9, 10)  # inclusive range of distractors per ``objects`` scene
TEST_PATH_MARGIN = 0.005  # test distractors may stand this close (+ radius) to the path
TEST_WALLS = _variant_ids(cat.WALL_VARIANTS, ("black painted wall", "dark slate tiles"))
TEST_SUPPORTS = _variant_ids(cat.COUNTER_VARIANTS, ("blue counter", "black granite counter"))
# Held out of training as well, though no test condition uses them any more.
SCREENED_OUT_WALLS = _variant_ids(cat.WALL_VARIANTS, ("yellow tiles", "brown bricks"))

# Training distribution.
TRAIN_CLUTTER_SLOTS: tuple[int, ...] = cat.TRAIN_CLUTTER_SLOTS
TRAIN_CLUTTER_COUNT = (0, 3)
TRAIN_WALLS = _variant_ids(
    cat.WALL_VARIANTS,
    (
        "white tiled wall",
        "plain white wall",
        "light grey wall",
        "cream wall",
        "pale blue wall",
        "pale green wall",
        "grey tiled wall",
        "wood panelled wall",
        "grey stone wall",
    ),
)
TRAIN_COUNTERS = tuple(i for i in range(len(cat.COUNTER_VARIANTS)) if i not in TEST_SUPPORTS)
TRAIN_NOMINAL_LOOK_PROB = 0.3  # per surface: the nominal wall / counter, else a uniform other

# Disjoint episode-seed ranges (an episode's root key is ``jax.random.key(seed)``).
SEED_RANGES = {
    "train": range(0, 1_000_000),
    "calibration": range(1_000_000, 1_100_000),
    "screening": range(2_000_000, 2_100_000),
    "evaluation": range(3_000_000, 3_100_000),
}
RUN_STRIDE = 10_000  # episode seeds of one ``--seed`` value: start + seed * stride + index

# Methods and declared variants of the evaluation (declared before any BYOVLA, BYOVLA\Sens or
# GradCAM result on this policy; a variant not implemented yet is run only as declared here).
METHODS = ("vla", "byovla", "byovla_nosens", "byovla_full", "gradcam")
VARIANTS = {
    "byovla_tau_cal": "BYOVLA with tau calibrated by the paper's procedure for this policy: the "
    "third quartile of Delta per region kind over the first frames of 60 scenes of the "
    "calibration split (experiments/calibrate_threshold.py); the values are written here "
    "(TAU_CAL) before the variant's first evaluation episode",
    "byovla_support_relevant": "BYOVLA with the counter (the task's support surface) treated as "
    "task-relevant by the localizer (ablation)",
    "byovla_shade": "BYOVLA whose background editor keeps the region's shading: the neutral "
    "colour multiplied by the local luminance ratio, so shadows (the gripper's) survive",
    # Kitchenette v3: diagnostic variants that decompose BYOVLA's gap to the raw policy's
    # nominal success (declared before any evaluation-split episode of them).
    "byovla_oracle_edit": "BYOVLA's probe and selection, with the simulator's oracle editor: "
    "each selected object removed from the scene state (present false) and each selected "
    "wall / counter re-rendered in its nominal look (NOMINAL_WALL, NOMINAL_COUNTER), on "
    "every frame; how good is BYOVLA's selection when its edits are perfect?",
    "byovla_nosens_oracle_edit": "BYOVLA\\Sens with the oracle editor: every task-irrelevant "
    "region oracle-edited (no probe); what would perfect editing of everything give?",
    # Kitchenette v3, part 2: probes beyond the paper (declared before any evaluation-split
    # episode of them; settings chosen on the calibration and screening splits only).
    "byovla_plus": "BYOVLA with both new probe options and the shading-keeping background "
    "editor (byovla_shade's): the group probe (one more row per region kind perturbing all "
    "its regions together; when a group reaches tau and no member does, its members are "
    "edited in descending Delta until the rest of the group, probed in one more batched "
    "call, is below tau; selectors.py) and the edit-consistent background probe (a "
    "background perturbed by a random neutral colour with its shading kept, the edit it "
    "would get, instead of additive noise); the thresholds are the protocol's",
    "byovla_plus_group": "byovla_plus without the edit-consistent background probe "
    "(backgrounds noised, as BYOVLA): what the group probe does alone",
    "byovla_plus_recolour": "byovla_plus without the group probe: what the edit-consistent "
    "background probe does alone",
}
# Set once, from the calibration sweep (before any byovla_tau_cal episode): third quartile of
# Delta over the first frames of the 60 calibration-split scenes, per region kind
# (96 object and 240 background regions; K = 5, the evaluation's probe). Rows and
# tau.json in experiments/results/kitchenette_tau/ (commands in docs/kitchenette.md).
TAU_CAL: dict[str, float] | None = {
    "object": 0.00011258217273280025,
    "background": 0.00013745763499173336,
}
CALIBRATION_SCENES = 60
DEFAULT_TRIALS = 100  # paired trials per cell of the final table

# Screening changes: (condition, change, reason), appended only from raw-policy screening
# results, before the protocol is frozen (see docs/kitchenette.md).
CHANGES: tuple[tuple[str, str, str], ...] = (
    (
        "objects",
        "5-7 of the paper's kinds placed >= 3 cm (+ radius) off the robot's path -> 9-10 kinds "
        "placed >= 0.5 cm off it",
        "screening (100 episodes, seed 0): raw nominal 98%, objects 92% (drop 6 < 20 points); "
        "7-9 kinds at 3 cm: 86%; 5-7 at 0.5 cm: 92%; 7-9 at 0.5 cm: 80%; 9-10 at 0.5 cm: 74%; "
        "with the change: objects 75% (drop 23)",
    ),
    (
        "background",
        "yellow tiles / brown bricks -> black painted wall / dark slate tiles (wall only)",
        "screening (100 episodes, seed 0): raw background 99% with the paper's walls (drop 0 "
        "< 20); red tiles 96%; black painted wall 63%; with the change (both dark walls): "
        "background 74% (drop 24)",
    ),
)


def episode_seed(split: str, index: int, seed: int = 0) -> int:
    """The integer seed of episode ``index`` of run ``seed`` in ``split`` (range-checked)."""
    if split not in SEED_RANGES:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SEED_RANGES)}")
    if not 0 <= int(index) < RUN_STRIDE:
        raise ValueError(f"episode index must be in [0, {RUN_STRIDE}), got {index}")
    r = SEED_RANGES[split]
    s = r.start + int(seed) * RUN_STRIDE + int(index)
    if not (int(seed) >= 0 and s in r):
        raise ValueError(f"seed {seed} leaves the {split} seed range [{r.start}, {r.stop})")
    return s


def episode_keys(split: str, indices, seed: int = 0) -> jax.Array:
    """Root keys [N] of the episodes ``indices`` of run ``seed`` in ``split``."""
    return jnp.stack([jax.random.key(episode_seed(split, i, seed)) for i in indices])


def _pick(key, options) -> jax.Array:
    opts = jnp.asarray(options, jnp.int32)
    return opts[jax.random.randint(key, (), 0, len(options))]


def _subset(key_count, key_order, slots, count_range) -> jax.Array:
    """A bool[NUM_OBJECTS] mask of between count_range[0] and [1] distinct ``slots``."""
    n = jax.random.randint(key_count, (), count_range[0], count_range[1] + 1)
    ranks = jnp.argsort(jnp.argsort(jax.random.uniform(key_order, (len(slots),))))
    return jnp.zeros(cat.NUM_OBJECTS, bool).at[jnp.asarray(slots)].set(ranks < n)


def training_scene(key: jax.Array, task) -> env.Scene:
    """A scene of the training distribution (vmappable over ``key``)."""
    k_wn, k_w, k_cn, k_c, k_n, k_o = named_keys(
        key,
        "wall_is_nominal",
        "wall",
        "counter_is_nominal",
        "counter",
        "clutter_count",
        "clutter_order",
    )
    other_walls = [w for w in TRAIN_WALLS if w != NOMINAL_WALL]
    other_counters = [c for c in TRAIN_COUNTERS if c != NOMINAL_COUNTER]
    wall = jnp.where(
        jax.random.uniform(k_wn) < TRAIN_NOMINAL_LOOK_PROB, NOMINAL_WALL, _pick(k_w, other_walls)
    )
    counter = jnp.where(
        jax.random.uniform(k_cn) < TRAIN_NOMINAL_LOOK_PROB,
        NOMINAL_COUNTER,
        _pick(k_c, other_counters),
    )
    clutter = _subset(k_n, k_o, TRAIN_CLUTTER_SLOTS, TRAIN_CLUTTER_COUNT)
    return env.Scene(
        jnp.asarray(task, jnp.int32),
        clutter,
        wall.astype(jnp.int32),
        counter.astype(jnp.int32),
        jnp.float32(env.PATH_MARGIN),
    )


def sample_scene(key: jax.Array, task, condition: str) -> env.Scene:
    """The scene of an evaluation ``condition``: the nominal look plus its distraction.

    ``key`` is the trial's root key; each condition draws its distraction from a stream
    of its own, so the base scene (``env.reset`` with the same key) is shared. Vmappable
    over ``key`` (the condition is static).
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; known: {', '.join(CONDITIONS)}")
    k = named_key(key, f"distraction/{condition}")
    task = jnp.asarray(task, jnp.int32)
    none = jnp.zeros(cat.NUM_OBJECTS, bool)
    wall, counter = jnp.int32(NOMINAL_WALL), jnp.int32(NOMINAL_COUNTER)
    if condition == "objects":
        k_n, k_o = named_keys(k, "count", "order")
        distractors = _subset(k_n, k_o, TEST_OBJECT_SLOTS, TEST_OBJECT_COUNT)
        return env.Scene(task, distractors, wall, counter, jnp.float32(TEST_PATH_MARGIN))
    if condition == "background":
        wall = _pick(named_key(k, "wall"), TEST_WALLS)
    elif condition == "support":
        counter = _pick(named_key(k, "counter"), TEST_SUPPORTS)
    return env.Scene(task, none, wall, counter, jnp.float32(env.PATH_MARGIN))


def check_disjoint() -> None:
    """Raises if any held-out distraction is part of the training distribution."""
    clash = set(TEST_OBJECT_SLOTS) & set(TRAIN_CLUTTER_SLOTS)
    clash_w = (set(TEST_WALLS) | set(SCREENED_OUT_WALLS)) & set(TRAIN_WALLS)
    clash_c = set(TEST_SUPPORTS) & set(TRAIN_COUNTERS)
    if clash or clash_w or clash_c:
        raise AssertionError(f"held-out distractions in training: {clash, clash_w, clash_c}")
    starts = sorted((r.start, r.stop) for r in SEED_RANGES.values())
    if any(a[1] > b[0] for a, b in zip(starts, starts[1:], strict=False)):
        raise AssertionError(f"overlapping seed ranges: {SEED_RANGES}")


check_disjoint()
