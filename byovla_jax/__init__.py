"""byovla-jax: BYOVLA (Bring Your Own VLA) in JAX.

    import byovla_jax as bv

    trained = bv.create_policy("octo", "/path/to/octo-base-1.5", dataset="bridge_dataset")
    localizer = bv.LOCALIZERS.create("vlm_grounded", vlm=vlm)   # VLM names + DINO/SAM2 masks
    byovla = bv.Byovla(trained.policy, localizer, bv.ByovlaConfig())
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

# public name -> "module:attribute" (the layer test reads these like the registries' tables)
_EXPORTS: dict[str, str] = {
    # Algorithm 1 and its settings
    "Byovla": "byovla_jax.byovla:Byovla",
    "ByovlaConfig": "byovla_jax.config:ByovlaConfig",
    "SELECTORS": "byovla_jax.selectors:SELECTORS",
    "PartSpec": "byovla_jax.settings:PartSpec",
    "ProbeConfig": "byovla_jax.probe:ProbeConfig",
    "run_probe": "byovla_jax.probe:run_probe",
    "RecolorConfig": "byovla_jax.editors.recolor:RecolorConfig",
    "BACKGROUND_EDITORS": "byovla_jax.editors.recolor:BACKGROUND_EDITORS",
    # the shared types
    "Region": "byovla_jax.types:Region",
    "RegionResult": "byovla_jax.types:RegionResult",
    "ProbeReport": "byovla_jax.types:ProbeReport",
    "annotate": "byovla_jax.types:annotate",
    "frame_info": "byovla_jax.types:frame_info",
    # policies, and building them by name
    "Policy": "byovla_jax.policies.base:Policy",
    "JaxPolicy": "byovla_jax.policies.base:JaxPolicy",
    "PureSampler": "byovla_jax.policies.base:PureSampler",
    "POLICIES": "byovla_jax.factory:POLICIES",
    "TrainedPolicy": "byovla_jax.factory:TrainedPolicy",
    "create_policy": "byovla_jax.factory:create_policy",
    "create_localizer": "byovla_jax.factory:create_localizer",
    # one spec of a run's parts (policy, localizer, BYOVLA's settings)
    "RunSpec": "byovla_jax.spec:RunSpec",
    # the other registries: every swappable part by name
    "LOCALIZERS": "byovla_jax.localize.base:LOCALIZERS",
    "OBJECT_EDITORS": "byovla_jax.editors.base:OBJECT_EDITORS",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    target = _EXPORTS.get(name)
    if target is None:
        raise AttributeError(f"module 'byovla_jax' has no attribute {name!r}")
    module, _, attr = target.partition(":")
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # the next lookup skips this function
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if TYPE_CHECKING:  # what type checkers and IDEs see (the names of __all__)
    from byovla_jax.byovla import Byovla  # noqa: F401
    from byovla_jax.config import ByovlaConfig  # noqa: F401
    from byovla_jax.editors.base import OBJECT_EDITORS  # noqa: F401
    from byovla_jax.editors.recolor import BACKGROUND_EDITORS, RecolorConfig  # noqa: F401
    from byovla_jax.factory import (  # noqa: F401
        POLICIES,
        TrainedPolicy,
        create_localizer,
        create_policy,
    )
    from byovla_jax.localize.base import LOCALIZERS  # noqa: F401
    from byovla_jax.policies.base import JaxPolicy, Policy, PureSampler  # noqa: F401
    from byovla_jax.probe import ProbeConfig, run_probe  # noqa: F401
    from byovla_jax.selectors import SELECTORS  # noqa: F401
    from byovla_jax.settings import PartSpec  # noqa: F401
    from byovla_jax.spec import RunSpec  # noqa: F401
    from byovla_jax.types import (  # noqa: F401
        ProbeReport,
        Region,
        RegionResult,
        annotate,
        frame_info,
    )
