"""Simulator-oracle localizer: the true names and visible masks of task-irrelevant regions.

It stands in for "VLM names + Grounding DINO/SAM2 masks" in the kitchenette benchmark.
Task-irrelevant = every present object except the task object and its goal, and every
background surface (wall, counter, sink, stove, under their variant names), each with
its visible-pixel mask from the renderer's label map. The robot's gripper is never
listed.

``OracleConfig`` can degrade it the way real perception fails: a region the "VLM" does
not name is missed for the whole episode (``miss_prob``), object masks are dilated or
eroded by a few pixels (``dilate_px``/``erode_px``; a segmenter's loose or tight
masks), and an object mask can be missed on a single frame (``frame_drop_prob``; a
detector below threshold). Degradation is seeded and repeatable. ``relevant_surfaces``
names background surfaces (of ``catalogue.BACKGROUNDS``, e.g. "counter") the oracle treats
as task-relevant: they are never listed (the ``byovla_support_relevant`` ablation).

The simulator hands the oracle its truth through the frame: a rendered frame carries its
state (``render.frame``: ``types.annotate(image, state=<one unbatched host state>,
labels=<int[H, W]>)``), and ``OracleLocalizer.localize(frame, instruction)`` reads it, as
any localizer reads the frame it is given. Built by name with keyword options like every
localizer (the ``OracleConfig`` fields), from this module's ``LOCALIZERS``: the library's
localizers (``byovla_jax.localize.LOCALIZERS``) and "oracle":

    loc = LOCALIZERS.create("oracle", miss_prob=0.1, relevant_surfaces=("counter",))
    regions = loc.localize(truth.frame(state, 64), instruction)   # kitchenette.truth

Or call :func:`oracle_regions` on a state directly.
"""

from __future__ import annotations

import dataclasses

import cv2
import jax
import numpy as np

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, render
from byovla_jax.localize import base as localize
from byovla_jax.types import Region, frame_info
from byovla_jax.validate import check_images, check_regions


@dataclasses.dataclass(frozen=True)
class OracleConfig:
    """How the oracle degrades (all off by default: the exact truth); see the module docstring.

    Attributes:
      include_backgrounds: whether background surfaces are listed at all (objects only when
        False).
      seed: seeds the degradation draws (with the episode's index, ``OracleLocalizer``).
    """

    miss_prob: float = 0.0  # per region and episode: never named
    frame_drop_prob: float = 0.0  # per object region and frame: mask missing
    dilate_px: int = 0  # object masks grown by up to this many pixels (random per frame)
    erode_px: int = 0  # object masks shrunk by up to this many pixels (random per frame)
    include_backgrounds: bool = True
    relevant_surfaces: tuple[str, ...] = ()  # e.g. ("counter",): treated as task-relevant
    seed: int = 0

    def __post_init__(self):
        for f in ("miss_prob", "frame_drop_prob"):
            v = getattr(self, f)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"OracleConfig.{f} must be in [0, 1], got {v}")
        for f in ("dilate_px", "erode_px"):
            v = getattr(self, f)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"OracleConfig.{f} must be a non-negative int, got {v!r}")
        unknown = set(self.relevant_surfaces) - set(cat.BACKGROUNDS)
        if isinstance(self.relevant_surfaces, str) or unknown:
            raise ValueError(
                f"OracleConfig.relevant_surfaces must be a tuple of {cat.BACKGROUNDS}, "
                f"got {self.relevant_surfaces!r}"
            )

    @property
    def degraded(self) -> bool:
        """Whether any degradation is on (misses, frame drops, dilation or erosion)."""
        return bool(self.miss_prob or self.frame_drop_prob or self.dilate_px or self.erode_px)


def irrelevant_labels(
    state: env.State, relevant_surfaces: tuple[str, ...] = ()
) -> list[tuple[int, str, str]]:
    """(label id, name, kind) of every task-irrelevant region of one (unbatched) state.

    Background surfaces named in ``relevant_surfaces`` ("wall", "counter", ...) are left out.
    """
    names = render.label_names(state.scene)
    out = [
        (i, names[i], "background")
        for i in range(cat.NUM_BACKGROUNDS)
        if cat.BACKGROUNDS[i] not in relevant_surfaces
    ]
    task = cat.TASKS[int(state.scene.task)]
    present = np.asarray(state.present)
    for slot in range(cat.NUM_OBJECTS):
        if present[slot] and slot not in (task.object_slot, task.goal_slot):
            out.append((cat.NUM_BACKGROUNDS + slot, names[cat.NUM_BACKGROUNDS + slot], "object"))
    return out


def _morph(mask: np.ndarray, px: int, grow: bool) -> np.ndarray:
    if px <= 0:
        return mask
    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    op = cv2.dilate if grow else cv2.erode
    return op(mask.astype(np.uint8), kernel).astype(bool)


def oracle_regions(
    state: env.State,
    size: int = render.DEFAULT_SIZE,
    *,
    config: OracleConfig = OracleConfig(),
    rng: np.random.Generator | None = None,
    missed: frozenset[str] = frozenset(),
    label_map: np.ndarray | None = None,
) -> list[Region]:
    """Task-irrelevant regions of one state with their (optionally degraded) masks.

    Args:
      state: one unbatched simulator state.
      size: render resolution the masks must match.
      config: degradation settings; ``rng`` draws the per-frame degradations.
      missed: names the episode's "VLM" did not list (dropped).
      label_map: int[H, W] labels of this frame if already rendered (saves a render).
    """
    lab = np.asarray(render.labels(state, size) if label_map is None else label_map)
    rng = rng if rng is not None else np.random.default_rng(config.seed)
    regions = []
    for label, name, kind in irrelevant_labels(state, tuple(config.relevant_surfaces)):
        if name in missed or (kind == "background" and not config.include_backgrounds):
            continue
        mask = lab == label
        if kind == "object":
            if config.frame_drop_prob and rng.random() < config.frame_drop_prob:
                continue
            if config.dilate_px:
                mask = _morph(mask, int(rng.integers(0, config.dilate_px + 1)), grow=True)
            if config.erode_px:
                mask = _morph(mask, int(rng.integers(0, config.erode_px + 1)), grow=False)
        if mask.any():
            regions.append(Region(name, kind, mask))
    return regions


class OracleLocalizer:
    """Localizer protocol over the simulator's truth, read from the frame it is given.

    Args:
      config: the oracle's settings; or give them as keyword ``options`` (the
        ``OracleConfig`` fields, e.g. ``miss_prob=0.1``), as ``LOCALIZERS.create`` does.

    ``localize(frame, instruction)`` needs a frame that carries its simulator state
    (``frame_info(frame)["state"]``, one unbatched state; ``["labels"]``, its int[H, W]
    label map, is optional and saves a render). ``reset()`` starts an episode: the regions
    the episode's "VLM" misses (``miss_prob``) are drawn again on its first frame.
    """

    needs_frame_info = True  # reads the simulator state the frame carries (serving refuses it)

    def __init__(self, config: OracleConfig | None = None, **options):
        if config is not None and options:
            raise ValueError("OracleLocalizer takes an OracleConfig or its fields, not both")
        self.config = config if config is not None else _config_from_options(options)
        self._episode = -1
        self._missed: frozenset[str] | None = None
        self.reset()

    def reset(self) -> None:
        """Starts the next episode: a fresh generator seeded by (``config.seed``, episode
        index), and the missed regions drawn again on the next frame."""
        self._episode += 1
        self._rng = np.random.default_rng([self.config.seed, self._episode])
        self._missed = None

    def localize(self, image: np.ndarray, instruction: str) -> list[Region]:
        """The task-irrelevant regions of a rendered frame ([H, W, 3], carrying its state),
        with bool[H, W] masks degraded per ``config``. ``instruction`` is unused (the state's
        task says what is relevant); a frame without a state is a ValueError."""
        check_images(image, name="image", batched=False)
        state, labels = frame_truth(image)
        if self._missed is None:  # the episode's "VLM" names regions once
            listed = irrelevant_labels(state, tuple(self.config.relevant_surfaces))
            names = [n for _, n, _ in listed]
            self._missed = frozenset(n for n in names if self._rng.random() < self.config.miss_prob)
        regions = oracle_regions(
            state,
            image.shape[0],
            config=self.config,
            rng=self._rng,
            missed=self._missed,
            label_map=labels,
        )
        return check_regions(regions, image.shape)


def _config_from_options(options: dict) -> OracleConfig:
    """The ``OracleConfig`` of keyword options (lists become tuples: config files give lists)."""
    fields = {f.name for f in dataclasses.fields(OracleConfig)}
    unknown = sorted(set(options) - fields)
    if unknown:
        raise ValueError(
            f"unknown oracle option(s) {', '.join(unknown)}; known: {', '.join(sorted(fields))}"
        )
    surfaces = options.get("relevant_surfaces", ())
    if isinstance(surfaces, list):
        options = {**options, "relevant_surfaces": tuple(surfaces)}
    return OracleConfig(**options)


def frame_truth(image) -> tuple[env.State, np.ndarray | None]:
    """The (host) state and label map a rendered frame carries; ValueError without a state."""
    info = frame_info(image)
    state = info.get("state")
    if state is None:
        raise ValueError(
            "the oracle reads the simulator state the frame carries, and this frame carries "
            "none: give it a rendered frame (truth.frame(state, size), or types.annotate("
            "image, state=<one unbatched state>, labels=<int[H, W]>))"
        )
    if np.ndim(state.t) != 0:
        raise ValueError("the frame's state must be one unbatched simulator state")
    labels = info.get("labels")
    if labels is not None:
        labels = np.asarray(labels)
        if labels.shape != image.shape[:2]:
            raise ValueError(f"the frame's labels are {labels.shape}, its image {image.shape[:2]}")
    elif image.shape[0] != image.shape[1]:
        raise ValueError(f"the simulator renders square frames; this one is {image.shape[:2]}")
    return jax.device_get(state), labels


# The one localizer registry ("oracle" in it builds ``OracleLocalizer`` from the frame's
# oracle, ``kitchenette.truth.ORACLE``); re-exported for the kitchenette's callers.
LOCALIZERS = localize.LOCALIZERS
