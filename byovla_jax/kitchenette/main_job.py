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

import json
import pathlib

from absl import app, flags
from ml_collections import config_flags

from byovla_jax.benchmark import report as kitchenette_report
from byovla_jax.kitchenette import eval_config
from byovla_jax.kitchenette import evaluation as kitchenette_eval
from byovla_jax.runs import cli, compile_cache

CONFIG_FILE = pathlib.Path(eval_config.__file__)

_CONFIG = config_flags.DEFINE_config_file("config", str(CONFIG_FILE), "benchmark settings")
_OUTPUT_DIR = flags.DEFINE_string(
    "output_dir",
    None,
    f"results and figures (default {kitchenette_eval.MAIN_OUTPUT_DIR}; "
    f"with --smoke {kitchenette_eval.SMOKE_OUTPUT_DIR})",
)
_SMOKE = flags.DEFINE_bool("smoke", False, f"short for --config={CONFIG_FILE}:smoke")
_METHODS = flags.DEFINE_string("methods", None, "comma-separated methods (default: all)")
_CONDITIONS = flags.DEFINE_string(
    "conditions",
    None,
    "comma-separated conditions (nominal, objects, background, support; default: all)",
)
_TRIALS = flags.DEFINE_integer("trials", None, "episodes per method x condition")
_SEED = flags.DEFINE_integer("seed", None, "seed of scenes and policy noise")
_SPLIT = flags.DEFINE_string(
    "split", None, "episode seeds: evaluation (default) or screening (raw-policy screening)"
)
_TRIAL_INDICES = flags.DEFINE_string(
    "trial_indices", None, "re-run only these trials of every cell, e.g. 3,17"
)
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_README = flags.DEFINE_string(
    "update_readme", None, "with --replot: rewrite this README's generated results block"
)
_CACHE = flags.DEFINE_string(
    "compilation_cache",
    compile_cache.DEFAULT_DIR,
    "JAX's persistent compilation cache folder (a warm start reuses its programs); '' off",
)
_REPLOT = flags.DEFINE_bool(
    "replot", False, "redraw results.md and the figures in --output_dir from its results.json"
)


def main(argv):
    """The absl main: ``--replot`` redraws saved results, otherwise runs the benchmark."""
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    if _REPLOT.value:
        out = _OUTPUT_DIR.value or kitchenette_eval.MAIN_OUTPUT_DIR
        try:
            print(kitchenette_eval.replot(out))
            if _README.value:
                results = json.loads((pathlib.Path(out) / "results.json").read_text())
                kitchenette_report.update_readme(_README.value, results)
                print(f"rewrote the results block of {_README.value}")
        except (FileNotFoundError, ValueError) as e:
            raise app.UsageError(str(e)) from None
        figures = "success_rates, success_heatmap, example_frames, delta_scatter"
        print(f"redrew results.md and the figures ({figures}) in {out}")
        return
    config = _CONFIG.value
    if _SMOKE.value:
        if flags.FLAGS["config"].present:
            raise app.UsageError("--smoke and --config both choose the config; give one")
        config = cli.with_overrides(cli.load_config(CONFIG_FILE, "smoke"))
    aliases = dict(
        methods=_METHODS,
        conditions=_CONDITIONS,
        trials=_TRIALS,
        seed=_SEED,
        split=_SPLIT,
        trial_indices=_TRIAL_INDICES,
    )
    config = cli.apply_aliases(config, aliases)
    cli.force_platform(_PLATFORM.value)
    try:
        kitchenette_eval.validate(config)
        output_dir = kitchenette_eval.choose_output_dir(_OUTPUT_DIR.value, _SMOKE.value)
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    if _CACHE.value:
        print(f"JAX's persistent compilation cache: {compile_cache.enable(_CACHE.value)}")
    counter = compile_cache.CompileCounter().start()
    try:
        kitchenette_eval.run(config, output_dir)
    finally:
        counter.stop()
        print(counter.summary())


def run() -> None:
    """Parses the command line and runs ``main`` (the console script and ``-m`` entry)."""
    cli.run(main)
