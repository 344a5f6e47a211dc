"""The VLM's few-shot prompt and the parsing of its answer (no network: see ``vlm.py``).

    exemplars (image, task, the two lists) + query image and task -> ``build_messages``
    answer text -> ``parse_proposal`` -> ``Proposal(objects, backgrounds)``

Parsing is tolerant (code fences, surrounding prose) and validation strict (two lists of
short strings; empties and duplicates dropped). The errors of the VLM stage live here too.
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
import unicodedata
from collections.abc import Iterable, Sequence
from typing import Any

import cv2
import numpy as np

from byovla_jax.types import Image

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
        """The answer in the VLM's JSON layout: ``{OBJECTS_KEY: [...], BACKGROUNDS_KEY: [...]}``."""
        return {OBJECTS_KEY: list(self.objects), BACKGROUNDS_KEY: list(self.backgrounds)}

    @property
    def empty(self) -> bool:
        """True when the VLM named neither an object nor a background."""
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
        """The image as a ``data:<mime>;base64,...`` URL (a chat-completions image part's url)."""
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
    """sha256 hex digest of the exemplars in order: each image's sha256, its task and its lists.

    Part of ``VlmClient.cache_key``, so a cached answer is not reused for other exemplars.
    """
    h = hashlib.sha256()
    for ex in exemplars:
        h.update(hashlib.sha256(ex.image).digest())
        h.update(json.dumps([ex.task, ex.objects, ex.backgrounds]).encode())
    return h.hexdigest()
