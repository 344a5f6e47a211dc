"""One spec of a run's parts: the policy, the localizer and BYOVLA's settings, as plain data.

    spec = RunSpec(
        policy=PartSpec("octo", {"path": "hf://rail-berkeley/octo-small-1.5",
                                 "dataset": "bridge_dataset"}),
        localizer=PartSpec("grid", {"rows": 3, "cols": 3}),
        byovla=ByovlaConfig(tau_object=0.004),        # None: the raw policy
    )
    trained = spec.create_policy()                    # factory.create_policy("octo", path=...)
    localizer = spec.create_localizer()               # factory.create_localizer("grid", ...)
    byovla = spec.create_byovla(trained.policy, localizer)
    RunSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec

Runs, sweeps, serving, the benchmarks and the scripts build their parts from a ``RunSpec``;
an ml_collections config keeps its own flags and turns them into one (``from_dict`` reads a
ConfigDict as well as a dict). A part is a registered name and its keyword options
(``PartSpec``); a policy's checkpoint is its option ``path``. Names are checked when the
spec is made (without importing the part), options when the part is built.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.factory import LOCALIZERS, POLICIES, TrainedPolicy, create_localizer
from byovla_jax.factory import create_policy as _create_policy
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.settings import PartSpec, plain_mapping

_FIELDS = ("policy", "localizer", "byovla")


def policy_spec(value: Any) -> PartSpec:
    """A policy's ``PartSpec`` from a name, a spec, a ``{name, options}`` mapping or the
    ``{name, path, options}`` mapping of ``runs.components.component_config`` (its ``path``
    becomes the option "path"; an empty path is dropped)."""
    if isinstance(value, (str, PartSpec)):
        return PartSpec.of(value, "policy")
    d = plain_mapping(value, "policy")
    path = d.pop("path", "")
    spec = PartSpec.of(d, "policy")
    if not path:
        return spec
    if "path" in spec.kwargs:
        raise ValueError("the policy's path is given twice: as path and as the option path")
    return spec.with_options(path=str(path))


def localizer_spec(value: Any) -> PartSpec:
    """A localizer's ``PartSpec`` from a name, a spec or a ``{name, options}`` mapping (the
    ``path`` of a ``component_config`` mapping must be empty: localizers take none)."""
    if isinstance(value, (str, PartSpec)):
        return PartSpec.of(value, "localizer")
    d = plain_mapping(value, "localizer")
    if d.pop("path", ""):
        raise ValueError("a localizer takes no path; give its settings as options")
    return PartSpec.of(d, "localizer")


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """The parts of a run: what acts, what finds the regions, and how BYOVLA edits.

    Attributes:
      policy: a name in ``factory.POLICIES`` and its options (the checkpoint is the option
        "path"), as a ``PartSpec``; a name, a ``{name, options}`` or a ``{name, path,
        options}`` mapping is accepted.
      localizer: a name in ``factory.LOCALIZERS`` and its options (a name or mapping is
        accepted); default ``client_regions``, the regions that come with each frame.
      byovla: Algorithm 1's settings (a ``ByovlaConfig``; its ``to_dict`` mapping is
        accepted); None runs the raw policy.

    Raises:
      KeyError: an unknown policy or localizer name (lists the close and the known names).
      ValueError: a malformed part or settings.
    """

    policy: PartSpec
    localizer: PartSpec = PartSpec("client_regions")
    byovla: ByovlaConfig | None = ByovlaConfig()

    def __post_init__(self):
        object.__setattr__(self, "policy", policy_spec(self.policy))
        object.__setattr__(self, "localizer", localizer_spec(self.localizer))
        if self.byovla is not None and not isinstance(self.byovla, ByovlaConfig):
            object.__setattr__(self, "byovla", ByovlaConfig.from_dict(self.byovla))
        POLICIES.check(self.policy.name)
        LOCALIZERS.check(self.localizer.name)

    @property
    def wraps(self) -> bool:
        """True when the policy runs inside BYOVLA (``byovla`` is set)."""
        return self.byovla is not None

    def to_dict(self) -> dict[str, Any]:
        """Plain types (dicts, lists or tuples, scalars, None) that ``json.dumps`` writes:
        ``{"policy": {name, options}, "localizer": {name, options}, "byovla": {...} | None}``."""
        return {
            "policy": self.policy.to_dict(),
            "localizer": self.localizer.to_dict(),
            "byovla": None if self.byovla is None else self.byovla.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | Any) -> RunSpec:
        """The spec ``to_dict`` wrote (a Mapping or ConfigDict; after a JSON round trip too).
        ``policy`` is required; a missing ``localizer`` or ``byovla`` takes its default."""
        d = plain_mapping(d, "a run spec")
        unknown = sorted(set(d) - set(_FIELDS))
        if unknown:
            raise ValueError(f"unknown run spec fields {unknown} (known: {', '.join(_FIELDS)})")
        if "policy" not in d:
            raise ValueError("a run spec needs a policy: {name, options}")
        return cls(**d)

    def replace(self, **changes: Any) -> RunSpec:
        """The same spec with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def create_policy(self) -> TrainedPolicy:
        """``factory.create_policy(name, **options)``: the policy and what a server announces
        about it."""
        return _create_policy(self.policy.name, **self.policy.kwargs)

    def create_localizer(self) -> Localizer:
        """A fresh localizer (``factory.create_localizer(name, **options)``), e.g. one per
        episode runner or per connection."""
        return create_localizer(self.localizer.name, **self.localizer.kwargs)

    def create_byovla(self, policy: Policy, localizer: Localizer | None = None) -> Byovla:
        """``Byovla(policy, localizer, byovla)`` (``localizer`` None: ``create_localizer()``).

        Raises:
          ValueError: the spec runs the raw policy (``byovla`` is None).
        """
        if self.byovla is None:
            raise ValueError("this run spec runs the raw policy (byovla=None): nothing to wrap")
        localizer = self.create_localizer() if localizer is None else localizer
        return Byovla(policy, localizer, self.byovla)

    def create_acting(self, policy: Policy | None = None) -> Policy:
        """What acts in the run: ``policy`` (default: ``create_policy().policy``) in BYOVLA,
        or the policy itself when ``byovla`` is None."""
        policy = self.create_policy().policy if policy is None else policy
        return policy if self.byovla is None else self.create_byovla(policy)
