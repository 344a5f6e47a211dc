"""The remote policy against real upstream servers: this project's (the kitchenette Octo, the
analytic policy), a stock-like one that draws fresh noise per request, a hung one and none."""

from __future__ import annotations

import time

import jax
import numpy as np
import pytest
from remote_utils import SeededRows, hung_upstream, upstream
from serving_utils import bounded, free_port

from byovla_jax.factory import create_policy
from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.policies.remote import KEY_PRESETS, RemotePolicy
from byovla_jax.probe import ProbeConfig, run_probe
from byovla_jax.serving.session import ServedPolicy
from byovla_jax.types import Region

PROMPT = "put the cup on the plate"


@pytest.fixture(scope="module")
def kitchenette():
    return create_policy("kitchenette").policy


def _frames(n: int, size: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (n, size, size, 3), dtype=np.uint8)


def test_a_seeded_upstream_gives_the_in_process_actions_with_shared_noise(kitchenette):
    served = ServedPolicy(kitchenette, "kitchenette", info={"dataset": "kitchenette"})
    with upstream(served) as up:
        remote = bounded(RemotePolicy, f"127.0.0.1:{up.port}", timeout=120)
        try:
            assert remote.seeded and remote.shared_noise and remote.dataset == "kitchenette"
            assert remote.image_size == (64, 64)
            images = _frames(3, 64)
            images[2] = images[0]
            key = jax.random.key(7)
            got = bounded(remote.sample_actions, key, images, PROMPT, 2)
            assert got.shape == (3, 2, 4, 7) and got.dtype == np.float32
            want = SeededRows(kitchenette).sample_actions(key, images, PROMPT, 2)
            np.testing.assert_allclose(got, want, atol=1e-5)
            # common random numbers: a repeated frame gets the same actions, samples differ
            np.testing.assert_allclose(got[2], got[0], atol=1e-5)
            assert not np.allclose(got[0, 0], got[0, 1])
            again = bounded(remote.sample_actions, key, images, PROMPT, 2)
            np.testing.assert_allclose(again, got, atol=1e-5)
        finally:
            remote.close()


def test_the_droid_preset_maps_the_frame_onto_the_servers_camera_key(kitchenette):
    droid = KEY_PRESETS["droid"]
    served = ServedPolicy(kitchenette, "kitchenette", image_key=droid.image)
    with upstream(served) as up:
        remote = bounded(RemotePolicy, f"ws://127.0.0.1:{up.port}", keys="droid", timeout=120)
        try:
            state = np.arange(7, dtype=np.float32)
            remote.observe_fields({"observation/joint_position": state})
            (obs,) = remote.requests(jax.random.key(0), _frames(1, 64), PROMPT, 1)
            assert obs["observation/exterior_image_1_left"].shape == (64, 64, 3)
            assert obs["observation/wrist_image_left"].shape == (224, 224, 3)
            assert obs["observation/gripper_position"].shape == (1,)
            np.testing.assert_array_equal(obs["observation/joint_position"], state)
            assert "observation/image" not in obs and obs["prompt"] == PROMPT
            got = bounded(remote.sample_actions, jax.random.key(0), _frames(1, 64), PROMPT, 1)
            assert got.shape == (1, 1, 4, 7)
        finally:
            remote.close()


# What openpi's example clients send, {key: shape} besides "prompt" (Physical-Intelligence/
# openpi at 15a9616: examples/libero/main.py, examples/droid/main.py).
OPENPI_CLIENTS = {
    "libero": {
        "observation/image": (224, 224, 3),
        "observation/wrist_image": (224, 224, 3),
        "observation/state": (8,),
    },
    "droid": {
        "observation/exterior_image_1_left": (224, 224, 3),
        "observation/wrist_image_left": (224, 224, 3),
        "observation/joint_position": (7,),
        "observation/gripper_position": (1,),
    },
}


@pytest.mark.parametrize("name", sorted(OPENPI_CLIENTS))
def test_the_presets_send_the_keys_of_openpis_example_clients(name):
    keys = KEY_PRESETS[name]
    assert keys.prompt == "prompt"
    sent = {keys.image: (224, 224, 3), **{k: v.shape for k, v in keys.zeros().items()}}
    assert sent == OPENPI_CLIENTS[name]
    cameras = [dtype for shape, dtype in keys.fill.values() if len(shape) == 3]
    assert cameras == ["uint8"]  # the wrist camera, as the clients send it


def test_no_server_is_a_clear_error_naming_it_within_a_bounded_time():
    port = free_port()
    t0 = time.monotonic()
    with pytest.raises(PolicyUnavailable, match=f"ws://127.0.0.1:{port} is unavailable"):
        bounded(create_policy, "remote", f"ws://127.0.0.1:{port}", retries=2, timeout=60)
    assert time.monotonic() - t0 < 10


def test_a_server_that_never_answers_times_out_instead_of_hanging():
    meta = {"server": "stuck", "episode": {"seed_key": "seed"}}
    with hung_upstream(meta) as port:
        remote = RemotePolicy(f"127.0.0.1:{port}", request_timeout=0.5, connections=2)
        try:
            t0 = time.monotonic()
            with pytest.raises(PolicyUnavailable, match="did not answer within 0.5 s"):
                bounded(remote.sample_actions, jax.random.key(0), _frames(2, 8), PROMPT, 2)
            assert time.monotonic() - t0 < 5
        finally:
            remote.close()


# ------------------------------------------------------------------ Eq. 1 and the noise floor

NOISY = {"box": "top_left", "statistic": "std", "gain": 0.1, "noise_std": 0.002}
TAU = 0.002  # metres


def _textured_frame_and_regions():
    image = _frames(1, 32, seed=3)[0]
    reacting = np.zeros((32, 32), bool)
    reacting[:16, :16] = True  # the analytic policy's box
    ignored = np.zeros((32, 32), bool)
    ignored[16:, 16:] = True  # a region the policy never looks at
    return image, [Region("cup", "object", reacting), Region("bowl", "object", ignored)]


@pytest.mark.parametrize("fresh_noise", [False, True], ids=["seeded", "fresh_noise"])
def test_the_probe_edits_what_the_policy_reacts_to_and_not_sampling_noise(fresh_noise):
    analytic = create_policy("analytic", **NOISY).policy
    image, regions = _textured_frame_and_regions()
    served = ServedPolicy(analytic, "analytic", fresh_noise=fresh_noise)
    with upstream(served) as up:
        remote = bounded(RemotePolicy, f"127.0.0.1:{up.port}", timeout=120)
        try:
            assert remote.shared_noise is not fresh_noise
            for seed in range(3):
                result = bounded(
                    run_probe, remote, jax.random.key(seed), image, regions, PROMPT, ProbeConfig()
                )
                reacting, ignored = result.deltas
                # not edited: after the floor, |Delta| is 0.3 mm on average (std 0.25, at
                # most 1.4 mm over 150 probes of a fresh-noise server, K = 5)
                assert reacting >= 5 * TAU and abs(ignored) < TAU, result
                if fresh_noise:  # the floor is far above tau: without it "bowl" is edited
                    assert result.noise_floor > 1.5 * TAU
                    assert result.batch_rows == 1 + len(regions) + 2
                else:
                    assert result.noise_floor == 0.0 and abs(ignored) < 1e-6
        finally:
            remote.close()


def test_without_the_floor_sampling_noise_alone_would_edit_the_ignored_region():
    """The case the floor is for: a fresh-noise server taken at its word (seeds=True)."""
    analytic = create_policy("analytic", **NOISY).policy
    image, regions = _textured_frame_and_regions()
    with upstream(ServedPolicy(analytic, "analytic", fresh_noise=True)) as up:
        remote = bounded(RemotePolicy, f"127.0.0.1:{up.port}", seeds=True, timeout=120)
        try:
            result = bounded(run_probe, remote, jax.random.key(0), image, regions, PROMPT)
            assert result.noise_floor == 0.0 and result.deltas[1] > TAU
        finally:
            remote.close()
