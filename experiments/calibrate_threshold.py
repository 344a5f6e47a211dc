r"""Chooses the sensitivity threshold tau from sweep results: third quartile and conformal.

    python experiments/calibrate_threshold.py \
        --results outputs/sweeps/bridge_debug.jsonl \
        --labels outputs/kitchenette/innocuous.jsonl --alpha 0.1 \
        --output_dir outputs/sweeps      # writes outputs/sweeps/tau.json

``--results`` is a results file, a folder of them or a glob: a multi-host sweep's
per-process files (``sweep.jsonl.p{i}-of-{n}``) are read together, as one sweep:

    python experiments/calibrate_threshold.py --results=outputs/sweeps \
        --output_dir=outputs/sweeps
    python experiments/calibrate_threshold.py --results='outputs/sweeps/sweep.jsonl.p*-of-4'

Without --labels (and without an ``innocuous`` field in the rows) only the quartile rule
is reported. See ``byovla_jax/sweep/calibrate.py`` for the rules and their guarantees.
"""

from __future__ import annotations

import json
import os

from absl import flags

from byovla_jax.runs import cli
from byovla_jax.sweep.calibrate import run_calibration

_RESULTS = flags.DEFINE_string(
    "results", None, "Sweep results: a JSONL file, a folder of them or a glob.", required=True
)
_OUTPUT_DIR = flags.DEFINE_string("output_dir", None, "Folder of tau.json (the thresholds).")
_LABELS = flags.DEFINE_string("labels", None, "Innocuous-region labels (JSONL or JSON list).")
_ALPHA = flags.DEFINE_float("alpha", 0.1, "Conformal level: P(innocuous region flagged) <= alpha.")
_Q = flags.DEFINE_float("q", 0.75, "Quantile of the paper's rule (third quartile).")
_POLICY = flags.DEFINE_string("policy", None, "Use rows of this policy only.")
_CONFIG_HASH = flags.DEFINE_string("config_hash", None, "Use rows of this sweep config only.")


def main(argv):
    del argv
    report = run_calibration(
        _RESULTS.value,
        os.path.join(_OUTPUT_DIR.value, "tau.json") if _OUTPUT_DIR.value else None,
        alpha=_ALPHA.value,
        q=_Q.value,
        labels_path=_LABELS.value,
        policy=_POLICY.value,
        config_hash=_CONFIG_HASH.value,
    )
    print(json.dumps({k: report[k] for k in ("quartile", "conformal", "conformal_note")}, indent=2))


if __name__ == "__main__":
    cli.run(main)
