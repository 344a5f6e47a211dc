r"""Serve a policy, optionally wrapped in BYOVLA, to robots over openpi-client's protocol.

    python experiments/serve_policy.py --policy=kitchenette --byovla --host=127.0.0.1 --port=8000
    python experiments/serve_policy.py --policy=octo --byovla --localizer=vlm_grounded \
        --checkpoint=hf://rail-berkeley/octo-small-1.5 --host=0.0.0.0 --api_key=...
    python experiments/serve_policy.py --policy=openvla --checkpoint=/models/openvla-7b --byovla

A robot connects with ``openpi_client.websocket_client_policy.WebsocketClientPolicy(host,
port, api_key)``, reads the metadata (image keys and size, action shape, BYOVLA settings)
and sends ``{"observation/image": uint8 [H, W, 3], "prompt": str, "regions": [...]}`` per
step; see ``byovla_jax/serving/`` and the README. Ctrl-C stops the server.
"""

from __future__ import annotations

import json
import logging
import os

from absl import app, flags

from byovla_jax.runs import cli
from byovla_jax.serving import policies
from byovla_jax.serving.server import DEFAULT_MAX_FRAME_BYTES, PolicyServer

_POLICY = flags.DEFINE_enum("policy", "kitchenette", policies.POLICY_NAMES, "what to serve")
_CHECKPOINT = flags.DEFINE_string(
    "checkpoint", "", "checkpoint folder (octo: also hf://...; kitchenette: default the shipped)"
)
_DATASET = flags.DEFINE_string("dataset", "", "octo: dataset whose action statistics to use")
_UNNORM = flags.DEFINE_string("unnorm_key", "bridge_orig", "openvla: action statistics key")
_POLICY_OPTIONS = flags.DEFINE_string("policy_options", "{}", "JSON: more policy arguments")
_BYOVLA = flags.DEFINE_bool("byovla", False, "wrap the policy in BYOVLA")
_SELECTOR = flags.DEFINE_string("selector", "probe", "BYOVLA selector: probe, all, gradcam")
_TAU_OBJECT = flags.DEFINE_float("tau_object", None, "object threshold (default: the policy's)")
_TAU_BACKGROUND = flags.DEFINE_float("tau_background", None, "background threshold")
_NUM_SAMPLES = flags.DEFINE_integer("num_samples", None, "K of the sensitivity probe")
_PROBE_EVERY = flags.DEFINE_integer("probe_every", 0, "probe every N frames (0: first only)")
_OBJECT_EDITOR = flags.DEFINE_string("object_editor", None, "object editor (opencv_telea, lama)")
_BACKGROUND_EDITOR = flags.DEFINE_string("background_editor", "neutral_search", "background")
_LOCALIZER = flags.DEFINE_string(
    "localizer", "client_regions", "client_regions (regions sent by the robot), grid, ..."
)
_LOCALIZER_OPTIONS = flags.DEFINE_string("localizer_options", "{}", "JSON: localizer arguments")
_HOST = flags.DEFINE_string("host", "127.0.0.1", "interface to listen on (0.0.0.0: all)")
_PORT = flags.DEFINE_integer("port", 8000, "port (0: any free port)")
_API_KEY = flags.DEFINE_string(
    "api_key", None, "required API key (default: $BYOVLA_SERVER_API_KEY; empty: none)"
)
_SEED = flags.DEFINE_integer("seed", 0, "seed of episodes whose start sends none")
_IMAGE_KEY = flags.DEFINE_string("image_key", "observation/image", "observation key of the image")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_MAX_FRAME = flags.DEFINE_integer("max_frame_bytes", DEFAULT_MAX_FRAME_BYTES, "frame size limit")


def _json(flag) -> dict:
    try:
        value = json.loads(flag.value)
    except json.JSONDecodeError as e:
        raise app.UsageError(f"--{flag.name} is not JSON: {e}") from None
    if not isinstance(value, dict):
        raise app.UsageError(f"--{flag.name} must be a JSON object")
    return value


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("byovla_jax.serving").setLevel(logging.INFO)
    name = _POLICY.value
    spec = None
    if _BYOVLA.value:
        spec = policies.byovla_spec(
            name,
            selector=_SELECTOR.value,
            probe_every=_PROBE_EVERY.value or None,
            localizer=_LOCALIZER.value,
            localizer_options=_json(_LOCALIZER_OPTIONS),
            background_editor=_BACKGROUND_EDITOR.value,
            tau_object=_TAU_OBJECT.value,
            tau_background=_TAU_BACKGROUND.value,
            num_samples=_NUM_SAMPLES.value,
            object_editor=_OBJECT_EDITOR.value,
        )
    options = _json(_POLICY_OPTIONS)
    if name == "octo" and _DATASET.value:
        options["dataset"] = _DATASET.value
    if name == "openvla":
        options["unnorm_key"] = _UNNORM.value
    served = policies.build_served(
        name,
        _CHECKPOINT.value,
        byovla=spec,
        seed=_SEED.value,
        policy_options=options,
        image_key=_IMAGE_KEY.value,
    )
    api_key = (
        _API_KEY.value if _API_KEY.value is not None else os.environ.get("BYOVLA_SERVER_API_KEY")
    )
    server = PolicyServer(
        served, _HOST.value, _PORT.value, api_key=api_key, max_frame_bytes=_MAX_FRAME.value
    )
    print(json.dumps(server.metadata(), indent=1, default=str), flush=True)
    server.serve_forever()


if __name__ == "__main__":
    app.run(main)
