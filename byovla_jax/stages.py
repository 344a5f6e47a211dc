"""The stages of Algorithm 1 on one episode's frame, as functions of a ``Frame`` record.

    begin          the frame's keys; localize; off a probe frame, reuse the decisions
    accept/reject  a probe frame's selector result (or its failure)
    edit_objects   the selected objects inpainted in one call (the union of their masks);
                   compositing between probes, the probe's edit pasted instead (``composite``)
    next_search    the queued backgrounds: re-painted between probes; on a probe frame the
                   next one whose search is due (a ``SearchJob``)
    searched       a background search's result (or its failure)
    close          the edited frame, the report and the episode's new ``EpisodeState``

A ``Frame`` is the working record of one episode during one step: the stages fill it in;
the state it came with is never changed (``close`` builds the next one). The batched
driver (``algorithm``) runs each stage for many episodes, batching the selector and the
searches across them. Failures inside a stage follow the robot fallback (``fail``).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from byovla_jax.editors.base import ObjectEditor
from byovla_jax.episode import Decision, EpisodeState, Parts
from byovla_jax.policies.base import PolicyUnavailable
from byovla_jax.rng import fold_in
from byovla_jax.selectors import not_edited
from byovla_jax.types import ProbeReport, Region, RegionResult
from byovla_jax.validate import check_images, check_regions, unique_region_names


@dataclasses.dataclass
class Frame:
    """One episode's frame between the stages of a step.

    Attributes:
      parts, state: the episode's parts and its state before this frame (not changed).
      k_select, k_background: the probe's key and the colour searches' root key.
      image: the frame as uint8[H, W, 3]; ``frame`` as passed (an ``AnnotatedFrame`` keeps
        what it carries, for the localizer and the editors).
      report: this frame's report; regions: the localizer's regions (None: it failed);
        present: those with a non-empty mask; results: the decision per region name.
      probing: whether the selector runs on this frame.
      decisions, probed_at: what the next state keeps (the state's, or this probe's).
      edited: the edit so far; backgrounds: the sensitive backgrounds still to edit.
    """

    parts: Parts
    state: EpisodeState
    k_select: jax.Array
    k_background: jax.Array
    image: np.ndarray
    frame: np.ndarray
    instruction: str
    report: ProbeReport
    decisions: dict[tuple[str, str], Decision]
    probed_at: int | None
    regions: list[Region] | None = None
    present: list[Region] = dataclasses.field(default_factory=list)
    results: dict[str, RegionResult] = dataclasses.field(default_factory=dict)
    probing: bool = False
    edited: np.ndarray | None = None
    backgrounds: list[tuple[int, Region]] = dataclasses.field(default_factory=list)


@dataclasses.dataclass(frozen=True)
class SearchJob:
    """One background's search on a probe frame: its key, region and tau (metres)."""

    key: jax.Array
    region: Region
    tau: float


def fail(f: Frame, stage: str, err: Exception) -> None:
    """The robot fallback: note that ``stage`` failed (the first failure names
    ``report.fallback``), or re-raise with ``fallback_on_error=False``. A policy that
    cannot be reached (``PolicyUnavailable``) always re-raises: the step fails and the
    episode's state stays as it was, so the probe runs again when the policy is back."""
    if not f.parts.config.fallback_on_error or isinstance(err, PolicyUnavailable):
        raise err
    if f.report.fallback is None:
        f.report.fallback = stage
    f.report.notes.append(
        f"{stage} failed ({type(err).__name__}: {err}); acting on the unedited regions"
    )


def begin(parts: Parts, state: EpisodeState, key: jax.Array, image, instruction: str) -> Frame:
    """A frame's keys, its regions and, off a probe frame, the decisions reused for them."""
    cfg = parts.config
    if cfg.fold_in_step:
        key = fold_in(key, state.step)
    k_select, k_background = jax.random.split(key)
    report = ProbeReport(step=state.step, probed=False)
    f = Frame(
        parts,
        state,
        k_select,
        k_background,
        image=np.asarray(image),
        frame=image,
        instruction=instruction,
        report=report,
        decisions=dict(state.decisions),
        probed_at=state.probed_at,
    )
    # the localizer and the object editor read what the frame carries (``types.frame_info``)
    f.regions = _localize(f)
    if f.regions is None:
        return f
    f.present = [r for r in f.regions if r.area > 0]
    why = "mask is empty in this frame; nothing to perturb or edit"
    f.results = {r.name: not_edited(r, cfg.tau(r.kind), why) for r in f.regions if r.area == 0}
    f.probing = state.probe_due(cfg) and bool(f.present)
    if not f.probing:
        f.results.update({r.name: _reuse(f, r) for r in f.present})
    return f


def _localize(f: Frame) -> list[Region] | None:
    """The frame's regions, checked and uniquely named; None when the localizer failed."""
    try:
        found = f.parts.localizer.localize(f.frame, f.instruction)
        regions = unique_region_names(check_regions(found, f.image.shape))
    except Exception as err:  # noqa: BLE001 - documented robot fallback
        fail(f, "localizer", err)
        return None
    if not regions:
        f.report.notes.append("no task-irrelevant regions found; nothing to edit")
    return regions


def _reuse(f: Frame, region: Region) -> RegionResult:
    """The last probe's decision for ``region`` (between probes); not edited if none."""
    d = f.state.decisions.get((region.name, region.kind))
    if d is None:
        at = f.state.probed_at
        last = "no probe yet" if at is None else f"the last probe, step {at}"
        why = f"not present at {last}; not edited until the next probe"
        return not_edited(region, f.parts.config.tau(region.kind), why)
    return dataclasses.replace(
        d.result,
        edited=False,
        why=f"{d.result.why} (decided at step {d.step})",
        extra={**d.result.extra, "decided_at": d.step},
    )


def select(f: Frame) -> None:
    """Runs the episode's selector on a probe frame's present regions, alone."""
    p = f.parts
    try:
        chosen = p.selector(f.k_select, p.policy, f.image, f.present, f.instruction, p.config)
    except Exception as err:  # noqa: BLE001 - documented robot fallback
        reject(f, err)
    else:
        accept(f, chosen)


def accept(f: Frame, chosen: list[RegionResult]) -> None:
    """A probe frame's decisions: kept (in the next state) for the frames until the next
    probe; a result count that does not match the regions is a selector failure."""
    if len(chosen) != len(f.present):
        n, m = len(chosen), len(f.present)
        return reject(f, ValueError(f"selector returned {n} results for {m} regions"))
    step = f.state.step
    f.report.probed = True
    f.decisions = {
        (r.name, r.kind): Decision(c, step) for r, c in zip(f.present, chosen, strict=True)
    }
    f.probed_at = step
    f.results.update(
        {
            r.name: dataclasses.replace(c, name=r.name, kind=r.kind, extra=dict(c.extra))
            for r, c in zip(f.present, chosen, strict=True)
        }
    )


def reject(f: Frame, err: Exception) -> None:
    """The selector failed on a probe frame: its regions stay unedited (robot fallback)."""
    cfg = f.parts.config
    f.report.probed = True
    fail(f, f"selector {cfg.selector.name!r}", err)
    why = "not edited: the selector failed (see notes)"
    f.results.update({r.name: not_edited(r, cfg.tau(r.kind), why) for r in f.present})


def edit_objects(f: Frame) -> None:
    """The first edit stage: the selected objects inpainted (``f.edited``), and the
    sensitive backgrounds queued for the next (``f.backgrounds``)."""
    if f.regions is None:  # the localizer failed: act on the unedited frame
        f.edited, f.backgrounds = f.image.copy(), []
        return
    if _compositing(f):
        f.edited, f.backgrounds = composite(f), []
        return
    f.edited = _inpaint(f)
    backgrounds = [x for x in f.present if x.kind == "background" and f.results[x.name].sensitive]
    f.backgrounds = list(enumerate(backgrounds))


def _inpaint(f: Frame) -> np.ndarray:
    """The selected object regions removed by the object editor (one call, union mask)."""
    objects = [r for r in f.present if r.kind == "object" and f.results[r.name].sensitive]
    if not objects:
        return f.frame
    editor, reports = f.parts.object_editor, [{}] * len(objects)
    try:
        if isinstance(editor, ObjectEditor):  # it may report per region
            out, reports = editor.edit_regions(f.frame, [r.mask for r in objects])
            if len(reports) != len(objects):
                raise ValueError(f"{len(reports)} reports for {len(objects)} regions")
        else:
            out = editor(f.frame, np.logical_or.reduce([r.mask for r in objects]))
        edited = np.asanyarray(check_images(out, name="edited", batched=False))
    except Exception as err:  # noqa: BLE001 - documented robot fallback
        fail(f, "object editor", err)
        for r in objects:
            f.results[r.name].why += "; not edited: the object editor failed (see notes)"
        return f.frame
    for r, report in zip(objects, reports, strict=True):
        f.results[r.name].edited = True
        if report:
            f.results[r.name].extra["editor"] = report
    return edited


def _compositing(f: Frame) -> bool:
    clean = f.state.clean
    return (
        f.parts.config.composite
        and not f.probing
        and clean is not None
        and clean.shape == f.image.shape
    )


def composite(f: Frame) -> np.ndarray:
    """Between probes with ``ByovlaConfig.composite``: the frame with the last probe's
    edit (``state.clean``) pasted under this frame's masks of the regions selected there;
    no editor runs. A mask's pixels that the probe did not edit (a region that moved or
    grew) come from the probe frame as it was; the regions not selected stay as they are."""
    clean, out = f.state.clean, f.image.copy()
    for r in f.present:
        res = f.results[r.name]
        if not res.sensitive:
            continue
        out[r.mask] = clean[r.mask]
        res.edited = True
        res.why += f"; composited from the edit of step {f.state.probed_at}"
    return out


def next_search(f: Frame) -> SearchJob | None:
    """Applies the queued backgrounds that need no search (between probes: the colour
    found at the probe); returns the next one that does (on a probe frame), or None."""
    while f.backgrounds:
        i, r = f.backgrounds[0]
        if f.probing:
            return SearchJob(fold_in(f.k_background, i), r, f.parts.config.tau(r.kind))
        res, decision = f.results[r.name], f.decisions.get((r.name, r.kind))
        if decision is not None and decision.colour is not None:
            _repaint(f, r, res, decision)
        else:  # the search found no colour at the probe: leave it
            res.why += "; no colour was found at the probe, not edited"
        f.backgrounds.pop(0)
    return None


def _repaint(f: Frame, region: Region, res: RegionResult, decision: Decision) -> None:
    """Between probes: the background painted the colour its search found at the probe."""
    editor, shading = f.parts.background_editor, f.parts.config.recolor.shading
    f.edited = np.asanyarray(editor.fill(f.edited, region.mask, decision.colour, shading=shading))
    res.edited = True
    res.why += f"; painted the colour {decision.colour} found at step {decision.step}"


def searched(f: Frame, job: SearchJob, outcome) -> None:
    """A background's search came back: ``(image, info)`` (``BackgroundEditor``'s info
    keys), or the exception it raised."""
    region, report = job.region, f.report
    name = (region.name, region.kind)
    res, decision = f.results[region.name], f.decisions.get(name)
    f.backgrounds.pop(0)
    if isinstance(outcome, Exception):
        fail(f, "background editor", outcome)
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
        colour = info.get("colour") if res.edited else None
        f.decisions[name] = dataclasses.replace(decision, colour=colour)


def close(f: Frame) -> tuple[EpisodeState, np.ndarray, ProbeReport]:
    """The episode's next state, the frame edited with its decisions, and its report."""
    if f.regions is not None:
        f.report.regions = [f.results[r.name] for r in f.regions]
    clean = f.state.clean
    if f.parts.config.composite and f.report.probed and f.regions is not None:
        clean = np.array(f.edited, copy=True)  # this probe's edit, for the frames until the next
    state = EpisodeState(f.state.step + 1, f.decisions, f.probed_at, f.report, clean)
    return state, np.asarray(f.edited), f.report
