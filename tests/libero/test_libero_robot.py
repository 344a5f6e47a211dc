"""LIBERO as a robot behind a policy server: its observations, and one short episode through
a real ``serve_policy.py`` that equals the same episode run in process, action for action and
edit for edit.

The scenes come from LIBERO's placement sampler (``--scene_seed``), never from a split's
bundled states.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from tests.libero.conftest import needs_libero

pytestmark = [needs_libero]

REPO = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def robot():
    from byovla_jax.libero.robot import LiberoRobot
    from byovla_jax.libero.vector import Trial

    made = LiberoRobot(Trial("libero_object", 0, seed=3), max_steps=3)
    yield made
    made.close()


def test_the_robot_sends_frame_state_prompt_and_the_oracles_regions(robot):
    from byovla_jax.serving import wire

    obs = robot.observation()
    image = obs[wire.OBS_IMAGE]
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8
    assert obs["observation/state"].shape == (8,)
    assert obs[wire.PROMPT] == robot.instruction and "alphabet soup" in robot.instruction
    names = [r["name"] for r in obs[wire.REGIONS]]
    kinds = {r["kind"] for r in obs[wire.REGIONS]}
    assert kinds == {"object", "background"} and "floor" in names
    assert not any("alphabet_soup" in n or "basket" in n for n in names)  # the task's own
    for r in obs[wire.REGIONS]:
        assert r["mask"].shape == (128, 128) and r["mask"].any()


def test_the_robot_runs_chunks_to_its_step_limit_and_refuses_bad_ones(robot):
    with pytest.raises(ValueError, match=r"\[T, 7\]"):
        robot.execute(np.zeros((4, 6), np.float32))
    robot.execute(np.zeros((2, 7), np.float32))
    assert robot.steps == 2 and not robot.done
    robot.execute(np.zeros((4, 7), np.float32))
    assert robot.steps == 3 and robot.done  # stopped at max_steps, mid-chunk


@pytest.mark.slow  # a server and a client process, each loading JAX, the policy and LIBERO
def test_an_episode_through_the_server_equals_the_one_in_process(tmp_path):
    sys.path.insert(0, str(REPO / "tests" / "serving"))
    from serving_utils import free_port, start_server, stop

    port = free_port()
    # Thresholds 0: every region the oracle sends is edited, so the edits are compared too.
    byovla = (
        "--byovla",
        "--config.byovla.probe.num_samples=2",
        "--config.byovla.tau_object=0",
        "--config.byovla.tau_background=0",
    )
    server, log = start_server(tmp_path / "server.log", "--policy=libero", *byovla, port=port)
    try:
        env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
        flags = ["--task=1", "--scene_seed=4", "--max_steps=8", "--compare_in_process"]
        done = subprocess.run(
            [sys.executable, "experiments/robot_client_libero.py", f"--port={port}", *flags],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
        lines = done.stdout.strip().splitlines()
        calls = [line for line in lines if line.startswith("call ")]
        assert len(calls) == 2  # 8 steps, chunks of 4
        assert all("BYOVLA edited ['" in line for line in calls)
        compared = [line for line in lines if line.startswith("in-process: ")]
        assert compared and compared[0].endswith("identical actions: True; identical edits: True")
        assert lines[-1].startswith("outcome: success=False steps=8 calls=2")
    finally:
        stop(server)
        log.close()
