"""Batching concurrent robots: ``step_batch`` equals each session alone, the worker gathers
the requests of open sessions (bounded), and 4 openpi clients get their solo actions.

Tolerance: a row of a vmapped policy call may be rounded by its place in the batch
(``byovla_jax.xla``); actions are compared to 1e-5 absolute and relative.
"""

from __future__ import annotations

import functools
import threading

import jax
import numpy as np
import pytest
from serving_utils import TIMEOUT, client, observation

from byovla_jax import xla
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.serving import batching as serving_batching
from byovla_jax.serving import wire
from byovla_jax.serving.batching import ModelWorker, step_batch
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy
from byovla_jax.types import Region

pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")
TOL = dict(rtol=1e-5, atol=1e-5)


class HistoryPolicy(BoxStatisticPolicy):
    """The analytic policy with a frame history, as Octo with ``window = 2`` has."""

    window = 2

    def observe(self, image) -> None:
        self.seen = getattr(self, "seen", 0) + 1


def _obs(i: int, prompt: str = "put the cup on the plate", **kw) -> wire.Observation:
    image = np.full((32, 32, 3), 20 * i, np.uint8)
    image[: 4 + i, : 3 + 2 * i] = 250  # the top-left box differs per robot
    return wire.Observation(image, prompt, None, **kw)


@pytest.fixture(scope="module")
def analytic():
    return ServedPolicy(BoxStatisticPolicy("top_left", statistic="std"), "analytic")


def _solo(served, seed: int, frames) -> list[np.ndarray]:
    s = served.new_session()
    return [s.step(_obs(i, episode_start=t == 0, seed=seed))["actions"] for t, i in frames]


def test_step_batch_equals_each_session_alone(analytic):
    frames = [[(0, 1), (1, 2)], [(0, 3), (1, 0)], [(0, 2), (1, 2)]]  # (t, image) per session
    alone = [_solo(analytic, 10 + b, f) for b, f in enumerate(frames)]
    sessions = [analytic.new_session() for _ in frames]
    together = [[] for _ in frames]
    for t in range(2):
        obs = [_obs(f[t][1], episode_start=t == 0, seed=10 + b) for b, f in enumerate(frames)]
        replies = step_batch(sessions, obs)
        for b, r in enumerate(replies):
            assert r["server_timing"]["batch_rows"] == 3 and r["episode"]["step"] == t
            together[b].append(r["actions"])
    for a, b in zip(alone, together, strict=True):
        np.testing.assert_allclose(np.stack(b), np.stack(a), **TOL)
    assert not np.allclose(alone[0][0], alone[1][0])  # the keys differ per robot


def test_one_robot_alone_gets_its_session_steps_actions(analytic):
    # A lone raw request runs the batched program with one row (its key made inside it).
    frames = [(0, 1), (1, 2), (2, 0)]
    want = _solo(analytic, 7, frames)
    s = analytic.new_session()
    for (t, i), a in zip(frames, want, strict=True):
        (reply,) = step_batch([s], [_obs(i, episode_start=t == 0, seed=7)])
        assert reply["server_timing"]["batch_rows"] == 1 and reply["episode"]["step"] == t
        np.testing.assert_allclose(reply["actions"], a, **TOL)


def test_a_batch_groups_by_prompt_and_fails_only_the_bad_request(analytic):
    sessions = [analytic.new_session() for _ in range(4)]
    for b, s in enumerate(sessions):
        s.step(_obs(b, seed=b))
    obs = [_obs(0, seed=0), _obs(1, "open the drawer"), _obs(2, seed=99), _obs(3)]
    replies = step_batch(sessions, obs)
    assert isinstance(replies[2], wire.ProtocolError) and "differs" in str(replies[2])
    assert [r["server_timing"]["batch_rows"] for r in (replies[0], replies[3])] == [2, 2]
    assert replies[1]["server_timing"]["batch_rows"] == 1  # alone with its prompt
    assert sessions[2].episode.step == 1 and sessions[3].episode.step == 2
    with pytest.raises(ValueError, match="one request per session"):
        step_batch([sessions[0], sessions[0]], obs[:2])


def test_sessions_with_a_frame_history_are_stepped_one_by_one(analytic):
    served = ServedPolicy(HistoryPolicy("top_left"), "history")
    assert analytic.batchable and not served.batchable
    sessions = [served.new_session() for _ in range(3)]
    replies = step_batch(sessions, [_obs(b, seed=b) for b in range(3)])
    assert [r["server_timing"]["batch_rows"] for r in replies] == [1, 1, 1]
    assert [s.policy.seen for s in sessions] == [1, 1, 1]  # each its own history
    wrapped = ServedPolicy(BoxStatisticPolicy("top_left"), "analytic", byovla=ByovlaSpec())
    assert not wrapped.new_session().batchable


def _regions(i: int) -> list[Region]:
    """A robot's regions: an object over its top-left box, the wall below (they differ)."""
    obj, wall = np.zeros((32, 32), bool), np.zeros((32, 32), bool)
    obj[: 4 + i, : 3 + 2 * i] = True
    wall[20:, :] = True
    return [Region("cup", "object", obj), Region("wall", "background", wall)]


def test_byovla_sessions_share_one_batched_step_and_get_their_solo_actions():
    """Three robots through BYOVLA (their own regions, two prompts): one batched step, and
    each robot's actions, edited frame and decisions are those it gets alone."""
    config = {
        "tau_object": 0.0,
        "tau_background": 0.0,
        "probe": {"num_samples": 2},
        "background_editor": {"name": "neutral_search", "options": {"max_rounds": 1}},
    }
    served = ServedPolicy(
        BoxStatisticPolicy("top_left", statistic="std"), "analytic", byovla=ByovlaSpec(config)
    )  # fmt: skip
    prompts = ["put the cup on the plate", "open the drawer", "put the cup on the plate"]

    def obs(b, t):
        return _obs(b, prompts[b], episode_start=t == 0, seed=3 + b, return_edited=True)

    def with_regions(o, b):
        return wire.Observation(o.image, o.prompt, _regions(b), o.episode_start, o.seed, True)

    alone, together = [], [served.new_session() for _ in prompts]
    for b in range(3):
        s = served.new_session()
        alone.append([s.step(with_regions(obs(b, t), b)) for t in range(2)])
    for t in range(2):
        replies = step_batch(together, [with_regions(obs(b, t), b) for b in range(3)])
        for b, r in enumerate(replies):
            want = alone[b][t]
            assert r["server_timing"]["batch_rows"] == 3 and r["episode"]["step"] == t
            np.testing.assert_allclose(r["actions"], want["actions"], **TOL)
            np.testing.assert_array_equal(r["edited_image"], want["edited_image"])
            assert r["byovla"]["edited"] == want["byovla"]["edited"] == ["cup", "wall"]
    assert not np.allclose(alone[0][0]["actions"], alone[2][0]["actions"])  # own keys


def test_worker_gathers_open_sessions_and_bounds_the_batch(analytic):
    worker = ModelWorker(max_batch=8, max_wait_ms=1000, open_sessions=lambda: 3)
    try:
        sessions = [analytic.new_session() for _ in range(3)]
        futures = [worker.step(s, _obs(b, seed=b)) for b, s in enumerate(sessions)]
        replies = [f.result(TIMEOUT) for f in futures]
        assert dict(worker.batches) == {3: 1}
        assert [r["server_timing"]["batch"] for r in replies] == [3, 3, 3]
    finally:
        worker.close()
    small = ModelWorker(max_batch=2, max_wait_ms=20, open_sessions=lambda: 3)
    try:
        futures = [small.step(s, _obs(b)) for b, s in enumerate(sessions)]
        assert all(f.result(TIMEOUT)["actions"].shape == (4, 7) for f in futures)
        assert dict(small.batches) == {2: 1, 1: 1}
    finally:
        small.close()
    with pytest.raises(RuntimeError, match="closed"):
        small.step(sessions[0], _obs(0))
    with pytest.raises(ValueError, match="max_batch"):
        ModelWorker(max_batch=0)


def test_one_session_alone_does_not_wait_for_the_batch(analytic):
    worker = ModelWorker(max_batch=8, max_wait_ms=1000, open_sessions=lambda: 1)
    try:
        session = analytic.new_session()
        for t in range(3):
            reply = worker.step(session, _obs(t)).result(TIMEOUT)
            # Queued until the worker took it, not until the 1000 ms deadline.
            assert reply["server_timing"]["queue_ms"] < 500
            assert reply["server_timing"]["batch"] == 1
    finally:
        worker.close()


@pytest.mark.slow  # compiles the kitchenette Octo for batches of 1, 2 and 4 rows
def test_four_concurrent_openpi_clients_get_their_solo_actions(byovla_served):
    served = ServedPolicy(byovla_served.policy, "kitchenette")  # the raw kitchenette Octo
    steps, n = 3, 4

    def run(port, b, barrier=None):
        c = client(port)
        try:
            out = []
            for t in range(steps):
                if barrier is not None:
                    barrier.wait(TIMEOUT)
                image = observation()["observation/image"].copy()
                image[: 8 * (b + 1), : 4 * (t + 1)] = 40 * b
                reply = c.infer(observation(**{"observation/image": image}, seed=7 + b))
                out.append((reply["actions"], reply["server_timing"]["batch_rows"]))
            return out
        finally:
            c._ws.close()

    with PolicyServer(served, "127.0.0.1", 0, max_wait_ms=500).start() as srv:
        alone = [run(srv.port, b) for b in range(n)]
        results, barrier = [None] * n, threading.Barrier(n)

        def worker(b):
            results[b] = run(srv.port, b, barrier)

        threads = [threading.Thread(target=worker, args=(b,), daemon=True) for b in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(TIMEOUT)
        assert not any(t.is_alive() for t in threads) and None not in results
        assert srv.stats()["batches"].get(n, 0) >= 1
    for b in range(n):
        assert [rows for _, rows in alone[b]] == [1] * steps
        assert max(rows for _, rows in results[b]) == n  # it was batched with the others
        for (solo, _), (together, _) in zip(alone[b], results[b], strict=True):
            np.testing.assert_allclose(together, solo, **TOL)
    assert not np.allclose(alone[0][0][0], alone[1][0][0])


@functools.cache
def _old_rows_sampler(fn):
    """The raw batch's program before ``batched.sample_rows`` served it (the keys made
    inside it from each row's seed and step), rebuilt as the reference."""

    def one(params, seed, step, image):
        key = jax.random.fold_in(jax.random.key(seed), step)
        return fn(params, key, image[None])[0, 0]

    return xla.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def _old_raw_rows(sessions, observations) -> np.ndarray:
    sampler = sessions[0].policy.pure_sampler(observations[0].prompt, 1)
    n = len(observations)
    order = [*range(n), *[n - 1] * ((1 << max(0, n - 1).bit_length()) - n)]
    seeds = np.asarray([sessions[i].episode.seed for i in order], np.uint32)
    steps = np.asarray([sessions[i].episode.step for i in order], np.uint32)
    images = np.stack([observations[i].image for i in order])
    out = _old_rows_sampler(sampler.fn)(sampler.params, *jax.device_put((seeds, steps, images)))
    return jax.device_get(out)[:n]


def _raw_rows_match_the_old_program(served, counts) -> None:
    for n in counts:  # 1 alone, 3 padded to 4
        sessions = [served.new_session() for _ in range(n)]
        obs = [_obs(i, episode_start=True, seed=20 + i) for i in range(n)]
        for s, o in zip(sessions, obs, strict=True):
            s.begin_step(o)
        got = serving_batching._sample_rows(sessions, obs)
        np.testing.assert_array_equal(got, _old_raw_rows(sessions, obs))


def test_the_raw_batch_computes_the_old_programs_actions_bit_for_bit(analytic):
    _raw_rows_match_the_old_program(analytic, (1, 3))


@pytest.mark.slow
def test_the_raw_octo_batch_computes_the_old_programs_actions_bit_for_bit():
    from byovla_jax.serving.policies import build_served

    _raw_rows_match_the_old_program(build_served("kitchenette"), (1, 3))
