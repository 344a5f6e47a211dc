"""The main job's settings, for ``--config=experiments/configs/kitchenette_eval.py[:smoke]``:
the package's own config file, ``byovla_jax/kitchenette/eval_config.py``, re-exported."""

from byovla_jax.kitchenette.eval_config import ARGS, get_config  # noqa: F401
