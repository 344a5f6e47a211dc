"""The kitchenette evaluation's methods: how each one builds its BYOVLA and its oracle.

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

The oracle-edit variants (``oracle_edit.py``) take their editors from ``editors(method)``
in place of the config's ``object_editor`` / ``background_editor``; everything else is the
config's, as for ``byovla`` and ``byovla_nosens``.

The variants are declared in ``protocol.VARIANTS`` (before any result on the policy).
"""

from __future__ import annotations

import dataclasses

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.kitchenette import protocol
from byovla_jax.kitchenette.oracle import OracleConfig
from byovla_jax.kitchenette.oracle_edit import oracle_editors
from byovla_jax.selectors import SELECTORS


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """What distinguishes a method: its selector and the variant's one change."""

    selector: str
    probe_every: bool = False  # probe every ``config.full_probe_every`` calls
    calibrated_tau: bool = False  # thresholds from ``protocol.TAU_CAL``
    relevant_surfaces: tuple[str, ...] = ()  # oracle: surfaces treated as task-relevant
    shading: str = "flat"  # background editor's fill
    oracle_edit: bool = False  # the simulator's oracle editors instead of the config's
    group_probe: bool = False  # the probe's group rows and the group rule (ProbeConfig.group)
    background_probe: str = "noise"  # ProbeConfig.background_perturbation


METHODS: dict[str, MethodSpec | None] = {
    "vla": None,
    "byovla": MethodSpec("probe"),
    "byovla_nosens": MethodSpec("all"),
    "byovla_full": MethodSpec("probe", probe_every=True),
    "gradcam": MethodSpec("gradcam"),
    "byovla_tau_cal": MethodSpec("probe", calibrated_tau=True),
    "byovla_support_relevant": MethodSpec("probe", relevant_surfaces=("counter",)),
    "byovla_shade": MethodSpec("probe", shading="keep"),
    "byovla_oracle_edit": MethodSpec("probe", oracle_edit=True),
    "byovla_nosens_oracle_edit": MethodSpec("all", oracle_edit=True),
    "byovla_plus": MethodSpec(
        "probe", shading="keep", group_probe=True, background_probe="recolour"
    ),
    "byovla_plus_group": MethodSpec("probe", shading="keep", group_probe=True),
    "byovla_plus_recolour": MethodSpec("probe", shading="keep", background_probe="recolour"),
}
assert set(METHODS) == set(protocol.METHODS) | set(protocol.VARIANTS), "protocol and methods"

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


def available_methods() -> tuple[str, ...]:
    """Every method whose selector is registered (``gradcam`` resolves lazily)."""
    return tuple(m for m, s in METHODS.items() if s is None or s.selector in SELECTORS)


def thresholds(method: str, config) -> tuple[float, float]:
    """(tau_object, tau_background) of ``method``: the config's (``config.byovla``), or the
    calibrated ones."""
    spec = METHODS[method]
    if spec is not None and spec.calibrated_tau:
        if protocol.TAU_CAL is None:
            raise ValueError(
                "byovla_tau_cal needs protocol.TAU_CAL: run the calibration sweep first "
                "(docs/kitchenette.md, 'Calibrated thresholds')"
            )
        return protocol.TAU_CAL["object"], protocol.TAU_CAL["background"]
    return config.byovla.tau_object, config.byovla.tau_background


def byovla_config(method: str, config) -> ByovlaConfig:
    """The ``ByovlaConfig`` of a wrapped method: ``config.byovla`` with the method's
    selector, probe schedule, thresholds, probe options and background shading (``ValueError`` for
    ``vla``)."""
    spec = METHODS[method]
    if spec is None:
        raise ValueError(f"method {method!r} runs the raw policy; it has no BYOVLA config")
    base = ByovlaConfig.from_dict(config.byovla)
    tau_object, tau_background = thresholds(method, config)
    return dataclasses.replace(
        base,
        tau_object=tau_object,
        tau_background=tau_background,
        selector=spec.selector,
        probe_every=config.full_probe_every if spec.probe_every else None,
        background_editor=base.background_editor.with_options(shading=spec.shading),
        probe=dataclasses.replace(
            base.probe, group=spec.group_probe, background_perturbation=spec.background_probe
        ),
    )


def editors(method: str) -> dict:
    """The ready-made editors ``Byovla`` takes for ``method`` (``object_editor=``,
    ``background_editor=``): the oracle pair for the oracle-edit variants, else none (the
    config's editors)."""
    spec = METHODS[method]
    if spec is None or not spec.oracle_edit:
        return {}
    objects, surfaces = oracle_editors()
    return {"object_editor": objects, "background_editor": surfaces}


def oracle_config(method: str, config) -> OracleConfig:
    """The oracle localizer's settings for ``method`` (the config's noise + the variant's)."""
    spec = METHODS[method]
    return OracleConfig(
        miss_prob=config.localizer.options.get("miss_prob", OracleConfig.miss_prob),
        dilate_px=config.localizer.options.get("dilate_px", OracleConfig.dilate_px),
        erode_px=config.localizer.options.get("erode_px", OracleConfig.erode_px),
        relevant_surfaces=spec.relevant_surfaces if spec is not None else (),
        seed=config.seed,
    )
