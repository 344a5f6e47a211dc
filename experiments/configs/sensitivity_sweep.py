r"""Offline sensitivity sweep settings (``byovla_jax.sweep.runner.run_sweep``).

    python experiments/sensitivity_sweep.py \
        --config=experiments/configs/sensitivity_sweep.py \
        --config.dataset.data_dir=tests/fixtures/bridge_debug/1.0.0 --config.frames=all \
        --output_dir=outputs/sweeps

``get_config("kitchenette")`` sweeps the simulator's first frames with the oracle's masks
(the frames carry them; the ``client_regions`` localizer reads them).
``get_config("kitchenette_calibration")`` is the kitchenette protocol's threshold calibration:
the shipped kitchenette policy probed on the first frames of the 60 training-distribution
scenes of the calibration split, as the evaluation probes (then
``experiments/calibrate_threshold.py`` on the rows gives ``protocol.TAU_CAL``):

    python experiments/sensitivity_sweep.py \
        --config=experiments/configs/sensitivity_sweep.py:kitchenette_calibration \
        --output_dir=experiments/results/kitchenette_tau
    python experiments/calibrate_threshold.py \
        --results=experiments/results/kitchenette_tau/sweep.jsonl \
        --output_dir=experiments/results/kitchenette_tau
"""

import ml_collections

from byovla_jax.probe import ProbeConfig
from byovla_jax.runs.components import component_config, settings_config

ARGS = ("kitchenette", "kitchenette_calibration")


def get_config(arg: str | None = None) -> ml_collections.ConfigDict:
    if arg and arg not in ARGS:
        raise ValueError(f"unknown sweep config {arg!r}; known: {', '.join(ARGS)}")
    c = ml_collections.ConfigDict()
    c.source = "rlds"  # a name in FRAME_SOURCES ("rlds", "kitchenette")
    c.dataset = ml_collections.ConfigDict()
    c.dataset.data_dir = ""  # TFDS version folder (or the dataset folder above it)
    c.dataset.split = "train"
    c.dataset.name = ""  # recorded in every row; default: the TFDS dataset name
    c.dataset.image_key = "observation/image_0"
    c.dataset.instruction_key = "language_instruction"
    c.dataset.start = 0  # episodes [start, stop)
    c.dataset.stop = -1  # -1: to the end
    c.frames = "first"  # "first" | "all" | "every:N" | "0,5,9" (steps)
    c.image_size = 0  # resize frames to image_size x image_size first (0: native)
    c.kitchenette = ml_collections.ConfigDict()  # source "kitchenette"
    c.kitchenette.num_episodes = 50
    c.kitchenette.condition = "objects"  # "nominal" | "objects" | "background"
    c.kitchenette.size = 64
    c.kitchenette.seed = 0
    c.kitchenette.split = ""  # "": legacy seeds; or a protocol split, e.g. "calibration"

    c.policy = component_config("analytic", box="top_left", noise_std=0.01)
    # "client_regions": the regions the frame source attached (the kitchenette's oracle)
    c.localizer = component_config("grid", rows=3, cols=3, kind="object")
    c.probe = settings_config(ProbeConfig())  # ProbeConfig's fields (--config.probe.<field>=)

    c.seed = 0
    c.batch_frames = 8  # frames per device per step
    c.num_devices = 0  # local devices to shard over (0: all)
    c.max_frames = 0  # stop after this many newly computed frames (0: no limit)
    c.results_path = "outputs/sweeps/sweep.jsonl"  # the script sets <output_dir>/sweep.jsonl
    c.progress = True

    c.distributed = ml_collections.ConfigDict()
    c.distributed.enabled = False
    c.distributed.coordinator_address = ""
    c.distributed.num_processes = 1
    c.distributed.process_id = 0
    c.distributed.initialization_timeout_s = 300  # joining the coordinator gives up after this

    if arg in ("kitchenette", "kitchenette_calibration"):
        c.source = "kitchenette"
        c.localizer = component_config("client_regions")
    if arg == "kitchenette_calibration":
        from byovla_jax.kitchenette import protocol, render
        from byovla_jax.kitchenette import training as kitchenette

        c.kitchenette.split = "calibration"
        c.kitchenette.num_episodes = protocol.CALIBRATION_SCENES
        c.kitchenette.size = render.DEFAULT_SIZE
        c.policy = component_config(
            "octo", str(kitchenette.SHIPPED_CHECKPOINT), dataset=kitchenette.DATASET_NAME
        )
    return c
