"""Parts built by name from a run's config (sweeps and scripts choose them by flag).

    policy:    ``{name, path, options}``: ``byovla_jax.factory.create_policy(name, path,
               **options)`` ("analytic", "octo", "kitchenette", "openvla")
    localizer: ``{name, options}``: any name in ``LOCALIZERS`` ("grid", "fixed",
               "vlm_grounded", ...)

``settings_config(ByovlaConfig())`` is how a config file holds a settings dataclass.

Both registries resolve their built-in names lazily: heavy or optional pieces are imported
only when chosen, and a missing one raises a ValueError that says which module is absent.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any

import ml_collections
from ml_collections import config_dict

from byovla_jax.localize.base import LOCALIZERS, Localizer
from byovla_jax.settings import PartSpec


def build_localizer(name: str, options: Mapping[str, Any] | None = None) -> Localizer:
    """A localizer by registered name; ``options`` go to its constructor."""
    return LOCALIZERS.create(name, **dict(options or {}))


def component_config(name: str, path: str = "", **options: Any) -> ml_collections.ConfigDict:
    """How a config names a part: ``{name, path, options}`` (``create_policy``'s arguments;
    a localizer ignores ``path``)."""
    return ml_collections.ConfigDict(
        {"name": name, "path": path, "options": ml_collections.ConfigDict(options)}
    )


def _value_type(hint: Any) -> type:
    """The type a None-valued field takes from the command line (``int | None`` -> int)."""
    args = [a for a in typing.get_args(hint) if a is not type(None)]
    inner = args[0] if args else hint
    return typing.get_origin(inner) or inner


def settings_config(settings: Any) -> ml_collections.ConfigDict:
    """``settings.to_dict()`` (a ``ByovlaConfig``, a ``ProbeConfig``) as a ConfigDict whose
    fields all take ``--config.<path>=`` overrides: a None field (``probe_every``) becomes
    a typed placeholder, which plain ``None`` cannot be. ``type(settings).from_dict`` reads
    it back."""
    hints = typing.get_type_hints(type(settings))
    c = ml_collections.ConfigDict()
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if isinstance(value, PartSpec):
            value = ml_collections.ConfigDict(value.to_dict())
        elif dataclasses.is_dataclass(value):
            value = settings_config(value)
        elif value is None:
            value = config_dict.placeholder(_value_type(hints[f.name]))
        c[f.name] = value
    return c
