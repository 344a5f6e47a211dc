"""Policies to serve, by name, and the BYOVLA wrapping the server applies to them.

    kitchenette  the shipped kitchenette Octo (``path``: another kitchenette checkpoint)
    octo         an Octo checkpoint folder or ``hf://`` path; ``dataset`` picks the action
                 statistics
    openvla      a local openvla-7b folder (torch; ``unnorm_key`` picks the statistics)
    analytic     ``BoxStatisticPolicy`` (no weights: demos and tests)

BYOVLA's defaults are the library's (``ByovlaConfig``, the OpenCV inpainter), which the
kitchenette evaluation uses too. Localizers: ``client_regions`` (the default: regions sent
by the robot with each observation) or any other name in ``LOCALIZERS`` (``grid``,
``vlm_grounded``, ...), built once per connection.
"""

from __future__ import annotations

import functools
from typing import Any

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.localize.base import LOCALIZERS
from byovla_jax.localize.client_regions import ClientRegionsLocalizer
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy

POLICY_NAMES = ("kitchenette", "octo", "openvla", "analytic")


def load_policy(
    name: str, path: str = "", *, dataset: str = "", unnorm_key: str = "bridge_orig", **options
) -> tuple[Policy, dict[str, Any]]:
    """(policy, metadata info) for a name in ``POLICY_NAMES``."""
    if name == "kitchenette":
        from byovla_jax.kitchenette.evaluation import load_policy as load_kitchenette
        from byovla_jax.kitchenette.training import SHIPPED_CHECKPOINT

        checkpoint = path or str(SHIPPED_CHECKPOINT)
        return load_kitchenette(checkpoint), {"checkpoint": checkpoint}
    if name == "octo":
        if not path:
            raise ValueError("--policy=octo needs --checkpoint (a folder or hf:// path)")
        from byovla_jax.policies.octo import OctoPolicy

        policy = OctoPolicy(path, **({"dataset": dataset} if dataset else {}), **options)
        return policy, {"checkpoint": path, "dataset": policy.dataset}
    if name == "openvla":
        if not path:
            raise ValueError("--policy=openvla needs --checkpoint (a local openvla-7b folder)")
        from byovla_jax.policies.openvla_torch import load_openvla

        return load_openvla(path, unnorm_key=unnorm_key, **options), {
            "checkpoint": path,
            "unnorm_key": unnorm_key,
        }
    if name == "analytic":
        from byovla_jax.policies.analytic import BoxStatisticPolicy

        return BoxStatisticPolicy(**options), {}
    raise ValueError(f"unknown policy {name!r}; choose from {', '.join(POLICY_NAMES)}")


def default_byovla_settings() -> dict[str, Any]:
    """tau_object, tau_background, num_samples, object_editor: the library's defaults."""
    base = ByovlaConfig()
    return {
        "tau_object": base.tau_object,
        "tau_background": base.tau_background,
        "num_samples": base.probe.num_samples,
        "object_editor": "opencv_telea",
    }


def localizer_factory(name: str, options: dict[str, Any] | None = None):
    """A zero-argument factory of fresh localizers (one per connection)."""
    if name == "oracle":
        raise ValueError(
            "the oracle reads the simulator's state, which the server does not have: let the "
            "robot send the oracle's regions (the default localizer, client_regions)"
        )
    LOCALIZERS.get(name)  # an unknown name fails now, with the known ones
    return functools.partial(LOCALIZERS.create, name, **dict(options or {}))


def byovla_spec(
    name: str,
    *,
    selector: str = "probe",
    probe_every: int | None = None,
    localizer: str = ClientRegionsLocalizer.name,
    localizer_options: dict[str, Any] | None = None,
    background_editor: str = "neutral_search",
    **settings: Any,
) -> ByovlaSpec:
    """BYOVLA settings for policy ``name``: the defaults, overridden by ``settings``
    (``tau_object``, ``tau_background``, ``num_samples``, ``object_editor``; None keeps
    the default)."""
    del name  # every policy starts from the library's defaults
    s = default_byovla_settings()
    s.update({k: v for k, v in settings.items() if v is not None})
    unknown = set(s) - set(default_byovla_settings())
    if unknown:
        raise ValueError(f"unknown BYOVLA settings {sorted(unknown)}")
    config = ByovlaConfig(
        tau_object=float(s["tau_object"]),
        tau_background=float(s["tau_background"]),
        selector=selector,
        probe_every=probe_every,
        probe=ProbeConfig(num_samples=int(s["num_samples"])),
    )
    return ByovlaSpec(
        config=config,
        object_editor=s["object_editor"],
        background_editor=background_editor,
        localizer=localizer,
        localizer_factory=localizer_factory(localizer, localizer_options),
    )


def build_served(
    name: str,
    path: str = "",
    *,
    byovla: ByovlaSpec | bool = False,
    seed: int = 0,
    policy_options: dict[str, Any] | None = None,
    **served_options: Any,
) -> ServedPolicy:
    """Loads policy ``name`` and wraps it for serving (``byovla=True``: its defaults)."""
    policy, info = load_policy(name, path, **dict(policy_options or {}))
    spec = byovla_spec(name) if byovla is True else (byovla or None)
    return ServedPolicy(policy, name, byovla=spec, seed=seed, info=info, **served_options)
