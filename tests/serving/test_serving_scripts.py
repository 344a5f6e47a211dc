"""The two scripts as a user runs them: serve_policy.py, then robot_client_kitchenette.py."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest
from serving_utils import REPO, free_port, start_server


def _serve(log_path: pathlib.Path, *flags: str, port: int):
    """``serve_policy.py --byovla`` (probe K = 2) with ``flags`` on 127.0.0.1:``port``, its
    output to ``log_path``; returns (the process, the open log) once it is healthy."""
    byovla = ("--byovla", "--config.byovla.probe.num_samples=2")
    return start_server(log_path, *flags, *byovla, port=port)


@pytest.mark.slow  # two processes load JAX and the policy: about a minute on 2 CPU cores
def test_serve_policy_and_robot_client_scripts(tmp_path):
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    server, log = _serve(tmp_path / "server.log", "--policy=kitchenette", port=port)
    try:
        robot = subprocess.run(
            [
                sys.executable,
                "experiments/robot_client_kitchenette.py",
                "--host=127.0.0.1",
                f"--port={port}",
                "--max_steps=4",
                "--condition=objects",
            ],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert robot.returncode == 0, robot.stderr[-3000:]
        last = robot.stdout.strip().splitlines()[-1]
        assert last.startswith("outcome: success=") and "steps=" in last, robot.stdout
        server.terminate()  # SIGTERM: the server closes its connections and exits cleanly
        assert server.wait(120) == 0
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(60)
        log.close()


@pytest.mark.slow  # imports JAX and torch in a subprocess
@pytest.mark.parametrize(
    "flags, message",
    [
        (["--policy=openvla", "--checkpoint=/no/such"], "OpenVLA model folder /no/such does not"),
        (["--policy=octo"], "the octo policy needs a checkpoint"),
        (["--byovla", "--config.localizer.name=oracle"], "the localizer 'oracle' reads what"),
        (["--policy=kitchenette", "--unnorm_key=x"], "unknown option(s) 'unnorm_key'"),
    ],
)
def test_serve_policy_says_what_is_wrong_in_one_line(flags, message):
    env = {**os.environ, "PYTHONPATH": str(REPO), "JAX_PLATFORMS": "cpu"}
    run = subprocess.run(
        [sys.executable, "experiments/serve_policy.py", *flags],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 1
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 2 and message in lines[0], run.stderr[-2000:]
    assert lines[0].startswith("serve_policy.py: error: ") and "--help" in lines[1]


@pytest.mark.slow  # a middlebox process loads JAX; the upstream runs in this process
def test_serve_policy_as_a_middlebox_in_front_of_a_policy_server(tmp_path):
    from remote_utils import upstream
    from serving_utils import client

    from byovla_jax.serving.policies import build_served

    port = free_port()
    with upstream(build_served("kitchenette")) as up:
        remote = (f"--remote=ws://127.0.0.1:{up.port}", "--remote_timeout=20")
        box, log = _serve(tmp_path / "middlebox.log", "--policy=remote", *remote, port=port)
        try:
            robot = client(port, timeout=300)
            meta = robot.get_server_metadata()
            assert meta["policy"]["remote"] == f"ws://127.0.0.1:{up.port}"
            assert meta["policy"]["upstream"]["name"] == "kitchenette"
            obs = {"observation/image": np.zeros((64, 64, 3), np.uint8), "prompt": "pick it up"}
            mask = np.zeros((64, 64), bool)
            mask[:20, :20] = True
            reply = robot.infer(
                {**obs, "regions": [{"name": "cup", "kind": "object", "mask": mask}]}
            )
            assert reply["actions"].shape == (4, 7) and reply["byovla"]["probed"]
            assert reply["byovla"]["regions"][0]["name"] == "cup"
            box.terminate()
            assert box.wait(120) == 0
        finally:
            if box.poll() is None:
                box.kill()
                box.wait(60)
            log.close()
