r"""BYOVLA in front of a policy server: the noise floor of a fresh-noise upstream, and the
middlebox's latency per step against the upstream alone (CPU, kitchenette Octo).

    nice python experiments/bench_remote.py --platform=cpu --steps=20 --probe_steps=4 \
        --out=experiments/results/serving_cpu/remote.json

Everything runs on 127.0.0.1 in this process: the upstream is this project's server hosting
the kitchenette Octo (raw), the middlebox is the same server serving BYOVLA over the remote
policy (``--policy=remote``), and the robot is ``openpi-client``.

* Noise floor: the upstream with ``fresh_noise`` (every request draws its own noise, as a
  stock openpi server does) and ``RemotePolicy(seeds=False)``: Eq. 1 (translations, the
  4-action chunk, K = 5) between a frame's rows and the same frame's rows again, over
  ``--floor_frames`` kitchenette first frames; then the same with seeds honoured (0).
* Latency: the robot's round trip per step (``infer`` wall time, median and p90) for the
  upstream alone (raw kitchenette Octo, one request per step), the middlebox's plain steps
  (BYOVLA reusing the first frame's decisions: one upstream request) and its probe steps
  (a new episode each: the probe's (R + 1) K rows as concurrent requests, the colour
  searches, the act), and, for reference, BYOVLA served in process (no middlebox).
  ``--probe_steps`` episodes of the ``objects`` scene (13 oracle regions, K = 5).
"""

from __future__ import annotations

import json
import os
import pathlib
import platform
import time

import jax
import numpy as np
from absl import app, flags

from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.probe import ProbeConfig, actions_deltas
from byovla_jax.runs import cli
from byovla_jax.serving import wire
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

_STEPS = flags.DEFINE_integer("steps", 20, "timed plain steps per setting")
_PROBE_STEPS = flags.DEFINE_integer("probe_steps", 4, "timed probe steps (episodes)")
_FLOOR_FRAMES = flags.DEFINE_integer("floor_frames", 8, "frames of the noise floor")
_CONNECTIONS = flags.DEFINE_integer("connections", 4, "the remote policy's connections")
_OUT = flags.DEFINE_string("out", "", "where to write the JSON results (default: print only)")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def _frame(seed: int) -> tuple[dict, str]:
    bot = kitchenette.KitchenetteRobot(seed, 0, "objects")
    return bot.observation(), bot.instruction


def _remote(port: int):
    """The remote policy of the upstream on ``port``, built by the factory."""
    uri = f"127.0.0.1:{port}"
    return create_policy("remote", uri, connections=_CONNECTIONS.value).policy


def noise_floor(octo, frames: int) -> dict:
    """Eq. 1 between repeated unperturbed rows, in mm: fresh noise vs seeds honoured."""
    config, out = ProbeConfig(), {}
    for name, fresh in (("fresh_noise", True), ("seeded", False)):
        with PolicyServer(
            ServedPolicy(octo, "kitchenette", fresh_noise=fresh), port=0
        ).start() as up:
            remote = _remote(up.port)
            deltas = []
            for seed in range(frames):
                obs, prompt = _frame(seed)
                rows = np.stack([obs[wire.OBS_IMAGE]] * 2)
                actions = remote.sample_actions(jax.random.key(seed), rows, prompt, 5)
                deltas.append(float(actions_deltas(actions, config=config)[0]) * 1000)
            remote.close()
        out[name] = {
            "mean_mm": float(np.mean(deltas)),
            "std_mm": float(np.std(deltas)),
            "max_mm": float(np.max(deltas)),
            "frames": frames,
        }
    return out


def _round_trips(port: int, steps: int, new_episode_each: bool) -> list[float]:
    """Robot round trips (ms) of ``steps`` steps on one frame (after an untimed first)."""
    from openpi_client import websocket_client_policy

    robot = websocket_client_policy.WebsocketClientPolicy("127.0.0.1", port)
    obs, _ = _frame(0)
    robot.infer({**obs, wire.EPISODE_START: True, wire.SEED: 0})
    times = []
    for t in range(steps):
        step = {**obs, wire.EPISODE_START: True, wire.SEED: t} if new_episode_each else obs
        t0 = time.perf_counter()
        robot.infer(step)
        times.append((time.perf_counter() - t0) * 1000)
    return times


def _summary(times: list[float]) -> dict:
    return {
        "median_ms": float(np.median(times)),
        "p90_ms": float(np.percentile(times, 90)),
        "steps": len(times),
    }


def latency(octo) -> dict:
    """Round trips per step: the upstream alone, the middlebox (plain, probe), in process."""
    spec = ByovlaSpec()
    out = {}
    with PolicyServer(ServedPolicy(octo, "kitchenette"), port=0).start() as up:
        out["upstream_alone"] = _summary(_round_trips(up.port, _STEPS.value, False))
        remote = _remote(up.port)
        with PolicyServer(ServedPolicy(remote, "remote", byovla=spec), port=0).start() as box:
            out["middlebox_plain"] = _summary(_round_trips(box.port, _STEPS.value, False))
            out["middlebox_probe"] = _summary(_round_trips(box.port, _PROBE_STEPS.value, True))
        remote.close()
    with PolicyServer(ServedPolicy(octo, "kitchenette", byovla=spec), port=0).start() as local:
        out["in_process_plain"] = _summary(_round_trips(local.port, _STEPS.value, False))
        out["in_process_probe"] = _summary(_round_trips(local.port, _PROBE_STEPS.value, True))
    return out


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    octo = create_policy("kitchenette").policy
    results = {
        "noise_floor": noise_floor(octo, _FLOOR_FRAMES.value),
        "latency": latency(octo),
        "connections": _CONNECTIONS.value,
        "machine": {
            "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(),
        },
        "backend": jax.default_backend(),
    }
    text = json.dumps(results, indent=1)
    print(text)
    if _OUT.value:
        pathlib.Path(_OUT.value).write_text(text + "\n")


if __name__ == "__main__":
    cli.run(main)
