r"""Serve a policy, optionally wrapped in BYOVLA, to robots over openpi-client's protocol.

    python experiments/serve_policy.py --policy=kitchenette --byovla --host=127.0.0.1 --port=8000
    python experiments/serve_policy.py --policy=octo --byovla --config.localizer.name=vlm_grounded \
        --checkpoint=hf://rail-berkeley/octo-small-1.5 --host=0.0.0.0 --api_key=...
    python experiments/serve_policy.py --policy=openvla --checkpoint=/models/openvla-7b --byovla \
        --config.byovla.tau_object=0.004 --config.byovla.probe.num_samples=3

The policy is built by ``byovla_jax.factory.create_policy(--policy, --checkpoint)``. BYOVLA's
settings and the localizer are ``experiments/configs/serve_policy.py`` (``--config=<file>``,
fields overridden with ``--config.byovla.<field>=`` and ``--config.localizer.<field>=``); the
metadata announces them. A robot connects with
``openpi_client.websocket_client_policy.WebsocketClientPolicy(host, port, api_key)``, reads
the metadata (image keys and size, action shape, BYOVLA settings) and sends
``{"observation/image": uint8 [H, W, 3], "prompt": str, "regions": [...]}`` per step; see
``byovla_jax/serving/`` and the README. Requests of concurrent robots are batched
(``--max_batch``, ``--max_wait_ms``; ``byovla_jax/serving/batching.py``). Ctrl-C stops the
server.
"""

from __future__ import annotations

import json
import logging
import os
import pathlib

from absl import app, flags
from ml_collections import config_flags

from byovla_jax.factory import POLICIES
from byovla_jax.paths import PathError
from byovla_jax.runs import cli
from byovla_jax.serving import policies
from byovla_jax.serving.batching import DEFAULT_MAX_BATCH, DEFAULT_MAX_WAIT_MS
from byovla_jax.serving.server import DEFAULT_MAX_FRAME_BYTES, PolicyServer
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

CONFIG_FILE = pathlib.Path(__file__).parent / "configs" / "serve_policy.py"

_CONFIG = config_flags.DEFINE_config_file("config", str(CONFIG_FILE), "BYOVLA and localizer")
_POLICY = flags.DEFINE_enum("policy", "kitchenette", POLICIES.names(), "what to serve")
_CHECKPOINT = flags.DEFINE_string(
    "checkpoint", "", "checkpoint folder (octo: also hf://...; kitchenette: default the shipped)"
)
_DATASET = flags.DEFINE_string("dataset", "", "octo: dataset whose action statistics to use")
_UNNORM = flags.DEFINE_string("unnorm_key", "bridge_orig", "openvla: action statistics key")
_BYOVLA = flags.DEFINE_bool("byovla", False, "wrap the policy in BYOVLA (--config.byovla.*)")
_HOST = flags.DEFINE_string("host", "127.0.0.1", "interface to listen on (0.0.0.0: all)")
_PORT = flags.DEFINE_integer("port", 8000, "port (0: any free port)")
_API_KEY = flags.DEFINE_string(
    "api_key", None, "required API key (default: $BYOVLA_SERVER_API_KEY; empty: none)"
)
_SEED = flags.DEFINE_integer("seed", 0, "seed of episodes whose start sends none")
_IMAGE_KEY = flags.DEFINE_string("image_key", "observation/image", "observation key of the image")
_PLATFORM = flags.DEFINE_string("platform", None, "force a JAX platform (e.g. cpu)")
_MAX_FRAME = flags.DEFINE_integer("max_frame_bytes", DEFAULT_MAX_FRAME_BYTES, "frame size limit")
_MAX_BATCH = flags.DEFINE_integer(
    "max_batch", DEFAULT_MAX_BATCH, "most robots' requests in one model step (1: no batching)"
)
_MAX_WAIT = flags.DEFINE_float(
    "max_wait_ms", DEFAULT_MAX_WAIT_MS, "how long a batch waits for more robots' requests"
)


def _message(e: Exception) -> str:
    return str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)


def byovla_spec(config) -> ByovlaSpec | None:
    """The BYOVLA wrapping of ``--config`` (None without ``--byovla``)."""
    if not _BYOVLA.value:
        return None
    try:
        return ByovlaSpec(config.byovla, config.localizer)
    except (KeyError, ValueError) as e:
        raise app.UsageError(f"--config.byovla / --config.localizer: {_message(e)}") from None


def served_policy(config) -> ServedPolicy:
    """The policy of the flags, ready to serve (a bad name or checkpoint: a usage error)."""
    name = _POLICY.value
    options = config.policy.options.to_dict()
    if name == "octo" and _DATASET.value:
        options["dataset"] = _DATASET.value
    if name == "openvla":
        options["unnorm_key"] = _UNNORM.value
    spec = byovla_spec(config)
    try:
        return policies.build_served(
            name,
            _CHECKPOINT.value,
            byovla=spec,
            seed=_SEED.value,
            policy_options=options,
            image_key=_IMAGE_KEY.value,
        )
    except (KeyError, ValueError, PathError) as e:
        hint = "" if _CHECKPOINT.value else " (give it with --checkpoint)"
        raise app.UsageError(f"--policy={name}: {_message(e)}{hint}") from None


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    cli.force_platform(_PLATFORM.value)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("byovla_jax.serving").setLevel(logging.INFO)
    served = served_policy(_CONFIG.value)
    api_key = (
        _API_KEY.value if _API_KEY.value is not None else os.environ.get("BYOVLA_SERVER_API_KEY")
    )
    try:
        server = PolicyServer(
            served,
            _HOST.value,
            _PORT.value,
            api_key=api_key,
            max_frame_bytes=_MAX_FRAME.value,
            max_batch=_MAX_BATCH.value,
            max_wait_ms=_MAX_WAIT.value,
        )
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    print(json.dumps(server.metadata(), indent=1, default=str), flush=True)
    server.serve_forever()


if __name__ == "__main__":
    cli.run(main)
