"""Named regions of a LIBERO scene, from the BDDL file and MuJoCo's geometry.

Every object and fixture the task's BDDL file declares is a region: its geoms are those
of the MuJoCo bodies under the instance's root body (``akita_black_bowl_1_main``). The
arena's floor, table and walls are backgrounds (``kind="background"``; the BDDL lists the
table or the floor as a fixture, the walls are geoms of the world body). The robot is
never a region. The task's objects of interest (``obj_of_interest`` in the BDDL file) are
task-relevant; everything else is what BYOVLA may remove or recolour.

A region's mask on a frame comes from a segmentation render of the same camera: MuJoCo
writes each pixel's geom id, ``region_lookup`` maps geom ids to region indices and
``masks`` turns one segmentation into bool[R, H, W] masks. ``hidden`` removes regions
from a render (their geoms moved to a geom group the renderer does not draw) and puts
them back.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from byovla_jax.types import Region

BACKGROUNDS = ("floor", "table", "walls")
_BACKGROUND_CATEGORIES = {"table": "table", "floor": "floor"}
HIDDEN_GROUP = 5  # drawn by no renderer option used here (MuJoCo shows groups 0-2 by default)


@dataclasses.dataclass(frozen=True)
class RegionInfo:
    """One named region of a scene, fixed for the episode.

    Attributes:
      key: the BDDL instance ("akita_black_bowl_1") or the background ("table").
      name: words a localizer would use ("akita black bowl", "table").
      kind: "object" or "background" (``types.REGION_KINDS``).
      relevant: True for the task's objects of interest.
      geoms: MuJoCo geom ids drawn for it.
    """

    key: str
    name: str
    kind: str
    relevant: bool
    geoms: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class SceneRegion:
    """A region on one frame: its ``RegionInfo`` and its visible pixels, bool[H, W]."""

    info: RegionInfo
    mask: np.ndarray

    @property
    def region(self) -> Region:
        """The region as the BYOVLA pipeline takes it (name, kind, mask)."""
        return Region(self.info.name, self.info.kind, self.mask)


def _words(instance: str, category: str, count: int) -> str:
    words = category.replace("_", " ")
    if count > 1:
        words += " " + instance[len(category) :].strip("_")
    return words


def _instances(problem: dict[str, Any]) -> dict[str, str]:
    """{instance: category} of the BDDL objects and fixtures."""
    out = {}
    for group in ("fixtures", "objects"):
        for category, names in problem[group].items():
            for name in names:
                out[name] = category
    return out


def relevant_instances(problem: dict[str, Any]) -> set[str]:
    """The task-relevant instances: the BDDL's objects of interest and every instance its
    goal predicates name (a region such as ``basket_1_contain_region`` names its owner).

    Some distractor suites' BDDL files leave ``obj_of_interest`` empty; the goal still
    names the objects, so relevance is the same in every condition of a task.
    """
    instances = _instances(problem)
    out = set(problem["obj_of_interest"])
    for predicate in problem["goal_state"]:
        for arg in predicate[1:]:
            owners = [i for i in instances if arg == i or arg.startswith(i + "_")]
            if owners:
                out.add(max(owners, key=len))  # "wooden_cabinet_1_top_region" -> the cabinet
    return out


def _root_names(model: Any) -> list[str]:
    """The root body name of every geom (``"world"`` for the arena's own geoms)."""
    roots = model.body_rootid[model.geom_bodyid]
    return [model.body(int(r)).name for r in roots]


def _background(geom_name: str, root: str) -> str | None:
    if root == "table" or root == "floor" or geom_name == "floor":
        return "table" if root == "table" else "floor"
    if root == "world" and "wall" in geom_name:
        return "walls"
    return None


def scene_regions(model: Any, problem: dict[str, Any]) -> list[RegionInfo]:
    """The regions of a scene: BDDL objects and fixtures, then floor, table and walls.

    Args:
      model: the ``mujoco.MjModel`` of the task's environment.
      problem: the environment's ``parsed_problem`` (the parsed BDDL file).

    Returns:
      One ``RegionInfo`` per region that has geoms, in BDDL order, backgrounds last.
    """
    instances = _instances(problem)
    relevant = relevant_instances(problem)
    per_category: dict[str, int] = {}
    for category in instances.values():
        per_category[category] = per_category.get(category, 0) + 1
    geoms: dict[str, list[int]] = {}
    for g, root in enumerate(_root_names(model)):
        owner = root[: -len("_main")] if root.endswith("_main") else None
        key = owner if owner in instances else _background(model.geom(g).name, root)
        if key is not None:
            geoms.setdefault(key, []).append(g)
    out = []
    for inst, category in instances.items():
        if category in _BACKGROUND_CATEGORIES or inst not in geoms:
            continue
        name = _words(inst, category, per_category[category])
        out.append(RegionInfo(inst, name, "object", inst in relevant, tuple(geoms[inst])))
    for bg in BACKGROUNDS:
        if bg in geoms:
            out.append(RegionInfo(bg, bg, "background", False, tuple(geoms[bg])))
    return out


def region_lookup(model: Any, regions: Sequence[RegionInfo]) -> np.ndarray:
    """int32[ngeom + 1]: region index of geom id ``g`` at ``g + 1`` (-1: robot, nothing)."""
    lut = np.full(model.ngeom + 1, -1, np.int32)
    for i, info in enumerate(regions):
        lut[np.asarray(info.geoms, np.int64) + 1] = i
    return lut


def masks(segmentation: np.ndarray, lut: np.ndarray, num_regions: int) -> np.ndarray:
    """bool[R, H, W] region masks from a MuJoCo segmentation render.

    Args:
      segmentation: int32[H, W, 2] (object id, object type) per pixel, -1 where empty.
      lut: ``region_lookup``'s table.
      num_regions: R.
    """
    geom_type = 5  # mujoco.mjtObj.mjOBJ_GEOM
    ids = np.where(segmentation[..., 1] == geom_type, segmentation[..., 0], -1)  # [H, W]
    labels = lut[ids + 1]  # [H, W]
    return labels[None] == np.arange(num_regions)[:, None, None]


@contextlib.contextmanager
def hidden(model: Any, regions: Sequence[RegionInfo]) -> Iterator[None]:
    """Within the block the regions' geoms are not drawn; their groups are restored after."""
    ids = np.asarray(sorted({g for r in regions for g in r.geoms}), np.int64)
    saved = model.geom_group[ids].copy()
    model.geom_group[ids] = HIDDEN_GROUP
    try:
        yield
    finally:
        model.geom_group[ids] = saved


class SurfaceLook:
    """A background's look, swappable: its geoms' materials drawn with a plain colour.

    ``set(rgba)`` draws every material of the region's geoms untextured in ``rgba``
    (float[4] in [0, 1]); ``set(None)`` restores the model's own textures and colours.
    """

    def __init__(self, model: Any, region: RegionInfo):
        self.model = model
        self.materials = np.asarray(
            sorted({int(model.geom_matid[g]) for g in region.geoms} - {-1}), np.int64
        )
        self._texid = model.mat_texid[self.materials].copy()
        self._rgba = model.mat_rgba[self.materials].copy()
        self.changed = False

    def set(self, rgba) -> None:
        """Draws the surface in ``rgba`` (None: its nominal look)."""
        self.changed = rgba is not None
        if rgba is None:
            self.model.mat_texid[self.materials] = self._texid
            self.model.mat_rgba[self.materials] = self._rgba
            return
        self.model.mat_texid[self.materials] = -1
        self.model.mat_rgba[self.materials] = np.asarray(rgba, np.float32)

    @contextlib.contextmanager
    def nominal(self) -> Iterator[None]:
        """Within the block the surface has its nominal look; its current look after."""
        texid = self.model.mat_texid[self.materials].copy()
        rgba = self.model.mat_rgba[self.materials].copy()
        self.set(None)
        try:
            yield
        finally:
            self.model.mat_texid[self.materials] = texid
            self.model.mat_rgba[self.materials] = rgba
