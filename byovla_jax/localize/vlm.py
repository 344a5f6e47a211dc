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

Command line (one query, prints the two lists as JSON):

  python -m byovla_jax.localize.vlm --image frame.png --instruction "put carrot on plate" \
      --base_url http://localhost:8000/v1 --model Qwen/Qwen2.5-VL-7B-Instruct
"""

from __future__ import annotations

import ast
import base64
import dataclasses
import hashlib
import json
import logging
import os
import pathlib
import re
import time
import unicodedata
from collections.abc import Iterable, Sequence
from typing import Any

import cv2
import numpy as np

from byovla_jax.types import Image
from byovla_jax.validate import check_images

log = logging.getLogger(__name__)

PROMPT_VERSION = "byovla-fewshot-v1"
DEFAULT_MODEL = "gpt-4o"
DEFAULT_EXEMPLAR_DIR = pathlib.Path(__file__).resolve().parent / "exemplars"

ENV_BASE_URL = "BYOVLA_VLM_BASE_URL"
ENV_MODEL = "BYOVLA_VLM_MODEL"
ENV_API_KEY = "BYOVLA_VLM_API_KEY"

OBJECTS_KEY = "not_relevant_objects"
BACKGROUNDS_KEY = "not_relevant_backgrounds"

# A name is a short noun phrase ("blue towel"); the prompt asks for one or two words.
MAX_NAME_WORDS = 4
MAX_NAME_CHARS = 40
MAX_NAMES_PER_LIST = 16
MAX_ANSWER_CHARS = 20_000

SYSTEM_TEXT = (
    "You are an assistant helping a robot determine what objects in the image are relevant "
    "for completing its task. You will be shown some text and images."
)
QUERY_TEXT = "The robotic arm in the image is given the following task: '{task}'."
ANSWER_TEXT = (
    "Provide a list of objects in the image that are not relevant for completing the task, "
    f"called '{OBJECTS_KEY}'. Then provide a list of backgrounds in the image that are not "
    f"relevant for completing the task, called '{BACKGROUNDS_KEY}'. Give your answer in the "
    "form of two different lists with one or two words per object. Answer with a single JSON "
    f'object and nothing else: {{"{OBJECTS_KEY}": [...], "{BACKGROUNDS_KEY}": [...]}}'
)

_MIME_BY_SUFFIX = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}


class VlmError(RuntimeError):
    """The VLM could not give a usable answer (the message says why)."""


class VlmUnreachableError(VlmError):
    """No connection to the server could be made."""


class VlmTimeoutError(VlmError):
    """The server did not answer within the per-request or overall time limit."""


class VlmResponseError(VlmError):
    """The server answered, but not with the two lists asked for."""


# --------------------------------------------------------------------------------------
# Names, proposals and parsing


@dataclasses.dataclass(frozen=True)
class Proposal:
    """The VLM's answer: names of task-irrelevant objects and backgrounds (cleaned)."""

    objects: tuple[str, ...]
    backgrounds: tuple[str, ...]

    def to_dict(self) -> dict[str, list[str]]:
        return {OBJECTS_KEY: list(self.objects), BACKGROUNDS_KEY: list(self.backgrounds)}

    @property
    def empty(self) -> bool:
        return not self.objects and not self.backgrounds


def clean_name(name: str) -> str:
    """Lower-cases a name and strips quotes, punctuation and extra spaces ('' when unusable).

    Dots are removed because the detector uses ". " to separate phrases.
    """
    s = unicodedata.normalize("NFKD", name.lower())
    s = "".join(c for c in s if not unicodedata.combining(c))  # "café" -> "cafe"
    s = re.sub(r"[\s_]+", " ", s)
    s = re.sub(r"[^a-z0-9 '\-/&]", " ", s)  # keep letters, digits and word joiners
    s = re.sub(r"\s+", " ", s).strip(" '-/&")
    if not s or len(s) > MAX_NAME_CHARS or len(s.split()) > MAX_NAME_WORDS:
        return ""
    return s


def clean_names(items: Iterable[Any], what: str, exclude: Iterable[str] = ()) -> tuple[str, ...]:
    """Cleans a list of names: drops non-strings, empties, over-long phrases and duplicates."""
    seen = set(exclude)
    out = []
    for item in items:
        if not isinstance(item, str):
            log.warning("dropping non-string %s entry %r", what, item)
            continue
        name = clean_name(item)
        if not name:
            if item.strip():
                log.warning("dropping unusable %s entry %r", what, item)
            continue
        if name in seen:
            continue
        seen.add(name)
        out.append(name)
    if len(out) > MAX_NAMES_PER_LIST:
        log.warning("keeping the first %d of %d %s", MAX_NAMES_PER_LIST, len(out), what)
        out = out[:MAX_NAMES_PER_LIST]
    return tuple(out)


def _as_list(value: Any, key: str) -> list[Any]:
    if isinstance(value, list | tuple):
        return list(value)
    if isinstance(value, str):  # "a, b and c" instead of a list
        return [p for p in re.split(r",|;|\band\b", value) if p.strip()]
    raise VlmResponseError(f"{key!r} must be a list of strings, got {type(value).__name__}")


def _json_objects(text: str) -> Iterable[dict]:
    """Yields every JSON object that starts at some '{' in ``text`` (first to last)."""
    decoder = json.JSONDecoder()
    for m in re.finditer(r"\{", text):
        try:
            obj, _ = decoder.raw_decode(text, m.start())
        except (json.JSONDecodeError, RecursionError):
            continue
        if isinstance(obj, dict):
            yield obj


def _list_after_key(text: str, key: str) -> list[Any] | None:
    """Finds ``key: [...]`` / ``key = [...]`` written loosely (Python quotes, no braces)."""
    m = re.search(rf"{key}['\"]?\s*[:=]\s*(\[[^\[\]]*\])", text)
    if not m:
        return None
    literal = m.group(1)
    for loads in (json.loads, ast.literal_eval):
        try:
            value = loads(literal)
        except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
            continue
        if isinstance(value, list):
            return value
    return None


def parse_proposal(text: str | None) -> Proposal:
    """Parses the VLM's answer into a ``Proposal``.

    Accepts a JSON object, optionally inside a code fence and surrounded by prose; falls back
    to ``not_relevant_objects: [...]`` lines. Both keys must be present (an empty list is a
    valid answer). A name given in both lists is kept as an object.

    Raises:
      VlmResponseError: naming what is missing or malformed.
    """
    if not isinstance(text, str) or not text.strip():
        raise VlmResponseError("the answer is empty")
    text = text[:MAX_ANSWER_CHARS]  # bounds the parsing work on a runaway answer
    fenced = re.findall(r"```[a-zA-Z]*\s*(.*?)```", text, flags=re.DOTALL)
    found: dict[str, Any] = {}
    for candidate in [*fenced, text]:
        for obj in _json_objects(candidate):
            if OBJECTS_KEY in obj or BACKGROUNDS_KEY in obj:
                found = obj
                break
        if found:
            break
    if not found:
        for key in (OBJECTS_KEY, BACKGROUNDS_KEY):
            value = _list_after_key(text, key)
            if value is not None:
                found[key] = value
    missing = [k for k in (OBJECTS_KEY, BACKGROUNDS_KEY) if k not in found]
    if missing:
        snippet = text.strip()[:200]
        raise VlmResponseError(f"the answer lacks {', '.join(map(repr, missing))}: {snippet!r}")
    objects = clean_names(_as_list(found[OBJECTS_KEY], OBJECTS_KEY), "objects")
    backgrounds = clean_names(
        _as_list(found[BACKGROUNDS_KEY], BACKGROUNDS_KEY), "backgrounds", exclude=objects
    )
    return Proposal(objects, backgrounds)


# --------------------------------------------------------------------------------------
# Exemplars and the prompt


@dataclasses.dataclass(frozen=True)
class Exemplar:
    """One few-shot demonstration: an encoded image, its task, and the two answer lists."""

    task: str
    image: bytes  # encoded PNG or JPEG
    mime: str
    objects: tuple[str, ...]
    backgrounds: tuple[str, ...]
    source: str = ""

    def data_url(self) -> str:
        return f"data:{self.mime};base64,{base64.b64encode(self.image).decode('ascii')}"


def load_exemplars(path: str | os.PathLike | None = None) -> tuple[Exemplar, ...]:
    """Loads exemplars from a folder holding ``exemplars.json`` (or from the JSON file itself).

    The file holds ``{"exemplars": [{"image": "relative/path.jpg", "task": "...",
    "not_relevant_objects": [...], "not_relevant_backgrounds": [...], "source": "..."}]}``;
    images are PNG or JPEG files, sent as they are stored. ``None`` loads the default set
    (first frames of real BridgeData V2 episodes).

    Raises:
      ValueError: naming the file and entry that is missing or malformed.
    """
    path = pathlib.Path(path) if path is not None else DEFAULT_EXEMPLAR_DIR
    index = path / "exemplars.json" if path.is_dir() else path
    if not index.is_file():
        raise ValueError(f"no exemplar index at {index}")
    try:
        spec = json.loads(index.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{index}: not valid JSON ({e})") from None
    entries = spec.get("exemplars") if isinstance(spec, dict) else spec
    if not isinstance(entries, list):
        raise ValueError(f"{index}: expected a list under 'exemplars'")
    out = []
    for i, entry in enumerate(entries):
        where = f"{index} entry {i}"
        if not isinstance(entry, dict):
            raise ValueError(f"{where}: expected an object")
        missing = [k for k in ("image", "task", OBJECTS_KEY, BACKGROUNDS_KEY) if k not in entry]
        if missing:
            raise ValueError(f"{where}: missing {', '.join(missing)}")
        image_path = index.parent / entry["image"]
        mime = _MIME_BY_SUFFIX.get(image_path.suffix.lower())
        if mime is None:
            raise ValueError(f"{where}: image must be .png/.jpg/.jpeg, got {image_path.name}")
        if not image_path.is_file():
            raise ValueError(f"{where}: image {image_path} not found")
        data = image_path.read_bytes()
        if cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) is None:
            raise ValueError(f"{where}: {image_path} is not a readable image")
        task = str(entry["task"]).strip()
        if not task:
            raise ValueError(f"{where}: empty task")
        for key in (OBJECTS_KEY, BACKGROUNDS_KEY):
            if not isinstance(entry[key], list):
                raise ValueError(f"{where}: {key} must be a list of strings")
        objects = clean_names(entry[OBJECTS_KEY], "objects")
        backgrounds = clean_names(entry[BACKGROUNDS_KEY], "backgrounds", exclude=objects)
        out.append(Exemplar(task, data, mime, objects, backgrounds, str(entry.get("source", ""))))
    return tuple(out)


def encode_png(image: Image) -> bytes:
    """uint8[H, W, 3] RGB -> PNG bytes (lossless, so the VLM sees the frame the robot saw)."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError("could not encode the image as PNG")
    return buf.tobytes()


def _image_part(url: str) -> dict[str, Any]:
    return {"type": "image_url", "image_url": {"url": url}}


def build_messages(image_png: bytes, instruction: str, exemplars: Sequence[Exemplar]) -> list[dict]:
    """The paper's few-shot prompt as chat-completions messages (one interleaved user turn)."""
    parts: list[dict[str, Any]] = []
    for i, ex in enumerate(exemplars, start=1):
        answer = json.dumps({OBJECTS_KEY: list(ex.objects), BACKGROUNDS_KEY: list(ex.backgrounds)})
        parts.append({"type": "text", "text": f"Example {i}. Task: '{ex.task}'\n\n{answer}"})
        parts.append(_image_part(ex.data_url()))
    query_url = f"data:image/png;base64,{base64.b64encode(image_png).decode('ascii')}"
    parts.append({"type": "text", "text": QUERY_TEXT.format(task=instruction.strip())})
    parts.append(_image_part(query_url))
    parts.append({"type": "text", "text": ANSWER_TEXT})
    return [{"role": "system", "content": SYSTEM_TEXT}, {"role": "user", "content": parts}]


def exemplar_digest(exemplars: Sequence[Exemplar]) -> str:
    h = hashlib.sha256()
    for ex in exemplars:
        h.update(hashlib.sha256(ex.image).digest())
        h.update(json.dumps([ex.task, ex.objects, ex.backgrounds]).encode())
    return h.hexdigest()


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
      request_timeout_s: limit for one HTTP request.
      total_timeout_s: limit for the whole query, retries and back-off included.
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
        request_timeout_s: float = 30.0,
        total_timeout_s: float = 120.0,
        max_attempts: int = 4,
        backoff_s: float = 1.0,
        max_backoff_s: float = 8.0,
        temperature: float = 0.0,
        max_tokens: int = 400,
        json_mode: bool = True,
        cache_dir: str | os.PathLike | None = None,
    ):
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
            err: VlmError = VlmTimeoutError(f"{where} did not answer in time {tries}")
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


# --------------------------------------------------------------------------------------
# Command line


def _main(argv: Sequence[str]) -> None:
    from absl import flags

    f = flags.FLAGS
    if len(argv) > 1:
        raise SystemExit(f"unexpected arguments: {argv[1:]}")
    image = cv2.imread(f.image, cv2.IMREAD_COLOR)
    if image is None:
        raise SystemExit(f"cannot read image {f.image}")
    client = VlmClient(
        model=f.model,
        base_url=f.base_url,
        api_key=os.environ.get(f.api_key_env) if f.api_key_env else None,
        exemplars=f.exemplars,
        cache_dir=f.cache_dir,
        total_timeout_s=f.timeout_s,
    )
    proposal = client.propose(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), f.instruction)
    print(json.dumps(proposal.to_dict(), indent=1))


def _define_flags() -> None:
    from absl import flags

    flags.DEFINE_string("image", None, "RGB image file (PNG/JPEG).", required=True)
    flags.DEFINE_string("instruction", None, "The robot's task.", required=True)
    flags.DEFINE_string("model", None, f"Model name (default ${ENV_MODEL} or {DEFAULT_MODEL}).")
    flags.DEFINE_string("base_url", None, f"Server URL (default ${ENV_BASE_URL}).")
    flags.DEFINE_string("api_key_env", ENV_API_KEY, "Environment variable holding the API key.")
    flags.DEFINE_string("exemplars", None, "Exemplar folder or JSON (default: bundled set).")
    flags.DEFINE_string("cache_dir", None, "Folder for cached answers.")
    flags.DEFINE_float("timeout_s", 120.0, "Overall time limit in seconds.")


if __name__ == "__main__":
    from absl import app

    _define_flags()
    app.run(_main)
