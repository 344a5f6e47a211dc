"""The renderer: masks agree with pixels, the gripper's state is visible, images vary."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, render

SIZE = 48  # odd-ish small size: shapes must not assume 64
render_jit = jax.jit(render.render_with_labels, static_argnames="size")


def scene_state(
    seed=0, task=0, distractors=("orange", "blue towel", "green cup", "donut", "grapes")
):
    return jax.jit(env.reset)(jax.random.key(seed), env.make_scene(task, distractors))


def test_labels_partition_the_image_and_match_masks():
    state = scene_state()
    img, lab = render_jit(state, size=SIZE)
    assert img.shape == (SIZE, SIZE, 3) and img.dtype == jnp.uint8
    m = np.asarray(render.masks(state, SIZE))
    assert m.shape == (render.NUM_LABELS, SIZE, SIZE)
    np.testing.assert_array_equal(m.sum(0), 1)  # exactly one label per pixel
    np.testing.assert_array_equal(np.argmax(m, 0), np.asarray(lab))
    names = render.label_names(state.scene)
    assert len(names) == render.NUM_LABELS
    visible = {names[i] for i in range(render.NUM_LABELS) if m[i].any()}
    for want in [
        "white tiled wall",
        "wooden counter",
        "sink",
        "stove",
        "carrot",
        "yellow plate",
        "orange",
        "blue towel",
        "green cup",
        "donut",
        "grapes",
        "robot gripper",
    ]:
        assert want in visible, want
    assert "pot" not in visible and "eggplant" not in visible  # absent slots draw nothing


@pytest.mark.parametrize("name", ["orange", "blue towel", "donut"])
def test_removing_an_object_changes_exactly_its_mask(name):
    state = scene_state(seed=1)
    slot = cat.OBJECT_NAMES.index(name)
    img, lab = map(np.asarray, render_jit(state, size=SIZE))
    gone = state._replace(present=state.present.at[slot].set(False))
    img2, lab2 = map(np.asarray, render_jit(gone, size=SIZE))
    mask = lab == cat.NUM_BACKGROUNDS + slot
    assert mask.sum() > 3
    changed = np.any(img != img2, axis=-1)
    assert changed[mask].mean() > 0.9  # its pixels show something else now
    assert not changed[~mask].any()  # nothing outside its mask moved
    assert not (lab2 == cat.NUM_BACKGROUNDS + slot).any()


def test_object_pixels_have_the_kind_colour():
    state = scene_state(seed=2)
    img, lab = map(np.asarray, render_jit(state, size=SIZE))
    px = lambda name: img[lab == cat.NUM_BACKGROUNDS + cat.OBJECT_NAMES.index(name)].mean(0)  # noqa: E731
    r, g, b = px("carrot")
    assert r > g > b  # orange
    r, g, b = px("blue towel")
    assert b > r and b > g
    r, g, b = px("green cup")
    assert g > r and g > b


def test_gripper_open_closed_and_height_are_visible():
    state = scene_state(seed=3)
    state = state._replace(gripper=jnp.array([0.1, 0.15, 0.06]))
    img_o, lab_o = map(np.asarray, render_jit(state, size=SIZE))
    closed = state._replace(gripper_open=jnp.bool_(False))
    img_c, lab_c = map(np.asarray, render_jit(closed, size=SIZE))
    g = cat.GRIPPER_LABEL
    # Fingers move inward: pixels change only near the gripper.
    changed = np.any(img_o != img_c, axis=-1)
    assert changed.any()
    rows, cols = np.nonzero((lab_o == g) | (lab_c == g))
    ch_r, ch_c = np.nonzero(changed)
    assert ch_r.min() >= rows.min() - 3 and ch_r.max() <= rows.max() + 6
    assert ch_c.min() >= cols.min() - 3 and ch_c.max() <= cols.max() + 3
    # Higher gripper: appears larger (closer to the camera).
    high = state._replace(gripper=jnp.array([0.1, 0.15, 0.16]))
    lab_h = np.asarray(render_jit(high, size=SIZE)[1])
    assert (lab_h == g).sum() > (lab_o == g).sum()


def test_lighting_jitter_and_background_variants_change_the_image():
    scene = env.make_scene(0)
    a = np.asarray(render_jit(jax.jit(env.reset)(jax.random.key(0), scene), size=SIZE)[0], float)
    b = np.asarray(render_jit(jax.jit(env.reset)(jax.random.key(1), scene), size=SIZE)[0], float)
    assert abs(a.mean() - b.mean()) > 1.0 or np.abs(a - b).mean() > 3.0
    assert a.std() > 20  # textured, not flat colour
    state = jax.jit(env.reset)(jax.random.key(0), scene)
    _, lab = map(np.asarray, render_jit(state, size=SIZE))
    yellow = state._replace(scene=state.scene._replace(wall_variant=jnp.int32(1)))
    y_img, _ = map(np.asarray, render_jit(yellow, size=SIZE))
    wall = lab == cat.WALL
    changed = np.any(np.asarray(render_jit(state, size=SIZE)[0]) != y_img, axis=-1)
    assert changed[wall].mean() > 0.9 and not changed[~wall].any()
    r, g, b = y_img[wall].mean(0)
    assert r > b + 40 and g > b + 30  # yellow
    assert render.label_names(yellow.scene)[cat.WALL] == "yellow tiles"


@pytest.mark.slow
def test_render_is_deterministic_and_vmappable():
    keys = jax.random.split(jax.random.key(4), 3)
    scenes = jax.vmap(lambda k: protocol.sample_scene(k, 1, "objects"))(keys)
    states = jax.jit(jax.vmap(env.reset))(keys, scenes)
    batched = np.asarray(jax.jit(jax.vmap(lambda s: render.render(s, SIZE)))(states))
    for i in range(3):
        one = np.asarray(render_jit(jax.tree.map(lambda x: x[i], states), size=SIZE)[0])  # noqa: B023
        np.testing.assert_array_equal(batched[i], one)


def test_project_matches_rendered_position():
    state = scene_state(seed=5, distractors=())
    lab = np.asarray(render_jit(state, size=SIZE)[1])
    rows, cols = np.nonzero(lab == cat.NUM_BACKGROUNDS + 2)  # yellow plate
    pos = np.asarray(state.obj_pos[2]).copy()
    pos[2] = cat.OBJECTS[2].height
    r, c = np.asarray(render.project(pos, SIZE))
    assert abs(r - rows.mean()) < 2.0 and abs(c - cols.mean()) < 2.0
