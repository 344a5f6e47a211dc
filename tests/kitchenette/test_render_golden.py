"""The renderer draws what it drew when the benchmark was frozen, pixel for pixel.

``tests/fixtures/kitchenette/render_golden.npz`` holds 16 frames and label maps
(``render_states.golden_states``: every condition, at reset and with the gripper moved),
rendered before the renderer was rewritten for speed. A change that moves one pixel changes
the benchmark's episodes, so it fails here.

The renderer visits only the shapes a scene has (2 objects in most conditions, 11-12 with
distractor objects); under ``vmap`` its loop runs as long as the fullest scene of the batch
needs. So the frames are checked in a batch of every condition, in a batch of the sparse
scenes alone and one at a time: each way must give the same pixels.
"""

import pathlib

import jax
import numpy as np
import pytest

from byovla_jax.kitchenette import render
from tests.kitchenette.render_states import golden_states

FIXTURE = pathlib.Path(__file__).parents[1] / "fixtures" / "kitchenette" / "render_golden.npz"


@pytest.fixture(scope="module")
def golden():
    return dict(np.load(FIXTURE)), golden_states()


def _render_batch(states):
    return map(np.asarray, jax.vmap(render.render_with_labels, in_axes=(0, None))(states, 64))


def test_frames_match_the_frozen_renderer_pixel_for_pixel(golden):
    want, states = golden
    images, labels = _render_batch(states)
    assert not np.array_equal(images[:8], images[8:])  # the later frames did move
    assert len(set(np.asarray(states.present).sum(1).tolist())) > 1  # sparse and full scenes
    np.testing.assert_array_equal(labels, want["labels"])
    np.testing.assert_array_equal(images, want["images"])


def test_sparse_scenes_alone_and_single_frames_draw_the_same_pixels(golden):
    want, states = golden
    counts = np.asarray(states.present).sum(1)
    sparse = np.flatnonzero(counts == counts.min())
    images, labels = _render_batch(jax.tree.map(lambda a: a[sparse], states))
    np.testing.assert_array_equal(images, want["images"][sparse])
    np.testing.assert_array_equal(labels, want["labels"][sparse])
    for b in (int(sparse[0]), int(np.argmax(counts))):
        image, label_map = render.render_with_labels(render.unbatch(states, b), 64)
        np.testing.assert_array_equal(np.asarray(image), want["images"][b])
        np.testing.assert_array_equal(np.asarray(label_map), want["labels"][b])
