"""BYOVLA in front of a policy server: this project's server hosting the kitchenette Octo (raw)
upstream, the middlebox (BYOVLA over the remote policy) in front, openpi-client as the robot."""

from __future__ import annotations

import time

import numpy as np
import pytest
from remote_utils import SeededRows, hung_upstream, upstream
from serving_utils import bounded, client

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.policies.remote import RemotePolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

# thresholds low enough that the kitchenette Octo has regions to edit in this scene
CONFIG = ByovlaConfig(tau_object=3e-4, tau_background=5e-4, probe=ProbeConfig(num_samples=2))
SPEC = ByovlaSpec(CONFIG)
SEED, STEPS = 4, 12  # 12 control steps: 3 chunks of 4


@pytest.fixture(scope="module")
def octo():
    return create_policy("kitchenette").policy


@pytest.fixture(scope="module")
def raw_upstream(octo):
    with upstream(ServedPolicy(octo, "kitchenette")) as up:
        yield up


def _middlebox(port: int, **remote_options) -> PolicyServer:
    remote = bounded(RemotePolicy, f"ws://127.0.0.1:{port}", timeout=120, **remote_options)
    served = ServedPolicy(remote, "remote", byovla=SPEC)
    return PolicyServer(served, "127.0.0.1", 0).start()


def _robot() -> kitchenette.KitchenetteRobot:
    return kitchenette.KitchenetteRobot(SEED, 0, "objects", max_steps=STEPS)


def test_an_episode_through_the_middlebox_equals_byovla_in_process(octo, raw_upstream):
    with _middlebox(raw_upstream.port) as box:
        robot_client = client(box.port, timeout=300)
        meta = robot_client.get_server_metadata()
        assert meta["policy"]["name"] == "remote" and meta["byovla"]["enabled"]
        assert meta["image_size"] == [64, 64] and meta["action_shape"] == [4, 7]
        remote = kitchenette.run_episode(_robot(), kitchenette.remote_actor(robot_client, SEED))
    local = kitchenette.run_episode(
        _robot(), kitchenette.in_process_actor(SPEC, SeededRows(octo), SEED)
    )
    assert remote.actions.shape == local.actions.shape == (3, 4, 7)
    np.testing.assert_allclose(remote.actions, local.actions, atol=1e-5)
    assert remote.reports[0]["probed"] and remote.reports[0]["edited"]
    for mine, theirs in zip(remote.reports, local.reports, strict=True):
        assert mine["edited"] == [r["name"] for r in theirs["regions"] if r["edited"]]


def _infer_until_answered(robot_client, obs, deadline_s: float = 120.0):
    """The robot's retry loop: resend the observation until the middlebox answers; the error
    texts seen on the way."""
    errors, deadline = [], time.monotonic() + deadline_s
    while True:
        try:
            return bounded(robot_client.infer, obs, timeout=300), errors
        except RuntimeError as e:
            errors.append(str(e))
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_the_upstream_dies_and_returns_mid_episode_and_nothing_is_lost(octo):
    served = ServedPolicy(octo, "kitchenette")
    up = PolicyServer(served, "127.0.0.1", 0).start()
    port = up.port
    with _middlebox(port, retries=1, backoff_s=0.05) as box:
        robot, other = client(box.port, timeout=300), client(box.port, timeout=300)
        actor = kitchenette.remote_actor(robot, SEED)
        bot = _robot()
        first, _ = actor(0, bot)
        bot.execute(first)
        other_first = other.infer(bot.observation())
        up.stop()  # the upstream dies mid-episode
        t0 = time.monotonic()
        with pytest.raises(RuntimeError, match="the policy is unavailable, the episode is kept"):
            bounded(robot.infer, bot.observation(), timeout=60)
        assert time.monotonic() - t0 < 10  # a clear error, fast, while the upstream is down
        assert box.stats()["open_sessions"] == 2  # the middlebox is up, both robots connected
        up = PolicyServer(served, "127.0.0.1", port).start()  # it comes back
        try:
            second, errors = _infer_until_answered(robot, bot.observation())
            assert second["episode"] == {"id": 0, "step": 1, "seed": SEED, "new": False}
            bot.execute(second["actions"])
            third, _ = _infer_until_answered(robot, bot.observation())
            other_second = other.infer(bot.observation())
        finally:
            up.stop()
    assert other_first["episode"]["step"] == 0 and other_second["episode"]["step"] == 1
    # nothing lost: the episode's actions are those of the same episode without the fault
    with upstream(served) as again, _middlebox(again.port) as box:
        calm = kitchenette.run_episode(_robot(), kitchenette.remote_actor(client(box.port), SEED))
    got = np.stack([first, second["actions"], third["actions"]])
    np.testing.assert_allclose(got, calm.actions, atol=1e-5)


def test_a_stuck_upstream_mid_episode_is_an_error_in_bounded_time_then_it_recovers(octo):
    served = ServedPolicy(octo, "kitchenette")
    up = PolicyServer(served, "127.0.0.1", 0).start()
    port = up.port
    with _middlebox(port, request_timeout=3.0) as box:
        robot = client(box.port, timeout=300)
        actor = kitchenette.remote_actor(robot, SEED)
        bot = _robot()
        bot.execute(actor(0, bot)[0])
        up.stop()
        with hung_upstream({"server": "stuck"}, port):  # accepts, never answers
            t0 = time.monotonic()
            with pytest.raises(RuntimeError, match="did not answer within 3.0 s"):
                bounded(robot.infer, bot.observation(), timeout=60)
            assert time.monotonic() - t0 < 10
        up = PolicyServer(served, "127.0.0.1", port).start()
        try:
            reply, _ = _infer_until_answered(robot, bot.observation())
        finally:
            up.stop()
        assert reply["episode"]["step"] == 1


def test_a_stuck_upstream_at_the_middleboxs_start_is_an_error_not_a_hang():
    meta = {"server": "stuck", "image_size": [32, 32], "episode": {"seed_key": "seed"}}
    with hung_upstream(meta) as port:
        # the middlebox's start sends one warm-up request: it must time out, not hang
        remote = RemotePolicy(f"127.0.0.1:{port}", request_timeout=0.5)
        t0 = time.monotonic()
        with pytest.raises(ConnectionError, match="did not answer within 0.5 s"):
            bounded(ServedPolicy, remote, "remote", byovla=SPEC, timeout=60)
        assert time.monotonic() - t0 < 5
        remote.close()
