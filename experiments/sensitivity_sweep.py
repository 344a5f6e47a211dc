r"""Offline sensitivity sweep: Delta for every selected frame x region of an RLDS dataset.

    python experiments/sensitivity_sweep.py \
        --config.dataset.data_dir=../shared/data/bridge_debug/1.0.0 \
        --config.localizer.name=grid --config.localizer.options.rows=4 \
        --config.policy.name=octo --config.policy.path=/path/to/octo-small \
        --config.out=outputs/sweeps/bridge_debug.jsonl

Rerunning the same command resumes: finished rows are kept and not recomputed. Multi-host:
add --config.distributed.enabled=true (plus coordinator_address, num_processes, process_id
where the cluster does not provide them). See byovla_jax/runs/sweep.py.
"""

from __future__ import annotations

import json

from absl import app
from ml_collections import config_flags

from byovla_jax.runs.sweep import default_config, run_sweep

_CONFIG = config_flags.DEFINE_config_dict("config", default_config(), "Sweep settings.")


def main(argv):
    del argv
    summary = run_sweep(_CONFIG.value)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    app.run(main)
