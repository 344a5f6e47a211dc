"""The judges' scenario, every part its own process (docs/serving.md, "The upstream killed
mid-episode"): this project's server hosting the kitchenette Octo as the upstream, the
middlebox (``serve_policy.py --policy=remote --byovla``) in front of it, the robot client
script driving an episode through the middlebox. The upstream is killed with SIGKILL after
the robot's first call and started again on the same port; the episode must finish as it
does without the fault, the robot must have seen the middlebox's error meanwhile, and the
middlebox must have stayed up."""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time

import pytest
from serving_utils import REPO, free_port, healthy, script_env, start_server, stop

# thresholds low enough that BYOVLA edits regions of this scene (the probe runs remotely)
BYOVLA = (
    "--byovla",
    "--config.byovla.probe.num_samples=2",
    "--config.byovla.tau_object=3e-4",
    "--config.byovla.tau_background=5e-4",
)
EPISODE = ("--seed=4", "--task=0", "--condition=objects", "--max_steps=12")  # 3 calls of 4
WAIT_S = 300  # the most any one wait below may take (a loaded 2-core machine)


class Lines:
    """A process's stdout, read line by line on a thread, waited on with a timeout."""

    def __init__(self, process: subprocess.Popen):
        self.all: list[str] = []
        self._new: queue.Queue[str | None] = queue.Queue()
        threading.Thread(target=self._read, args=(process.stdout,), daemon=True).start()

    def _read(self, stream) -> None:
        for line in stream:
            self._new.put(line.rstrip("\n"))
        self._new.put(None)  # end of output

    def wait(self, predicate, timeout: float = WAIT_S) -> str:
        """The first coming line for which ``predicate`` holds (AssertionError at the end of
        the output or after ``timeout`` s)."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                line = self._new.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"no such line within {timeout} s: {self.all}") from None
            if line is None:
                raise AssertionError(f"the output ended without such a line: {self.all}")
            self.all.append(line)
            if predicate(line):
                return line


def _robot(port: int, *flags: str) -> subprocess.Popen:
    cmd = [sys.executable, "experiments/robot_client_kitchenette.py", f"--port={port}"]
    return subprocess.Popen(
        [*cmd, *EPISODE, *flags],
        cwd=REPO,
        env=script_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _calm_run(port: int) -> list[str]:
    """The robot's call and outcome lines of the episode without a fault."""
    calm = _robot(port)
    try:
        out, _ = calm.communicate(timeout=WAIT_S)
    finally:
        stop(calm)
    assert calm.returncode == 0, out[-3000:]
    return [ln for ln in out.splitlines() if ln.startswith(("call ", "outcome:"))]


@pytest.mark.slow  # three processes load JAX; the upstream starts twice: about a minute
def test_the_upstream_killed_mid_episode_and_restarted_the_episode_finishes(tmp_path):
    up_port, box_port = free_port(), free_port()
    up_flags = ("--policy=kitchenette",)
    box_flags = ("--policy=remote", f"--remote=ws://127.0.0.1:{up_port}", *BYOVLA)
    up, up_log = start_server(tmp_path / "upstream.log", *up_flags, port=up_port)
    procs, logs = [up], [up_log]
    try:
        box, box_log = start_server(tmp_path / "middlebox.log", *box_flags, port=box_port)
        procs.append(box), logs.append(box_log)
        calm = _calm_run(box_port)
        assert len(calm) == 4 and "BYOVLA edited" in calm[0], calm  # 3 calls, the outcome

        robot = _robot(box_port, "--control_hz=2", "--retry_s=240")  # 2 s a chunk
        procs.append(robot)
        lines = Lines(robot)
        lines.wait(lambda ln: ln.startswith("call 0: 4 actions"))
        up.kill()  # SIGKILL, mid-episode: the robot executes call 0's chunk meanwhile
        up.wait(60)
        down = lines.wait(lambda ln: "the policy is unavailable" in ln)
        assert down.startswith("call 1: the policy is unavailable (try 1,"), down
        assert f"the policy server at ws://127.0.0.1:{up_port} is unavailable" in down
        assert box.poll() is None and healthy(box_port)  # the middlebox is up meanwhile

        up, up_log = start_server(tmp_path / "upstream2.log", *up_flags, port=up_port)
        procs.append(up), logs.append(up_log)
        lines.wait(lambda ln: ln.startswith("outcome:"))
        assert robot.wait(WAIT_S) == 0, lines.all
        done = [ln for ln in lines.all if ln.startswith(("call ", "outcome:"))]
        got = [ln for ln in done if "the policy is unavailable" not in ln]
        assert got == calm  # the same calls, edits, steps and final state: nothing lost
        assert box.poll() is None and healthy(box_port)  # the same middlebox process
    finally:
        for p in procs:
            stop(p)
        for log in logs:
            log.close()
