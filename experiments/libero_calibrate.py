"""LIBERO's thresholds: the paper's rule on the protocol's calibration split.

    python experiments/libero_calibrate.py --output_dir=experiments/results/libero_tau

Probes the first frame of each of the 50 calibration trials (nominal) with the shipped
policy (``byovla_jax.libero.calibration``), writes ``rows.jsonl`` (one row per region) and
``tau.json`` (the third quartile of Delta per region kind), which ``protocol.TAU`` copies.
"""

from __future__ import annotations

import json
import pathlib

from absl import flags

from byovla_jax.factory import create_policy
from byovla_jax.libero import calibration
from byovla_jax.libero.simulator import Libero
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs import cli

_OUTPUT_DIR = flags.DEFINE_string("output_dir", None, "folder of rows.jsonl and tau.json")
_CHECKPOINT = flags.DEFINE_string("checkpoint", "", "policy checkpoint (default: the shipped)")
_SEED = flags.DEFINE_integer("seed", 0, "seed of the trials' keys")
_SAMPLES = flags.DEFINE_integer("num_samples", ProbeConfig().num_samples, "K, chunks per row")


def main(argv):
    del argv
    policy = create_policy("libero", _CHECKPOINT.value).policy
    simulator = Libero()
    try:
        config = ProbeConfig(num_samples=_SAMPLES.value)
        rows = calibration.calibration_rows(policy, simulator, _SEED.value, config)
    finally:
        simulator.close()
    tau = calibration.quartile_tau(rows)
    tau |= {"rule": "third quartile of Delta per region kind", "num_samples": _SAMPLES.value}
    print(json.dumps(tau, indent=1))
    if _OUTPUT_DIR.value:
        out = pathlib.Path(_OUTPUT_DIR.value)
        out.mkdir(parents=True, exist_ok=True)
        (out / "rows.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
        (out / "tau.json").write_text(json.dumps(tau, indent=1))


if __name__ == "__main__":
    cli.run(main)
