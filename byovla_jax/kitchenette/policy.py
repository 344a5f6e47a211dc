"""The kitchenette's small Octo at inference: where the shipped checkpoint is and how it loads.

    load_model(path)   -> OctoModel (the Octo loader; a clear error names a missing checkpoint)

The policy itself (``OctoPolicy`` with the kitchenette's action statistics) comes from the
factory: ``byovla_jax.factory.create_policy("kitchenette", path, **options)``.

Imports no training code (no optax): serving, the evaluation and the policy factory read
the checkpoint through here; ``kitchenette.training`` writes it.
"""

from __future__ import annotations

import pathlib

from byovla_jax import paths
from byovla_jax.models.octo import OctoModel, load_octo

DATASET_NAME = "kitchenette"
SHIPPED_CHECKPOINT = pathlib.Path(__file__).resolve().parent / "assets" / "kitchenette_octo"


def load_model(path=SHIPPED_CHECKPOINT) -> OctoModel:
    """Loads a kitchenette checkpoint (str or Path; relative, ``~``) with the Octo loader."""
    try:
        return load_octo(path or SHIPPED_CHECKPOINT)
    except (paths.MissingPathError, paths.WrongFolderError) as e:
        how = "train one with `python experiments/train_kitchenette_policy.py --output_dir <dir>`"
        raise type(e)(f"no kitchenette checkpoint: {e}; {how}") from e
