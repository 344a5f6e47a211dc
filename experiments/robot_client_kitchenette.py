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

from absl import app, flags

from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.runs import cli
from byovla_jax.serving import robot as robots

_SEED = flags.DEFINE_integer("seed", 0, "seed of the scene and of the episode's policy keys")
_TASK = flags.DEFINE_integer("task", 0, "kitchenette task index")
_CONDITION = flags.DEFINE_enum("condition", "objects", kitchenette.CONDITIONS, "scene condition")
_MAX_STEPS = flags.DEFINE_integer("max_steps", 60, "environment steps before giving up")
_CLIENT = robots.define_client_flags()  # host, port, retry_s, control_hz, ...


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_CLIENT.platform.value)

    def robot(control_hz: float = 0.0):
        return kitchenette.KitchenetteRobot(
            _SEED.value,
            _TASK.value,
            _CONDITION.value,
            max_steps=_MAX_STEPS.value,
            control_hz=control_hz,
        )

    try:
        robots.run_client_flags(robot, "kitchenette", _CLIENT, _SEED.value)
    except ValueError as e:
        raise app.UsageError(str(e)) from None


if __name__ == "__main__":
    cli.run(main)
