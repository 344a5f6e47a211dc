"""A run's config (ml_collections, flags) and the ``RunSpec`` it describes.

A config file names its parts in flat, flag-friendly sections, and ``run_spec(config)`` is
the one function that turns them into a ``byovla_jax.spec.RunSpec``:

    policy:    ``{name, path, options}``: ``factory.create_policy(name, path=path,
               **options)`` ("analytic", "octo", "kitchenette", "openvla", "octo_random")
    localizer: ``{name, options}``: any name in ``factory.LOCALIZERS`` ("grid",
               "client_regions", "vlm_grounded", ...)
    byovla:    ``ByovlaConfig``'s fields (absent: the raw policy, as in a sweep)

``component_config(name, path, **options)`` writes a part's section and
``settings_config(ByovlaConfig())`` a settings dataclass's.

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

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.factory import create_localizer
from byovla_jax.localize.base import Localizer
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec


def run_spec(config: ml_collections.ConfigDict) -> RunSpec:
    """The ``RunSpec`` of a config's ``policy``, ``localizer`` and ``byovla`` sections (no
    ``byovla`` section, or None: the raw policy)."""
    byovla = config.get("byovla")
    return RunSpec(
        config.policy,
        config.localizer,
        None if byovla is None else ByovlaConfig.from_dict(byovla),
    )


def build_localizer(name: str, options: Mapping[str, Any] | None = None) -> Localizer:
    """``factory.create_localizer(name, **options)``: a localizer by registered name."""
    return create_localizer(name, **dict(options or {}))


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
