"""Every policy the project can build, by name: ``create_policy(name, path, **options)``.

    analytic     ``BoxStatisticPolicy(**options)`` (no weights: demos and tests)
    octo         an Octo checkpoint: a folder (absolute, relative to the current directory,
                 ``~``) or ``hf://owner/name``; ``dataset`` picks the action statistics;
                 the other options go to ``OctoPolicy``
    kitchenette  the kitchenette's small Octo (``path`` default: the shipped checkpoint)
    openvla      a local openvla-7b folder (torch); ``unnorm_key`` picks the action
                 statistics; the other options go to ``load_openvla``

    trained = create_policy("octo", "hf://rail-berkeley/octo-small-1.5", dataset="bridge_dataset")
    trained.policy      # a Policy
    trained.metadata    # what a server announces about it: {"checkpoint", "dataset", ...}

The builders import what they load (the Octo model, torch and transformers, the kitchenette
package) when they are called, so importing this module imports none of them. ``POLICIES``
resolves its built-in names from ``POLICY_BUILTINS`` (see ``byovla_jax.registry``); code
outside the package adds a policy with ``POLICIES.register(name)``: a builder ``(path="",
**options) -> TrainedPolicy``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from byovla_jax.localize.base import LOCALIZERS as LIBRARY_LOCALIZERS
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.registry import Registry
from byovla_jax.settings import check_options, keyword_names


@dataclasses.dataclass(frozen=True)
class TrainedPolicy:
    """A built policy and what a server announces about it (checkpoint, dataset, ...)."""

    policy: Policy
    metadata: Mapping[str, Any] = dataclasses.field(default_factory=dict)


def analytic(path: str = "", **options: Any) -> TrainedPolicy:
    """``BoxStatisticPolicy(**options)`` (a ``box`` given as a list becomes a tuple)."""
    if path:
        raise ValueError(f"the analytic policy has no weights to load; got the path {path!r}")
    from byovla_jax.policies.analytic import BoxStatisticPolicy

    if "box" in options and not isinstance(options["box"], str):
        options["box"] = tuple(float(x) for x in options["box"])
    return TrainedPolicy(BoxStatisticPolicy(**options))


def octo(path: str = "", *, dataset: str = "", **options: Any) -> TrainedPolicy:
    """``OctoPolicy(load_octo(path), dataset=dataset, **options)`` (``dataset`` "": the
    adapter's default statistics)."""
    if not path:
        raise ValueError("the octo policy needs a checkpoint: a folder or an hf://owner/name path")
    from byovla_jax.models.octo import load_octo
    from byovla_jax.policies.octo import OctoPolicy

    model = load_octo(path)
    policy = OctoPolicy(model, **({"dataset": dataset} if dataset else {}), **options)
    return TrainedPolicy(policy, {"checkpoint": str(path), "dataset": policy.dataset})


def kitchenette(path: str = "", **options: Any) -> TrainedPolicy:
    """The kitchenette Octo of checkpoint ``path`` (default: the shipped one); ``options``
    go to ``OctoPolicy``."""
    from byovla_jax.kitchenette import policy as kitchenette_policy

    checkpoint = str(path or kitchenette_policy.SHIPPED_CHECKPOINT)
    policy = kitchenette_policy.load_policy(checkpoint, **options)
    return TrainedPolicy(policy, {"checkpoint": checkpoint, "dataset": policy.dataset})


def openvla(path: str = "", *, unnorm_key: str = "bridge_orig", **options: Any) -> TrainedPolicy:
    """``load_openvla(path, unnorm_key=unnorm_key, **options)``: a local openvla-7b folder."""
    if not path:
        raise ValueError("the openvla policy needs a checkpoint: a local openvla-7b folder")
    from byovla_jax.policies.openvla import load_openvla

    policy = load_openvla(path, unnorm_key=unnorm_key, **options)
    return TrainedPolicy(policy, {"checkpoint": str(path), "unnorm_key": unnorm_key})


# policy name -> its builder, as "module:attribute" (resolved on first use).
POLICY_BUILTINS: Mapping[str, str] = {
    "analytic": "byovla_jax.factory:analytic",
    "octo": "byovla_jax.factory:octo",
    "kitchenette": "byovla_jax.factory:kitchenette",
    "openvla": "byovla_jax.factory:openvla",
}
POLICIES: Registry[TrainedPolicy] = Registry("policy", POLICY_BUILTINS)


def create_policy(name: str, path: str = "", **options: Any) -> TrainedPolicy:
    """The policy ``name`` (a name in ``POLICIES``) loaded from ``path`` with ``options``.

    Raises:
      KeyError: an unknown name (the message lists the close and the known names).
      ValueError: a policy that needs a path got none, or bad options.
      byovla_jax.paths.PathError: the checkpoint is missing or incomplete (names the path).
    """
    return POLICIES.create(name, str(path or ""), **options)


# Every localizer by name: the library's (``byovla_jax.localize.LOCALIZERS``) and the ones a
# simulator provides, which read the truth its frames carry (the kitchenette's oracle).
LOCALIZER_BUILTINS: Mapping[str, str] = {
    "oracle": "byovla_jax.kitchenette.oracle:OracleLocalizer",
}
LOCALIZERS: Registry[Localizer] = Registry(
    "localizer", LOCALIZER_BUILTINS, parent=LIBRARY_LOCALIZERS
)


def create_localizer(name: str, **options: Any) -> Localizer:
    """The localizer ``name`` (a name in ``LOCALIZERS``) built with ``options``.

    Raises:
      KeyError: an unknown name (the message lists the close and the known names).
      ValueError: an option the localizer does not take (names it and the known ones), or a
        localizer whose module cannot be imported.
    """
    factory = LOCALIZERS.get(name)
    check_options(options, keyword_names(factory), f"the localizer {name!r}")
    return factory(**options)
