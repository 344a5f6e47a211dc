"""The one batching layer (``byovla_jax.batched``): one probe driver, one row sampler.

* The single-frame probe is the driver's call of one frame, and runs the unvmapped program.
* Frames probed together equal each frame alone (to float rounding), and equal bit for bit
  the program the driver ran before it was the one driver (rebuilt here as a reference:
  ``_old_probe_deltas_frames``), the sweep's sharded batch included.
* ``sample_rows`` equals the old vmapped row program bit for bit, at the same padded batch,
  and reproduces the kitchenette's episode ``Actor`` and the removal analysis'
  counterfactual program exactly (the calls the kitchenette can switch to).
"""

from __future__ import annotations

import functools

import jax
import numpy as np
import pytest
from scene_utils import CountingPolicy, box_mask, scene_regions, textured_image

from byovla_jax import batched, padding, probe, xla
from byovla_jax.batched import merge_params, run_probe_batch, sample_rows, split_params
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.types import Region

POLICY = BoxStatisticPolicy("top_left", statistic="std", gain=0.5, noise_std=0.05)
CFG = ProbeConfig(num_samples=2)


@functools.partial(xla.jit, static_argnames=("fn", "config", "treedef", "is_stacked"))
def _old_probe_deltas_frames(
    fn, shared, stacked, keys, images, masks, is_object, *, config, treedef, is_stacked
):
    """The vmapped probe as ``batched.probe_deltas_frames`` was before the one driver."""

    def one(stacked_f, key, image, m, obj):
        params = merge_params(treedef, shared, stacked_f, is_stacked)
        return probe.probe_deltas(fn, params, key, image, m, obj, config=config)

    return jax.vmap(one)(stacked, keys, images, masks, is_object)


@functools.partial(xla.jit, static_argnames=("fn", "treedef", "is_stacked"))
def _old_sample_rows(fn, shared, stacked, keys, images, *, treedef, is_stacked):
    """The vmapped row sampler as ``batched._sample_rows`` was."""

    def one(stacked_b, key, image):
        params = merge_params(treedef, shared, stacked_b, is_stacked)
        return fn(params, key, image[None])[0]

    return jax.vmap(one)(stacked, keys, images)


def _old_masks(frames, order, config):
    """(images, masks, is_object) of the frames in ``order``, stacked as the old driver did."""
    rp = padding.bucket_size(max(len(r) for _, r in frames), config.buckets)
    h, w = frames[0][0].shape[:2]
    masks = np.zeros((len(order), rp, h, w), bool)
    is_object = np.zeros((len(order), rp), bool)
    for j, i in enumerate(order):
        regs = frames[i][1]
        masks[j, : len(regs)] = np.stack([r.mask for r in regs])
        is_object[j, : len(regs)] = [r.kind == "object" for r in regs]
    return np.stack([frames[i][0] for i in order]), masks, is_object


def _old_probe_batch(policy, keys, frames, texts, config):
    """f32[F, Rp]: the old vmapped probe of ``frames`` [(image, regions)], the frame count
    padded to ``config.buckets``."""
    n = len(frames)
    order = padding.pad_order(n, padding.bucket_size(n, config.buckets))
    samplers = [policy.pure_sampler(t, config.samples_per_row) for t in texts]
    treedef, shared, stacked, is_stacked = split_params([samplers[i].params for i in order])
    inputs = jax.device_put(_old_masks(frames, order, config))
    out = _old_probe_deltas_frames(
        samplers[0].fn,
        shared,
        stacked,
        jax.numpy.stack([keys[i] for i in order]),
        *inputs,
        config=config,
        treedef=treedef,
        is_stacked=is_stacked,
    )
    return np.asarray(jax.device_get(out), np.float32)


def _frames(counts, shape=(29, 35)):
    """(image, regions) per count: textured frames with ``count`` box regions each."""
    out = []
    for s, c in enumerate(counts):
        regions = [
            Region(f"r{i}", "object" if i % 2 else "background", box_mask(i, i + 4, 2, 12, shape))
            for i in range(c)
        ]
        out.append((textured_image(s, shape), regions))
    return out


# ----------------------------------------------------------------------------- the probe


@pytest.mark.parametrize("host", [False, True])
@pytest.mark.parametrize("group", [False, True])
def test_the_single_frame_probe_is_the_drivers_one_frame_call(host, group):
    policy = CountingPolicy(POLICY, host=True) if host else POLICY
    config = ProbeConfig(num_samples=2, group=group)
    image, regions = textured_image(3), scene_regions()
    key = jax.random.key(5)
    alone = probe.run_probe(policy, key, image, regions, "a", config)
    (driver,) = run_probe_batch(policy, [key], [image], [regions], ["a"], config)
    np.testing.assert_array_equal(driver.deltas, alone.deltas)
    assert driver.group_deltas == alone.group_deltas and bool(alone.group_deltas) == group
    assert (driver.batch_rows, driver.padded_regions, driver.jitted) == (
        alone.batch_rows,
        alone.padded_regions,
        alone.jitted,
    )
    assert alone.jitted is not host


def test_one_frame_runs_the_unvmapped_probe_program():
    image, regions = textured_image(4), scene_regions()
    key = jax.random.key(2)
    got = probe.run_probe(POLICY, key, image, regions, "a", CFG).deltas
    s = POLICY.pure_sampler("a", CFG.samples_per_row)
    inputs = jax.device_put(probe.prepare_masks(image, regions, CFG))
    want = jax.device_get(probe.probe_deltas(s.fn, s.params, key, *inputs, config=CFG))
    np.testing.assert_array_equal(got, np.asarray(want, np.float32)[: len(regions)])


def test_frames_together_equal_each_frame_alone_and_the_old_program():
    frames = _frames([1, 4, 7])  # buckets 1, 4, 8: one bucket of 8 for the batch
    keys = [jax.random.key(s) for s in range(3)]
    texts = ["a", "b", "a"]
    got = run_probe_batch(POLICY, keys, [f for f, _ in frames], [r for _, r in frames], texts, CFG)
    old = _old_probe_batch(POLICY, keys, frames, texts, CFG)
    for f, ((image, regions), result) in enumerate(zip(frames, got, strict=True)):
        alone = probe.run_probe(POLICY, keys[f], image, regions, texts[f], CFG)
        np.testing.assert_allclose(result.deltas, alone.deltas, atol=1e-6, rtol=0)
        np.testing.assert_array_equal(result.deltas, old[f, : len(regions)])
        assert result.padded_regions == 8 and result.batch_rows == CFG.rows(8)


def test_frames_of_two_sizes_each_run_the_one_frame_program():
    small, big = _frames([2])[0], _frames([3], shape=(33, 41))[0]
    keys = [jax.random.key(0), jax.random.key(1)]
    got = run_probe_batch(POLICY, keys, [small[0], big[0]], [small[1], big[1]], ["a", "a"], CFG)
    for k, (image, regions), result in zip(keys, [small, big], got, strict=True):
        alone = probe.run_probe(POLICY, k, image, regions, "a", CFG)
        np.testing.assert_array_equal(result.deltas, alone.deltas)


def test_a_sampler_drawing_other_than_k_is_refused_once_for_every_driver():
    class Wrong(BoxStatisticPolicy):
        def pure_sampler(self, instruction, num_samples):
            return super().pure_sampler(instruction, num_samples + 1)

    image, regions = textured_image(0), scene_regions()
    key = jax.random.key(0)
    with pytest.raises(ValueError, match="draws 3 samples, asked for 2"):
        probe.run_probe(Wrong(), key, image, regions, "a", CFG)
    with pytest.raises(ValueError, match="draws 3 samples, asked for 2"):
        run_probe_batch(Wrong(), [key] * 2, [image] * 2, [regions] * 2, ["a"] * 2, CFG)
    with pytest.raises(ValueError, match="draws 2 samples, asked for 1"):
        sample_rows(Wrong(), [key] * 2, np.stack([image] * 2), ["a"] * 2, 1)


def test_one_call_needs_a_pure_sampler_for_every_row_and_one_program():
    a, b = POLICY.pure_sampler("a", 2), BoxStatisticPolicy("top_right").pure_sampler("a", 2)
    assert batched.one_call([a, a]) and batched.one_call([a])
    assert not batched.one_call([a, None]) and not batched.one_call([a, b])


# ----------------------------------------------------------------------------- the sweep


def test_the_sweeps_sharded_batch_equals_the_old_program():
    from byovla_jax.sweep.batching import BatchProber, Work, frame_key, local_mesh
    from byovla_jax.sweep.frames import Frame

    frames = _frames([2, 5, 3])
    work = [
        Work(Frame("d", e, 2 * e + 1, image, "ab"[e % 2]), regions)
        for e, (image, regions) in enumerate(frames)
    ]
    mesh = local_mesh()
    prober = BatchProber(POLICY, CFG, 7, mesh, batch_size=4)
    got = prober.deltas(work)
    # the old sweep step: 4 frames (the batch size), regions to the bucket of the largest
    order = [0, 1, 2, 2]
    samplers = [POLICY.pure_sampler(w.frame.instruction, 2) for w in work]
    treedef, shared, stacked, is_stacked = split_params([samplers[i].params for i in order])
    keys = jax.vmap(lambda e, s: frame_key(7, e, s))(
        jax.numpy.asarray([work[i].frame.episode for i in order]),
        jax.numpy.asarray([work[i].frame.step for i in order]),
    )
    put = functools.partial(jax.device_put, device=prober.items)
    old = _old_probe_deltas_frames(
        samplers[0].fn,
        jax.device_put(shared, prober.replicated),
        tuple(put(x) for x in stacked),
        put(keys),
        *(put(x) for x in _old_masks(frames, order, CFG)),
        config=CFG,
        treedef=treedef,
        is_stacked=is_stacked,
    )
    old = np.asarray(jax.device_get(old), np.float32)
    for f, (d, (_, regions)) in enumerate(zip(got, frames, strict=True)):
        np.testing.assert_array_equal(d, old[f, : len(regions)])


# ----------------------------------------------------------------------------- the rows


@pytest.mark.parametrize("rule", [padding.DEFAULT_BUCKETS, padding.power_of_two, None])
def test_sample_rows_equals_the_old_row_program_at_the_same_padded_batch(rule):
    images = np.stack([textured_image(s) for s in range(3)])
    keys = [jax.random.key(s) for s in range(3)]
    texts = ["a", "b", "a"]
    got = sample_rows(POLICY, keys, images, texts, 2, rule)
    order = padding.pad_order(3, padding.as_rule(rule)(3))
    samplers = [POLICY.pure_sampler(t, 2) for t in texts]
    treedef, shared, stacked, is_stacked = split_params([samplers[i].params for i in order])
    want = _old_sample_rows(
        samplers[0].fn,
        shared,
        stacked,
        jax.numpy.stack([keys[i] for i in order]),
        jax.device_put(images[order]),
        treedef=treedef,
        is_stacked=is_stacked,
    )
    np.testing.assert_array_equal(got, np.asarray(jax.device_get(want))[:3])
    for b in range(3):  # and each row is its own call, to float rounding
        alone = np.asarray(POLICY.sample_actions(keys[b], images[b][None], texts[b], 2))[0]
        np.testing.assert_allclose(got[b], alone, atol=1e-6, rtol=0)


def test_one_row_goes_through_sample_actions_unless_vmapped():
    counting = CountingPolicy(POLICY, host=True)
    image = textured_image(1)[None]
    key = jax.random.key(3)
    sample_rows(counting, [key], image, ["a"], 2)
    assert counting.batches == [1]  # the policy's own call
    got = sample_rows(POLICY, [key], image, ["a"], 2, vmap_single=True)
    s = POLICY.pure_sampler("a", 2)
    treedef, shared, stacked, is_stacked = split_params([s.params])
    want = _old_sample_rows(
        s.fn,
        shared,
        stacked,
        jax.numpy.stack([key]),
        jax.device_put(image),
        treedef=treedef,
        is_stacked=is_stacked,
    )
    np.testing.assert_array_equal(got, np.asarray(jax.device_get(want)))


def _old_actor(policy, instruction, keys, images):
    """The kitchenette episodes' former private actor, rebuilt here as the reference: one
    instruction's sampler vmapped over (key, image) rows, params shared, no padding."""
    sampler = policy.pure_sampler(instruction, 1)

    def one(params, key, image):
        return sampler.fn(params, key, image[None])[0, 0]

    program = xla.jit(jax.vmap(one, in_axes=(None, 0, 0)))
    return np.asarray(program(sampler.params, keys, jax.numpy.asarray(images)))  # [B, T, A]


def _actor_check(policy, instruction, images, keys):
    """``sample_rows`` as the closed loop calls it (no padding, one row vmapped too, keys a
    key array) reproduces the former actor exactly."""
    want = _old_actor(policy, instruction, keys, images)
    got = sample_rows(policy, keys, images, [instruction] * len(images), 1, None, vmap_single=True)
    np.testing.assert_array_equal(got[:, 0], want)


@pytest.mark.parametrize("b", [1, 3])
def test_sample_rows_reproduces_the_episode_actor(b):
    images = np.stack([textured_image(s) for s in range(b)])
    keys = jax.vmap(jax.random.key)(np.arange(b, dtype=np.uint32))
    _actor_check(POLICY, "a", images, keys)


@functools.partial(xla.jit, static_argnames=("fn", "config"))
def _old_removal_deltas(fn, params, key, images, config):
    _, k_policy = probe.probe_keys(key)
    actions = probe.trim_horizon(fn(params, k_policy, images), config)
    return probe.deltas_from_actions(actions, jax.numpy.asarray(config.weights, "float32"))


@functools.partial(xla.jit, static_argnames=("fn", "config", "treedef", "is_stacked"))
def _old_removal_frames(fn, shared, stacked, keys, images, *, config, treedef, is_stacked):
    def one(stacked_f, key, rows):
        params = merge_params(treedef, shared, stacked_f, is_stacked)
        return _old_removal_deltas(fn, params, key, rows, config)

    return jax.vmap(one)(stacked, keys, images)


def _old_removal_program(policy, keys, rows, texts, config):
    """The removal analysis' former private program, rebuilt here as the reference: per
    frame, K samples of its rows with the probe's policy key, Eq. 1 against row 0, vmapped
    over the frames with their own params (``frame_params``)."""
    batch = batched.frame_params(policy, keys, texts, config.num_samples, config.buckets)
    out = _old_removal_frames(
        batch.fn,
        batch.shared,
        batch.stacked,
        batch.keys,
        jax.device_put(rows[batch.order]),
        config=config,
        treedef=batch.treedef,
        is_stacked=batch.is_stacked,
    )
    return np.asarray(jax.device_get(out))[: len(keys)]


def _removal_check(policy, keys, rows, texts, config):
    """``rows_deltas_batch`` reproduces the removal analysis' former counterfactual program."""
    want = _old_removal_program(policy, keys, rows, texts, config)
    got = batched.rows_deltas_batch(policy, keys, rows, texts, config)
    np.testing.assert_array_equal(got, want)
    assert got.shape == (len(keys), rows.shape[1] - 1)


def test_rows_deltas_batch_reproduces_the_removal_program():
    rows = np.stack([np.stack([textured_image(3 * f + j) for j in range(4)]) for f in range(3)])
    keys = [jax.random.key(f) for f in range(3)]
    _removal_check(POLICY, keys, rows, ["a", "b", "a"], CFG)
    with pytest.raises(ValueError, match="one pure JAX sampler"):
        batched.rows_deltas_batch(CountingPolicy(POLICY, host=True), keys, rows, ["a"] * 3, CFG)


# ----------------------------------------------------------------------------- Octo


@pytest.fixture(scope="module")
def octo():
    from byovla_jax.factory import create_policy

    return create_policy("kitchenette").policy


@pytest.mark.slow
def test_octo_rows_reproduce_the_actor_and_the_removal_program(octo):
    from byovla_jax.kitchenette import catalogue as cat

    text = cat.INSTRUCTIONS[0]
    size = octo.image_size
    images = np.stack([textured_image(s, size) for s in range(3)])
    keys = jax.vmap(jax.random.key)(np.arange(3, dtype=np.uint32))
    _actor_check(octo, text, images, keys)
    _actor_check(octo, text, images[:1], keys[:1])
    rows = np.stack([images, images[::-1]])  # two frames of three rows
    _removal_check(octo, [keys[0], keys[1]], rows, [text, cat.INSTRUCTIONS[1]], CFG)


@pytest.mark.slow
def test_octo_probe_batch_equals_the_old_program(octo):
    from byovla_jax.kitchenette import catalogue as cat

    frames = _frames([2, 3], shape=octo.image_size)
    keys = [jax.random.key(4), jax.random.key(5)]
    texts = [cat.INSTRUCTIONS[0], cat.INSTRUCTIONS[1]]
    got = run_probe_batch(octo, keys, [f for f, _ in frames], [r for _, r in frames], texts, CFG)
    old = _old_probe_batch(octo, keys, frames, texts, CFG)
    for f, (result, (_, regions)) in enumerate(zip(got, frames, strict=True)):
        np.testing.assert_array_equal(result.deltas, old[f, : len(regions)])
