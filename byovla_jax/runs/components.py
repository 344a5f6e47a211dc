"""Policies and localizers built by name from a config (sweeps and scripts choose by flag).

    policy:    "analytic"  a ``BoxStatisticPolicy`` (tests, demos; no weights)
               "octo"      ``OctoPolicy(load_octo(path), **options)`` (real runs)
    localizer: any name in ``LOCALIZERS`` ("grid", "fixed", "vlm_grounded", "oracle")

Both registries resolve their built-in names lazily (``registry.BUILTINS``): heavy or
optional pieces are imported only when chosen, and a missing one raises a ValueError that
says which module is absent.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import ml_collections

from byovla_jax.localize.base import LOCALIZERS, Localizer
from byovla_jax.paths import PathError
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig
from byovla_jax.registry import Registry, resolve

POLICY_FACTORIES: Registry[Policy] = Registry("policy")


def analytic_policy(path: str = "", **options: Any) -> Policy:
    """A ``BoxStatisticPolicy`` (no weights: ``path`` is ignored)."""
    del path
    if "box" in options and not isinstance(options["box"], str):
        options["box"] = tuple(float(x) for x in options["box"])
    return resolve("byovla_jax.policies.analytic:BoxStatisticPolicy")(**options)


def octo_policy(path: str = "", **options: Any) -> Policy:
    """``OctoPolicy(load_octo(path), **options)``."""
    if not path:
        raise ValueError("the octo policy needs a checkpoint path (policy.path)")
    load_octo = resolve("byovla_jax.models.octo:load_octo")
    try:
        model = load_octo(path)  # relative (to the current directory), ~, hf://owner/name
    except PathError as e:
        raise type(e)(f"policy.path: {e}") from e
    return resolve("byovla_jax.policies.octo:OctoPolicy")(model, **options)


def build_policy(name: str, path: str = "", options: Mapping[str, Any] | None = None) -> Policy:
    """A policy by registered name; ``options`` go to its constructor."""
    return POLICY_FACTORIES.create(name, path, **dict(options or {}))


def build_localizer(name: str, options: Mapping[str, Any] | None = None) -> Localizer:
    """A localizer by registered name; ``options`` go to its constructor."""
    return LOCALIZERS.create(name, **dict(options or {}))


def component_config(name: str, path: str = "", **options: Any) -> ml_collections.ConfigDict:
    """How a config names a part: ``{name, path, options}`` (``build_policy``'s arguments)."""
    return ml_collections.ConfigDict(
        {"name": name, "path": path, "options": ml_collections.ConfigDict(options)}
    )


# ProbeConfig fields a run's config exposes (the rest keep their library defaults).
_PROBE_FIELDS = ("num_samples", "weights", "blur_sigma_frac", "noise_std", "mode")


def probe_config_dict() -> ml_collections.ConfigDict:
    """``ProbeConfig``'s defaults as a ConfigDict (``horizon`` 0: the whole chunk)."""
    defaults = ProbeConfig()
    c = ml_collections.ConfigDict({k: getattr(defaults, k) for k in _PROBE_FIELDS})
    c.horizon = defaults.horizon or 0
    return c


def probe_from_config(c: ml_collections.ConfigDict) -> ProbeConfig:
    """The ``ProbeConfig`` of a ``probe_config_dict`` (after command-line overrides)."""
    return ProbeConfig(
        num_samples=int(c.num_samples),
        weights=tuple(float(w) for w in c.weights),
        blur_sigma_frac=float(c.blur_sigma_frac),
        noise_std=float(c.noise_std),
        mode=c.mode,
        horizon=int(c.horizon) or None,
    )
