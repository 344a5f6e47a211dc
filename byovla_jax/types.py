"""Core value types shared by every stage: regions, per-region probe results, reports."""

from __future__ import annotations

import dataclasses
import json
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
        return int(self.mask.sum())

    def with_mask(self, mask: Mask) -> Region:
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
        return [r.name for r in self.regions if r.edited]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self, **kwargs) -> str:
        return json.dumps(self.to_dict(), default=_json_default, **kwargs)


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")
