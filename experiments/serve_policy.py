r"""Serve a policy, optionally wrapped in BYOVLA, to robots over openpi-client's protocol.

    python experiments/serve_policy.py --policy=kitchenette --byovla --host=127.0.0.1 --port=8000
    python experiments/serve_policy.py --policy=octo --byovla --config.localizer.name=vlm_grounded \
        --checkpoint=hf://rail-berkeley/octo-small-1.5 --host=0.0.0.0 --api_key=...
    python experiments/serve_policy.py --policy=openvla --checkpoint=/models/openvla-7b --byovla \
        --config.byovla.tau_object=0.004 --config.byovla.probe.num_samples=3
    # BYOVLA in front of a running openpi policy server (a middlebox; robots connect here):
    python experiments/serve_policy.py --policy=remote --remote=ws://gpu-box:8000 --byovla \
        --port=8001 --remote_keys=libero

The parts are one ``RunSpec``: the policy ``--policy`` (built by
``byovla_jax.factory.create_policy``; ``--checkpoint`` is its option ``path``, ``--dataset``
and ``--unnorm_key`` its options of those names when given; ``--remote`` is the remote
policy's path, ``--remote_keys`` and ``--remote_timeout`` its options ``keys`` and
``request_timeout``). BYOVLA's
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
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec

CONFIG_FILE = pathlib.Path(__file__).parent / "configs" / "serve_policy.py"

_CONFIG = config_flags.DEFINE_config_file("config", str(CONFIG_FILE), "BYOVLA and localizer")
_POLICY = flags.DEFINE_enum("policy", "kitchenette", POLICIES.names(), "what to serve")
_CHECKPOINT = flags.DEFINE_string(
    "checkpoint", "", "checkpoint folder (octo: also hf://...; kitchenette: default the shipped)"
)
_DATASET = flags.DEFINE_string(
    "dataset", "", "the policy's option dataset (octo: whose action statistics to use)"
)
_UNNORM = flags.DEFINE_string(
    "unnorm_key", "bridge_orig", "the policy's option unnorm_key (openvla: action statistics)"
)
_BYOVLA = flags.DEFINE_bool("byovla", False, "wrap the policy in BYOVLA (--config.byovla.*)")
_HOST = flags.DEFINE_string("host", "127.0.0.1", "interface to listen on (0.0.0.0: all)")
_PORT = flags.DEFINE_integer("port", 8000, "port (0: any free port)")
_API_KEY = flags.DEFINE_string(
    "api_key", None, "required API key (default: $BYOVLA_SERVER_API_KEY; empty: none)"
)
_SEED = flags.DEFINE_integer("seed", 0, "seed of episodes whose start sends none")
_FRESH_NOISE = flags.DEFINE_bool(
    "fresh_noise", False, "ignore requests' seeds, fresh noise per episode (a stock openpi server)"
)
_REMOTE = flags.DEFINE_string("remote", "", "--policy=remote: the server, ws://host:port")
_REMOTE_KEYS = flags.DEFINE_string(
    "remote_keys",
    "byovla",
    "--policy=remote: the server's observation keys (byovla, libero, droid)",
)
_REMOTE_TIMEOUT = flags.DEFINE_float(
    "remote_timeout", 30.0, "--policy=remote: seconds the server may take per request"
)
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
    """The text of an error (a KeyError's message without its quotes)."""
    return str(e.args[0]) if isinstance(e, KeyError) and e.args else str(e)


def byovla_spec(config) -> ByovlaSpec | None:
    """The BYOVLA wrapping of ``--config`` (None without ``--byovla``)."""
    if not _BYOVLA.value:
        return None
    try:
        return ByovlaSpec(config.byovla, config.localizer)
    except (KeyError, ValueError) as e:
        raise app.UsageError(f"--config.byovla / --config.localizer: {_message(e)}") from None


def policy_part(config) -> PartSpec:
    """The policy of the flags: ``--policy`` with ``--config.policy.options``, the path of
    ``--checkpoint`` and the option flags that were given (``--dataset``, ``--unnorm_key``;
    a policy that takes no such option says so)."""
    options = config.policy.options.to_dict()
    if _CHECKPOINT.value or _REMOTE.value:
        options["path"] = _REMOTE.value or _CHECKPOINT.value
    for holder in (_DATASET, _UNNORM):
        if flags.FLAGS[holder.name].present:
            options[holder.name] = holder.value
    remote = {"keys": _REMOTE_KEYS, "request_timeout": _REMOTE_TIMEOUT}
    for option, holder in remote.items():
        if flags.FLAGS[holder.name].present:
            options[option] = holder.value
    return PartSpec(_POLICY.value, options)


def run_spec(config) -> RunSpec:
    """The parts the flags and ``--config`` name, as a ``RunSpec`` (usage errors on bad ones)."""
    wrapping = byovla_spec(config)
    try:
        part = policy_part(config)
        return RunSpec(part, byovla=None) if wrapping is None else wrapping.run_spec(part)
    except (KeyError, ValueError) as e:
        raise app.UsageError(f"--policy={_POLICY.value}: {_message(e)}") from None


def served_policy(config) -> ServedPolicy:
    """The policy of the flags, ready to serve (a bad name or checkpoint: a usage error)."""
    spec = run_spec(config)
    try:
        return policies.serve(
            spec, seed=_SEED.value, image_key=_IMAGE_KEY.value, fresh_noise=_FRESH_NOISE.value
        )
    except (KeyError, ValueError, PathError, ConnectionError) as e:
        hint = "" if _CHECKPOINT.value else " (give it with --checkpoint)"
        raise app.UsageError(f"--policy={_POLICY.value}: {_message(e)}{hint}") from None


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
