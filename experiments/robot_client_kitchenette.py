r"""The kitchenette as a robot, driven through openpi-client against a running policy server.

    python experiments/serve_policy.py --policy=kitchenette --byovla --port=8000 &
    python experiments/robot_client_kitchenette.py --host=127.0.0.1 --port=8000 \
        --seed=0 --task=0 --condition=objects [--retry_s=120] [--control_hz=0] \
        [--compare_in_process]

Each step renders the camera image, adds the simulator oracle's task-irrelevant regions
(names, kinds, masks) and sends ``{"observation/image", "prompt", "regions"}`` with
``openpi_client.websocket_client_policy.WebsocketClientPolicy.infer``; the first observation
carries ``episode_start: True`` and the seed. The returned chunk is executed open loop
(``--control_hz``: at a real robot's pace), and each call prints one line ``call t: ...``.

When the server answers that its policy is unavailable (a middlebox whose upstream is down:
"the policy is unavailable, the episode is kept"), the same observation is sent again after
0.5 s, doubling up to 5 s, for at most ``--retry_s`` seconds, one line per failure
(``byovla_jax.serving.retry``); then, or at any other error, the client stops with one line
``robot client: ...`` on stderr and exit status 1.
``--compare_in_process`` then runs the same episode with the policy, BYOVLA (settings read
from the server's metadata) and the oracle in this process and checks that every action is
identical. The last line printed is the outcome.
"""

from __future__ import annotations

import functools
import os
import time

import numpy as np
from absl import app, flags

from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.runs import cli
from byovla_jax.serving.retry import Retry, one_line

_HOST = flags.DEFINE_string("host", "127.0.0.1", "policy server host")
_PORT = flags.DEFINE_integer("port", 8000, "policy server port")
_API_KEY = flags.DEFINE_string("api_key", None, "API key (default: $BYOVLA_SERVER_API_KEY)")
_SEED = flags.DEFINE_integer("seed", 0, "seed of the scene and of the episode's policy keys")
_TASK = flags.DEFINE_integer("task", 0, "kitchenette task index")
_CONDITION = flags.DEFINE_enum("condition", "objects", kitchenette.CONDITIONS, "scene condition")
_MAX_STEPS = flags.DEFINE_integer("max_steps", 60, "environment steps before giving up")
_CONNECT_TIMEOUT = flags.DEFINE_float("connect_timeout", 60.0, "seconds to wait for the server")
_RETRY = flags.DEFINE_float(
    "retry_s", 120.0, "seconds to keep resending a step while the policy is unavailable (0: none)"
)
_CONTROL_HZ = flags.DEFINE_float(
    "control_hz", 0.0, "execute actions at this rate, as a real robot (0: as fast as possible)"
)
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


def announced(actor, say):
    """``actor`` that says one line per answered call (its chunk, the step it starts at and
    what BYOVLA edited)."""

    def act(t: int, robot: kitchenette.KitchenetteRobot):
        actions, report = actor(t, robot)
        edited = f"; BYOVLA edited {report['edited']}" if report and report.get("edited") else ""
        say(f"call {t}: {len(actions)} actions from step {robot.steps}{edited}")
        return actions, report

    return act


def remote_episode(client, robot: kitchenette.KitchenetteRobot, seed: int, retry: Retry):
    """The episode through ``client``; a policy unavailable past the retry budget or any
    other error stops the client with one line."""
    say = functools.partial(print, flush=True)
    actor = announced(kitchenette.remote_actor(client, seed, retry, say=say), say)
    try:
        return kitchenette.run_episode(robot, actor)
    except PolicyUnavailable as e:
        raise SystemExit(f"robot client: giving up at step {robot.steps}: {e}") from None
    except RuntimeError as e:  # openpi's client: the server's error text
        raise SystemExit(
            f"robot client: the server refused the call at step {robot.steps}: {one_line(e)}"
        ) from None
    except Exception as e:  # noqa: BLE001 - a closed connection, a bad reply: say it, stop
        raise SystemExit(
            f"robot client: stopped at step {robot.steps}: {type(e).__name__}: {one_line(e)}"
        ) from None


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    try:
        retry = Retry(total_s=_RETRY.value)
    except ValueError as e:
        raise app.UsageError(f"--retry_s: {e}") from None
    api_key = _API_KEY.value or os.environ.get("BYOVLA_SERVER_API_KEY")
    client = connect(_HOST.value, _PORT.value, api_key, _CONNECT_TIMEOUT.value)
    meta = client.get_server_metadata()
    print(f"server: {meta['policy']}; BYOVLA: {meta['byovla']}", flush=True)

    def robot(control_hz: float = 0.0):
        return kitchenette.KitchenetteRobot(
            _SEED.value,
            _TASK.value,
            _CONDITION.value,
            max_steps=_MAX_STEPS.value,
            control_hz=control_hz,
        )

    t0 = time.perf_counter()
    remote = remote_episode(client, robot(_CONTROL_HZ.value), _SEED.value, retry)
    seconds = time.perf_counter() - t0
    edited = sorted({n for r in remote.reports if r for n in r.get("edited", [])})
    print(f"{len(remote.actions)} policy calls in {seconds:.2f} s; BYOVLA edited: {edited}")
    if _COMPARE.value:
        compare_in_process(meta, robot, remote)
    print(remote.outcome())


def compare_in_process(meta, robot, remote) -> None:
    """Runs the episode in this process (policy, BYOVLA and oracle here) and stops the
    client if any action differs from the one over the network."""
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


if __name__ == "__main__":
    cli.run(main)
