r"""A LIBERO robot driven through openpi-client against a running policy server.

    python experiments/serve_policy.py --policy=libero --byovla --port=8000 &
    python experiments/robot_client_libero.py --port=8000 \
        --split=screening --condition=with_mug --trial=3 [--compare_in_process]
    python experiments/robot_client_libero.py --port=8000 --task=2 --scene_seed=7   # a
                                               # scene from LIBERO's placement sampler

Each policy call renders the agentview frame (``protocol.FRAME_SIZE`` px, upright), adds the
simulator oracle's task-irrelevant regions (names, kinds, masks) and the 8 proprio values,
and sends ``{"observation/image", "observation/state", "prompt", "regions"}`` with
``WebsocketClientPolicy.infer``, the way openpi's LIBERO example drives a server; the first
observation carries ``episode_start: True`` and the seed. The chunk it gets back is executed
open loop, and each call prints one line ``call t: ...``. A protocol trial
(``--split``/``--condition``/``--trial``) is the table's scene and instruction; ``--scene_seed``
draws a ``libero_object`` scene of task ``--task`` from the placement sampler instead.

A server whose policy is unavailable is retried for ``--retry_s`` seconds
(``serving.retry``); then, or at any other error, the client stops with one line
``robot client: ...`` and exit status 1. ``--compare_in_process`` runs the same episode
again with the policy, BYOVLA (settings from the server's metadata) and the oracle in this
process and checks that every action is identical. The last line printed is the outcome.
"""

from __future__ import annotations

from absl import app, flags

from byovla_jax.libero import protocol
from byovla_jax.libero.robot import LiberoRobot
from byovla_jax.libero.vector import Trial
from byovla_jax.runs import cli
from byovla_jax.serving import robot as robots

_SEED = flags.DEFINE_integer("seed", 0, "seed of the episode's policy keys")
_SPLIT = flags.DEFINE_enum("split", "screening", list(protocol.SPLIT_STATES), "protocol split")
_CONDITION = flags.DEFINE_enum("condition", "nominal", protocol.CONDITIONS, "protocol condition")
_TRIAL = flags.DEFINE_integer("trial", 0, "protocol trial (task trial % 10)")
_TASK = flags.DEFINE_integer("task", 0, "--scene_seed: the libero_object task")
_SCENE_SEED = flags.DEFINE_integer(
    "scene_seed", None, "draw the scene from LIBERO's placement sampler with this seed"
)
_MAX_STEPS = flags.DEFINE_integer("max_steps", None, "control steps (default: the horizon)")
_CLIENT = robots.define_client_flags()  # host, port, retry_s, control_hz, ...


def make_robot(control_hz: float = 0.0) -> LiberoRobot:
    """The flags' robot: a protocol trial, or a sampled scene of ``--task``."""
    options = dict(max_steps=_MAX_STEPS.value, control_hz=control_hz)
    if _SCENE_SEED.value is not None:
        if not 0 <= _TASK.value < protocol.NUM_TASKS:
            raise app.UsageError(f"--task must be in [0, {protocol.NUM_TASKS}), got {_TASK.value}")
        return LiberoRobot(Trial(protocol.SUITE, _TASK.value, seed=_SCENE_SEED.value), **options)
    try:
        return LiberoRobot.of_trial(_SPLIT.value, _CONDITION.value, _TRIAL.value, **options)
    except ValueError as e:
        raise app.UsageError(str(e)) from None


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_CLIENT.platform.value)
    try:
        robots.run_client_flags(make_robot, "libero", _CLIENT, _SEED.value)
    except ValueError as e:
        raise app.UsageError(str(e)) from None


if __name__ == "__main__":
    cli.run(main)
