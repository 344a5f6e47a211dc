"""Core value types shared by every stage: frames, regions, per-region results, reports."""

from __future__ import annotations

import dataclasses
import json
import types
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
from jaxtyping import Bool, Float, UInt8

RegionKind = Literal["object", "background"]
REGION_KINDS: tuple[str, ...] = ("object", "background")

# Shape-annotated aliases for public APIs (jaxtyping; documentation, not runtime checks).
Image = UInt8[np.ndarray, "H W 3"]
Images = UInt8[np.ndarray, "B H W 3"]
Mask = Bool[np.ndarray, "H W"]
ActionChunks = Float[np.ndarray, "B K T A"]


class AnnotatedFrame(np.ndarray):
    """A camera image (uint8[H, W, 3]) that carries what its source knows about it.

    A localizer reads what it needs from the frame it is given, so no localizer needs a
    side call before ``localize``: a robot that localizes itself sends its regions with the
    observation (``info["regions"]``, read by ``client_regions``), a dataset with true masks
    attaches them the same way, and the simulator attaches its state (``info["state"]``,
    ``info["labels"]``, read by the kitchenette's oracle). It is an ``np.ndarray`` in every
    other respect; arrays derived from it (copies, slices) keep the info, and
    ``np.asarray`` drops it.
    """

    info: Mapping[str, Any]

    def __new__(cls, image, info: Mapping[str, Any]):
        frame = np.asarray(image).view(cls)
        frame.info = types.MappingProxyType(dict(info))
        return frame

    def __array_finalize__(self, obj):
        self.info = getattr(obj, "info", types.MappingProxyType({}))

    def __reduce__(self):  # pickles (and copies) as the plain array plus its info
        return (AnnotatedFrame, (np.asarray(self), dict(self.info)))


def annotate(image, **info: Any) -> AnnotatedFrame:
    """``image`` carrying ``info`` (added to any info it already carries)."""
    return AnnotatedFrame(image, {**frame_info(image), **info})


def frame_info(image) -> Mapping[str, Any]:
    """What ``image`` carries (``annotate``); empty for a plain array."""
    return image.info if isinstance(image, AnnotatedFrame) else types.MappingProxyType({})


@dataclasses.dataclass(frozen=True, eq=False)
class Region:
    """A task-irrelevant region of one frame.

    Attributes:
      name: what the localizer called it ("blue towel", "yellow tiles").
      kind: "object" (removed by inpainting) or "background" (recoloured).
      mask: bool[H, W], True inside the region.
    """

    name: str
    kind: RegionKind
    mask: Mask

    def __post_init__(self):
        if self.kind not in REGION_KINDS:
            raise ValueError(
                f"Region {self.name!r}: kind must be one of {REGION_KINDS}, got {self.kind!r}"
            )
        mask = np.asarray(self.mask)
        if mask.ndim != 2:
            raise ValueError(
                f"Region {self.name!r}: mask must be 2-D [H, W], got shape {mask.shape}"
            )
        if mask.dtype != np.bool_:
            raise ValueError(f"Region {self.name!r}: mask must be boolean, got dtype {mask.dtype}")
        object.__setattr__(self, "mask", mask)

    @property
    def area(self) -> int:
        """Pixels in the region (True entries of ``mask``)."""
        return int(self.mask.sum())

    def with_mask(self, mask: Mask) -> Region:
        """The same name and kind with another mask bool[H, W]."""
        return Region(self.name, self.kind, mask)


@dataclasses.dataclass
class RegionResult:
    """What the method decided for one region, and why."""

    name: str
    kind: RegionKind
    delta: float | None  # Eq. 1 value; None when the region was not probed
    tau: float
    sensitive: bool
    edited: bool
    why: str
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass
class ProbeReport:
    """Per-frame account of localisation, probing and editing.

    Attributes:
      step: frame index in the episode.
      probed: whether the selector (the probe) ran on this frame.
      regions: the decision per region.
      notes: what else happened, in words.
      fallback: the first stage that failed ("localizer", "selector 'probe'", "object
        editor", "background editor"), after which the policy acted on the unedited
        regions; None when every stage ran.
    """

    step: int
    probed: bool
    regions: list[RegionResult] = dataclasses.field(default_factory=list)
    notes: list[str] = dataclasses.field(default_factory=list)
    fallback: str | None = None

    @property
    def edited_names(self) -> list[str]:
        """Names of the regions edited on this frame, in report order."""
        return [r.name for r in self.regions if r.edited]

    @property
    def extra_probe_calls(self) -> int:
        """Policy calls the probe made beyond its one batched call (the group rule's)."""
        return max((int(r.extra.get("extra_probe_calls", 0)) for r in self.regions), default=0)

    def to_dict(self) -> dict[str, Any]:
        """The report as nested dicts and lists (``dataclasses.asdict``; numpy values kept)."""
        return dataclasses.asdict(self)

    def to_json(self, **kwargs) -> str:
        """The report as JSON (numpy values as numbers or lists); ``kwargs`` go to json.dumps."""
        return json.dumps(self.to_dict(), default=_json_default, **kwargs)


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")
