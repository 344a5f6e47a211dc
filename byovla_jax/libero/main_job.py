"""The LIBERO benchmark: closed-loop success of the raw policy and BYOVLA variants.

    python experiments/libero_eval.py                 # the protocol's table
    python experiments/libero_eval.py --smoke         # into outputs/libero_smoke
    python experiments/libero_eval.py --methods=vla --split=screening --trials=100 \
        --config.removal_analysis=False --output_dir=outputs/libero_screening

The same entry point is ``python -m byovla_jax.libero`` and the console script
``byovla-libero``, with these flags (``benchmark.main_job``): ``--config=<file>[:smoke]``
(default ``byovla_jax/libero/eval_config.py``) with ``--config.<field>=`` overrides;
``--smoke``; ``--methods``, ``--conditions`` (nominal, with_mug, with_yellow_book),
``--trials``, ``--seed``, ``--split`` (calibration, screening, evaluation) and
``--trial_indices=3,17`` (re-runs those trials of every cell, with the same per-episode
outcome as in the full run); ``--output_dir`` (default ``outputs/libero``); ``--platform``;
``--replot``. Needs the ``libero`` extra (``pip install -e ".[libero]"``) and a GL backend
(``MUJOCO_GL=egl`` on a machine without a display). The protocol is
``byovla_jax/libero/protocol.py`` (prose: ``docs/libero.md``).
"""

from __future__ import annotations

import pathlib

from byovla_jax.benchmark.main_job import BenchmarkJob
from byovla_jax.libero import eval_config
from byovla_jax.libero import evaluation as libero_eval

CONFIG_FILE = pathlib.Path(eval_config.__file__)
JOB = BenchmarkJob(libero_eval, CONFIG_FILE)
main = JOB.main


def run() -> None:
    """Parses the command line and runs ``main`` (the console script and ``-m`` entry)."""
    JOB.run()
