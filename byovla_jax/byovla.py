"""Algorithm 1 (BYOVLA) as a policy that wraps another policy.

Per frame:

    localizer.localize(image)                 -> regions (task-irrelevant; names + masks)
    selector(key, policy, image, regions)     -> which regions to edit   [probe frames only]
        "probe": the visual sensitivity probe, Delta >= tau             (BYOVLA)
        "all":   every irrelevant region                                 (BYOVLA\\Sens)
    object_editor(image, union of selected object masks)                 (inpainting)
    background_editor(key, policy, image, mask, tau=...)                 (neutral colour search)
    policy.sample_actions(edited image)

The selectors and their registry ``SELECTORS`` are in ``selectors.py``.

The probe runs on the first frame of an episode (``probe_every=None``) or every N frames.
Between probes the decisions are cached by region name (and kind) and re-applied to each new
frame with that frame's masks from the localizer: selected objects are inpainted again,
selected backgrounds are painted the colour found at the probe. A region that was not
present at the last probe is left alone until the next one. Several regions with the same
name get unique names in order of appearance ("cup", "cup#2").

Editors see the frame as the caller passed it: the object editor gets it (an ``AnnotatedFrame``
keeps what it carries, e.g. a simulator's state), and each background editor gets what the
stage before returned, uncopied (``np.asanyarray``), so an editor may hand on a frame that
carries its own edit. The frame returned by ``edit`` is a plain ``np.ndarray``.

Safe fallback: invalid input (not a uint8 [H, W, 3] image, an empty instruction) raises
ValueError. A failure inside a stage (localizer, probe, editor) or a non-finite Delta does
not stop the robot: the affected regions stay unedited, the report says why, and
``report.fallback`` names the first stage that failed (``fallback_on_error=False``
re-raises instead).

Keys: ``edit`` splits its key into ``k_select`` (probe) and ``k_background`` (colour
search, one ``fold_in`` per region); ``act`` splits into ``k_edit`` and ``k_act``. With
``fold_in_step=True`` the key is first folded with the frame index, so a caller may pass
one episode key for every frame.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from byovla_jax.editors.base import OBJECT_EDITORS, ObjectEditor
from byovla_jax.editors.recolor import BACKGROUND_EDITORS, RecolorConfig, fill_colour
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig
from byovla_jax.rng import fold_in
from byovla_jax.selectors import (
    SELECTORS,  # noqa: F401 - re-exported, a public name
    Selector,
    make_selector,
    not_edited,
    probe_selector,
)
from byovla_jax.settings import PartSpec, fields_from_dict, fields_to_dict
from byovla_jax.step import FrameInFlight, SearchJob, act_batch, edit_batch, finish_all
from byovla_jax.types import ProbeReport, Region, RegionResult
from byovla_jax.validate import (
    check_images,
    check_instruction,
    check_num_samples,
    check_regions,
    unique_region_names,
)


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


@dataclasses.dataclass
class _Decision:
    result: RegionResult  # as decided at the probe
    step: int
    colour: list[int] | None = None  # background colour found by the search


def for_policy(config: ByovlaConfig, policy: Policy) -> ByovlaConfig:
    """``config`` with K = 1 for a deterministic policy (OpenVLA greedy decoding gives K
    identical samples)."""
    if policy.deterministic and config.probe.mode == "single" and config.probe.num_samples > 1:
        return dataclasses.replace(config, probe=dataclasses.replace(config.probe, num_samples=1))
    return config


class Byovla(Policy):
    """Algorithm 1 around ``policy``; see the module docstring.

    Args:
      policy: the VLA (any ``Policy``).
      localizer: finds task-irrelevant regions per frame.
      config: ``ByovlaConfig``: thresholds, the probe, and the selector and editors by name;
        for a deterministic policy the probe draws K = 1 sample.
      object_editor: a ready-made ``ObjectEditor`` instead of ``config.object_editor``.
      background_editor: a ready-made callable ``(key, policy, image, mask, instruction, *,
        tau, probe) -> (image, info)`` instead of ``config.background_editor``.
    """

    def __init__(
        self,
        policy: Policy,
        localizer: Localizer,
        config: ByovlaConfig = ByovlaConfig(),
        *,
        object_editor: ObjectEditor | None = None,
        background_editor: Callable[..., tuple[np.ndarray, dict]] | None = None,
    ):
        if not isinstance(policy, Policy):
            raise ValueError(f"policy must be a Policy, got {type(policy).__name__}")
        if not isinstance(config, ByovlaConfig):
            raise ValueError(
                f"config must be a ByovlaConfig, got {type(config).__name__} (editors are "
                "named in the config, or passed as object_editor= / background_editor=)"
            )
        config = for_policy(config, policy)
        self.policy, self.localizer, self.config = policy, localizer, config
        if object_editor is None:
            object_editor = config.object_editor.create(OBJECT_EDITORS)
        if background_editor is None:
            background_editor = config.background_editor.create(BACKGROUND_EDITORS)
        self.object_editor, self.background_editor = object_editor, background_editor
        self.selector: Selector = make_selector(config.selector)
        self.deterministic = policy.deterministic
        self.last_reports: list[ProbeReport] = []
        self.reset()

    # ------------------------------------------------------------------ episode state

    def reset(self) -> None:
        self._step = 0
        self._decisions: dict[tuple[str, str], _Decision] = {}
        self._probed_at: int | None = None
        self.localizer.reset()
        self.policy.reset()

    @property
    def step(self) -> int:
        return self._step

    def _probe_due(self) -> bool:
        if self._probed_at is None:
            return True
        every = self.config.probe_every
        return every is not None and self._step - self._probed_at >= every

    # ------------------------------------------------------------------ public API

    def edit(self, key: jax.Array, image, instruction: str) -> tuple[np.ndarray, ProbeReport]:
        """rho(o_t): the edited frame and the report of this frame (advances the frame index);
        the one-episode case of ``step.edit_batch``."""
        check_images(image, name="image", batched=False)
        check_instruction(instruction)
        return edit_batch([self], [key], [image], [instruction])[0]

    def act(
        self, key: jax.Array, image, instruction: str, num_samples: int = 1
    ) -> tuple[np.ndarray, np.ndarray, ProbeReport]:
        """Edits the frame, then samples f32[K, T, A] actions from the policy on the edit; the
        one-episode case of ``step.act_batch``."""
        check_images(image, name="image", batched=False)
        check_instruction(instruction)
        return act_batch([self], [key], [image], [instruction], num_samples)[0]

    def sample_actions(self, key, images, instruction, num_samples):
        """Policy contract: the B rows are frames of the current step of one episode.

        A due probe runs on row 0; every row is edited with the resulting decisions (its own
        masks from the localizer); then ONE policy call on the B edited frames. Reports are
        in ``last_reports``.
        """
        images = np.asarray(check_images(images))
        check_instruction(instruction)
        num_samples = check_num_samples(num_samples)
        k_edit, k_act = jax.random.split(key)
        edited, reports = [], []
        for b, frame in enumerate(images):
            out, report = self._edit(
                fold_in(k_edit, b), frame, instruction, allow_probe=b == 0
            )
            edited.append(out)
            reports.append(report)
        self._step += 1
        self.last_reports = reports
        return self.policy.sample_actions(k_act, np.stack(edited), instruction, num_samples)

    # ------------------------------------------------------------------ one frame

    def _fail(self, report: ProbeReport, stage: str, err: Exception) -> None:
        if not self.config.fallback_on_error:
            raise err
        if report.fallback is None:
            report.fallback = stage
        report.notes.append(
            f"{stage} failed ({type(err).__name__}: {err}); acting on the unedited regions"
        )

    def _edit(
        self, key, image: np.ndarray, instruction: str, allow_probe: bool
    ) -> tuple[np.ndarray, ProbeReport]:
        """One frame: localize, decide (probe now, or reuse the last probe's decisions), apply."""
        frame = self._begin(key, image, instruction, allow_probe)
        if frame.probing:
            self._select(frame)
        return finish_all([self], [frame])[0]

    def _begin(self, key, image, instruction: str, allow_probe: bool) -> FrameInFlight:
        """A frame's regions and, off a probe frame, the decisions reused for them."""
        cfg = self.config
        if cfg.fold_in_step:
            key = fold_in(key, self._step)
        k_select, k_background = jax.random.split(key)
        f = FrameInFlight(k_select, k_background, np.asarray(image), instruction, frame=image)
        f.report = ProbeReport(step=self._step, probed=False)
        # the localizer and the object editor read what the frame carries (``types.frame_info``)
        f.regions = self._localize(image, f.image.shape, instruction, f.report)
        if f.regions is None:
            return f
        f.present = [r for r in f.regions if r.area > 0]
        why = "mask is empty in this frame; nothing to perturb or edit"
        f.results = {r.name: not_edited(r, cfg.tau(r.kind), why) for r in f.regions if r.area == 0}
        f.probing = allow_probe and self._probe_due() and bool(f.present)
        if not f.probing:
            f.results.update({r.name: self._reuse(r) for r in f.present})
        return f

    def _edit_objects(self, f: FrameInFlight) -> None:
        """The first edit stage: the selected objects inpainted (``f.edited``), and the
        sensitive backgrounds queued for the next (``f.backgrounds``)."""
        if f.regions is None:  # the localizer failed: act on the unedited frame
            f.edited, f.backgrounds = f.image.copy(), []
            return
        f.edited = self._inpaint(f.frame, f.present, f.results, f.report)
        backgrounds = [
            x for x in f.present if x.kind == "background" and f.results[x.name].sensitive
        ]
        f.backgrounds = list(enumerate(backgrounds))

    def _next_search(self, f: FrameInFlight) -> SearchJob | None:
        """Applies the queued backgrounds that need no search (between probes: the colour
        found at the probe); returns the next one that does (on a probe frame), or None."""
        while f.backgrounds:
            i, r = f.backgrounds[0]
            res, decision = f.results[r.name], self._decisions.get((r.name, r.kind))
            if f.probing:
                key = fold_in(f.k_background, i)
                return SearchJob(key, r, self.config.tau(r.kind))
            if decision is not None and decision.colour is not None:
                f.edited = self._repaint(f.edited, r, res, decision)
            else:  # the search found no colour at the probe: leave it
                res.why += "; no colour was found at the probe, not edited"
            f.backgrounds.pop(0)
        return None

    def _searched(self, f: FrameInFlight, job: SearchJob, outcome) -> None:
        """A background's search came back (``step.finish_all``): ``(image, info)``, or the
        exception it raised."""
        region, report = job.region, f.report
        res, decision = f.results[region.name], self._decisions.get((region.name, region.kind))
        f.backgrounds.pop(0)
        if isinstance(outcome, Exception):
            self._fail(report, "background editor", outcome)
            res.why += "; not edited: the background editor failed (see notes)"
            return
        out, info = outcome
        f.edited = np.asanyarray(check_images(out, name="recoloured", batched=False))
        res.edited = bool(info.get("edited", True))
        res.why += f"; {info.get('why', 'recoloured')}"
        res.extra["recolor"] = info
        if info.get("outcome") not in ("passed", None):
            report.notes.append(f"background {region.name!r}: {info['why']}")
        if decision is not None:
            decision.colour = info.get("colour") if res.edited else None

    def _close(self, f: FrameInFlight) -> tuple[np.ndarray, ProbeReport]:
        """The frame edited with its decisions, and its report."""
        if f.regions is not None:
            f.report.regions = [f.results[r.name] for r in f.regions]
        return np.asarray(f.edited), f.report

    @property
    def batches_probe(self) -> bool:
        """Whether this wrapper's selector is the plain probe (``probe_selector``), which a
        batched step runs for many episodes in one call."""
        return self.selector is probe_selector

    def _localize(self, frame, shape, instruction: str, report) -> list[Region] | None:
        """The frame's regions, checked and uniquely named; None when the localizer failed."""
        try:
            regions = unique_region_names(
                check_regions(self.localizer.localize(frame, instruction), shape)
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback
            self._fail(report, "localizer", err)
            return None
        if not regions:
            report.notes.append("no task-irrelevant regions found; nothing to edit")
        return regions

    def _select(self, f: FrameInFlight) -> None:
        """Runs the selector on a probe frame's present regions (``_accept`` its decisions)."""
        try:
            chosen = self.selector(
                f.k_select, self.policy, f.image, f.present, f.instruction, self.config
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback
            self._reject(f, err)
        else:
            self._accept(f, chosen)

    def _accept(self, f: FrameInFlight, chosen: list[RegionResult]) -> None:
        """A probe frame's decisions: kept for the frames until the next probe."""
        if len(chosen) != len(f.present):
            n, m = len(chosen), len(f.present)
            return self._reject(f, ValueError(f"selector returned {n} results for {m} regions"))
        f.report.probed = True
        self._decisions = {
            (r.name, r.kind): _Decision(c, self._step)
            for r, c in zip(f.present, chosen, strict=True)
        }
        self._probed_at = self._step
        f.results.update(
            {
                r.name: dataclasses.replace(c, name=r.name, kind=r.kind, extra=dict(c.extra))
                for r, c in zip(f.present, chosen, strict=True)
            }
        )

    def _reject(self, f: FrameInFlight, err: Exception) -> None:
        """The selector failed on a probe frame: its regions stay unedited (robot fallback)."""
        cfg = self.config
        f.report.probed = True
        self._fail(f.report, f"selector {cfg.selector.name!r}", err)
        why = "not edited: the selector failed (see notes)"
        f.results.update({r.name: not_edited(r, cfg.tau(r.kind), why) for r in f.present})

    def _reuse(self, region: Region) -> RegionResult:
        """The last probe's decision for ``region`` (between probes); not edited if none."""
        d = self._decisions.get((region.name, region.kind))
        if d is None:
            at = self._probed_at
            last = "no probe yet" if at is None else f"the last probe, step {at}"
            why = f"not present at {last}; not edited until the next probe"
            return not_edited(region, self.config.tau(region.kind), why)
        return dataclasses.replace(
            d.result,
            edited=False,
            why=f"{d.result.why} (decided at step {d.step})",
            extra={**d.result.extra, "decided_at": d.step},
        )

    def _inpaint(self, image, present, results, report) -> np.ndarray:
        """The selected object regions removed by the object editor (one call, union mask)."""
        objects = [r for r in present if r.kind == "object" and results[r.name].sensitive]
        if not objects:
            return image
        union = np.logical_or.reduce([r.mask for r in objects])
        try:
            edited = np.asanyarray(
                check_images(self.object_editor(image, union), name="edited", batched=False)
            )
        except Exception as err:  # noqa: BLE001 - documented robot fallback
            self._fail(report, "object editor", err)
            for r in objects:
                results[r.name].why += "; not edited: the object editor failed (see notes)"
            return image
        for r in objects:
            results[r.name].edited = True
        return edited

    def _repaint(self, edited, region: Region, res: RegionResult, decision: _Decision):
        """Between probes: the background painted the colour its search found at the probe."""
        fill = getattr(self.background_editor, "fill", None) or functools.partial(
            fill_colour, shading=self.config.recolor.shading
        )
        edited = np.asanyarray(fill(edited, region.mask, decision.colour))
        res.edited = True
        res.why += f"; painted the colour {decision.colour} found at step {decision.step}"
        return edited
