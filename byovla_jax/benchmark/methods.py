"""The benchmark's methods: how each one names its parts (BYOVLA's settings, its localizer).

    vla                      the raw policy (no wrapper)
    byovla                   probe once per episode, edit Delta >= tau (tau: the config's)
    byovla_nosens            BYOVLA\\Sens: edit every task-irrelevant region, no probe
    byovla_full              probe every ``full_probe_every`` policy calls
    gradcam                  the "gradcam" selector (GradCAM saliency per region)
    byovla_tau_cal           BYOVLA with ``protocol.TAU_CAL`` (the paper's calibration)
    byovla_support_relevant  BYOVLA; the oracle treats the counter as task-relevant
    byovla_shade             BYOVLA; the background editor keeps the region's shading
    byovla_oracle_edit       BYOVLA's probe and selection; the oracle editor re-renders the
                             selected regions (objects removed, surfaces nominal)
    byovla_nosens_oracle_edit  every task-irrelevant region oracle-edited (no probe)
    byovla_plus              the group probe and its rule, the edit-consistent (recolour)
                             background probe, the shading-keeping background editor
    byovla_plus_group        byovla_plus without the recolour probe (noise, as BYOVLA)
    byovla_plus_recolour     byovla_plus without the group probe

``CANDIDATES`` holds kitchenette v4's candidate rows (objects always edited, the group
probe, the reference editor), built like the declared methods but not declared by any
protocol yet.

A method is its parts by name: ``byovla_config(method, config)`` (the run's BYOVLA settings
with the method's one change; the oracle-edit variants name the "oracle" object and
background editors, registered like any editor) and ``localizer_spec(method, config)`` (the
run's localizer with the method's options, e.g. ``byovla_support_relevant``'s
``relevant_surfaces``). A simulator's protocol declares which of them it runs (the
kitchenette's ``protocol.METHODS`` and ``protocol.VARIANTS``, before any result on the
policy).
"""

from __future__ import annotations

import dataclasses

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.selectors import SELECTORS
from byovla_jax.settings import PartSpec

ORACLE = PartSpec("oracle")  # the simulator's oracle parts (``benchmark.oracle``)


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """What distinguishes a method: its selector and the variant's one change."""

    selector: str
    probe_every: bool = False  # probe every ``config.full_probe_every`` calls
    calibrated_tau: bool = False  # thresholds from ``protocol.TAU_CAL``
    localizer_options: tuple[tuple[str, object], ...] = ()  # the method's localizer options
    shading: str = "flat"  # background editor's fill
    oracle_edit: bool = False  # the "oracle" object and background editors
    group_probe: bool = False  # the probe's group rows and the group rule (ProbeConfig.group)
    background_probe: str = "noise"  # ProbeConfig.background_perturbation
    reference_edit: bool = False  # the "reference" editors, the config's as their fallback


METHODS: dict[str, MethodSpec | None] = {
    "vla": None,
    "byovla": MethodSpec("probe"),
    "byovla_nosens": MethodSpec("all"),
    "byovla_full": MethodSpec("probe", probe_every=True),
    "gradcam": MethodSpec("gradcam"),
    "byovla_tau_cal": MethodSpec("probe", calibrated_tau=True),
    "byovla_support_relevant": MethodSpec(
        "probe", localizer_options=(("relevant_surfaces", ("counter",)),)
    ),
    "byovla_shade": MethodSpec("probe", shading="keep"),
    "byovla_oracle_edit": MethodSpec("probe", oracle_edit=True),
    "byovla_nosens_oracle_edit": MethodSpec("all", oracle_edit=True),
    "byovla_plus": MethodSpec(
        "probe", shading="keep", group_probe=True, background_probe="recolour"
    ),
    "byovla_plus_group": MethodSpec("probe", shading="keep", group_probe=True),
    "byovla_plus_recolour": MethodSpec("probe", shading="keep", background_probe="recolour"),
}

# The paper's methods; the others are variants (a simulator's protocol declares them).
BASELINES = ("vla", "byovla", "byovla_nosens", "byovla_full", "gradcam")
VARIANTS = tuple(m for m in METHODS if m not in BASELINES)

METHOD_LABELS = {
    "vla": "Octo (raw)",
    "byovla": "BYOVLA",
    "byovla_nosens": "BYOVLA\\Sens",
    "byovla_full": "BYOVLA-Full",
    "gradcam": "GradCAM",
    "byovla_tau_cal": "BYOVLA (calibrated tau)",
    "byovla_support_relevant": "BYOVLA (counter relevant)",
    "byovla_shade": "BYOVLA (shading kept)",
    "byovla_oracle_edit": "BYOVLA (oracle edit)",
    "byovla_nosens_oracle_edit": "BYOVLA\\Sens (oracle edit)",
    "byovla_plus": "BYOVLA+",
    "byovla_plus_group": "BYOVLA+ (group probe only)",
    "byovla_plus_recolour": "BYOVLA+ (recolour probe only)",
}


# Kitchenette v4's candidate rows (issue 39), not declared yet: a simulator's protocol
# declares the ones it runs, in one commit before any evaluation-split episode of them.
CANDIDATES: dict[str, MethodSpec] = {
    "byovla_objects_all": MethodSpec("objects_all"),
    "byovla_objects_all_group": MethodSpec("objects_all", shading="keep", group_probe=True),
    "byovla_reference": MethodSpec("probe", reference_edit=True),
    "byovla_objects_all_reference": MethodSpec(
        "objects_all", group_probe=True, reference_edit=True
    ),
}
CANDIDATE_LABELS = {
    "byovla_objects_all": "BYOVLA (objects all)",
    "byovla_objects_all_group": "BYOVLA (objects all, group probe, shading kept)",
    "byovla_reference": "BYOVLA (reference editor)",
    "byovla_objects_all_reference": "BYOVLA (objects all, group probe, reference editor)",
}


def method_spec(method: str) -> MethodSpec | None:
    """The ``MethodSpec`` of a declared method or a candidate row (KeyError otherwise)."""
    return METHODS[method] if method in METHODS else CANDIDATES[method]


def available_methods() -> tuple[str, ...]:
    """Every method whose selector is registered (``gradcam`` resolves lazily)."""
    return tuple(m for m, s in METHODS.items() if s is None or s.selector in SELECTORS)


def thresholds(method: str, config, calibrated_tau: dict | None = None) -> tuple[float, float]:
    """(tau_object, tau_background) of ``method``: the config's (``config.byovla``), or the
    simulator's calibrated ones (``calibrated_tau``: {"object", "background"})."""
    spec = method_spec(method)
    if spec is not None and spec.calibrated_tau:
        if calibrated_tau is None:
            raise ValueError(
                "byovla_tau_cal needs the calibrated thresholds: run the calibration sweep "
                "first (docs/kitchenette.md, 'Calibrated thresholds')"
            )
        return calibrated_tau["object"], calibrated_tau["background"]
    return config.byovla.tau_object, config.byovla.tau_background


def byovla_config(method: str, config, calibrated_tau: dict | None = None) -> ByovlaConfig:
    """The ``ByovlaConfig`` of a wrapped method: ``config.byovla`` with the method's
    selector, probe schedule, thresholds, probe options and editors (the background
    editor's shading; the "oracle" editors for the oracle-edit variants); ``ValueError``
    for ``vla``."""
    spec = method_spec(method)
    if spec is None:
        raise ValueError(f"method {method!r} runs the raw policy; it has no BYOVLA config")
    base = ByovlaConfig.from_dict(config.byovla)
    tau_object, tau_background = thresholds(method, config, calibrated_tau)
    editors = {"background_editor": base.background_editor.with_options(shading=spec.shading)}
    if spec.oracle_edit:
        editors = {"object_editor": ORACLE, "background_editor": ORACLE}
    if spec.reference_edit:
        editors = reference_editors(base, editors["background_editor"], config)
    return dataclasses.replace(
        base,
        tau_object=tau_object,
        tau_background=tau_background,
        selector=spec.selector,
        probe_every=config.full_probe_every if spec.probe_every else None,
        probe=dataclasses.replace(
            base.probe, group=spec.group_probe, background_perturbation=spec.background_probe
        ),
        **editors,
    )


def reference_editors(base: ByovlaConfig, background: PartSpec, config) -> dict[str, PartSpec]:
    """The "reference" object and background editors with the config's editors as their
    fallbacks; the references are ``config.references`` (files; none: the frames' own)."""
    references = tuple(config.get("references", ()) or ())
    return {
        "object_editor": PartSpec(
            "reference", {"references": references, "fallback": base.object_editor.to_dict()}
        ),
        "background_editor": PartSpec(
            "reference", {"references": references, "fallback": background.to_dict()}
        ),
    }


def localizer_spec(method: str, config) -> PartSpec:
    """The localizer of ``method``'s episodes: ``config.localizer`` ({name, options}) with
    the method's own options set (``MethodSpec.localizer_options``)."""
    spec = PartSpec.of(config.localizer, "config.localizer")
    own = method_spec(method)
    return spec.with_options(**dict(own.localizer_options)) if own is not None else spec
