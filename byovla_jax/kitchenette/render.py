"""Ray-cast renderer of the kitchenette: ``render(state) -> uint8[H, W, 3]`` and label maps.

One fixed pinhole camera looks down obliquely at the counter from the robot's side, as the
BridgeV2 "over the shoulder" camera does. Per pixel (all vectorised over the pixel grid):

1. The ray hits the counter plane z = 0, or the back wall y = y_wall first.
2. Every object (and each part of the gripper) is an extruded footprint (ellipse or box
   between a base and a top height). The ray's horizontal position is affine in its height,
   so its intersection with an extruded ellipse is one quadratic, with a box four linear
   bounds: exact hit heights, no sampling. The hit with the smallest ray parameter wins
   (z-buffer); its label makes the ground-truth masks, so masks and pixels cannot disagree.
3. Colour: per-kind albedo (parts, interiors, stripes), Lambert shading from a light whose
   azimuth is jittered per episode, the gripper's soft shadow straight below it (height is
   readable from the gripper-shadow gap and from perspective scale), world-anchored texture
   noise, per-episode brightness and tint, sensor noise per frame, vignetting, gamma to uint8.
"""

from __future__ import annotations

import functools
import operator
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int, UInt8

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env

# Shape aliases (L = NUM_LABELS).
Rays = Float[Array, "H W 3"]
Points3 = Float[Array, "... 3"]
Points2 = Float[Array, "... 2"]
Field = Float[Array, "..."]
ImageArray = UInt8[Array, "H W 3"]
LabelMap = Int[Array, "H W"]
LabelMasks = Bool[Array, "L H W"]


CAMERA_POS = np.array([0.0, -0.08, 0.60], np.float32)
CAMERA_LOOK_AT = np.array([0.0, 0.22, 0.0], np.float32)
CAMERA_VFOV_DEG = 46.0
DEFAULT_SIZE = 64
OPEN_TOP = np.zeros(cat.NUM_OBJECTS, bool)
OPEN_TOP[[cat.OBJECT_NAMES.index(n) for n in ("pot", "green cup", "white mug", "white bowl")]] = (
    True
)
FINGER_GAP_OPEN, FINGER_GAP_CLOSED = 0.056, 0.022
_EPS = 1e-6
NUM_PARTS = 4  # gripper: two fingers, palm, wrist
_INF = 1e9


def _camera_basis():  # (forward, right, up) unit vectors, tan of half the field of view
    fwd = CAMERA_LOOK_AT - CAMERA_POS
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, np.array([0.0, 0.0, 1.0]))
    right = right / np.linalg.norm(right)
    up = np.cross(right, fwd)
    half = np.tan(np.deg2rad(CAMERA_VFOV_DEG) / 2)
    return fwd, right, up, half


def camera_rays(size: int) -> Rays:
    """Unnormalised ray directions of the fixed camera (square image)."""
    fwd, right, up, half = _camera_basis()
    s = (np.arange(size) + 0.5) / size * 2 - 1  # pixel centres in [-1, 1]
    v, u = np.meshgrid(-s, s, indexing="ij")  # row 0 is the top of the image
    d = fwd[None, None] + half * (u[..., None] * right + v[..., None] * up)
    return jnp.asarray(d, jnp.float32)


def project(points: Points3, size: int) -> Points2:
    """World points -> (row, col) pixel coordinates (continuous) of the camera."""
    fwd, right, up, half = _camera_basis()
    rel = jnp.asarray(points) - CAMERA_POS
    z = rel @ fwd
    u = (rel @ right) / (z * half)
    v = (rel @ up) / (z * half)
    return jnp.stack([(1 - v) / 2 * size - 0.5, (u + 1) / 2 * size - 0.5], -1)


def _extruded_hit(p0, slope, centre, yaw, axes, z_lo, z_hi, is_box):
    """Highest height in [z_lo, z_hi] where the ray is inside an extruded footprint.

    The ray's horizontal position at height z is ``p0 + z * slope`` ([H, W, 2] each).
    Returns (hit bool[H,W], z_hit f32[H,W], local coords at the hit (qx, qy) f32[H,W] each).
    Every quantity is a separate [H, W] field (no trailing axis of 2: fast on a CPU).
    """
    c, s = jnp.cos(yaw), jnp.sin(yaw)

    def to_local(vx, vy):  # world -> local frame, scaled by the semi-axes
        return (c * vx + s * vy) / axes[0], (-s * vx + c * vy) / axes[1]

    q0x, q0y = to_local(p0[..., 0] - centre[0], p0[..., 1] - centre[1])
    q1x, q1y = to_local(slope[..., 0], slope[..., 1])
    # Ellipse: |q0 + z q1|^2 <= 1  <=>  a z^2 + 2 b z + g <= 0.
    a = q1x * q1x + q1y * q1y
    b = q0x * q1x + q0y * q1y
    g = (q0x * q0x + q0y * q0y) - 1.0
    disc = b * b - a * g
    sq = jnp.sqrt(jnp.maximum(disc, 0.0))
    safe_a = jnp.where(a > _EPS, a, 1.0)
    e_lo = jnp.where(a > _EPS, (-b - sq) / safe_a, jnp.where(g <= 0, -_INF, _INF))
    e_hi = jnp.where(a > _EPS, (-b + sq) / safe_a, jnp.where(g <= 0, _INF, -_INF))
    e_lo = jnp.where((a > _EPS) & (disc < 0), _INF, e_lo)
    # Box: |q0_i + z q1_i| <= 1 for both axes.
    (x_lo, x_hi), (y_lo, y_hi) = _slab(q0x, q1x), _slab(q0y, q1y)
    lo = jnp.maximum(jnp.where(is_box, jnp.maximum(x_lo, y_lo), e_lo), z_lo)
    hi = jnp.minimum(jnp.where(is_box, jnp.minimum(x_hi, y_hi), e_hi), z_hi)
    hit = lo <= hi
    z_hit = jnp.where(hit, hi, 0.0)
    return hit, z_hit, (q0x + z_hit * q1x, q0y + z_hit * q1y)


def _slab(q0, q1):
    """Heights (lo, hi) where ``|q0 + z q1| <= 1`` along one local axis."""
    moving = jnp.abs(q1) > _EPS
    safe_q1 = jnp.where(moving, q1, 1.0)
    r1 = (-1.0 - q0) / safe_q1
    r2 = (1.0 - q0) / safe_q1
    inside_const = jnp.abs(q0) <= 1.0
    lo = jnp.where(moving, jnp.minimum(r1, r2), jnp.where(inside_const, -_INF, _INF))
    hi = jnp.where(moving, jnp.maximum(r1, r2), jnp.where(inside_const, _INF, -_INF))
    return lo, hi


def _hash_noise(p: Points2, seed) -> Float[Array, ...]:
    """Cell noise in [-0.5, 0.5) anchored to 2-D coordinates (cells of 4 mm)."""
    cell = jnp.floor(p / 0.004)
    h = jnp.sin(cell[..., 0] * 12.9898 + cell[..., 1] * 78.233 + seed) * 43758.5453
    return h - jnp.floor(h) - 0.5


def _surface(variants, index, u, v, seed) -> Float[Array, "H W 3"]:
    """Albedo of a wall or counter look at surface coordinates (u, v) in metres.

    ``u`` runs along the surface (x), ``v`` up the wall (z) or into the room (y). Styles are
    the catalogue's: tiles and bricks (cells with grout lines), plain paint, vertical
    planks, stone (per-cell colour between the two colours), wood grain, marble veins.
    """
    tbl = lambda f: jnp.asarray([getattr(s, f) for s in variants], jnp.float32)[index]  # noqa: E731
    rgb, rgb2, scale = tbl("rgb"), tbl("rgb2"), tbl("scale")
    style = jnp.asarray([s.style for s in variants], jnp.int32)[index]
    row = jnp.floor(v / scale)
    brick = style == cat.BRICKS
    width = jnp.where(brick, 2.0 * scale, scale)
    cu = u / width + jnp.where(brick, 0.5 * row, 0.0)
    grout = (cu - jnp.floor(cu) < 0.07) | (v / scale - row < 0.09)
    cell_jit = 0.05 * _hash_noise(jnp.stack([jnp.floor(cu), row], -1) * 0.004, seed)
    tiles = jnp.where(grout[..., None], rgb2, rgb * (1 + cell_jit[..., None]))
    plank = u / scale
    seam = plank - jnp.floor(plank) < 0.05
    plank_jit = 0.06 * _hash_noise(jnp.stack([jnp.floor(plank), 0 * plank], -1) * 0.004, seed)
    planks = jnp.where(seam[..., None], rgb2, rgb * (1 + plank_jit[..., None]))
    cell = _hash_noise(jnp.stack([u, v], -1) * (0.004 / scale), seed) + 0.5  # [0, 1)
    stone = rgb + (rgb2 - rgb) * cell[..., None] ** 2
    grain = rgb * (1 + 0.06 * jnp.sin(v * 260.0 + 3.0 * jnp.sin(u * 40.0)))[..., None]
    vein = jnp.abs(jnp.sin(u * 35.0 + 4.0 * jnp.sin(v * 23.0) + 2.0 * jnp.sin(u * 9.0 + v * 7.0)))
    marble = rgb + (rgb2 - rgb) * jnp.clip(1.0 - vein / 0.12, 0.0, 1.0)[..., None]
    plain = jnp.broadcast_to(rgb, tiles.shape)
    return jnp.select(
        [(style == k) for k in (cat.TILES, cat.BRICKS, cat.PLAIN, cat.PLANKS, cat.STONE, cat.WOOD)],
        [tiles, tiles, plain, planks, stone, grain],
        marble,
    )


def _shapes(state: env.State):
    """Per-shape arrays for the objects plus the gripper's parts (fingers, palm, arm)."""
    kt = cat.kind_table()
    g = state.gripper
    gap = jnp.where(state.gripper_open, FINGER_GAP_OPEN, FINGER_GAP_CLOSED)
    top_clip = CAMERA_POS[2] - 0.03
    gripper_parts = [  # (centre xy, axes, z_lo, z_hi)
        (g[:2] + jnp.array([-gap / 2, 0.0]), jnp.array([0.006, 0.012]), g[2], g[2] + 0.05),
        (g[:2] + jnp.array([gap / 2, 0.0]), jnp.array([0.006, 0.012]), g[2], g[2] + 0.05),
        (g[:2], jnp.stack([gap / 2 + 0.012, jnp.float32(0.017)]), g[2] + 0.05, g[2] + 0.08),
        (
            g[:2] + jnp.array([0.0, 0.012]),
            jnp.array([0.014, 0.016]),
            g[2] + 0.08,
            jnp.minimum(g[2] + 0.16, top_clip),
        ),
    ]
    n = cat.NUM_OBJECTS
    centre = jnp.concatenate([state.obj_pos[:, :2], jnp.stack([p[0] for p in gripper_parts])])
    axes = jnp.concatenate([jnp.asarray(kt["axes"]), jnp.stack([p[1] for p in gripper_parts])])
    z_lo = jnp.concatenate([state.obj_pos[:, 2], jnp.stack([p[2] for p in gripper_parts])])
    z_hi = jnp.concatenate(
        [state.obj_pos[:, 2] + jnp.asarray(kt["height"]), jnp.stack([p[3] for p in gripper_parts])]
    )
    yaw = jnp.concatenate([state.obj_yaw, jnp.zeros(NUM_PARTS)])
    is_box = jnp.concatenate([jnp.asarray(kt["shape"]) == cat.BOX, jnp.ones(NUM_PARTS, bool)])
    present = jnp.concatenate([state.present, jnp.ones(NUM_PARTS, bool)])
    label = jnp.concatenate(
        [cat.NUM_BACKGROUNDS + jnp.arange(n), jnp.full(NUM_PARTS, cat.GRIPPER_LABEL)]
    )
    return centre, axes, z_lo, z_hi, yaw, is_box, present, label


def _background_hits(size: int):
    """Per pixel of the fixed camera: ray directions, where the ray meets the counter plane,
    and the background it shows (the wall when it passes the wall first)."""
    d = camera_rays(size)  # [H, W, 3]
    cam = jnp.asarray(CAMERA_POS)
    t_table = -cam[2] / d[..., 2]
    p_table = cam + t_table[..., None] * d
    y_wall = env.COUNTER_Y[1]
    t_wall = (y_wall - cam[1]) / jnp.where(d[..., 1] > _EPS, d[..., 1], _EPS)
    on_wall = (d[..., 1] > _EPS) & (p_table[..., 1] > y_wall)
    t_bg = jnp.where(on_wall, t_wall, t_table)
    return d, cam, p_table, on_wall, t_bg


def _background_albedo(state: env.State, p_bg: Points3, on_wall):
    """Label and albedo of the background (wall, counter, sink, stove) at its hit points."""
    x, y = p_bg[..., 0], p_bg[..., 1]
    sx0, sx1, sy0, sy1 = env.SINK_BOX
    tx0, tx1, ty0, ty1 = env.STOVE_BOX
    in_sink = (x > sx0) & (x < sx1) & (y > sy0) & (y < sy1)
    in_stove = (x > tx0) & (x < tx1) & (y > ty0) & (y < ty1)
    bg_label = jnp.where(
        on_wall, cat.WALL, jnp.where(in_sink, cat.SINK, jnp.where(in_stove, cat.STOVE, cat.COUNTER))
    )
    seed = state.light[5]
    wall_rgb = _surface(cat.WALL_VARIANTS, state.scene.wall_variant, x, p_bg[..., 2], seed)
    counter_rgb = _surface(cat.COUNTER_VARIANTS, state.scene.counter_variant, x, y, seed)
    counter_rgb = jnp.where((y < 0.0)[..., None], counter_rgb * 0.75, counter_rgb)  # front edge
    rim = (x < sx0 + 0.015) | (x > sx1 - 0.015) | (y < sy0 + 0.015) | (y > sy1 - 0.015)
    basin = 0.8 + 0.2 * jnp.clip((y - sy0) / (sy1 - sy0), 0, 1)
    drain = jnp.hypot(x - (sx0 + sx1) / 2, y - (sy0 + sy1) / 2) < 0.012
    sink_rgb = jnp.where(
        rim[..., None],
        jnp.array([0.72, 0.84, 0.90]),
        jnp.array([0.55, 0.70, 0.80]) * basin[..., None],
    )
    sink_rgb = jnp.where(drain[..., None], jnp.array([0.25, 0.27, 0.30]), sink_rgb)
    burner_d = jnp.stack([jnp.hypot(x - bx, y - by) for bx, by in env.STOVE_BURNERS], -1).min(-1)
    ring = (burner_d < 0.03) & ((burner_d > 0.022) | (burner_d < 0.01))
    stove_rgb = jnp.where(
        ring[..., None], jnp.array([0.45, 0.12, 0.08]), jnp.array([0.17, 0.17, 0.19])
    )
    bg_rgb = jnp.select(
        [(bg_label == k)[..., None] for k in range(cat.NUM_BACKGROUNDS)],
        [wall_rgb, counter_rgb, sink_rgb, stove_rgb],
    )
    return bg_label, bg_rgb


class _ShapeHits(NamedTuple):
    """The nearest shape (object or gripper part) along each pixel's ray, and its hit."""

    best: Int[Array, "H W"]  # shape index (objects, then the gripper's parts)
    t_best: Field  # ray parameter of its hit (_INF when no shape is hit)
    qx: Field  # local footprint coordinates of its hit
    qy: Field
    top: Bool[Array, "H W"]  # the hit is on its top face
    interior: Bool[Array, "H W"]  # ... inside an open top (the floor shows)


def _shape_hits(p0, slope, d, cam, shapes) -> _ShapeHits:
    """The nearest hit of the present shapes' extruded footprints (z-buffer): a loop over the
    present shapes alone, in index order, keeping the nearest (the first on a tie, as an argmin
    over all would). Most scenes show 2 of the catalogue's objects; under ``vmap`` the loop runs
    as long as the batch's fullest scene needs."""
    kt = cat.kind_table()
    centre, axes, z_lo, z_hi, yaw, is_box, present, _ = shapes
    hole = jnp.concatenate([jnp.asarray(kt["hole_frac"]), jnp.zeros(NUM_PARTS)])
    inner = jnp.concatenate([jnp.asarray(kt["inner_frac"]), jnp.zeros(NUM_PARTS)])
    open_top = jnp.concatenate([jnp.asarray(OPEN_TOP), jnp.zeros(NUM_PARTS, bool)])
    order = jnp.argsort(~present, stable=True)  # present shapes first, in index order

    def one(i):  # shape i's ray parameter and local hit, per pixel
        hit, z_hit, (qx, qy) = _extruded_hit(
            p0, slope, centre[i], yaw[i], axes[i], z_lo[i], z_hi[i], is_box[i]
        )
        top = jnp.abs(z_hit - z_hi[i]) < 1e-6
        r_local = jnp.sqrt(qx * qx + qy * qy)
        in_hole = top & (r_local < hole[i])
        interior = top & open_top[i] & (r_local < inner[i])
        # An open top shows its floor: the hit moves down, so whatever stands inside is in front.
        z_eff = jnp.where(interior, z_lo[i] + 0.006, z_hit)
        t = jnp.where(hit & ~in_hole, (z_eff - cam[2]) / d[..., 2], _INF)
        return _ShapeHits(jnp.full(t.shape, i, jnp.int32), t, qx, qy, top, interior)

    def body(carry):
        k, near = carry
        cand = one(order[k])
        closer = cand.t_best < near.t_best
        return k + 1, jax.tree.map(lambda c, n: jnp.where(closer, c, n), cand, near)

    f = jnp.zeros(d.shape[:2])
    init = _ShapeHits(f.astype(jnp.int32), f + _INF, f, f, f > 0, f > 0)
    return jax.lax.while_loop(lambda c: c[0] < jnp.sum(present), body, (0, init))[1]


def _shape_albedo(hits: _ShapeHits, axes):
    """Albedo of the winning shape at its hit: parts, interiors, patterns, gripper grey."""
    kt = cat.kind_table()
    n_obj = cat.NUM_OBJECTS
    best, qx, qy = hits.best, hits.qx, hits.qy
    slot = jnp.minimum(best, n_obj - 1)
    is_gripper = best >= n_obj
    part = qx > jnp.asarray(kt["part_frac"])[slot]
    rgb = jnp.where(part[..., None], jnp.asarray(kt["rgb2"])[slot], jnp.asarray(kt["rgb"])[slot])
    inner_zone = hits.top & (jnp.hypot(qx, qy) < jnp.asarray(kt["inner_frac"])[slot])
    rgb = jnp.where(inner_zone[..., None], jnp.asarray(kt["rgb3"])[slot], rgb)
    ax_b = axes[best]
    freq = jnp.asarray(kt["pattern_freq"])[slot]
    pat = jnp.sin(freq * qx * ax_b[..., 0]) * jnp.sin(freq * qy * ax_b[..., 1])
    rgb = rgb * (1 + jnp.asarray(kt["pattern"])[slot] * pat)[..., None]
    finger = best < n_obj + 2
    grip_rgb = jnp.where(
        finger[..., None], jnp.array([0.30, 0.30, 0.32]), jnp.array([0.09, 0.09, 0.10])
    )
    return jnp.where(is_gripper[..., None], grip_rgb, rgb)


def _shape_normal(hits: _ShapeHits, axes, yaw, is_box):
    """Normal of the winning shape at its hit: up on top faces, radial (ellipse) or axis (box)
    on sides."""
    best, qx, qy = hits.best, hits.qx, hits.qy
    ax_b = axes[best]
    c, s = jnp.cos(yaw[best]), jnp.sin(yaw[best])
    box_b = is_box[best]
    nq = jnp.where(
        box_b[..., None],
        jnp.where(
            (jnp.abs(qx) > jnp.abs(qy))[..., None],
            jnp.stack([jnp.sign(qx), 0 * qx], -1),
            jnp.stack([0 * qy, jnp.sign(qy)], -1),
        ),
        jnp.stack([qx / ax_b[..., 0], qy / ax_b[..., 1]], -1),
    )
    nx = c * nq[..., 0] - s * nq[..., 1]
    ny = s * nq[..., 0] + c * nq[..., 1]
    side_n = jnp.stack([nx, ny, jnp.zeros_like(nx)], -1)
    side_n = side_n / jnp.maximum(jnp.linalg.norm(side_n, axis=-1, keepdims=True), _EPS)
    flat = (hits.top | hits.interior)[..., None]
    return jnp.where(flat, jnp.array([0.0, 0.0, 1.0]), side_n)


def _trace(state: env.State, size: int):
    """Per-pixel label, hit point, normal, albedo (before lighting)."""
    d, cam, p_table, on_wall, t_bg = _background_hits(size)
    slope = d[..., :2] / d[..., 2:3]  # horizontal move per unit height along the ray
    p0 = p_table[..., :2]
    p_bg = cam + t_bg[..., None] * d
    bg_label, bg_rgb = _background_albedo(state, p_bg, on_wall)
    bg_normal = jnp.where(
        on_wall[..., None], jnp.array([0.0, -1.0, 0.0]), jnp.array([0.0, 0.0, 1.0])
    )
    shapes = _shapes(state)
    _, axes, _, _, yaw, is_box, _, label = shapes
    hits = _shape_hits(p0, slope, d, cam, shapes)
    obj_wins = hits.t_best < t_bg
    label_map = jnp.where(obj_wins, label[hits.best], bg_label)
    rgb = _shape_albedo(hits, axes)
    rgb = jnp.where(hits.interior[..., None], rgb * 0.55, rgb)
    albedo = jnp.where(obj_wins[..., None], rgb, bg_rgb)
    normal = jnp.where(obj_wins[..., None], _shape_normal(hits, axes, yaw, is_box), bg_normal)
    t_fin = jnp.where(obj_wins, hits.t_best, t_bg)
    point = cam + t_fin[..., None] * d
    return label_map, point, normal, albedo


@functools.partial(jax.jit, static_argnames="size")
def render_with_labels(state: env.State, size: int = DEFAULT_SIZE):
    """(uint8[H, W, 3] image, int32[H, W] labels) of one state (``render_batch``: of a batch)."""
    label_map, point, normal, albedo = _trace(state, size)
    bright, tint, az, seed = state.light[0], state.light[1:4], state.light[4], state.light[5]
    light_dir = jnp.array([0.55 * jnp.sin(az), -0.45, 0.75])
    light_dir = light_dir / jnp.linalg.norm(light_dir)
    shade = 0.5 + 0.5 * jnp.maximum(jnp.sum(normal * light_dir, -1), 0.0)
    # Soft gripper shadow straight below the gripper, on anything lower than the fingers.
    g = state.gripper
    gap = jnp.where(state.gripper_open, FINGER_GAP_OPEN, FINGER_GAP_CLOSED)
    rx, ry = gap / 2 + 0.014, 0.022
    rr = jnp.hypot((point[..., 0] - g[0]) / rx, (point[..., 1] - g[1]) / ry)
    below = (point[..., 2] < g[2] - 0.003) & (label_map != cat.GRIPPER_LABEL)
    shadow = 1.0 - 0.45 * jnp.clip((1.25 - rr) / 0.5, 0.0, 1.0) * below
    tex = _hash_noise(point[..., :2] + point[..., 2:3] * 0.7, seed)
    rgb = albedo * (shade * shadow * (1 + 0.08 * tex))[..., None] * bright * tint
    # Vignetting and per-frame sensor noise.
    h = w = size
    yy, xx = jnp.meshgrid(jnp.linspace(-1, 1, h), jnp.linspace(-1, 1, w), indexing="ij")
    rgb = rgb * (1 - 0.12 * (xx**2 + yy**2))[..., None]
    noise = 0.012 * jax.random.normal(
        jax.random.fold_in(jax.random.wrap_key_data(state.noise_key), state.t), rgb.shape
    )
    rgb = jnp.clip(rgb + noise, 0.0, 1.0) ** (1 / 1.1)
    return jnp.round(rgb * 255).astype(jnp.uint8), label_map.astype(jnp.int32)


render_batch = jax.jit(jax.vmap(render_with_labels, in_axes=(0, None)), static_argnums=1)


def render(state: env.State, size: int = DEFAULT_SIZE) -> ImageArray:
    """The camera image of one state (uint8 RGB)."""
    return render_with_labels(state, size)[0]


def unbatch(states: env.State, index: int) -> env.State:
    """Row ``index`` of a batch of states (host or device arrays)."""
    return jax.tree.map(operator.itemgetter(index), states)


def labels(state: env.State, size: int = DEFAULT_SIZE) -> LabelMap:
    """Per-pixel label: 0..3 backgrounds, 4 + slot objects, ``GRIPPER_LABEL`` the gripper."""
    return render_with_labels(state, size)[1]


NUM_LABELS = cat.GRIPPER_LABEL + 1


def masks(state: env.State, size: int = DEFAULT_SIZE) -> LabelMasks:
    """Visible-pixel masks for every label (backgrounds, object slots, gripper)."""
    lab = labels(state, size)
    return lab[None] == jnp.arange(NUM_LABELS)[:, None, None]


def label_names(scene: env.Scene) -> tuple[str, ...]:
    """Names of the labels of ``masks`` for one (unbatched) scene."""
    return (
        cat.background_names(int(scene.wall_variant), int(scene.counter_variant))
        + cat.OBJECT_NAMES
        + ("robot gripper",)
    )
