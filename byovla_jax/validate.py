"""Input checks shared by every stage (the bottom layer: numpy, jax and ``types`` only).

Each check returns its input (or a normalised copy) or raises ValueError naming what is
wrong, so a malformed frame, region list or instruction fails at the entry point that got
it, with the same message whichever stage is called first.

    check_images(images)            uint8 [B, H, W, 3] (or [H, W, 3] with batched=False)
    check_num_samples(k)            a positive int
    check_sample_count(drawn, k)    a pure sampler draws the K samples asked for
    check_regions(regions, shape)   every mask bool [H, W] of the image
    check_instruction(text)         a non-empty string
    unique_region_names(regions)    "cup", "cup#2", ...: one name per (name, kind) occurrence
"""

from __future__ import annotations

import collections
from collections.abc import Sequence
from typing import Any

import numpy as np

from byovla_jax.types import Region


def check_images(images: Any, *, name: str = "images", batched: bool = True) -> Any:
    """Validate a uint8 [B, H, W, 3] (or [H, W, 3] when ``batched=False``) image array.

    Accepts numpy or JAX arrays and returns the input unchanged, or raises ValueError
    naming what is wrong (dtype, rank, channel count, empty size).
    """
    shape = getattr(images, "shape", None)
    dtype = getattr(images, "dtype", None)
    if shape is None or dtype is None:
        raise ValueError(f"{name} must be an array, got {type(images).__name__}")
    want = "[B, H, W, 3]" if batched else "[H, W, 3]"
    rank = 4 if batched else 3
    if len(shape) != rank:
        raise ValueError(f"{name} must have shape {want}, got shape {tuple(shape)}")
    if shape[-1] != 3:
        raise ValueError(
            f"{name} must have 3 (RGB) channels in the last axis, "
            f"got {shape[-1]} (shape {tuple(shape)})"
        )
    if np.dtype(dtype) != np.uint8:
        raise ValueError(f"{name} must be uint8 RGB in [0, 255], got dtype {np.dtype(dtype)}")
    if any(int(s) == 0 for s in shape):
        raise ValueError(f"{name} has an empty axis: shape {tuple(shape)}")
    return images


def check_num_samples(num_samples: Any) -> int:
    """``num_samples`` as an int, or ValueError unless it is a positive int (not a bool)."""
    if isinstance(num_samples, bool) or not isinstance(num_samples, (int, np.integer)):
        raise ValueError(f"num_samples must be a positive int, got {num_samples!r}")
    if num_samples < 1:
        raise ValueError(f"num_samples must be a positive int, got {num_samples!r}")
    return int(num_samples)


def check_sample_count(drawn: int, asked: int, who: str = "the policy's pure sampler") -> None:
    """ValueError unless a sampler that draws ``drawn`` samples per row serves a call that
    asks for ``asked`` (``PureSampler.num_samples`` against the probe's or the act's K)."""
    if drawn != asked:
        raise ValueError(f"{who} draws {drawn} samples, asked for {asked}")


def check_instruction(instruction: Any) -> str:
    """The instruction, or ValueError unless it is a string with a non-blank character."""
    if not isinstance(instruction, str):
        raise ValueError(f"instruction must be a str, got {type(instruction).__name__}")
    if not instruction.strip():
        raise ValueError(f"instruction must be a non-empty string, got {instruction!r}")
    return instruction


def check_regions(regions: Sequence[Region], image_shape: tuple[int, ...]) -> list[Region]:
    """Checks every region's mask matches the image's [H, W]; raises ValueError naming it."""
    h, w = image_shape[:2]
    out = []
    for r in regions:
        if not isinstance(r, Region):
            raise ValueError(f"expected Region, got {type(r).__name__}")
        if r.mask.shape != (h, w):
            raise ValueError(
                f"region {r.name!r}: mask shape {r.mask.shape} "
                f"does not match image [H, W] = {(h, w)}"
            )
        out.append(r)
    return out


def unique_region_names(regions: Sequence[Region]) -> list[Region]:
    """Renames repeats of a (name, kind) in order ("cup", "cup#2", ...).

    The one naming rule of the package: ``Byovla`` keys its cached decisions by
    (name, kind) and a sweep writes one row per name, so both call this. A name used by an
    object and a background keeps its plain name for each (they differ by kind).
    """
    seen: collections.Counter[tuple[str, str]] = collections.Counter()
    out = []
    for r in regions:
        seen[(r.name, r.kind)] += 1
        n = seen[(r.name, r.kind)]
        out.append(r if n == 1 else Region(f"{r.name}#{n}", r.kind, r.mask))
    return out
