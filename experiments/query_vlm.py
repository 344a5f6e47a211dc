r"""One VLM query: the task-irrelevant objects and backgrounds of a frame, printed as JSON.

    python experiments/query_vlm.py --image=frame.png --instruction="put carrot on plate" \
        --base_url=http://localhost:8000/v1 --model=Qwen/Qwen2.5-VL-7B-Instruct

Server, model and key default to ``$BYOVLA_VLM_BASE_URL``, ``$BYOVLA_VLM_MODEL`` and
``$BYOVLA_VLM_API_KEY`` (see ``byovla_jax/localize/vlm.py``), the overall limit to
``$BYOVLA_VLM_TIMEOUT_S`` or 20 s. An error is one line on stderr (exit 1); ``--traceback``
shows the full traceback.
"""

from __future__ import annotations

import json
import os
import sys

from absl import app, flags

from byovla_jax.localize.vlm import (
    DEFAULT_MODEL,
    DEFAULT_TOTAL_TIMEOUT_S,
    ENV_API_KEY,
    ENV_BASE_URL,
    ENV_MODEL,
    ENV_TIMEOUT_S,
    VlmClient,
)
from byovla_jax.runs import cli
from byovla_jax.runs.single_image import read_rgb

_IMAGE = flags.DEFINE_string("image", None, "RGB image file (PNG/JPEG).", required=True)
_INSTRUCTION = flags.DEFINE_string("instruction", None, "The robot's task.", required=True)
_MODEL = flags.DEFINE_string("model", None, f"Model (default ${ENV_MODEL} or {DEFAULT_MODEL}).")
_BASE_URL = flags.DEFINE_string("base_url", None, f"Server URL (default ${ENV_BASE_URL}).")
_API_KEY_ENV = flags.DEFINE_string("api_key_env", ENV_API_KEY, "Variable holding the API key.")
_EXEMPLARS = flags.DEFINE_string("exemplars", None, "Exemplar folder or JSON (default: bundled).")
_CACHE_DIR = flags.DEFINE_string("cache_dir", None, "Folder for cached answers.")
_TIMEOUT_S = flags.DEFINE_float(
    "timeout_s",
    None,
    f"Overall time limit in seconds (default ${ENV_TIMEOUT_S} or {DEFAULT_TOTAL_TIMEOUT_S:g}).",
)
_TRACEBACK = flags.DEFINE_bool("traceback", False, "On an error, show the full traceback.")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    try:
        image = read_rgb(_IMAGE.value)
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    try:
        client = VlmClient(
            model=_MODEL.value,
            base_url=_BASE_URL.value,
            api_key=os.environ.get(_API_KEY_ENV.value) if _API_KEY_ENV.value else None,
            exemplars=_EXEMPLARS.value,
            cache_dir=_CACHE_DIR.value,
            total_timeout_s=_TIMEOUT_S.value,
        )
        proposal = client.propose(image, _INSTRUCTION.value)
    except Exception as e:  # one line for the user; the traceback behind --traceback
        if _TRACEBACK.value:
            raise
        text = " ".join(str(e).split())
        print(f"query_vlm: {type(e).__name__}: {text} (--traceback for details)", file=sys.stderr)
        sys.exit(1)
    print(json.dumps(proposal.to_dict(), indent=1))


if __name__ == "__main__":
    cli.run(main)
