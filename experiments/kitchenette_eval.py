"""The kitchenette benchmark: closed-loop success of the raw policy and BYOVLA variants.

    python experiments/kitchenette_eval.py                       # default: 50 trials per cell
    python experiments/kitchenette_eval.py --smoke               # seconds, every method
    python experiments/kitchenette_eval.py --methods=vla,byovla --conditions=objects \
        --config.trials=100 --output_dir=outputs/kitchenette_objects

Writes results.json, results.md, success_rates.png and example_frames.png to
``--output_dir``. The same flags give the same table. The logic lives in
``byovla_jax.runs.kitchenette_eval.run``.
"""

from __future__ import annotations

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from absl import app, flags  # noqa: E402
from ml_collections import config_flags  # noqa: E402

from byovla_jax.runs import kitchenette_eval as evaluate  # noqa: E402

_OUT = flags.DEFINE_string("output_dir", "outputs/kitchenette", "where results and figures go")
_METHODS = flags.DEFINE_string("methods", None, "comma-separated methods (default: all available)")
_CONDITIONS = flags.DEFINE_string(
    "conditions", None, "comma-separated conditions (nominal, objects, background; default: all)"
)
_TRIALS = flags.DEFINE_integer("trials", None, "episodes per method x condition")
_SEED = flags.DEFINE_integer("seed", None, "seed of scenes and policy noise")
_SMOKE = flags.DEFINE_bool("smoke", False, "tiny run (a few short episodes) for tests")
_CONFIG = config_flags.DEFINE_config_dict("config", evaluate.get_config())


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    config = evaluate.smoke_config() if _SMOKE.value else _CONFIG.value
    for name, flag in [
        ("methods", _METHODS),
        ("conditions", _CONDITIONS),
        ("trials", _TRIALS),
        ("seed", _SEED),
    ]:
        if flag.value is not None:
            config[name] = flag.value
    try:
        evaluate.validate(config)
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    evaluate.run(config, _OUT.value)


if __name__ == "__main__":
    app.run(main)
