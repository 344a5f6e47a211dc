"""The served policy: a ``RunSpec``'s policy, built by the factory, optionally in BYOVLA.

    served = serve(RunSpec(PartSpec("kitchenette"), byovla=ByovlaConfig()))  # the defaults
    served = serve(RunSpec(PartSpec("octo", {"path": "hf://rail-berkeley/octo-small-1.5"}),
                           "grid", ByovlaConfig(tau_object=0.004)))
    served = build_served("kitchenette", byovla=True)        # the same, by name and path

The policy and the metadata the server announces about it (checkpoint, dataset, unnorm_key)
come from ``create_policy``. BYOVLA's settings are the spec's ``ByovlaConfig`` (thresholds,
probe, selector and editors by name; its defaults are the library's, which the kitchenette
evaluation uses too) and its localizer, built once per connection (``client_regions`` by
default: the regions the robot sends with each observation); ``ByovlaSpec.of(spec)`` is
that part of the spec.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from byovla_jax.serving.session import ByovlaSpec, ServedPolicy
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec


def serve(spec: RunSpec, *, seed: int = 0, **served_options: Any) -> ServedPolicy:
    """The spec's policy ready to serve (in BYOVLA unless ``spec.byovla`` is None);
    ``served_options`` go to ``ServedPolicy`` (``image_key``)."""
    wrapping = ByovlaSpec.of(spec)  # refuses parts that need what only a simulator has
    trained = spec.create_policy()
    return ServedPolicy(
        trained.policy,
        spec.policy.name,
        byovla=wrapping,
        seed=seed,
        info=dict(trained.metadata),
        **served_options,
    )


def build_served(
    name: str,
    path: str = "",
    *,
    byovla: ByovlaSpec | bool | None = None,
    seed: int = 0,
    policy_options: Mapping[str, Any] | None = None,
    **served_options: Any,
) -> ServedPolicy:
    """``serve`` of the policy ``name`` at ``path`` with ``policy_options`` (``byovla=True``:
    in BYOVLA with ``ByovlaSpec()``'s defaults; None or False: the raw policy)."""
    options = dict(policy_options or {})
    if path:
        options["path"] = str(path)
    policy = PartSpec(name, options)
    wrapping = ByovlaSpec() if byovla is True else (byovla or None)
    spec = RunSpec(policy, byovla=None) if wrapping is None else wrapping.run_spec(policy)
    return serve(spec, seed=seed, **served_options)
