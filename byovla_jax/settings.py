"""Settings as plain data: a part named with its options, and dataclass <-> dict conversion.

    PartSpec("opencv_ns", {"dilation": 4})    a registered part and its keyword options
    PartSpec.of("grid")                       a plain name, a {name, options} map or a spec
    spec.create(OBJECT_EDITORS)               OBJECT_EDITORS.create("opencv_ns", dilation=4)

A config file holds ``{name, options}`` maps and plain values; ``ByovlaConfig.from_dict``
and ``ProbeConfig.from_dict`` (built on ``fields_from_dict`` here) turn them back into the
frozen, hashable dataclasses the library runs on, and ``to_dict`` writes them out again.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
from collections.abc import Callable, Iterable, Mapping
from typing import Any


def plain_mapping(value: Any, what: str) -> dict[str, Any]:
    """A dict of ``value``: a Mapping or an ``ml_collections.ConfigDict`` (``to_dict``)."""
    if hasattr(value, "to_dict") and not isinstance(value, Mapping):
        value = value.to_dict()
    if not isinstance(value, Mapping):
        raise ValueError(f"{what} must be a mapping, got {type(value).__name__}: {value!r}")
    return dict(value)


class FrozenOptions(tuple):
    """A mapping option frozen as sorted (name, value) pairs (hashable; ``_thawed`` reads it
    back as a dict)."""

    __slots__ = ()


def _frozen(value: Any) -> Any:
    """``value`` made hashable: lists become tuples, mappings ``FrozenOptions``."""
    if isinstance(value, Mapping) or (hasattr(value, "to_dict") and hasattr(value, "keys")):
        items = plain_mapping(value, "an option").items()
        return FrozenOptions(sorted((str(k), _frozen(v)) for k, v in items))
    if isinstance(value, (list, tuple)):
        return tuple(_frozen(v) for v in value)
    return value


def _tuples(value: Any) -> Any:
    """``value`` with its lists made tuples (mappings left as they are)."""
    if isinstance(value, (list, tuple)):
        return tuple(_tuples(v) for v in value)
    return value


def _thawed(value: Any) -> Any:
    """The plain value ``_frozen`` froze (``FrozenOptions`` back to dicts)."""
    if isinstance(value, FrozenOptions):
        return {k: _thawed(v) for k, v in value}
    if isinstance(value, tuple):
        return tuple(_thawed(v) for v in value)
    return value


@dataclasses.dataclass(frozen=True)
class PartSpec:
    """A swappable part chosen by its registered name, with keyword options.

    Attributes:
      name: the name in the part's registry (``OBJECT_EDITORS``, ``SELECTORS``, ...).
      options: the factory's keyword arguments, stored as sorted (name, value) pairs so that
        a spec is hashable (lists become tuples, nested mappings ``FrozenOptions``); a
        mapping is accepted. ``kwargs`` gives them back as plain values.
    """

    name: str
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a part's name must be a non-empty string, got {self.name!r}")
        raw = self.options
        what = f"options of {self.name!r}"
        options = dict(raw) if isinstance(raw, (tuple, list)) else plain_mapping(raw, what)
        bad = [k for k in options if not isinstance(k, str)]
        if bad:
            raise ValueError(f"option names of {self.name!r} must be strings, got {bad}")
        frozen = tuple(sorted((k, _frozen(v)) for k, v in options.items()))
        for k, v in frozen:
            try:
                hash(v)
            except TypeError:
                raise ValueError(
                    f"option {k!r} of {self.name!r} must be plain data (numbers, strings, "
                    f"bools, None, sequences, mappings), got {type(v).__name__}: {v!r}"
                ) from None
        object.__setattr__(self, "options", frozen)

    @classmethod
    def of(cls, value: Any, what: str = "part") -> PartSpec:
        """A spec from a name, a ``{name, options}`` mapping (or ConfigDict) or a spec."""
        if isinstance(value, PartSpec):
            return value
        if isinstance(value, str):
            return cls(value)
        d = plain_mapping(value, what)
        unknown = set(d) - {"name", "options"}
        if unknown or "name" not in d:
            raise ValueError(
                f"{what} must be a name or a {{name, options}} mapping, got keys {sorted(d)}"
            )
        return cls(d["name"], plain_mapping(d.get("options") or {}, f"{what} options"))

    @property
    def kwargs(self) -> dict[str, Any]:
        """The options as keyword arguments (plain values: dicts, tuples, scalars)."""
        return {k: _thawed(v) for k, v in self.options}

    def with_options(self, **options: Any) -> PartSpec:
        """The same part with ``options`` set (the others kept)."""
        return PartSpec(self.name, {**self.kwargs, **options})

    def create(self, registry, *args: Any) -> Any:
        """``registry.create(name, *args, **options)``."""
        return registry.create(self.name, *args, **self.kwargs)

    def to_dict(self) -> dict[str, Any]:
        """``{"name": name, "options": {...}}`` in plain types (``PartSpec.of`` reads it)."""
        return {"name": self.name, "options": self.kwargs}


def keyword_names(target: Callable[..., Any]) -> frozenset[str] | None:
    """The keyword arguments ``target`` (a function or a class) takes; None when it takes
    any (``**kwargs``) or its signature cannot be read."""
    try:
        params = inspect.signature(target).parameters.values()
    except (TypeError, ValueError):
        return None
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return frozenset(p.name for p in params if p.kind in kinds)


def check_options(options: Iterable[str], known: Iterable[str] | None, what: str) -> None:
    """Nothing if every option name is in ``known`` (None: anything goes); else a
    ValueError that names the unknown options, the close names and the known ones."""
    if known is None:
        return
    known = sorted(known)
    unknown = sorted(set(options) - set(known))
    if not unknown:
        return
    close = sorted({c for u in unknown for c in difflib.get_close_matches(u, known, n=2)})
    hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
    raise ValueError(
        f"unknown option(s) {', '.join(map(repr, unknown))} of {what}{hint} "
        f"(known: {', '.join(known) or 'none'})"
    )


def fields_to_dict(config: Any) -> dict[str, Any]:
    """A frozen settings dataclass as nested plain types (fields with ``to_dict`` nest)."""
    out = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        out[f.name] = value.to_dict() if hasattr(value, "to_dict") else value
    return out


def fields_from_dict(
    cls: type, d: Any, nested: Mapping[str, Callable[[Any], Any]] | None = None
) -> Any:
    """``cls(**d)`` from what ``fields_to_dict`` wrote (a Mapping or ConfigDict).

    Missing fields keep their defaults; an unknown field is a ValueError naming it. Lists
    (a JSON round trip, a ConfigDict) become tuples; ``nested[field]`` converts a field's
    value (e.g. ``ProbeConfig.from_dict``).
    """
    d = plain_mapping(d, cls.__name__)
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(
            f"unknown {cls.__name__} fields {unknown} (known: {', '.join(sorted(known))})"
        )
    nested = nested or {}
    kwargs = {k: nested[k](v) if k in nested else _tuples(v) for k, v in d.items()}
    return cls(**kwargs)
