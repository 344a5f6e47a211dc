"""The served policy: a policy of ``byovla_jax.factory`` by name, optionally in BYOVLA.

    served = build_served("kitchenette", byovla=True)               # the library's defaults
    served = build_served("octo", "hf://rail-berkeley/octo-small-1.5",
                          byovla=ByovlaSpec(ByovlaConfig(tau_object=0.004), "grid"))

The policy and the metadata the server announces about it (checkpoint, dataset, unnorm_key)
come from ``create_policy``. BYOVLA's settings are a ``ByovlaSpec``: a ``ByovlaConfig``
(thresholds, probe, selector and editors by name; its defaults are the library's, which
the kitchenette evaluation uses too) and the localizer each connection builds
(``client_regions`` by default: the regions the robot sends with each observation).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from byovla_jax.factory import create_policy
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy


def build_served(
    name: str,
    path: str = "",
    *,
    byovla: ByovlaSpec | bool | None = None,
    seed: int = 0,
    policy_options: Mapping[str, Any] | None = None,
    **served_options: Any,
) -> ServedPolicy:
    """``create_policy(name, path, **policy_options)`` ready to serve (``byovla=True``: in
    BYOVLA with ``ByovlaSpec()``'s defaults; None or False: the raw policy)."""
    trained = create_policy(name, path, **dict(policy_options or {}))
    spec = ByovlaSpec() if byovla is True else (byovla or None)
    return ServedPolicy(
        trained.policy, name, byovla=spec, seed=seed, info=dict(trained.metadata), **served_options
    )
