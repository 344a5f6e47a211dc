r"""Serving on CPU: throughput with concurrent robots, and the round-trip overhead per step.

    python experiments/bench_serving.py --mode=throughput --clients=1,2,4,8 --steps=200 \
        --rounds=5 --platform=cpu --out=experiments/results/serving_cpu/throughput.json
    python experiments/bench_serving.py --mode=overhead --episodes=4 --max_steps=24 \
        --out=experiments/results/serving_cpu/results.json

``--mode=throughput``: steps/s of the kitchenette policy served to 1, 2, 4, 8 concurrent
openpi clients, each its own process (so clients do not share the server's interpreter),
all with one instruction (they batch), each repeating its first kitchenette frame (another
scene per client) with the oracle's regions after one episode start (seed = client index).
Raw policy with the default batching, raw with ``max_batch=1`` (one by one: the baseline,
and what one robot alone gets without batching), and BYOVLA (one batched BYOVLA step per
batch). Every batch shape is compiled before the timing; throughput = all clients' timed
steps / (last end - first start). Before the clients, the raw policy's ``step_batch`` of
1, 2, 4 and 8 rows is timed alone (no network, no clients): the ceiling batching can
reach (``raw_step_batch_ms``). ``--rounds=R`` runs the client counts R times against
one server, alternately up and down; each count's row is its round of median throughput,
and "x one" is the median over rounds of its throughput over one client's (the smallest
count's) in the same round, with the rounds' range.

``--mode=overhead``: starts a ``PolicyServer`` on 127.0.0.1 in this process and drives
kitchenette episodes through the real ``openpi-client``, for the raw kitchenette Octo and
for it in BYOVLA (the oracle's regions sent with every observation). Per step it records
the client's round trip (``infer`` wall time) and the server's own ``policy_ms`` (BYOVLA +
policy on the worker), ``decode_ms`` (msgpack + checks) and ``queue_ms``; overhead = round
trip - policy_ms. Each mode runs its episodes twice and times the second pass (the first
compiles the probe for each scene's number of regions).
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np
from absl import app, flags

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import robot as kitchenette
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs import cli
from byovla_jax.serving import wire
from byovla_jax.serving.batching import DEFAULT_MAX_BATCH, step_batch
from byovla_jax.serving.policies import build_served
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

_MODE = flags.DEFINE_enum("mode", "throughput", ["throughput", "overhead"], "what to measure")
_CLIENTS = flags.DEFINE_list("clients", ["1", "2", "4", "8"], "throughput: concurrent clients")
_STEPS = flags.DEFINE_integer("steps", 30, "throughput: timed steps per client")
_WARM = flags.DEFINE_integer("warm_steps", 3, "throughput: untimed steps per client first")
_ROUNDS = flags.DEFINE_integer(
    "rounds", 1, "throughput: rounds over the client counts (x one: median within-round ratio)"
)
_EPISODES = flags.DEFINE_integer("episodes", 4, "timed episodes per mode (after one warm-up)")
_MAX_STEPS = flags.DEFINE_integer("max_steps", 24, "environment steps per episode")
_CONDITION = flags.DEFINE_enum("condition", "objects", kitchenette.CONDITIONS, "scene condition")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", None, "probe K (default: the kitchenette's)")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_OUT = flags.DEFINE_string("out", "outputs/bench_serving/throughput.json", "JSON output")
CLIENT_TIMEOUT_S = 600  # any wait on a client process (start, warm-up, the timed steps)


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


# ----------------------------------------------------------------------------- throughput

_CLIENT = r"""
import json, os, sys, time
import numpy as np
from openpi_client.websocket_client_policy import WebsocketClientPolicy
port, npz, seed, warm, steps, folder, timeout = sys.argv[1:]
d = np.load(npz)
obs = {"observation/image": d["image"], "prompt": str(d["prompt"])}
if "masks" in d:
    obs["regions"] = [{"name": str(n), "kind": str(k), "mask": m}
                      for n, k, m in zip(d["names"], d["kinds"], d["masks"])]
c = WebsocketClientPolicy("127.0.0.1", int(port))
c.infer({**obs, "episode_start": True, "seed": int(seed)})
for _ in range(int(warm)):
    c.infer(obs)
open(os.path.join(folder, f"ready{seed}"), "w").close()
deadline = time.monotonic() + float(timeout)
while not os.path.exists(os.path.join(folder, "go")):
    if time.monotonic() > deadline:
        sys.exit("no go signal")
    time.sleep(0.002)
rtts, batches, start = [], [], time.time()
for _ in range(int(steps)):
    t = time.perf_counter()
    reply = c.infer(obs)
    rtts.append((time.perf_counter() - t) * 1000)
    batches.append(reply["server_timing"].get("batch", 1))
print(json.dumps({"start": start, "end": time.time(), "rtt_ms": rtts, "batch": batches}))
"""


def _client_frames(folder: str, n: int, condition: str, regions: bool) -> list[str]:
    """Client b's observation (the first frame of kitchenette scene b, task 0) as an .npz."""
    paths = []
    for b in range(n):
        obs = kitchenette.KitchenetteRobot(b, 0, condition, send_regions=regions).observation()
        arrays = {"image": obs[wire.OBS_IMAGE], "prompt": np.asarray(obs[wire.PROMPT])}
        if regions and obs[wire.REGIONS]:
            rs = obs[wire.REGIONS]
            arrays.update(
                names=np.asarray([r["name"] for r in rs]),
                kinds=np.asarray([r["kind"] for r in rs]),
                masks=np.stack([r["mask"] for r in rs]),
            )
        paths.append(os.path.join(folder, f"client{b}.npz"))
        np.savez(paths[-1], **arrays)
    return paths


def _compile_and_time_batches(
    served: ServedPolicy, frame: str, max_batch: int, repeats: int = 50
) -> dict:
    """Runs every padded batch shape (1, 2, 4, ... rows) once so no timed step compiles, then
    times ``step_batch`` of each, ``repeats`` times: the server's own cost of a batch with
    no network and no clients. Returns {rows: {"median_ms", "min_ms"}}."""
    d = np.load(frame)
    obs = wire.parse_observation({wire.OBS_IMAGE: d["image"], wire.PROMPT: str(d["prompt"])})
    rows, out = 1, {}
    while rows <= max_batch:
        sessions = [served.new_session() for _ in range(rows)]
        times = []
        for _ in range(1 + repeats):
            t0 = time.perf_counter()
            for reply in step_batch(sessions, [obs] * rows):
                if isinstance(reply, Exception):
                    raise reply
            times.append((time.perf_counter() - t0) * 1000)
        out[rows] = {"median_ms": float(np.median(times[1:])), "min_ms": float(min(times[1:]))}
        rows *= 2
    return out


def _wait_ready(folder: str, n: int, procs) -> None:
    deadline = time.monotonic() + CLIENT_TIMEOUT_S
    while not all(os.path.exists(os.path.join(folder, f"ready{b}")) for b in range(n)):
        failed = [p for p in procs if p.poll() is not None]
        if failed:
            raise RuntimeError(f"a client exited during its warm-up: {failed[0].stderr.read()}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"the clients were not ready within {CLIENT_TIMEOUT_S} s")
        time.sleep(0.01)


def run_clients(port: int, frames: list[str], n: int, folder: str) -> list[dict]:
    """n client processes: warm up, start together, time ``--steps`` steps each."""
    run = tempfile.mkdtemp(dir=folder)
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-c",
                _CLIENT,
                str(port),
                frames[b],
                str(b),
                str(_WARM.value),
                str(_STEPS.value),
                run,
                str(CLIENT_TIMEOUT_S),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for b in range(n)
    ]
    try:
        _wait_ready(run, n, procs)
        open(os.path.join(run, "go"), "w").close()
        outs = []
        for p in procs:
            stdout, stderr = p.communicate(timeout=CLIENT_TIMEOUT_S)
            if p.returncode:
                raise RuntimeError(f"a client failed: {stderr[-2000:]}")
            outs.append(json.loads(stdout.strip().splitlines()[-1]))
        return outs
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.communicate(timeout=30)


def _throughput_row(outs: list[dict]) -> dict:
    wall = max(o["end"] for o in outs) - min(o["start"] for o in outs)
    steps = sum(len(o["rtt_ms"]) for o in outs)
    rtts = [r for o in outs for r in o["rtt_ms"]]
    batches = [b for o in outs for b in o["batch"]]
    return {
        "clients": len(outs),
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "rtt_ms": _stats(rtts),
        "mean_batch": float(np.mean(batches)),
    }


def rounds_row(rounds: list[dict], one_client: list[dict]) -> dict:
    """One client count's row over its rounds: the round of median throughput, with every
    round's steps/s and its ratio to one client's steps/s in the same round (rounds run
    the counts back to back, so a ratio compares runs minutes, not a whole run, apart)."""
    if len(rounds) != len(one_client) or not rounds:
        raise ValueError(f"{len(rounds)} rounds against {len(one_client)} one-client rounds")
    rates = [r["steps_per_s"] for r in rounds]
    ratios = [r["steps_per_s"] / o["steps_per_s"] for r, o in zip(rounds, one_client, strict=True)]
    median = sorted(range(len(rounds)), key=lambda i: rates[i])[(len(rounds) - 1) // 2]
    return {
        **rounds[median],
        "rounds_steps_per_s": rates,
        "ratio_to_one": {
            "median": float(np.median(ratios)),
            "min": min(ratios),
            "max": max(ratios),
            "rounds": ratios,
        },
    }


def bench_throughput(served: ServedPolicy, frames, counts, folder: str, **server_options):
    """``--rounds`` rounds over ``counts`` (alternately up and down) against one server."""
    runs: dict[int, list[dict]] = {n: [] for n in counts}
    with PolicyServer(served, "127.0.0.1", 0, **server_options).start() as server:
        for r in range(_ROUNDS.value):
            for n in counts if r % 2 == 0 else counts[::-1]:
                row = _throughput_row(run_clients(server.port, frames, n, folder))
                runs[n].append(row)
                print(
                    f"{served.name} byovla={served.byovla is not None} {server_options}: "
                    f"round {r + 1}, {n} clients {row['steps_per_s']:.1f} steps/s, rtt median "
                    f"{row['rtt_ms']['median']:.1f} ms, mean batch {row['mean_batch']:.2f}",
                    flush=True,
                )
        rows = [rounds_row(runs[n], runs[counts[0]]) for n in counts]
        rows.append({"server_batches": server.stats()["batches"]})
    return rows


def _machine() -> dict:
    return {
        "platform": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_1min": os.getloadavg()[0],
        "jax_backend": jax.default_backend(),
    }


def main_throughput(byovla: ServedPolicy, raw: ServedPolicy, out: pathlib.Path) -> dict:
    counts = sorted({int(c) for c in _CLIENTS.value})
    folder = tempfile.mkdtemp(prefix="bench_serving_")
    frames = _client_frames(folder, max(counts), _CONDITION.value, regions=True)
    t0 = time.perf_counter()
    alone = _compile_and_time_batches(raw, frames[0], DEFAULT_MAX_BATCH)
    print(f"compiled and timed the batch shapes in {time.perf_counter() - t0:.1f} s", flush=True)
    for rows, t in alone.items():
        print(
            f"raw step_batch of {rows} rows alone (no network): median {t['median_ms']:.2f} ms, "
            f"{rows / t['median_ms'] * 1000:.0f} steps/s, "
            f"{rows * alone[1]['median_ms'] / t['median_ms']:.2f}x one row's"
        )
    results = {
        "machine": _machine(),
        "settings": {
            "clients": counts,
            "steps": _STEPS.value,
            "warm_steps": _WARM.value,
            "rounds": _ROUNDS.value,
            "condition": _CONDITION.value,
            "num_samples": byovla.byovla.config.probe.num_samples,
        },
        "raw_step_batch_ms": alone,  # the server's own cost per batch size (no network)
        "modes": {
            "raw": bench_throughput(raw, frames, counts, folder),
            "raw_max_batch_1": bench_throughput(raw, frames, counts, folder, max_batch=1),
            "byovla": bench_throughput(byovla, frames, counts, folder),
        },
    }
    results["machine"]["load_average_1min_after"] = os.getloadavg()[0]
    out.write_text(json.dumps(results, indent=1))
    print(
        f"{'mode':16s} {'clients':>7s} {'steps/s':>8s} {'x one':>6s} {'x one range':>12s} "
        f"{'rtt med ms':>10s}"
    )
    for mode, rows in results["modes"].items():
        for r in rows[:-1]:
            ratio = r["ratio_to_one"]
            print(
                f"{mode:16s} {r['clients']:7d} {r['steps_per_s']:8.1f} {ratio['median']:6.2f} "
                f"{ratio['min']:5.2f}-{ratio['max']:<6.2f} {r['rtt_ms']['median']:10.1f}"
            )
    return results


def main_overhead(byovla: ServedPolicy, raw: ServedPolicy, out: pathlib.Path) -> dict:
    results = {
        "machine": _machine(),
        "settings": {
            "episodes": _EPISODES.value,
            "max_steps": _MAX_STEPS.value,
            "condition": _CONDITION.value,
            "num_samples": byovla.byovla.config.probe.num_samples,
        },
        "modes": {},
    }
    for name, served in (("raw", raw), ("byovla", byovla)):
        results["modes"][name] = bench_mode(
            served, _EPISODES.value, _MAX_STEPS.value, _CONDITION.value
        )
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
    return results


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    config = ByovlaConfig()
    if _NUM_SAMPLES.value is not None:
        config = dataclasses.replace(config, probe=ProbeConfig(num_samples=_NUM_SAMPLES.value))
    spec = ByovlaSpec(config)
    byovla = build_served("kitchenette", byovla=spec)
    raw = ServedPolicy(byovla.policy, "kitchenette")
    out = pathlib.Path(_OUT.value)
    out.parent.mkdir(parents=True, exist_ok=True)
    (main_throughput if _MODE.value == "throughput" else main_overhead)(byovla, raw, out)
    print(f"medians; results in {out}")


if __name__ == "__main__":
    cli.run(main)
