"""The sweep's multi-host path: 2 local processes joined through a coordinator on 127.0.0.1.

Each process (CPU, ``jax.distributed.initialize(127.0.0.1:<free port>, 2, i)``) sweeps every
other episode into its own results file; together the files hold the rows of a one-process
sweep (same row keys, Deltas to float tolerance), and ``calibrate_threshold.py`` reads them
from their folder or a glob. Every wait is bounded: the coordinator join
(``distributed.initialization_timeout_s``) and each process (``PROCESS_TIMEOUT``).
"""

from __future__ import annotations

import json
import os
import pathlib
import socket
import subprocess
import sys

import pytest
from test_sweep import InstructionGainPolicy, _config

from byovla_jax.sweep.calibrate import run_calibration
from byovla_jax.sweep.results import read_results, read_rows, row_key
from byovla_jax.sweep.runner import run_sweep

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
PROCESS_TIMEOUT = 240  # seconds per process, compile included, on a loaded 2-core machine
EPISODES = 7

_PROCESS_SCRIPT = """
import json, sys
import jax
from test_sweep import InstructionGainPolicy, _config
from byovla_jax.sweep.runner import run_sweep
bridge, out, address, pid = sys.argv[1:5]
config = _config(bridge, out, batch_frames=3, **{
    "dataset.stop": int(sys.argv[5]),
    "distributed.enabled": True,
    "distributed.coordinator_address": address,
    "distributed.num_processes": 2,
    "distributed.process_id": int(pid),
    "distributed.initialization_timeout_s": 60,
})
summary = run_sweep(config, policy=InstructionGainPolicy("top_left", statistic="std"))
summary.update(index=jax.process_index(), count=jax.process_count(), local=jax.local_device_count())
print(json.dumps(summary), flush=True)
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _two_processes(bridge_dir, out: str) -> list[dict]:
    env = dict(
        os.environ,
        JAX_PLATFORMS="cpu",
        PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests"), str(HERE)]),
    )
    env.pop("XLA_FLAGS", None)  # one CPU device per process
    address = f"127.0.0.1:{_free_port()}"
    args = [str(bridge_dir), out, address]
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", _PROCESS_SCRIPT, *args, str(i), str(EPISODES)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
        )
        for i in range(2)
    ]
    outputs = []
    try:
        for p in procs:
            stdout, stderr = p.communicate(timeout=PROCESS_TIMEOUT)
            assert p.returncode == 0, stderr[-3000:]
            outputs.append(json.loads(stdout.strip().splitlines()[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate(timeout=30)
    return outputs


@pytest.mark.slow  # two processes import JAX and compile the probe: ~20 s on 2 cores
def test_two_processes_together_give_the_rows_of_one(bridge_dir, tmp_path):
    out = str(tmp_path / "multi" / "sweep.jsonl")
    summaries = _two_processes(bridge_dir, out)
    assert [(s["index"], s["count"], s["local"]) for s in summaries] == [(0, 2, 1), (1, 2, 1)]
    files = [f"{out}.p{i}-of-2" for i in range(2)]
    assert [s["path"] for s in summaries] == [os.path.abspath(f) for f in files]
    shares = [list(read_rows(f)) for f in files]
    for i, rows in enumerate(shares):  # process i sweeps the episodes i, i + 2, ...
        assert {r["episode"] for r in rows} == set(range(i, EPISODES, 2))

    one = tmp_path / "one.jsonl"
    policy = InstructionGainPolicy("top_left", statistic="std")
    single = run_sweep(_config(bridge_dir, one, **{"dataset.stop": EPISODES}), policy=policy)
    assert single["config_hash"] == summaries[0]["config_hash"] == summaries[1]["config_hash"]
    alone = {row_key(r): r["delta"] for r in read_rows(one)}
    together = {row_key(r): r["delta"] for rows in shares for r in rows}
    assert len(alone) == EPISODES * 4 and sum(map(len, shares)) == len(together)
    assert together.keys() == alone.keys()
    for k, delta in alone.items():
        assert together[k] == pytest.approx(delta, rel=1e-6, abs=1e-12)
    assert any(d > 0 for d in alone.values())

    # Calibration reads the per-process files from their folder or a glob, as one sweep.
    for spec in (os.path.dirname(out), out + ".p*-of-2"):
        files_read, rows = read_results(spec)
        assert files_read == files and {row_key(r) for r in rows} == alone.keys()
    by_folder = run_calibration(os.path.dirname(out))
    by_file = run_calibration(str(one))
    assert by_folder["quartile"]["all"]["n"] == by_file["quartile"]["all"]["n"] == EPISODES * 4
    assert by_folder["quartile"]["all"]["tau"] == pytest.approx(by_file["quartile"]["all"]["tau"])
