"""Where and how the scripted expert grasps: geometry read from MuJoCo.

    geom_box(model, data, geoms)   world-aligned box around geoms (the object's extent)
    long_axis(model, data, geoms)  the xy direction of an object's longer side, if any
    plan_grasp(...)                the yaw and the point along the object that keep the
                                   hand clear of its neighbours

A top-down grasp closes the fingers across the object's shorter horizontal side (boxes
such as the cream cheese) or in any direction (cans, bottles). The Panda hand is wide
along the fingers' axis (about 21 cm) and sits 2.5 cm above the fingertips, so a tall
neighbour a few centimetres away can stop the descent; among a few yaws (round objects)
or points along the long side (boxes), the plan keeps the one with the most clearance,
preferring the centre and the starting yaw.
"""

from __future__ import annotations

import numpy as np

HAND_HALF = np.array([0.035, 0.105])  # half extents across / along the fingers' axis (metres)
HAND_ABOVE_TIPS = 0.025  # the hand's bottom above the grip site
ENOUGH = 0.02  # clearance beyond which a grasp is not preferred for more of it
OPENING = 0.075  # round objects wider than this (the open fingers' span) are held by the rim
RIM_INSET = 0.012  # the rim grasp's fingertips' centre this far inside the outer edge


def geom_box(model, data, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-aligned (lo, hi) corners, float[3] each, around the geoms' bounding boxes."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in geoms:
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        rot = data.geom_xmat[g].reshape(3, 3)
        c = data.geom_xpos[g] + rot @ centre
        h = np.abs(rot) @ half
        lo, hi = np.minimum(lo, c - h), np.maximum(hi, c + h)
    return lo, hi


def long_axis(model, data, geoms: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The unit xy direction of the object's longer horizontal side and its half-length
    (None: about round). Read from its largest collision geom's two most horizontal axes.
    """
    half = model.geom_aabb[geoms, 3:]  # [G, 3], in the geoms' frames
    g = geoms[int(np.argmax(np.prod(half, axis=1)))]
    axes = data.geom_xmat[g].reshape(3, 3)  # columns: the geom's axes in the world
    size = model.geom_aabb[g, 3:]
    a, b = sorted(np.argsort(np.abs(axes[2]))[:2], key=lambda i: -size[i])
    if size[a] < 1.2 * size[b]:
        return None
    xy = axes[:2, a]
    return xy / np.linalg.norm(xy), float(size[a])


def yaw_matrix(angle: float) -> np.ndarray:
    """float[3, 3]: a turn by ``angle`` radians about the vertical."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _wrap(angle: float) -> float:
    """``angle`` in [-pi/2, pi/2): the fingers are symmetric under a half turn."""
    return float((angle + np.pi / 2) % np.pi - np.pi / 2)


def _clearance(centre: np.ndarray, along: np.ndarray, boxes: list) -> float:
    """Least xy distance from the hand's footprint (centre, fingers' axis ``along``) to
    the obstacles' boxes (``[(lo, hi), ...]``), sampled on a 5 x 11 grid of the footprint."""
    if not boxes:
        return np.inf
    across = np.array([-along[1], along[0]])
    u, v = np.meshgrid(np.linspace(-1, 1, 5), np.linspace(-1, 1, 11))
    pts = centre + (u.ravel()[:, None] * HAND_HALF[0]) * across
    pts = pts + (v.ravel()[:, None] * HAND_HALF[1]) * along  # [55, 2]
    best = np.inf
    for lo, hi in boxes:
        gap = np.maximum(np.maximum(lo[:2] - pts, pts - hi[:2]), 0.0)  # [55, 2]
        best = min(best, float(np.min(np.linalg.norm(gap, axis=1))))
    return best


def _rim_grasp(centre: np.ndarray, radius: float, base: float, tall: list):
    """The rim point (of 8 around) whose grasp, fingers along the radius, has the most
    room, preferring small turns; returns (turn, offset)."""
    best, choice = -np.inf, (0.0, np.zeros(2))
    for angle in np.deg2rad(np.arange(0, 360, 45)):
        radial = np.array([np.cos(angle), np.sin(angle)])
        turn = _wrap(angle - base)
        along = np.array([np.cos(base + turn), np.sin(base + turn)])
        room = min(_clearance(centre + radius * radial, along, tall), ENOUGH)
        score = room - 0.005 * abs(turn)
        if score > best:
            best, choice = score, (turn, radius * radial)
    return choice


def is_rim_grasp(model, data, geoms: np.ndarray) -> bool:
    """Whether ``plan_grasp`` holds the object by its rim (round, wider than the open fingers)."""
    lo, hi = geom_box(model, data, geoms)
    return long_axis(model, data, geoms) is None and float(np.min(hi[:2] - lo[:2])) > OPENING


def plan_grasp(
    model, data, geoms: np.ndarray, obstacles: list, fingers: np.ndarray, grasp_z: float
) -> tuple[float, np.ndarray]:
    """The grasp's yaw (radians, about the vertical) and xy offset from the object's centre.

    Args:
      model, data: MuJoCo's model and data.
      geoms: the object's collision geoms.
      obstacles: the other objects' collision geoms, one array per object.
      fingers: the fingers' sliding axis now, xy unit vector.
      grasp_z: the grip site's height at the grasp.
    """
    lo, hi = geom_box(model, data, geoms)
    centre = (lo[:2] + hi[:2]) / 2
    boxes = [geom_box(model, data, g) for g in obstacles]
    tall = [(b_lo, b_hi) for b_lo, b_hi in boxes if b_hi[2] > grasp_z + HAND_ABOVE_TIPS - 0.01]
    side = long_axis(model, data, geoms)
    base = np.arctan2(fingers[1], fingers[0])
    width = float(np.min(hi[:2] - lo[:2]))
    if side is None and width > OPENING:  # a bowl: one finger in, one out, on the rim
        return _rim_grasp(centre, width / 2 - RIM_INSET, base, tall)
    if side is None:  # round: any yaw, at the centre
        options = [(_wrap(d), 0.0) for d in np.deg2rad([0, 30, -30, 60, -60, 90])]
        axis = np.zeros(2)
    else:  # a box: fingers across its short side, anywhere along its long one
        axis, half_long = side
        turn = _wrap(np.arctan2(axis[0], -axis[1]) - base)  # fingers along the short side
        reach = max(half_long - 0.012, 0.0)
        options = [(turn, s) for s in np.linspace(-reach, reach, 7)]
    best, choice = -np.inf, (0.0, np.zeros(2))
    for turn, s in options:
        along = np.array([np.cos(base + turn), np.sin(base + turn)])
        room = min(_clearance(centre + s * axis, along, tall), ENOUGH)
        score = room - 0.2 * abs(s) - 0.005 * abs(turn)
        if score > best:
            best, choice = score, (turn, s * axis)
    return choice
