"""A benchmark's command line: one set of flags, one main, for every simulator.

    JOB = BenchmarkJob(evaluation_module, CONFIG_FILE)   # defines the flags (once a process)
    JOB.run()                                            # parses argv and runs the table

``evaluation_module`` is a simulator's binding of ``benchmark.evaluation`` (the
kitchenette's ``kitchenette.evaluation``, LIBERO's ``libero.evaluation``): ``validate``,
``choose_output_dir``, ``run``, ``replot``, ``CONDITIONS`` and ``MAIN_OUTPUT_DIR`` /
``SMOKE_OUTPUT_DIR``. Flags: ``--config=<file>[:smoke]`` with ``--config.<field>=``
overrides; ``--smoke`` (short for ``--config=<file>:smoke``); ``--methods``,
``--conditions``, ``--trials``, ``--seed``, ``--split`` and ``--trial_indices``, short for
``--config.<same name>=`` (giving both for one field is an error); ``--output_dir``;
``--platform``; ``--resume`` (reuse the finished cells a stopped run saved,
``benchmark.cells``); ``--replot`` (redraw a results folder) with ``--update_readme``.
"""

from __future__ import annotations

import json
import pathlib
from types import ModuleType

from absl import app, flags
from ml_collections import config_flags

from byovla_jax.benchmark import report
from byovla_jax.runs import cli, compile_cache

ALIASES = ("methods", "conditions", "trials", "seed", "split", "trial_indices")
COMPILE_SUMMARY_TOP = 6  # the most expensive jitted functions the job's last lines name
FIGURES = "success_rates, success_heatmap, example_frames, delta_scatter, removal_sets_frames"


class BenchmarkJob:
    """The flags and main of one benchmark (define it once per process: absl's flags are
    global).

    Args:
      evaluation: the simulator's evaluation module (the module docstring lists its names).
      config_file: the settings file (``get_config(arg)``), ``--config``'s default.
    """

    def __init__(self, evaluation: ModuleType, config_file: pathlib.Path):
        self.evaluation, self.config_file = evaluation, pathlib.Path(config_file)
        main_dir, smoke_dir = evaluation.MAIN_OUTPUT_DIR, evaluation.SMOKE_OUTPUT_DIR
        self._config = config_flags.DEFINE_config_file(
            "config", str(self.config_file), "benchmark settings"
        )
        self._output_dir = flags.DEFINE_string(
            "output_dir",
            None,
            f"results and figures (default {main_dir}; with --smoke {smoke_dir})",
        )
        self._smoke = flags.DEFINE_bool("smoke", False, f"short for --config={config_file}:smoke")
        conditions = ", ".join(evaluation.CONDITIONS)
        self._aliases = dict(
            methods=flags.DEFINE_string("methods", None, "comma-separated methods (default: all)"),
            conditions=flags.DEFINE_string(
                "conditions", None, f"comma-separated conditions ({conditions}; default: all)"
            ),
            trials=flags.DEFINE_integer("trials", None, "episodes per method x condition"),
            seed=flags.DEFINE_integer("seed", None, "seed of the trials' keys"),
            split=flags.DEFINE_string(
                "split", None, "the protocol's split (evaluation by default, or screening)"
            ),
            trial_indices=flags.DEFINE_string(
                "trial_indices", None, "re-run only these trials of every cell, e.g. 3,17"
            ),
        )
        self._resume = flags.DEFINE_bool(
            "resume",
            False,
            "reuse the cells a stopped run saved in --output_dir/cells (same settings only)",
        )
        self._platform = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
        self._cache = flags.DEFINE_string(
            "compilation_cache",
            compile_cache.DEFAULT_DIR,
            "JAX's persistent compilation cache folder (a warm start reuses its programs); '' off",
        )
        self._readme = flags.DEFINE_string(
            "update_readme", None, "with --replot: rewrite this README's generated results block"
        )
        self._replot = flags.DEFINE_bool(
            "replot", False, "redraw results.md and the figures in --output_dir from results.json"
        )

    def replot(self) -> None:
        """``--replot``: redraws results.md and the figures (and a README's results block)."""
        out = self._output_dir.value or self.evaluation.MAIN_OUTPUT_DIR
        try:
            print(self.evaluation.replot(out))
            if self._readme.value:
                results = json.loads((pathlib.Path(out) / "results.json").read_text())
                report.update_readme(self._readme.value, results)
                print(f"rewrote the results block of {self._readme.value}")
        except (FileNotFoundError, ValueError) as e:
            raise app.UsageError(str(e)) from None
        print(f"redrew results.md and the figures ({FIGURES}) in {out}")

    def config(self):
        """The run's settings: the config file (or its smoke), overrides and aliases applied."""
        config = self._config.value
        if self._smoke.value:
            if flags.FLAGS["config"].present:
                raise app.UsageError("--smoke and --config both choose the config; give one")
            config = cli.with_overrides(cli.load_config(self.config_file, "smoke"))
        config = cli.apply_aliases(config, self._aliases)
        if self._resume.value:
            with config.unlocked():  # a config file's ConfigDict is locked
                config.resume = True
        return config

    def main(self, argv) -> None:
        """The absl main: ``--replot`` redraws saved results, otherwise runs the benchmark."""
        if len(argv) > 1:
            raise app.UsageError(f"unexpected arguments: {argv[1:]}")
        if self._replot.value:
            return self.replot()
        config = self.config()
        cli.force_platform(self._platform.value)
        try:
            self.evaluation.validate(config)
            output_dir = self.evaluation.choose_output_dir(
                self._output_dir.value, self._smoke.value
            )
        except ValueError as e:
            raise app.UsageError(str(e)) from None
        if self._cache.value:
            print(f"JAX's persistent compilation cache: {compile_cache.enable(self._cache.value)}")
        counter = compile_cache.CompileCounter().start()
        try:
            self.evaluation.run(config, output_dir)
        finally:
            counter.stop()
            print(counter.summary(top=COMPILE_SUMMARY_TOP))

    def run(self) -> None:
        """Parses the command line and runs ``main`` (console scripts and ``-m`` entries)."""
        cli.run(self.main)
