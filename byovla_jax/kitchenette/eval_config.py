r"""Kitchenette benchmark settings (``byovla_jax.kitchenette.evaluation.run``).

The main job's config file: ``python -m byovla_jax.kitchenette`` (an installed package) and
``python experiments/kitchenette_eval.py`` (a checkout) both load it, and
``experiments/configs/kitchenette_eval.py`` re-exports it for ``--config=`` paths.

    python -m byovla_jax.kitchenette          # this file: 100 paired trials per cell
    python -m byovla_jax.kitchenette --smoke  # get_config("smoke")
    python -m byovla_jax.kitchenette --config=byovla_jax/kitchenette/eval_config.py:v4
    python experiments/kitchenette_eval.py --methods=vla,byovla --conditions=objects \
        --config.max_steps=80 --output_dir=outputs/kitchenette_objects

BYOVLA's settings are ``c.byovla``: ``ByovlaConfig()``'s fields (the library's defaults) as a
nested ConfigDict, e.g. ``--config.byovla.tau_object=0.004``,
``--config.byovla.probe.num_samples=3``, ``--config.byovla.object_editor.name=opencv_ns``;
each method derives its own settings from them (``benchmark.methods.byovla_config``).
The oracle's noise defaults to ``OracleConfig``'s.

``"v4"`` (and ``"v4_smoke"``, its smoke run) is kitchenette v4's table (issue 39): the
default settings with coarser padding, so the job compiles fewer programs (the probe's
regions and frames and the colour search's rounds padded to ``padding.COARSE_BUCKETS``,
powers of two; its episodes are not the v3 table's bit for bit), and the reference editor's
committed reference (``config.references``: ``kitchenette.reference.REFERENCE_FILE``).
"""

import ml_collections

from byovla_jax import padding
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import evaluation as kitchenette_eval
from byovla_jax.kitchenette import protocol
from byovla_jax.kitchenette.oracle import OracleConfig
from byovla_jax.kitchenette.policy import SHIPPED_CHECKPOINT
from byovla_jax.kitchenette.reference import REFERENCE_FILE
from byovla_jax.runs.components import settings_config

ARGS = ("smoke", "v4", "v4_smoke")


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    """The default evaluation (100 paired trials per cell), or ``"smoke"``: a few short episodes per
    cell that exercise every method and output (the test suite); ``"v4"``: v4's table
    (``v4_settings``), ``"v4_smoke"`` its smoke run."""
    if arg not in (None, "", *ARGS):
        raise ValueError(f"unknown kitchenette_eval config {arg!r}; known: {', '.join(ARGS)}")
    oracle = OracleConfig()
    c = ml_collections.ConfigDict()
    c.methods = ",".join(kitchenette_eval.available_methods())
    c.conditions = ",".join(kitchenette_eval.CONDITIONS)
    c.trials = protocol.DEFAULT_TRIALS  # paired trials per cell, alternating the two tasks
    c.seed = 0
    c.split = "evaluation"  # or "screening" (the raw policy's screening seeds, protocol.py)
    c.trial_indices = ""  # e.g. "3,17": re-run only these trials of every cell
    c.max_steps = protocol.HORIZON
    c.checkpoint = str(SHIPPED_CHECKPOINT)
    c.byovla = settings_config(ByovlaConfig())  # thresholds, the probe (K), the editors
    c.full_probe_every = 4  # policy calls between probes of byovla_full
    # The episodes' localizer, built by name like every localizer (one per episode):
    # LOCALIZERS.create(name, **options). "oracle": the simulator's truth, read from the frames
    # (byovla_jax/kitchenette/oracle.py), with its noise here; a method adds its own options
    # (benchmark.methods.localizer_spec: byovla_support_relevant treats the counter as
    # relevant). Another localizer replaces the options, e.g.
    #   --config.localizer.name=vlm_sam3 \
    #   --config.localizer.options='{"segmenter_kwargs": {"model": "/path/to/sam3"}}'
    # (a VLM server and checkpoints needed; see byovla_jax/localize/).
    c.localizer = ml_collections.ConfigDict(
        {
            "name": "oracle",
            "options": {
                "miss_prob": oracle.miss_prob,
                "dilate_px": oracle.dilate_px,
                "erode_px": oracle.erode_px,
                "relevant_surfaces": (),  # byovla_support_relevant adds the counter
                "seed": oracle.seed,  # the seed of its noise (its own, not the run's)
            },
        }
    )
    c.example_size = 64
    # After the cells: probe Delta vs the counterfactual removal Delta of every distraction
    # region (and of all object regions together) on each trial's first frame
    # (byovla_jax/kitchenette/removal.py; results "removal") ...
    c.removal_analysis = True
    # ... and on later frames of the raw policy's own episodes: the state at the start of every
    # removal_later_every-th policy call, at most removal_later_frames per trial (0: none).
    c.removal_later_every = 4
    c.removal_later_frames = 3
    if arg in ("v4", "v4_smoke"):
        v4_settings(c)
    if arg in ("smoke", "v4_smoke"):
        c.trials = 2
        c.max_steps = 8
        c.byovla.probe.num_samples = 2
        c.full_probe_every = 1
        c.removal_later_every = 1  # the smoke run's one later frame: policy call 1
        c.removal_later_frames = 1
    return c


def v4_settings(c: ml_collections.ConfigDict) -> None:
    """Turns the default config ``c`` into v4's (in place): the probe's buckets (its regions
    and the frames of a batched probe) and the colour search's (the searches of a round)
    both ``padding.COARSE_BUCKETS``, and the reference editor's references the committed
    ``REFERENCE_FILE`` (a training-split scene, ``kitchenette.reference``)."""
    c.byovla.probe.buckets = padding.COARSE_BUCKETS
    c.byovla.background_editor.options.search_buckets = padding.COARSE_BUCKETS
    c.references = (str(REFERENCE_FILE),)
