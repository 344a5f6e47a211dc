"""What can appear in the kitchenette: object kinds, background surfaces and their variants.

Every object kind owns one fixed *slot* in the simulator state (slot = index in
``OBJECTS``), so scenes differ only in which slots are present; array shapes never
change and the simulator stays vmappable. Slots 0-3 are the task objects and goals of
the two tasks; slots 4-13 are the paper's distractor kinds (held out for testing) and slots 14.. the
training clutter; ``byovla_jax.kitchenette.protocol`` says which a scene may hold.

Geometry is in metres on the counter plane: x lateral (right positive), y depth (away
from the camera), z up. A kind is an extruded footprint (ellipse or box, semi-axes
``a`` along its long axis and ``b`` across) of height ``height``; colours are linear
RGB in [0, 1]. ``part_frac``: beyond this coordinate along the long axis (-1..1) the
kind is painted ``rgb2`` (a carrot's leaves, a knife's blade); ``inner_frac``: on the
top face inside this fraction of the radius it is painted ``rgb3`` (a pot's interior,
a cup's mouth, a lid's knob); ``hole_frac``: see-through centre (a donut);
``pattern``: amplitude of a stripe/bump texture (a towel's weave, grapes).
"""

from __future__ import annotations

import dataclasses

import numpy as np

ELLIPSE, BOX = 0, 1


@dataclasses.dataclass(frozen=True)
class ObjectKind:
    """One object kind: its footprint, height and paint (fields: see the module docstring).

    ``shape`` is ``ELLIPSE`` or ``BOX``; ``a``, ``b`` and ``height`` are in metres;
    ``pattern_freq`` is the texture's spatial frequency in radians per metre; ``graspable``
    says whether the gripper can pick it up (not the plates, the pot or the bowl).
    """

    name: str
    shape: int
    a: float
    b: float
    height: float
    rgb: tuple[float, float, float]
    rgb2: tuple[float, float, float] | None = None
    part_frac: float = 2.0  # > 1: no second part
    rgb3: tuple[float, float, float] | None = None
    inner_frac: float = 0.0
    hole_frac: float = 0.0
    pattern: float = 0.0
    pattern_freq: float = 0.0
    graspable: bool = True


OBJECTS: tuple[ObjectKind, ...] = (
    # Task objects and goals.
    ObjectKind(
        "carrot",
        ELLIPSE,
        0.045,
        0.013,
        0.026,
        (0.93, 0.42, 0.08),
        rgb2=(0.20, 0.55, 0.12),
        part_frac=0.72,
    ),
    ObjectKind(
        "eggplant",
        ELLIPSE,
        0.045,
        0.021,
        0.036,
        (0.33, 0.10, 0.38),
        rgb2=(0.25, 0.50, 0.15),
        part_frac=0.70,
    ),
    ObjectKind(
        "yellow plate",
        ELLIPSE,
        0.056,
        0.056,
        0.012,
        (0.95, 0.84, 0.22),
        rgb3=(0.98, 0.90, 0.40),
        inner_frac=0.72,
        graspable=False,
    ),
    ObjectKind(
        "pot",
        ELLIPSE,
        0.062,
        0.062,
        0.058,
        (0.62, 0.62, 0.66),
        rgb3=(0.16, 0.16, 0.18),
        inner_frac=0.86,
        graspable=False,
    ),
    # Distractor catalogue (paper, Sec. 5).
    ObjectKind(
        "orange", ELLIPSE, 0.030, 0.030, 0.055, (1.00, 0.52, 0.04), pattern=0.06, pattern_freq=90.0
    ),
    ObjectKind(
        "blue towel", BOX, 0.060, 0.045, 0.008, (0.15, 0.30, 0.78), pattern=0.18, pattern_freq=120.0
    ),
    ObjectKind(
        "green knife",
        BOX,
        0.070,
        0.010,
        0.010,
        (0.10, 0.62, 0.22),
        rgb2=(0.82, 0.82, 0.86),
        part_frac=0.0,
    ),
    ObjectKind(
        "green cup",
        ELLIPSE,
        0.030,
        0.030,
        0.080,
        (0.22, 0.70, 0.32),
        rgb3=(0.08, 0.35, 0.12),
        inner_frac=0.78,
    ),
    ObjectKind(
        "donut",
        ELLIPSE,
        0.036,
        0.036,
        0.024,
        (0.88, 0.50, 0.62),
        hole_frac=0.33,
        pattern=0.10,
        pattern_freq=150.0,
    ),
    ObjectKind(
        "silver lid",
        ELLIPSE,
        0.046,
        0.046,
        0.016,
        (0.78, 0.78, 0.82),
        rgb3=(0.15, 0.15, 0.16),
        inner_frac=0.22,
    ),
    ObjectKind(
        "olive oil",
        ELLIPSE,
        0.022,
        0.022,
        0.16,
        (0.30, 0.42, 0.08),
        rgb3=(0.05, 0.05, 0.05),
        inner_frac=0.6,
    ),
    ObjectKind(
        "black pepper",
        ELLIPSE,
        0.018,
        0.018,
        0.090,
        (0.07, 0.07, 0.07),
        rgb3=(0.45, 0.45, 0.45),
        inner_frac=0.55,
    ),
    ObjectKind(
        "grapes", ELLIPSE, 0.036, 0.026, 0.030, (0.45, 0.62, 0.18), pattern=0.25, pattern_freq=260.0
    ),
    ObjectKind(
        "pink plate",
        ELLIPSE,
        0.050,
        0.050,
        0.012,
        (0.95, 0.55, 0.70),
        rgb3=(0.98, 0.68, 0.80),
        inner_frac=0.70,
        graspable=False,
    ),
)
# Training clutter (never rendered by the evaluation's distraction conditions).
TRAIN_CLUTTER: tuple[ObjectKind, ...] = (
    ObjectKind(
        "red apple",
        ELLIPSE,
        0.032,
        0.032,
        0.060,
        (0.74, 0.10, 0.10),
        pattern=0.05,
        pattern_freq=70.0,
    ),
    ObjectKind(
        "banana",
        ELLIPSE,
        0.065,
        0.016,
        0.030,
        (0.95, 0.83, 0.25),
        rgb2=(0.35, 0.25, 0.10),
        part_frac=0.85,
    ),
    ObjectKind(
        "wooden spoon",
        BOX,
        0.075,
        0.012,
        0.012,
        (0.72, 0.52, 0.30),
        rgb2=(0.80, 0.60, 0.38),
        part_frac=0.3,
    ),
    ObjectKind(
        "white mug",
        ELLIPSE,
        0.034,
        0.034,
        0.075,
        (0.92, 0.92, 0.90),
        rgb3=(0.35, 0.25, 0.18),
        inner_frac=0.80,
    ),
    ObjectKind(
        "sponge",
        BOX,
        0.040,
        0.028,
        0.025,
        (0.92, 0.85, 0.20),
        rgb3=(0.20, 0.55, 0.25),
        inner_frac=0.9,
    ),
    ObjectKind(
        "tomato can",
        ELLIPSE,
        0.033,
        0.033,
        0.100,
        (0.80, 0.15, 0.10),
        rgb3=(0.75, 0.75, 0.78),
        inner_frac=0.95,
    ),
    ObjectKind(
        "purple cloth",
        BOX,
        0.065,
        0.050,
        0.006,
        (0.50, 0.30, 0.62),
        pattern=0.15,
        pattern_freq=110.0,
    ),
    ObjectKind(
        "white bowl",
        ELLIPSE,
        0.052,
        0.052,
        0.040,
        (0.90, 0.90, 0.92),
        rgb3=(0.80, 0.80, 0.82),
        inner_frac=0.85,
        graspable=False,
    ),
)
OBJECTS = OBJECTS + TRAIN_CLUTTER
OBJECT_NAMES: tuple[str, ...] = tuple(k.name for k in OBJECTS)
NUM_OBJECTS = len(OBJECTS)
NUM_TASK_SLOTS = 4
# Every non-task slot can be present in a scene; which ones a scene may hold is the protocol's
# business (``byovla_jax.kitchenette.protocol``): the paper's kinds for testing, the clutter
# for training.
DISTRACTOR_SLOTS: tuple[int, ...] = tuple(range(NUM_TASK_SLOTS, NUM_OBJECTS))
PAPER_DISTRACTOR_SLOTS: tuple[int, ...] = tuple(
    range(NUM_TASK_SLOTS, NUM_OBJECTS - len(TRAIN_CLUTTER))
)
TRAIN_CLUTTER_SLOTS: tuple[int, ...] = tuple(range(NUM_OBJECTS - len(TRAIN_CLUTTER), NUM_OBJECTS))


@dataclasses.dataclass(frozen=True)
class Task:
    """A task: its instruction and the slots of its task object and goal in ``OBJECTS``."""

    instruction: str
    object_slot: int
    goal_slot: int


TASKS: tuple[Task, ...] = (
    Task("put the carrot on the yellow plate", 0, 2),
    Task("put the eggplant in the pot", 1, 3),
)
INSTRUCTIONS: tuple[str, ...] = tuple(t.instruction for t in TASKS)

# Background surfaces (label ids 0..3). Variant 0 of each is the nominal scene.
BACKGROUNDS: tuple[str, ...] = ("wall", "counter", "sink", "stove")
NUM_BACKGROUNDS = len(BACKGROUNDS)
WALL, COUNTER, SINK, STOVE = range(NUM_BACKGROUNDS)
GRIPPER_LABEL = NUM_BACKGROUNDS + NUM_OBJECTS

# Surface styles of the renderer (walls: tiles, bricks, plain paint, vertical planks, stone;
# counters: wood grain, plain, speckled stone, marble veins).
TILES, BRICKS, PLAIN, PLANKS, STONE = range(5)
WOOD, MARBLE = 5, 6


@dataclasses.dataclass(frozen=True)
class Surface:
    """A wall or counter look: base colour, second colour (grout, grain, veins), style."""

    name: str
    rgb: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    style: int
    scale: float = 0.05  # tile / brick / plank / stone cell size in metres


WALL_VARIANTS: tuple[Surface, ...] = (
    Surface("white tiled wall", (0.86, 0.87, 0.88), (0.62, 0.62, 0.62), TILES, 0.05),
    Surface("yellow tiles", (0.93, 0.80, 0.20), (0.55, 0.48, 0.20), TILES, 0.05),
    Surface("brown bricks", (0.52, 0.28, 0.16), (0.70, 0.66, 0.60), BRICKS, 0.04),
    Surface("plain white wall", (0.90, 0.90, 0.88), (0.90, 0.90, 0.88), PLAIN),
    Surface("light grey wall", (0.70, 0.71, 0.72), (0.70, 0.71, 0.72), PLAIN),
    Surface("cream wall", (0.90, 0.85, 0.72), (0.90, 0.85, 0.72), PLAIN),
    Surface("pale blue wall", (0.66, 0.76, 0.86), (0.66, 0.76, 0.86), PLAIN),
    Surface("pale green wall", (0.70, 0.82, 0.68), (0.70, 0.82, 0.68), PLAIN),
    Surface("grey tiled wall", (0.62, 0.63, 0.65), (0.84, 0.84, 0.84), TILES, 0.07),
    Surface("wood panelled wall", (0.80, 0.66, 0.48), (0.62, 0.48, 0.32), PLANKS, 0.06),
    Surface("grey stone wall", (0.62, 0.60, 0.57), (0.46, 0.44, 0.41), STONE, 0.025),
    Surface("black painted wall", (0.05, 0.05, 0.05), (0.05, 0.05, 0.05), PLAIN),
    Surface("dark slate tiles", (0.13, 0.14, 0.16), (0.32, 0.32, 0.33), TILES, 0.05),
)
COUNTER_VARIANTS: tuple[Surface, ...] = (
    Surface("wooden counter", (0.76, 0.64, 0.48), (0.76, 0.64, 0.48), WOOD),
    Surface("blue counter", (0.32, 0.48, 0.70), (0.32, 0.48, 0.70), PLAIN),
    Surface("black granite counter", (0.13, 0.13, 0.14), (0.38, 0.38, 0.40), STONE, 0.006),
    Surface("light oak counter", (0.86, 0.75, 0.57), (0.86, 0.75, 0.57), WOOD),
    Surface("walnut counter", (0.56, 0.41, 0.29), (0.56, 0.41, 0.29), WOOD),
    Surface("white counter", (0.88, 0.88, 0.86), (0.88, 0.88, 0.86), PLAIN),
    Surface("grey stone counter", (0.66, 0.66, 0.64), (0.50, 0.50, 0.49), STONE, 0.006),
    Surface("beige stone counter", (0.80, 0.74, 0.62), (0.66, 0.60, 0.50), STONE, 0.006),
    Surface("white marble counter", (0.90, 0.90, 0.90), (0.62, 0.62, 0.65), MARBLE),
    Surface("sage green counter", (0.56, 0.66, 0.52), (0.56, 0.66, 0.52), PLAIN),
)


def kind_table() -> dict[str, np.ndarray]:
    """Per-slot parameter arrays [N, ...] (float32 / bool) for the vectorised renderer."""

    def col(c, default):
        return c if c is not None else default

    return {
        "shape": np.array([k.shape for k in OBJECTS], np.int32),
        "axes": np.array([(k.a, k.b) for k in OBJECTS], np.float32),
        "height": np.array([k.height for k in OBJECTS], np.float32),
        "rgb": np.array([k.rgb for k in OBJECTS], np.float32),
        "rgb2": np.array([col(k.rgb2, k.rgb) for k in OBJECTS], np.float32),
        "part_frac": np.array([k.part_frac for k in OBJECTS], np.float32),
        "rgb3": np.array([col(k.rgb3, k.rgb) for k in OBJECTS], np.float32),
        "inner_frac": np.array([k.inner_frac for k in OBJECTS], np.float32),
        "hole_frac": np.array([k.hole_frac for k in OBJECTS], np.float32),
        "pattern": np.array([k.pattern for k in OBJECTS], np.float32),
        "pattern_freq": np.array([k.pattern_freq for k in OBJECTS], np.float32),
        "graspable": np.array([k.graspable for k in OBJECTS], bool),
        "radius": np.array([max(k.a, k.b) for k in OBJECTS], np.float32),
    }


def background_names(wall_variant: int, counter_variant: int) -> tuple[str, ...]:
    """Names of the background surfaces (label ids 0..3) for a scene's variants."""
    return (
        WALL_VARIANTS[int(wall_variant)].name,
        COUNTER_VARIANTS[int(counter_variant)].name,
        "sink",
        "stove",
    )
