"""``ByovlaConfig``: the settings of Algorithm 1, in a module of their own.

The config names the parts (the selector, the object editor, the background editor) as
``PartSpec``s and holds the thresholds, the probe's settings and the probe schedule. It is
frozen and hashable, and travels as plain types (``to_dict`` / ``from_dict``) in run
files, sweeps and the server's metadata. ``for_policy`` adapts it to a deterministic
policy. The step core (``algorithm``) and the facade (``byovla.Byovla``) read it; it
imports neither.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from byovla_jax.editors.recolor import RecolorConfig
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig
from byovla_jax.settings import PartSpec, fields_from_dict, fields_to_dict


def _default_background_editor() -> PartSpec:
    return PartSpec("neutral_search", dataclasses.asdict(RecolorConfig()))


@dataclasses.dataclass(frozen=True)
class ByovlaConfig:
    """Settings of Algorithm 1 (frozen, hashable; ``to_dict``/``from_dict``: plain types).

    Attributes:
      tau_object, tau_background: sensitivity thresholds (metres; paper: 2 mm and 1 mm).
      selector: a name in ``SELECTORS`` ("probe" = BYOVLA, "all" = BYOVLA\\Sens, ...) and
        its keyword options, as a ``PartSpec`` (a plain name is accepted).
      probe_every: None probes once per episode (first frame); N probes every N frames.
      probe: the sensitivity probe's settings (K, weights, perturbations, buckets).
      object_editor: a name in ``OBJECT_EDITORS`` and its options (the editor's defaults).
      background_editor: a name in ``BACKGROUND_EDITORS`` and its options; the default is
        the neutral-colour search with every ``RecolorConfig`` field (see ``recolor``).
      fold_in_step: fold the frame index into the key of every frame.
      fallback_on_error: on a failure inside a stage, act on the unedited regions and say
        why (True), or re-raise (False).
      composite: edit once per probe, then composite the probe's clean pixels into each
        later frame under that frame's (tracked) masks of the regions selected, instead of
        editing every frame (the CGVD anchor's idea; ``stages.composite``). False (the
        paper): every frame edited.
    """

    tau_object: float = 0.002
    tau_background: float = 0.001
    selector: PartSpec = PartSpec("probe")
    probe_every: int | None = None
    probe: ProbeConfig = ProbeConfig()
    object_editor: PartSpec = PartSpec("opencv_telea")
    background_editor: PartSpec = dataclasses.field(default_factory=_default_background_editor)
    fold_in_step: bool = False
    fallback_on_error: bool = True
    composite: bool = False

    def __post_init__(self):
        for name in ("selector", "object_editor", "background_editor"):
            object.__setattr__(self, name, PartSpec.of(getattr(self, name), name))
        if not isinstance(self.probe, ProbeConfig):
            raise ValueError(f"probe must be a ProbeConfig, got {type(self.probe).__name__}")
        if not (self.tau_object >= 0 and self.tau_background >= 0):
            raise ValueError(
                f"thresholds must be >= 0, got {self.tau_object}, {self.tau_background}"
            )
        if self.probe_every is not None and (
            isinstance(self.probe_every, bool) or self.probe_every < 1
        ):
            raise ValueError(f"probe_every must be None or >= 1, got {self.probe_every!r}")

    def tau(self, kind: str) -> float:
        """The threshold of a region ``kind`` ("object" or "background"), in metres."""
        return self.tau_object if kind == "object" else self.tau_background

    @property
    def recolor(self) -> RecolorConfig:
        """The ``RecolorConfig`` fields among the background editor's options (the others
        at their defaults): the colour search's settings, and the shading with which a
        colour found at a probe is painted again by an editor without its own ``fill``."""
        names = {f.name for f in dataclasses.fields(RecolorConfig)}
        kwargs = self.background_editor.kwargs
        return RecolorConfig(**{k: v for k, v in kwargs.items() if k in names})

    def to_dict(self) -> dict[str, Any]:
        """Nested plain types (parts as ``{name, options}``, ``probe`` as a dict)."""
        return fields_to_dict(self)

    @classmethod
    def from_dict(cls, d) -> ByovlaConfig:
        """The config ``to_dict`` wrote (a Mapping or ConfigDict; missing fields: defaults)."""
        return fields_from_dict(cls, d, {"probe": ProbeConfig.from_dict})


def for_policy(config: ByovlaConfig, policy: Policy) -> ByovlaConfig:
    """``config`` with K = 1 for a deterministic policy (OpenVLA greedy decoding gives K
    identical samples)."""
    if policy.deterministic and config.probe.mode == "single" and config.probe.num_samples > 1:
        return dataclasses.replace(config, probe=dataclasses.replace(config.probe, num_samples=1))
    return config
