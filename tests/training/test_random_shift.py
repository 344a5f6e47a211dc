"""The trainer's augmentation: each frame moved as a whole, by at most the pad, seeded."""

import jax
import numpy as np

from byovla_jax.training import loop


def test_each_frame_is_its_own_shifted_copy_within_the_pad():
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (16, 20, 24, 3), np.uint8)
    pad = 3
    out = np.asarray(loop.random_shift(jax.random.key(0), frames, pad))
    assert out.shape == frames.shape and out.dtype == np.uint8
    padded = np.pad(frames, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    offsets = set()
    for f, o in zip(padded, out, strict=True):
        found = [
            (dy, dx)
            for dy in range(2 * pad + 1)
            for dx in range(2 * pad + 1)
            if np.array_equal(f[dy : dy + 20, dx : dx + 24], o)
        ]
        assert found, "a shifted frame is not a crop of its padded original"
        offsets.add(found[0])
    assert len(offsets) > 4  # frames get different offsets
    again = np.asarray(loop.random_shift(jax.random.key(0), frames, pad))
    np.testing.assert_array_equal(out, again)
    other = np.asarray(loop.random_shift(jax.random.key(1), frames, pad))
    assert not np.array_equal(out, other)
