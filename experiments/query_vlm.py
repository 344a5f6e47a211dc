r"""One VLM query: the task-irrelevant objects and backgrounds of a frame, printed as JSON.

    python experiments/query_vlm.py --image=frame.png --instruction="put carrot on plate" \
        --base_url=http://localhost:8000/v1 --model=Qwen/Qwen2.5-VL-7B-Instruct

Server, model and key default to ``$BYOVLA_VLM_BASE_URL``, ``$BYOVLA_VLM_MODEL`` and
``$BYOVLA_VLM_API_KEY`` (see ``byovla_jax/localize/vlm.py``).
"""

from __future__ import annotations

import json
import os

from absl import app, flags

from byovla_jax.localize.vlm import DEFAULT_MODEL, ENV_API_KEY, ENV_BASE_URL, ENV_MODEL, VlmClient
from byovla_jax.runs.single_image import read_rgb

_IMAGE = flags.DEFINE_string("image", None, "RGB image file (PNG/JPEG).", required=True)
_INSTRUCTION = flags.DEFINE_string("instruction", None, "The robot's task.", required=True)
_MODEL = flags.DEFINE_string("model", None, f"Model (default ${ENV_MODEL} or {DEFAULT_MODEL}).")
_BASE_URL = flags.DEFINE_string("base_url", None, f"Server URL (default ${ENV_BASE_URL}).")
_API_KEY_ENV = flags.DEFINE_string("api_key_env", ENV_API_KEY, "Variable holding the API key.")
_EXEMPLARS = flags.DEFINE_string("exemplars", None, "Exemplar folder or JSON (default: bundled).")
_CACHE_DIR = flags.DEFINE_string("cache_dir", None, "Folder for cached answers.")
_TIMEOUT_S = flags.DEFINE_float("timeout_s", 120.0, "Overall time limit in seconds.")


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"unexpected arguments: {argv[1:]}")
    try:
        image = read_rgb(_IMAGE.value)
    except ValueError as e:
        raise app.UsageError(str(e)) from None
    client = VlmClient(
        model=_MODEL.value,
        base_url=_BASE_URL.value,
        api_key=os.environ.get(_API_KEY_ENV.value) if _API_KEY_ENV.value else None,
        exemplars=_EXEMPLARS.value,
        cache_dir=_CACHE_DIR.value,
        total_timeout_s=_TIMEOUT_S.value,
    )
    print(json.dumps(client.propose(image, _INSTRUCTION.value).to_dict(), indent=1))


if __name__ == "__main__":
    app.run(main)
