r"""Round-trip overhead of serving: socket + serialisation per step against the policy's time.

    python experiments/bench_serving.py --episodes=4 --max_steps=24 \
        --out=experiments/results/serving_cpu/results.json

Starts a ``PolicyServer`` on 127.0.0.1 in this process and drives kitchenette episodes
through the real ``openpi-client``, for the raw kitchenette Octo and for it in BYOVLA (the
oracle's regions sent with every observation). Per step it records the client's round trip
(``infer`` wall time) and the server's own ``policy_ms`` (BYOVLA + policy on the worker),
``decode_ms`` (msgpack + checks) and ``queue_ms``; overhead = round trip - policy_ms. Each mode
runs its episodes twice and times the second pass (the first compiles the probe for each
scene's number of regions).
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

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs import cli
from byovla_jax.serving import wire
from byovla_jax.serving.policies import build_served
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

_EPISODES = flags.DEFINE_integer("episodes", 4, "timed episodes per mode (after one warm-up)")
_MAX_STEPS = flags.DEFINE_integer("max_steps", 24, "environment steps per episode")
_CONDITION = flags.DEFINE_enum("condition", "objects", kitchenette.CONDITIONS, "scene condition")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", None, "probe K (default: the kitchenette's)")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_OUT = flags.DEFINE_string("out", "outputs/bench_serving/results.json", "JSON output")


def _stats(xs) -> dict:
    xs = np.asarray(xs, np.float64)
    return {
        "min": float(xs.min()),
        "median": float(np.median(xs)),
        "p90": float(np.percentile(xs, 90)),
        "mean": float(xs.mean()),
        "n": int(xs.size),
    }


class _Recording:
    """The openpi client, timing each ``infer`` (the round trip) and keeping the replies."""

    def __init__(self, client, rows: list):
        self.client, self.rows, self.last_reply, self.last_obs = client, rows, None, None

    def infer(self, obs):
        obs_bytes = len(wire.pack(obs))  # what the client's packer sends, outside the timing
        t0 = time.perf_counter()
        reply = self.client.infer(obs)
        rtt = (time.perf_counter() - t0) * 1000
        self.rows.append(
            {
                "t": reply["episode"]["step"],
                "rtt_ms": rtt,
                "obs_bytes": obs_bytes,
                **reply["server_timing"],
            }
        )
        self.last_reply, self.last_obs = reply, obs
        return reply


def _codec_ms(obs: dict, reply: dict, reps: int = 200) -> dict:
    """Serialisation alone, per step: both ends' pack and unpack of one observation + reply."""
    from openpi_client import msgpack_numpy

    packer = msgpack_numpy.Packer()
    obs_frame, reply_frame = packer.pack(obs), wire.pack(reply)
    parts = {
        "client_pack_obs": lambda: packer.pack(obs),
        "server_unpack_obs": lambda: wire.parse_observation(wire.unpack(obs_frame)),
        "server_pack_reply": lambda: wire.pack(reply),
        "client_unpack_reply": lambda: msgpack_numpy.unpackb(reply_frame),
    }
    out = {}
    for name, fn in parts.items():
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        out[name] = (time.perf_counter() - t0) * 1000 / reps
    out["total"] = sum(out.values())
    return out


def bench_mode(served: ServedPolicy, episodes: int, max_steps: int, condition: str) -> dict:
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    rows, warmup = [], []
    with PolicyServer(served, "127.0.0.1", 0).start() as server:
        client = WebsocketClientPolicy("127.0.0.1", server.port)
        for timed in (False, True):  # the same episodes twice: the first pass compiles
            for e in range(episodes):
                recording = _Recording(client, rows if timed else warmup)
                robot = kitchenette.KitchenetteRobot(e, 0, condition, max_steps=max_steps)
                kitchenette.run_episode(robot, kitchenette.remote_actor(recording, e))
                print(
                    f"{served.name}/{served.byovla is not None}: episode {e} "
                    f"{'timed' if timed else 'warm-up'} done",
                    flush=True,
                )
        client._ws.close()
    reply_bytes = len(wire.pack(recording.last_reply))
    overhead = [r["rtt_ms"] - r["policy_ms"] for r in rows]
    out = {
        "steps": {},
        "reply_bytes": reply_bytes,
        "codec_ms": _codec_ms(recording.last_obs, recording.last_reply),
    }
    for name, keep in (
        ("all", lambda t: True),
        ("first_frame", lambda t: t == 0),
        ("later_frames", lambda t: t > 0),
    ):
        rr = [r for r in rows if keep(r["t"])]
        if not rr:
            continue
        ov = [r["rtt_ms"] - r["policy_ms"] for r in rr]
        out["steps"][name] = {
            "rtt_ms": _stats([r["rtt_ms"] for r in rr]),
            "policy_ms": _stats([r["policy_ms"] for r in rr]),
            "overhead_ms": _stats(ov),
            "decode_ms": _stats([r["decode_ms"] for r in rr]),
            "queue_ms": _stats([r["queue_ms"] for r in rr]),
            "obs_bytes": _stats([r["obs_bytes"] for r in rr]),
            "overhead_share_of_rtt": float(np.median(ov) / np.median([r["rtt_ms"] for r in rr])),
        }
    out["overhead_ms_all_steps"] = _stats(overhead)
    return out


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    spec = ByovlaSpec(ByovlaConfig(probe=ProbeConfig(num_samples=_NUM_SAMPLES.value)))
    byovla = build_served("kitchenette", byovla=spec)
    raw = ServedPolicy(byovla.policy, "kitchenette")
    results = {
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "jax_backend": jax.default_backend(),
        },
        "settings": {
            "episodes": _EPISODES.value,
            "max_steps": _MAX_STEPS.value,
            "condition": _CONDITION.value,
            "num_samples": spec.config.probe.num_samples,
        },
        "modes": {},
    }
    for name, served in (("raw", raw), ("byovla", byovla)):
        results["modes"][name] = bench_mode(
            served, _EPISODES.value, _MAX_STEPS.value, _CONDITION.value
        )
    out = pathlib.Path(_OUT.value)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(
        f"{'mode':7s} {'frames':13s} {'rtt ms':>8s} {'policy ms':>10s} {'overhead ms':>12s} "
        f"{'decode ms':>10s} {'queue ms':>9s} {'obs bytes':>10s}"
    )
    for mode, r in results["modes"].items():
        for frames, s in r["steps"].items():
            print(
                f"{mode:7s} {frames:13s} {s['rtt_ms']['median']:8.2f} "
                f"{s['policy_ms']['median']:10.2f} {s['overhead_ms']['median']:12.2f} "
                f"{s['decode_ms']['median']:10.3f} {s['queue_ms']['median']:9.3f} "
                f"{s['obs_bytes']['median']:10.0f}"
            )
    for mode, r in results["modes"].items():
        print(f"{mode}: serialisation alone {r['codec_ms']['total']:.3f} ms per step")
    print(f"medians; results in {out}")


if __name__ == "__main__":
    cli.run(main)
