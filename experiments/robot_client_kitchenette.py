r"""The kitchenette as a robot, driven through openpi-client against a running policy server.

    python experiments/serve_policy.py --policy=kitchenette --byovla --port=8000 &
    python experiments/robot_client_kitchenette.py --host=127.0.0.1 --port=8000 \
        --seed=0 --task=0 --condition=objects [--compare_in_process]

Each step renders the camera image, adds the simulator oracle's task-irrelevant regions
(names, kinds, masks) and sends ``{"observation/image", "prompt", "regions"}`` with
``openpi_client.websocket_client_policy.WebsocketClientPolicy.infer``; the first observation
carries ``episode_start: True`` and the seed. The returned chunk is executed open loop.
``--compare_in_process`` then runs the same episode with the policy, BYOVLA (settings read
from the server's metadata) and the oracle in this process and checks that every action is
identical. The last line printed is the outcome.
"""

from __future__ import annotations

import os
import time

import numpy as np
from absl import app, flags

from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.runs import cli

_HOST = flags.DEFINE_string("host", "127.0.0.1", "policy server host")
_PORT = flags.DEFINE_integer("port", 8000, "policy server port")
_API_KEY = flags.DEFINE_string("api_key", None, "API key (default: $BYOVLA_SERVER_API_KEY)")
_SEED = flags.DEFINE_integer("seed", 0, "seed of the scene and of the episode's policy keys")
_TASK = flags.DEFINE_integer("task", 0, "kitchenette task index")
_CONDITION = flags.DEFINE_enum("condition", "objects", kitchenette.CONDITIONS, "scene condition")
_MAX_STEPS = flags.DEFINE_integer("max_steps", 60, "environment steps before giving up")
_CONNECT_TIMEOUT = flags.DEFINE_float("connect_timeout", 60.0, "seconds to wait for the server")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_COMPARE = flags.DEFINE_bool(
    "compare_in_process", False, "also run the episode in this process and compare actions"
)


def connect(host: str, port: int, api_key: str | None, timeout: float):
    """openpi's client, retrying while the server is not up yet (the 0.1.2 client fails at once)."""
    from openpi_client import websocket_client_policy

    deadline = time.monotonic() + timeout
    while True:
        try:
            return websocket_client_policy.WebsocketClientPolicy(host, port, api_key=api_key)
        except (ConnectionRefusedError, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.5)


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    api_key = _API_KEY.value or os.environ.get("BYOVLA_SERVER_API_KEY")
    client = connect(_HOST.value, _PORT.value, api_key, _CONNECT_TIMEOUT.value)
    meta = client.get_server_metadata()
    print(f"server: {meta['policy']}; BYOVLA: {meta['byovla']}")

    def robot():
        return kitchenette.KitchenetteRobot(
            _SEED.value, _TASK.value, _CONDITION.value, max_steps=_MAX_STEPS.value
        )

    t0 = time.perf_counter()
    remote = kitchenette.run_episode(robot(), kitchenette.remote_actor(client, _SEED.value))
    seconds = time.perf_counter() - t0
    edited = sorted({n for r in remote.reports if r for n in r.get("edited", [])})
    print(f"{len(remote.actions)} policy calls in {seconds:.2f} s; BYOVLA edited: {edited}")
    if _COMPARE.value:
        from byovla_jax.factory import create_policy
        from byovla_jax.serving.session import spec_from_metadata

        if meta["policy"]["name"] != "kitchenette":
            raise app.UsageError("--compare_in_process needs a server of --policy=kitchenette")
        policy = create_policy("kitchenette", meta["policy"].get("checkpoint", "")).policy
        spec = spec_from_metadata(meta["byovla"])
        local = kitchenette.run_episode(
            robot(), kitchenette.in_process_actor(spec, policy, _SEED.value)
        )
        same = local.actions.shape == remote.actions.shape and np.array_equal(
            local.actions, remote.actions
        )
        print(f"in-process: {local.outcome()}; identical actions: {same}")
        if not same:
            raise SystemExit("the in-process episode differs from the one over the network")
    print(remote.outcome())


if __name__ == "__main__":
    cli.run(main)
