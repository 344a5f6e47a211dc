"""The kitchenette benchmark: closed-loop success of the raw policy and BYOVLA variants.

    python -m byovla_jax.kitchenette                # default: 100 trials per cell
    python -m byovla_jax.kitchenette --smoke        # into outputs/kitchenette_smoke
    python -m byovla_jax.kitchenette --methods=vla,byovla --conditions=objects \
        --trials=100 --config.max_steps=80 --output_dir=outputs/kitchenette_objects

The same entry point is the console script ``byovla-kitchenette`` and, in a checkout,
``python experiments/kitchenette_eval.py`` (a thin caller), all with these flags.

Settings: ``byovla_jax/kitchenette/eval_config.py`` (``--config=<file>[:smoke]``, fields
overridden with ``--config.<field>=``). ``--smoke`` is short for ``--config=<that
file>:smoke``; ``--methods``, ``--conditions``, ``--trials`` and ``--seed`` are short for
``--config.<same name>=`` (giving both for one field is an error), as are ``--split``
(``screening`` runs the protocol's screening seeds) and ``--trial_indices=3,17`` (re-runs
those trials of every cell, with the same per-episode outcome as in the full run). The
episodes' localizer is ``--config.localizer.name`` (the simulator's oracle by default) built
with ``--config.localizer.options`` (one option: ``--config.localizer.options.miss_prob=0.1``;
another localizer with its options as a whole: ``--config.localizer.name=grid
--config.localizer.options='{"rows": 2, "cols": 2}'``). Writes
results.json, results.md, example.npz, success_rates.png, example_frames.png and
delta_scatter.png and removal_sets_frames.png to ``--output_dir``
(default ``outputs/kitchenette``; ``outputs/kitchenette_smoke`` with ``--smoke``, which
never writes into the main results folder). JAX picks the device; ``--platform=cpu``
forces the CPU. Compiled programs are kept in JAX's persistent compilation cache under
``outputs/jax_compilation_cache`` (``--compilation_cache=<folder>``; ``''`` turns it off),
so a second run skips most compiles; the job prints how many programs it compiled. The
logic lives in
``byovla_jax.kitchenette.evaluation.run`` (the benchmark's
``byovla_jax.benchmark.evaluation.run`` on the kitchenette).
"""

from __future__ import annotations

import pathlib

from byovla_jax.benchmark.main_job import BenchmarkJob
from byovla_jax.kitchenette import eval_config
from byovla_jax.kitchenette import evaluation as kitchenette_eval

CONFIG_FILE = pathlib.Path(eval_config.__file__)
JOB = BenchmarkJob(kitchenette_eval, CONFIG_FILE)
main = JOB.main


def run() -> None:
    """Parses the command line and runs ``main`` (the console script and ``-m`` entry)."""
    JOB.run()
