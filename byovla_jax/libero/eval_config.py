r"""LIBERO benchmark settings (``byovla_jax.libero.evaluation.run``).

    python experiments/libero_eval.py            # the protocol's table (this file)
    python experiments/libero_eval.py --smoke    # get_config("smoke"): seconds per cell
    python experiments/libero_eval.py --methods=vla --split=screening --trials=100 \
        --output_dir=outputs/libero_screening

BYOVLA's settings are ``c.byovla`` (``ByovlaConfig()``'s fields as a nested ConfigDict),
with the protocol's thresholds (``protocol.TAU``) in place of the paper's metres.
"""

import ml_collections

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.libero import evaluation as libero_eval
from byovla_jax.libero import protocol
from byovla_jax.libero.policy import SHIPPED_CHECKPOINT
from byovla_jax.runs.components import settings_config

ARGS = ("smoke",)


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    """The protocol's table (``protocol.DEFAULT_TRIALS`` paired trials per cell of the
    evaluation split), or ``"smoke"``: two short episodes per cell, every method and output."""
    c = ml_collections.ConfigDict()
    c.methods = ",".join(libero_eval.available_methods())
    c.conditions = ",".join(libero_eval.CONDITIONS)
    c.trials = protocol.DEFAULT_TRIALS  # trial i: task i % 10, initial state i // 10 of the split
    c.seed = 0
    c.split = "evaluation"  # or "screening", "calibration" (protocol.SPLIT_STATES)
    c.trial_indices = ""  # e.g. "3,17": re-run only these trials of every cell
    c.max_steps = protocol.HORIZON
    c.checkpoint = str(SHIPPED_CHECKPOINT)
    c.byovla = settings_config(ByovlaConfig())
    if protocol.TAU is not None:
        c.byovla.tau_object = protocol.TAU["object"]
        c.byovla.tau_background = protocol.TAU["background"]
    c.full_probe_every = 4  # policy calls between probes of byovla_full
    # The episodes' localizer: "oracle" reads LIBERO's segmentation from the frames
    # (libero/environment.py): every object and fixture but the goal's, and the floor,
    # table and walls.
    c.localizer = ml_collections.ConfigDict(
        {"name": "oracle", "options": {"include_backgrounds": True}}
    )
    c.example_size = protocol.FRAME_SIZE
    # After the cells: probe Delta vs the removal Delta of every object (and of all objects
    # together) on the first frames and on later frames of the raw policy's episodes.
    c.removal_analysis = True
    c.removal_later_every = 16
    c.removal_later_frames = 2
    if arg == "smoke":
        c.split = "screening"  # a smoke never runs an evaluation-split episode
        c.trials = 2
        c.max_steps = 8
        c.byovla.probe.num_samples = 2
        c.full_probe_every = 1
        c.removal_later_every = 1
        c.removal_later_frames = 1
    elif arg:
        raise ValueError(f"unknown libero_eval config {arg!r}; known: {', '.join(ARGS)}")
    return c
