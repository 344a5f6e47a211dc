"""Step 1a: ask a vision-language model which regions of the first frame are task-irrelevant.

Data flow (once per episode):

  image uint8[H, W, 3] + instruction
    -> few-shot chat prompt (paper appendix): system text, K exemplars (task text, the two
       lists, the exemplar image as a base64 data URL), then the query task and image, and
       a request for JSON with ``not_relevant_objects`` and ``not_relevant_backgrounds``
    -> any OpenAI-compatible chat-completions server (OpenAI, vLLM, Ollama, ...) through the
       official ``openai`` client, with bounded retries and an overall deadline
    -> ``parse_proposal``: tolerant parsing (code fences, surrounding prose) and strict
       validation (two lists of short strings; empties and duplicates dropped)
    -> ``Proposal(objects, backgrounds)``, cached on disk by image hash, instruction, model,
       prompt version and exemplar set.

The names are then turned into masks by ``grounded.py`` on every probed frame.

Configuration: base URL, model and API key come from arguments, else from the environment
(``BYOVLA_VLM_BASE_URL``, ``BYOVLA_VLM_MODEL``, ``BYOVLA_VLM_API_KEY``; the usual
``OPENAI_BASE_URL`` / ``OPENAI_API_KEY`` are honoured as fallbacks). The key is handed to the
client only: it is never logged, cached or written anywhere.

The prompt, its exemplars and the parsing are in ``vlm_prompt.py`` (re-exported here).
Command line (one query, prints the two lists as JSON): ``experiments/query_vlm.py``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import pathlib
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from byovla_jax.localize.vlm_prompt import (  # re-exported: the VLM stage's names
    ANSWER_TEXT,
    BACKGROUNDS_KEY,
    DEFAULT_EXEMPLAR_DIR,
    DEFAULT_MODEL,
    ENV_API_KEY,
    ENV_BASE_URL,
    ENV_MODEL,
    MAX_ANSWER_CHARS,
    MAX_NAME_CHARS,
    MAX_NAME_WORDS,
    MAX_NAMES_PER_LIST,
    OBJECTS_KEY,
    PROMPT_VERSION,
    QUERY_TEXT,
    SYSTEM_TEXT,
    Exemplar,
    Proposal,
    VlmError,
    VlmResponseError,
    VlmTimeoutError,
    VlmUnreachableError,
    build_messages,
    clean_name,
    clean_names,
    encode_png,
    exemplar_digest,
    load_exemplars,
    parse_proposal,
)
from byovla_jax.types import Image
from byovla_jax.validate import check_images

__all__ = [
    "ANSWER_TEXT",
    "BACKGROUNDS_KEY",
    "DEFAULT_EXEMPLAR_DIR",
    "DEFAULT_MODEL",
    "DEFAULT_TOTAL_TIMEOUT_S",
    "ENV_API_KEY",
    "ENV_BASE_URL",
    "ENV_MODEL",
    "ENV_TIMEOUT_S",
    "Exemplar",
    "MAX_ANSWER_CHARS",
    "MAX_NAMES_PER_LIST",
    "MAX_NAME_CHARS",
    "MAX_NAME_WORDS",
    "OBJECTS_KEY",
    "PROMPT_VERSION",
    "Proposal",
    "QUERY_TEXT",
    "SYSTEM_TEXT",
    "VlmError",
    "VlmResponseError",
    "VlmTimeoutError",
    "VlmUnreachableError",
    "build_messages",
    "clean_name",
    "clean_names",
    "encode_png",
    "exemplar_digest",
    "load_exemplars",
    "parse_proposal",
    "VlmClient",
]

log = logging.getLogger(__name__)

# A robot waits for this answer at the start of an episode: fail fast, and say what to set.
DEFAULT_TOTAL_TIMEOUT_S = 20.0
ENV_TIMEOUT_S = "BYOVLA_VLM_TIMEOUT_S"  # overrides the default overall limit, in seconds

# --------------------------------------------------------------------------------------
# The client


def _first_env(*names: str) -> str | None:
    for name in names:
        value = os.environ.get(name)
        if value:
            return value
    return None


class VlmClient:
    """Few-shot irrelevant-region proposals from an OpenAI-compatible chat-completions server.

    Args:
      model: model name on the server (else ``$BYOVLA_VLM_MODEL``, else ``gpt-4o``).
      base_url: e.g. ``http://localhost:8000/v1`` (else ``$BYOVLA_VLM_BASE_URL``, else
        ``$OPENAI_BASE_URL``, else the OpenAI API).
      api_key: else ``$BYOVLA_VLM_API_KEY``, else ``$OPENAI_API_KEY``; servers that need none
        (a local vLLM/Ollama) may go without. Never logged or written.
      exemplars: the few-shot set (default: ``load_exemplars()``); pass ``()`` for zero-shot.
      request_timeout_s: limit for one HTTP request (default: half the overall limit).
      total_timeout_s: limit for the whole query, retries and back-off included (default
        ``$BYOVLA_VLM_TIMEOUT_S``, else 20 s: a robot waits for this at episode start).
      max_attempts: requests per query at most (1 = no retry).
      backoff_s, max_backoff_s: back-off doubles from ``backoff_s`` up to ``max_backoff_s``
        (a server's ``Retry-After`` is honoured within that cap).
      json_mode: ask for ``response_format={"type": "json_object"}``; dropped for the rest of
        the session when the server rejects it.
      cache_dir: folder for cached answers (None: no cache).
    """

    def __init__(
        self,
        model: str | None = None,
        base_url: str | None = None,
        api_key: str | None = None,
        *,
        exemplars: Sequence[Exemplar] | str | os.PathLike | None = None,
        request_timeout_s: float | None = None,
        total_timeout_s: float | None = None,
        max_attempts: int = 3,
        backoff_s: float = 1.0,
        max_backoff_s: float = 8.0,
        temperature: float = 0.0,
        max_tokens: int = 400,
        json_mode: bool = True,
        cache_dir: str | os.PathLike | None = None,
    ):
        if total_timeout_s is None:
            env = _first_env(ENV_TIMEOUT_S)
            try:
                total_timeout_s = float(env) if env else DEFAULT_TOTAL_TIMEOUT_S
            except ValueError:
                raise ValueError(
                    f"${ENV_TIMEOUT_S} must be a number of seconds, got {env!r}"
                ) from None
        if request_timeout_s is None:
            request_timeout_s = total_timeout_s / 2
        if request_timeout_s <= 0 or total_timeout_s <= 0:
            raise ValueError("timeouts must be positive")
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
        self.model = model or _first_env(ENV_MODEL) or DEFAULT_MODEL
        self.base_url = base_url or _first_env(ENV_BASE_URL, "OPENAI_BASE_URL")
        key = api_key or _first_env(ENV_API_KEY, "OPENAI_API_KEY")
        if key is None:
            if self.base_url is None:
                raise ValueError(
                    f"no API key for the OpenAI API: pass api_key= or set ${ENV_API_KEY} "
                    f"(or give base_url= for a server that needs none)"
                )
            key = "unused"  # the openai client insists on a key; keyless servers ignore it
        if exemplars is None or isinstance(exemplars, str | os.PathLike):
            exemplars = load_exemplars(exemplars)
        self.exemplars = tuple(exemplars)
        self.request_timeout_s = float(request_timeout_s)
        self.total_timeout_s = float(total_timeout_s)
        self.max_attempts = int(max_attempts)
        self.backoff_s = float(backoff_s)
        self.max_backoff_s = float(max_backoff_s)
        self.temperature = float(temperature)
        self.max_tokens = int(max_tokens)
        self.json_mode = bool(json_mode)
        self.cache_dir = pathlib.Path(cache_dir) if cache_dir is not None else None
        self._exemplar_digest = exemplar_digest(self.exemplars)

        import openai  # lazy: only this client needs it

        self._openai = openai
        self._client = openai.OpenAI(api_key=key, base_url=self.base_url, max_retries=0)

    def __repr__(self) -> str:  # no key in here
        return (
            f"VlmClient(model={self.model!r}, base_url={self.base_url!r}, "
            f"exemplars={len(self.exemplars)}, prompt={PROMPT_VERSION!r})"
        )

    # -- cache ---------------------------------------------------------------------------

    def cache_key(self, image: Image, instruction: str) -> str:
        """sha256 of (image bytes and shape, instruction, model, prompt version, exemplars)."""
        image = np.ascontiguousarray(image)
        fields = {
            "image": hashlib.sha256(image.tobytes()).hexdigest(),
            "shape": list(image.shape),
            "instruction": instruction.strip(),
            "model": self.model,
            "prompt": PROMPT_VERSION,
            "exemplars": self._exemplar_digest,
        }
        return hashlib.sha256(json.dumps(fields, sort_keys=True).encode()).hexdigest()

    def _cache_read(self, key: str) -> Proposal | None:
        if self.cache_dir is None:
            return None
        path = self.cache_dir / f"{key}.json"
        if not path.is_file():
            return None
        try:
            data = json.loads(path.read_text())
            objects, backgrounds = data[OBJECTS_KEY], data[BACKGROUNDS_KEY]
            if not (isinstance(objects, list) and isinstance(backgrounds, list)):
                raise TypeError("lists expected")
        except (OSError, ValueError, KeyError, TypeError):
            log.warning("ignoring unreadable cache entry %s", path)
            return None
        objects = clean_names(objects, "objects")
        return Proposal(objects, clean_names(backgrounds, "backgrounds", exclude=objects))

    def _cache_write(self, key: str, proposal: Proposal, instruction: str) -> None:
        if self.cache_dir is None:
            return
        record = {
            **proposal.to_dict(),
            "instruction": instruction,
            "model": self.model,
            "prompt_version": PROMPT_VERSION,
        }
        tmp = self.cache_dir / f".{key}.{os.getpid()}.tmp"
        try:
            self.cache_dir.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(record, indent=1))
            os.replace(tmp, self.cache_dir / f"{key}.json")  # atomic: no half-written entries
        except OSError as e:  # a full or read-only disk must not cost the answer
            log.warning("could not cache the answer in %s: %s", self.cache_dir, e)

    # -- query ---------------------------------------------------------------------------

    def propose(self, image: Image, instruction: str) -> Proposal:
        """Asks which objects/backgrounds in ``image`` are irrelevant to ``instruction``.

        Raises:
          ValueError: bad image or empty instruction.
          VlmUnreachableError, VlmTimeoutError, VlmResponseError, VlmError: after the bounded
            retries, with the reason.
        """
        check_images(image, name="image", batched=False)
        if not isinstance(instruction, str) or not instruction.strip():
            raise ValueError("instruction must be a non-empty string")
        key = self.cache_key(image, instruction)
        cached = self._cache_read(key)
        if cached is not None:
            return cached
        messages = build_messages(encode_png(image), instruction, self.exemplars)
        proposal = self._ask(messages)
        self._cache_write(key, proposal, instruction.strip())
        return proposal

    def _backoff(self, attempt: int, error: Exception | None) -> float:
        delay = self.backoff_s * 2.0**attempt
        response = getattr(error, "response", None)
        retry_after = response.headers.get("retry-after") if response is not None else None
        if retry_after is not None:
            try:
                delay = float(retry_after)
            except ValueError:
                pass
        return max(0.0, min(delay, self.max_backoff_s))

    def _ask(self, messages: list[dict]) -> Proposal:
        oa = self._openai
        deadline = time.monotonic() + self.total_timeout_s
        where = self.base_url or "the OpenAI API"
        last: Exception | None = None
        attempt = 0
        while attempt < self.max_attempts:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            kwargs: dict[str, Any] = {}
            if self.json_mode:
                kwargs["response_format"] = {"type": "json_object"}
            try:
                response = self._client.with_options(
                    timeout=min(self.request_timeout_s, remaining)
                ).chat.completions.create(
                    model=self.model,
                    messages=messages,
                    temperature=self.temperature,
                    max_tokens=self.max_tokens,
                    **kwargs,
                )
            except (oa.BadRequestError, oa.UnprocessableEntityError) as e:
                if self.json_mode:
                    # Servers without JSON mode reject response_format: ask again without it.
                    log.warning("%s rejected response_format (%s); retrying without", where, e)
                    self.json_mode = False  # flips once, so this loop stays bounded
                    continue
                raise VlmError(f"{where} rejected the request ({e.status_code}): {e}") from e
            except (oa.AuthenticationError, oa.PermissionDeniedError) as e:
                raise VlmError(f"{where} refused the API key ({e.status_code})") from e
            except oa.NotFoundError as e:
                raise VlmError(f"{where}: not found ({e}); check base_url and model") from e
            except (oa.APITimeoutError, oa.APIConnectionError, oa.RateLimitError) as e:
                last = e
            except oa.APIStatusError as e:
                if e.status_code < 500:
                    raise VlmError(f"{where} answered {e.status_code}: {e}") from e
                last = e
            else:
                try:
                    text = response.choices[0].message.content
                except (AttributeError, IndexError, TypeError):
                    text = None
                try:
                    return parse_proposal(text)
                except VlmResponseError as e:
                    log.warning("unusable answer from %s: %s", where, e)
                    last = e
            attempt += 1
            if attempt < self.max_attempts:
                delay = self._backoff(attempt - 1, last)
                if time.monotonic() + delay >= deadline:
                    break
                log.info("retrying %s in %.2f s after: %s", where, delay, last)
                time.sleep(delay)
        raise self._final_error(last, attempt, where)

    def _final_error(self, last: Exception | None, attempts: int, where: str) -> VlmError:
        oa = self._openai
        tries = f"after {attempts} attempt(s) within {self.total_timeout_s:g} s"
        if isinstance(last, oa.APITimeoutError) or last is None:
            err: VlmError = VlmTimeoutError(
                f"{where} did not answer in time {tries}; for a slower server raise the limit: "
                f"VlmClient(total_timeout_s=..., request_timeout_s=...) or ${ENV_TIMEOUT_S}"
            )
        elif isinstance(last, oa.APIConnectionError):
            err = VlmUnreachableError(f"cannot reach the VLM server at {where} {tries}: {last}")
        elif isinstance(last, VlmResponseError):
            err = VlmResponseError(f"no usable answer from {where} {tries}: {last}")
        elif isinstance(last, oa.RateLimitError):
            err = VlmError(f"{where} kept rate-limiting (429) {tries}")
        else:
            err = VlmError(f"{where} kept failing {tries}: {last}")
        err.__cause__ = last
        return err
