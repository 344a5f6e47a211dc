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

import time

from absl import app, flags

from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.runs import cli
from byovla_jax.serving import robot as robots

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


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    try:
        client, meta, retry = robots.open_client(
            _HOST.value, _PORT.value, _API_KEY.value, _CONNECT_TIMEOUT.value, _RETRY.value
        )
    except ValueError as e:
        raise app.UsageError(str(e)) from None

    def robot(control_hz: float = 0.0):
        return kitchenette.KitchenetteRobot(
            _SEED.value,
            _TASK.value,
            _CONDITION.value,
            max_steps=_MAX_STEPS.value,
            control_hz=control_hz,
        )

    t0 = time.perf_counter()
    remote = robots.client_episode(client, robot(_CONTROL_HZ.value), _SEED.value, retry)
    seconds = time.perf_counter() - t0
    calls = len(remote.actions)
    print(f"{calls} policy calls in {seconds:.2f} s; BYOVLA edited: {remote.edited()}")
    if _COMPARE.value:
        try:
            robots.compare_in_process(meta, "kitchenette", robot, remote, _SEED.value)
        except ValueError as e:
            raise app.UsageError(f"--compare_in_process: {e}") from None
    print(remote.outcome())


if __name__ == "__main__":
    cli.run(main)
