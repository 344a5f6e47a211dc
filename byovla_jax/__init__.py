"""byovla-jax: BYOVLA (Bring Your Own VLA) in JAX.

    import byovla_jax as bv

    policy, info = bv.create_policy("octo", "/path/to/octo-base-1.5")
    byovla = bv.Byovla(policy, bv.LOCALIZERS.create("vlm_grounded", vlm=...), bv.ByovlaConfig())
    actions, edited, report = byovla.act(jax.random.key(0), frame, "put the carrot on the plate")

Data flow (Algorithm 1 of the paper):

    localize/   names + masks of task-irrelevant regions      -> list[Region]
    probe.py    perturb each region, sample actions, Eq. 1    -> Delta per region
    editors/    inpaint sensitive objects, recolour backgrounds
    byovla.py   the wrapper policy that ties the three together

The names below load lazily (PEP 562): ``import byovla_jax`` imports nothing but this
module, and ``byovla_jax.Byovla`` imports Algorithm 1 and what it needs (JAX, NumPy,
OpenCV), never torch, transformers or matplotlib. See docs/architecture.md.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

# public name -> the module that defines it
_EXPORTS: dict[str, str] = {
    # Algorithm 1 and its settings
    "Byovla": "byovla_jax.byovla",
    "ByovlaConfig": "byovla_jax.byovla",
    "ProbeConfig": "byovla_jax.probe",
    "RecolorConfig": "byovla_jax.editors.recolor",
    "run_probe": "byovla_jax.probe",
    # the shared types
    "Region": "byovla_jax.types",
    "RegionResult": "byovla_jax.types",
    "ProbeReport": "byovla_jax.types",
    "annotate": "byovla_jax.types",
    "frame_info": "byovla_jax.types",
    # policies
    "Policy": "byovla_jax.policies.base",
    "JaxPolicy": "byovla_jax.policies.base",
    "PureSampler": "byovla_jax.policies.base",
    # the registries: every swappable part by name
    "SELECTORS": "byovla_jax.byovla",
    "LOCALIZERS": "byovla_jax.localize.base",
    "OBJECT_EDITORS": "byovla_jax.editors.base",
    "BACKGROUND_EDITORS": "byovla_jax.editors.recolor",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'byovla_jax' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next lookup skips this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # what type checkers and IDEs see
    from byovla_jax.byovla import SELECTORS, Byovla, ByovlaConfig
    from byovla_jax.editors.base import OBJECT_EDITORS
    from byovla_jax.editors.recolor import BACKGROUND_EDITORS, RecolorConfig
    from byovla_jax.localize.base import LOCALIZERS
    from byovla_jax.policies.base import JaxPolicy, Policy, PureSampler
    from byovla_jax.probe import ProbeConfig, run_probe
    from byovla_jax.types import ProbeReport, Region, RegionResult, annotate, frame_info
