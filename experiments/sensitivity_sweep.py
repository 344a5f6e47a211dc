r"""Offline sensitivity sweep: Delta for every selected frame x region of an RLDS dataset.

    python experiments/sensitivity_sweep.py \
        --config.dataset.data_dir=tests/fixtures/bridge_debug/1.0.0 \
        --config.localizer.name=grid --config.localizer.options.rows=4 \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small \
        --output_dir=outputs/sweeps

Settings: ``experiments/configs/sensitivity_sweep.py`` (``:kitchenette`` sweeps simulated
frames with the oracle's masks, read by the ``client_regions`` localizer). Rows go to
``<output_dir>/sweep.jsonl``. Rerunning the same command resumes: finished rows are kept and
not recomputed. Multi-host: add
--config.distributed.enabled=true (plus coordinator_address, num_processes, process_id where
the cluster does not provide them). See ``byovla_jax/sweep/runner.py``.
"""

from __future__ import annotations

import json
import os
import pathlib

from absl import app, flags
from ml_collections import config_flags

from byovla_jax.runs import cli
from byovla_jax.sweep.runner import run_sweep

_CONFIG = config_flags.DEFINE_config_file(
    "config", str(pathlib.Path(__file__).parent / "configs" / "sensitivity_sweep.py")
)
_OUTPUT_DIR = flags.DEFINE_string("output_dir", "outputs/sweeps", "folder of sweep.jsonl")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    config = _CONFIG.value
    config.results_path = os.path.join(_OUTPUT_DIR.value, "sweep.jsonl")
    print(json.dumps(run_sweep(config), indent=2))


if __name__ == "__main__":
    cli.run(main)
