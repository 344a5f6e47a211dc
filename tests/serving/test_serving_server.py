"""The server against the real openpi-client (0.1.2) on 127.0.0.1.

Episodes are short (8 environment steps = 2 policy calls) and compared for equality only,
never for success, so the tests hold for any kitchenette checkpoint.
"""

from __future__ import annotations

import gc
import os
import pathlib
import signal
import socket
import subprocess
import sys
import threading
import weakref

import msgpack
import numpy as np
import pytest
import websockets
from conftest import MAX_FRAME_BYTES
from serving_utils import TIMEOUT, bounded, client, observation, raw_call, wait_for

from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.serving import policies, wire
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ServedPolicy

REPO = pathlib.Path(__file__).resolve().parents[2]
# openpi-client 0.1.2 calls websockets' connect() the pre-14 way (still supported).
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")
STEPS = 8


def remote_episode(port, seed, task, condition):
    c = client(port)
    try:
        robot = kitchenette.KitchenetteRobot(seed, task, condition, max_steps=STEPS)
        return kitchenette.run_episode(robot, kitchenette.remote_actor(c, seed))
    finally:
        c._ws.close()


def local_episode(served, seed, task, condition):
    robot = kitchenette.KitchenetteRobot(seed, task, condition, max_steps=STEPS)
    actor = kitchenette.in_process_actor(served.byovla, served.policy, seed)
    return kitchenette.run_episode(robot, actor)


def assert_same_episode(a, b):
    assert a.actions.shape == b.actions.shape
    np.testing.assert_array_equal(a.actions, b.actions)  # bit for bit
    assert (a.success, a.steps, a.measures) == (b.success, b.steps, b.measures)


def test_metadata_on_connect(server, byovla_served):
    c = client(server.port)
    meta = c.get_server_metadata()
    c._ws.close()
    assert meta["server"] == "byovla-jax" and meta["policy"]["name"] == "kitchenette"
    assert meta["image_keys"] == {
        "observation/image": {
            "shape": [64, 64, 3],
            "dtype": "uint8",
            "required": True,
            "note": "primary camera RGB; other sizes are resized by the policy",
        }
    }
    assert meta["prompt_key"] == "prompt"
    assert meta["action_shape"] == [4, 7] == list(byovla_served.action_shape)
    b = meta["byovla"]
    assert b["enabled"] and b["localizer"] == {"name": "client_regions", "options": {}}
    c = b["config"]
    assert c["selector"] == {"name": "probe", "options": {}}
    assert (c["tau_object"], c["tau_background"], c["probe"]["num_samples"]) == (0.002, 0.001, 2)
    assert c["object_editor"]["name"] == "opencv_telea" and b["regions_key"] == "regions"
    assert meta["episode"]["ctrl"] == ["episode_start", "episode_end"]
    assert meta["max_frame_bytes"] == MAX_FRAME_BYTES and meta["api_key_required"] is False
    assert meta["max_prompt_bytes"] == wire.MAX_PROMPT_BYTES
    assert meta["batching"] == {"max_batch": 8, "max_wait_ms": 5.0}


@pytest.mark.slow  # about 35 s on 2 CPU cores, most of it compiling the probe
def test_byovla_episode_over_the_socket_equals_in_process(server, byovla_served):
    remote = remote_episode(server.port, seed=1, task=0, condition="objects")
    local = local_episode(byovla_served, seed=1, task=0, condition="objects")
    assert_same_episode(remote, local)
    assert len(remote.actions) == STEPS // 4
    first = remote.reports[0]
    assert first["probed"] and first["regions"], "the first frame is probed on the oracle regions"
    assert not any(r["probed"] for r in remote.reports[1:])
    for r, lr in zip(remote.reports, local.reports, strict=True):
        got = [(x["name"], x["kind"], x["delta"], x["edited"]) for x in r["regions"]]
        assert got == [(x["name"], x["kind"], x["delta"], x["edited"]) for x in lr["regions"]]
        assert r["edited"] == [x["name"] for x in lr["regions"] if x["edited"]]


@pytest.mark.slow
def test_raw_policy_served_without_byovla_equals_in_process(byovla_served):
    served = ServedPolicy(byovla_served.policy, "kitchenette")  # the same Octo, unwrapped
    with PolicyServer(served, "127.0.0.1", 0).start() as srv:
        remote = remote_episode(srv.port, seed=2, task=1, condition="nominal")
    robot = kitchenette.KitchenetteRobot(2, 1, "nominal", max_steps=STEPS)
    local = kitchenette.run_episode(robot, kitchenette.in_process_actor(None, served.policy, 2))
    assert_same_episode(remote, local)
    assert remote.reports == [None, None]


@pytest.mark.slow
def test_two_concurrent_clients_match_their_runs_alone(server):
    episodes = [(3, 0, "objects"), (4, 1, "objects")]
    alone = [remote_episode(server.port, *e) for e in episodes]
    results, barrier = [None, None], threading.Barrier(2)

    def run(i):
        barrier.wait(TIMEOUT)
        results[i] = remote_episode(server.port, *episodes[i])

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(TIMEOUT)
    assert not any(t.is_alive() for t in threads) and None not in results
    for together, single in zip(results, alone, strict=True):
        assert_same_episode(together, single)
    assert not np.array_equal(alone[0].actions, alone[1].actions)


@pytest.mark.slow
def test_episode_starts_reset_byovla_the_same_way(server):
    """A fresh connection, the episode_start flag and the newer client's control message
    all start an episode the same way (VLM query and first-frame probe again)."""
    robot_obs = kitchenette.KitchenetteRobot(5, 0, "objects").observation()
    fresh = client(server.port)
    want = fresh.infer({**robot_obs, "seed": 5})
    assert want["episode"] == {"id": 0, "step": 0, "seed": 5, "new": True}
    assert want["byovla"]["probed"]
    again = fresh.infer(robot_obs)  # same episode: no probe, step 1
    assert again["episode"]["step"] == 1 and not again["byovla"]["probed"]

    flagged = fresh.infer({**robot_obs, "episode_start": True, "seed": 5})
    assert flagged["episode"] == {"id": 1, "step": 0, "seed": 5, "new": True}
    ack = fresh.infer({"__ctrl__": "episode_start", "__task__": "t", "__extra__": {"seed": 5}})
    assert ack == {
        "__ack__": "episode_start",
        "episode": {"id": 2, "seed": 5, "steps": 0, "task": "t"},
    }
    ctrl = fresh.infer(robot_obs)
    assert ctrl["episode"] == {"id": 2, "step": 0, "seed": 5, "new": False}
    for reply in (flagged, ctrl):
        np.testing.assert_array_equal(reply["actions"], want["actions"])
        assert reply["byovla"]["regions"] == want["byovla"]["regions"]
    end = fresh.infer({"__ctrl__": "episode_end", "__success__": True})
    assert end == {
        "__ack__": "episode_end",
        "episode": {"id": 2, "seed": 5, "steps": 1, "task": "t", "success": True},
    }
    assert fresh.infer({"__ctrl__": "prefill_trajectory"})["__ack__"] == "ignored"
    after_end = fresh.infer(robot_obs)  # the next observation starts an episode itself
    assert after_end["episode"]["new"] and after_end["episode"]["id"] == 3
    with pytest.raises(RuntimeError, match="differs from this episode's seed"):
        fresh.infer({**robot_obs, "seed": 9})
    fresh._ws.close()


def _bad_array():
    return {b"__ndarray__": True, b"data": b"\0" * 7, b"dtype": "|u1", b"shape": [64, 64, 3]}


BAD_REQUESTS = {
    # name: (observation dict sent through client.infer, or raw frame, expected text)
    "missing-image": ({"prompt": "x"}, "missing key 'observation/image'"),
    "missing-prompt": ({"observation/image": np.zeros((64, 64, 3), np.uint8)}, "'prompt'"),
    "float-image": (observation(**{"observation/image": np.zeros((64, 64, 3))}), "uint8"),
    "2d-image": (observation(**{"observation/image": np.zeros((64, 64), np.uint8)}), "[H, W, 3]"),
    "rgba-image": (observation(**{"observation/image": np.zeros((8, 8, 4), np.uint8)}), "3 (RGB)"),
    "list-image": (observation(**{"observation/image": [[1, 2, 3]]}), "numpy array"),
    "bytes-prompt-not-utf8": (observation(prompt=b"\xff\xfe"), "'prompt' is not valid UTF-8"),
    "str-prompt-not-utf8": (
        b"\x81\xa6prompt\xa2\xff\xfe",
        "string that is not valid UTF-8",
    ),
    "empty-prompt": (observation(prompt="  "), "'prompt' is empty"),
    "oversize": (
        observation(**{"observation/image": np.zeros((1024, 1024, 3), np.uint8)}),
        f"more than this server's limit of {MAX_FRAME_BYTES}",
    ),
    "not-msgpack": (b"\xc1\xc1 not msgpack", "not valid msgpack"),
    "text-frame": ("hello", "expected a binary msgpack frame"),
    "not-a-map": (msgpack.packb([1, 2, 3]), "expected a msgpack map"),
    "short-array": (msgpack.packb({"observation/image": _bad_array()}), "needs 12288 bytes"),
    "region-mask-shape": (
        observation(regions=[{"name": "cup", "kind": "object", "mask": np.ones((3, 3), bool)}]),
        "regions[0].mask must be an array [H, W] = [64, 64]",
    ),
    "region-kind": (
        observation(regions=[{"name": "cup", "kind": "thing", "mask": np.ones((64, 64), bool)}]),
        "regions[0].kind must be one of",
    ),
    "region-not-list": (observation(regions="cup"), "'regions' must be a list"),
    "seed-type": (observation(seed="zero"), "'seed' must be an int"),
    "seed-range": (observation(seed=-1), "'seed' must be in [0, 2147483648)"),
    "flag-type": (observation(episode_start="yes"), "'episode_start' must be a bool"),
    "ctrl-type": ({"__ctrl__": 3}, "'__ctrl__' must be a string"),
    "ctrl-long": ({"__ctrl__": "x" * 300}, "must be a string of at most 256 bytes"),
    "prompt-long": (
        observation(prompt="put the cup " * 400),
        f"'prompt' has 4800 bytes (UTF-8), more than this server's limit of "
        f"{wire.MAX_PROMPT_BYTES}",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD_REQUESTS))
def test_bad_input_gets_an_error_and_the_connection_keeps_working(server, case):
    request, message = BAD_REQUESTS[case]
    c = client(server.port)
    first = c.infer(observation())
    errors = server.stats()["errors"]
    if isinstance(request, dict):
        with pytest.raises(RuntimeError, match="Error in inference server") as err:
            c.infer(request)
        text = str(err.value)
    else:
        text = raw_call(c, request)
        assert isinstance(text, str), "errors come back as a text frame"
    assert "byovla-jax server: bad request: " in text and message in text, text
    assert server.stats()["errors"] == errors + 1
    after = c.infer(observation())  # same connection, same episode: the bad step did not count
    assert after["actions"].shape == (4, 7) and after["actions"].dtype == np.float32
    assert after["episode"] == {**first["episode"], "step": 1, "new": False}
    c._ws.close()


def test_internal_error_is_reported_and_the_server_keeps_serving(server, monkeypatch):
    before = set(server.sessions)
    c = client(server.port)
    c.infer(observation())
    (session,) = [server.sessions[sid] for sid in set(server.sessions) - before]
    monkeypatch.setattr(session.wrapper, "act", lambda *a, **k: 1 / 0)
    with pytest.raises(RuntimeError, match="internal error while answering .ZeroDivisionError"):
        c.infer(observation())
    monkeypatch.undo()
    assert c.infer(observation())["actions"].shape == (4, 7)
    c._ws.close()


CHILD = """
import sys, time
import numpy as np
from openpi_client import websocket_client_policy
c = websocket_client_policy.WebsocketClientPolicy("127.0.0.1", int(sys.argv[1]))
obs = {"observation/image": np.zeros((64, 64, 3), np.uint8), "prompt": "x", "regions": []}
c.infer({**obs, "episode_start": True, "seed": 3})
print("stepped", flush=True)
time.sleep(120)
"""


def test_killed_client_frees_its_state(server):
    before = set(server.sessions)
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(server.port)],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    try:
        assert bounded(child.stdout.readline, timeout=TIMEOUT).strip() == "stepped"
        (sid,) = set(server.sessions) - before
        session = weakref.ref(server.sessions[sid])
        assert session().episode is not None and session().steps == 1  # mid-episode
        child.send_signal(signal.SIGKILL)
        child.wait(30)
        wait_for(lambda: sid not in server.sessions, 30, "the session dropped")
        gc.collect()
        assert session() is None, "the session (episode state, BYOVLA wrapper) was freed"
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(30)
    assert bounded(client, server.port).infer(observation())["actions"].shape == (4, 7)


def test_slow_clients_do_not_stall_the_others(server):
    idle = client(server.port)  # connected, never sends
    half = socket.create_connection(("127.0.0.1", server.port), timeout=10)
    half.sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # a handshake that never ends
    lazy = client(server.port)
    lazy._ws.send(wire.pack(observation()))  # asks, then never reads the reply
    try:
        remote = bounded(remote_episode, server.port, 6, 0, "objects", timeout=TIMEOUT)
        assert len(remote.actions) == STEPS // 4
    finally:
        half.close()
        idle._ws.close()
        lazy._ws.close()


def test_wrong_api_key_is_refused_before_any_model_work(byovla_served):
    calls = []
    served = ServedPolicy(byovla_served.policy, "kitchenette")
    served.new_session = lambda: calls.append(1) or ServedPolicy.new_session(served)
    with PolicyServer(served, "127.0.0.1", 0, api_key="sesame").start() as srv:
        for key in ("wrong", None):
            with pytest.raises(websockets.exceptions.InvalidStatus) as err:
                client(srv.port, api_key=key)
            assert err.value.response.status_code == 401
            assert b"API key" in err.value.response.body
        assert srv.stats()["refused"] == 2 and srv.stats()["connections"] == 0 and not calls
        good = client(srv.port, api_key="sesame")
        assert good.get_server_metadata()["api_key_required"] is True
        assert good.infer(observation())["actions"].shape == (4, 7)
        good._ws.close()
    assert calls == [1]


def test_frame_over_the_hard_limit_closes_only_that_connection():
    served = policies.build_served("analytic")
    with PolicyServer(served, "127.0.0.1", 0, max_frame_bytes=20_000).start() as srv:
        c = client(srv.port)
        big = observation(**{"observation/image": np.zeros((100, 100, 3), np.uint8)})
        assert "more than this server's limit" in raw_call(c, wire.pack(big))  # 30 kB
        huge = observation(**{"observation/image": np.zeros((200, 200, 3), np.uint8)})
        with pytest.raises(websockets.ConnectionClosed) as err:
            raw_call(c, wire.pack(huge))  # 120 kB > 4 x 20 kB: not even read
        assert err.value.rcvd.code == 1009  # "message too big"
        wait_for(lambda: not srv.sessions, 30, "the session dropped")
        assert client(srv.port).infer(observation())["actions"].shape == (4, 7)
