"""Policies and localizers built by name from a config (sweeps and scripts choose by flag).

    policy:    "analytic"  a ``BoxStatisticPolicy`` (tests, demos; no weights)
               "octo"      ``OctoPolicy(load_octo(path), **options)`` (real runs)
    localizer: "grid"      ``GridLocalizer(rows, cols, kind)`` (real data without labels)
               any other name registered in ``LOCALIZERS`` (the VLM + segmentation stack,
               the simulator oracle), imported on demand.

Heavy or optional pieces are imported only when chosen, and a missing one raises a
ValueError that says which module is absent.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from byovla_jax.localize.base import LOCALIZERS, Localizer
from byovla_jax.localize.grid import GridLocalizer
from byovla_jax.policies.base import Policy
from byovla_jax.registry import Registry

POLICY_FACTORIES: Registry[Policy] = Registry("policy")

# Modules that register further localizers in LOCALIZERS when imported.
_LOCALIZER_MODULES = (
    "byovla_jax.localize.grounded",
    "byovla_jax.localize.vlm",
    "byovla_jax.localize.oracle",
)


def _import(module: str, what: str):
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ValueError(f"{what} needs the module {module}, which cannot be imported: {e}") from e


@POLICY_FACTORIES.register("analytic")
def _analytic(path: str = "", **options: Any) -> Policy:
    del path  # no weights
    mod = _import("byovla_jax.policies.analytic", "the analytic policy")
    if "box" in options and not isinstance(options["box"], str):
        options["box"] = tuple(float(x) for x in options["box"])
    return mod.BoxStatisticPolicy(**options)


@POLICY_FACTORIES.register("octo")
def _octo(path: str = "", **options: Any) -> Policy:
    if not path:
        raise ValueError("the octo policy needs a checkpoint path (policy.path)")
    load_octo = _import("byovla_jax.models.octo", "the octo policy").load_octo
    octo_policy = _import("byovla_jax.policies.octo", "the octo policy").OctoPolicy
    return octo_policy(load_octo(path), **options)


def build_policy(name: str, path: str = "", options: Mapping[str, Any] | None = None) -> Policy:
    """A policy by registered name; ``options`` go to its constructor."""
    return POLICY_FACTORIES.create(name, path, **dict(options or {}))


def build_localizer(name: str, options: Mapping[str, Any] | None = None) -> Localizer:
    """A localizer by registered name; ``options`` go to its constructor."""
    options = dict(options or {})
    if name == "grid":
        return GridLocalizer(**options)
    if name not in LOCALIZERS:
        for module in _LOCALIZER_MODULES:
            try:
                importlib.import_module(module)
            except ImportError:
                continue
    return LOCALIZERS.create(name, **options)
