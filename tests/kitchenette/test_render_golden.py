"""The renderer draws what it drew when the benchmark was frozen, pixel for pixel.

``tests/fixtures/kitchenette/render_golden.npz`` holds 16 frames and label maps
(``render_states.golden_states``: every condition, at reset and with the gripper moved),
rendered before the renderer was rewritten for speed. A change that moves one pixel changes
the benchmark's episodes, so it fails here.
"""

import pathlib

import jax
import numpy as np

from byovla_jax.kitchenette import render
from tests.kitchenette.render_states import golden_states

FIXTURE = pathlib.Path(__file__).parents[1] / "fixtures" / "kitchenette" / "render_golden.npz"


def test_frames_match_the_frozen_renderer_pixel_for_pixel():
    golden = np.load(FIXTURE)
    states = golden_states()
    images, labels = map(
        np.asarray, jax.vmap(render.render_with_labels, in_axes=(0, None))(states, 64)
    )
    assert not np.array_equal(images[:8], images[8:])  # the later frames did move
    np.testing.assert_array_equal(labels, golden["labels"])
    np.testing.assert_array_equal(images, golden["images"])
