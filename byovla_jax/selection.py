"""The selector contract: which task-irrelevant regions Algorithm 1 edits on a probe frame.

    selector(key, policy, image, regions, instruction, config) -> [RegionResult] per region
    selector.select_batch(keys, policy, images, regions, instructions, config)
                                            -> one such list per frame (many episodes)
    selector.batch_key(config)              which frames may share one select_batch call
    selector.with_options(**options)        the selector with a config's options bound

``Selector`` is a small base class with defaults: ``select_batch`` runs the frames one by
one and ``batch_key`` is None (every frame alone), so a selector that only implements
``__call__`` works everywhere; one that batches (the probe, ``selectors.ProbeSelector``)
overrides both. ``FunctionSelector`` makes a plain function of ``__call__``'s signature a
selector (how the registry's functions and a config's options are bound).
"""

from __future__ import annotations

import abc
import inspect
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import jax
import numpy as np

from byovla_jax.config import ByovlaConfig
from byovla_jax.policies.base import Policy
from byovla_jax.types import Region, RegionResult


class Selector(abc.ABC):
    """Decides, on a probe frame, which task-irrelevant regions to edit.

    ``__call__(key, policy, image, regions, instruction, config)`` gets the frame's probe key,
    the policy, the frame (uint8[H, W, 3]), its present regions (masks bool[H, W], each
    non-empty), the instruction and the ``ByovlaConfig``; it returns one ``RegionResult``
    per region, in order (``sensitive`` True: edit it; ``edited`` False: the editors set it).
    """

    @abc.abstractmethod
    def __call__(
        self,
        key: jax.Array,
        policy: Policy,
        image: np.ndarray,
        regions: Sequence[Region],
        instruction: str,
        config: ByovlaConfig,
    ) -> list[RegionResult]:
        """The decision per region of one frame (see the class docstring)."""

    def select_batch(
        self,
        keys: Sequence[jax.Array],
        policy: Policy,
        images: Sequence[np.ndarray],
        regions: Sequence[Sequence[Region]],
        instructions: Sequence[str],
        config: ByovlaConfig,
    ) -> list[list[RegionResult]]:
        """``__call__`` of every frame f (key, image, regions and instruction f) with one
        policy and config; the default runs them one by one."""
        return [
            self(k, policy, image, r, text, config)
            for k, image, r, text in zip(keys, images, regions, instructions, strict=True)
        ]

    def batch_key(self, config: ByovlaConfig) -> Hashable | None:
        """Which frames may share one ``select_batch`` call: those of selectors of the same
        type and policy whose keys are equal. None (the default): every frame alone."""
        del config
        return None

    def with_options(self, **options: Any) -> Selector:
        """This selector with a config's options bound; the default takes none (TypeError)."""
        if options:
            raise TypeError(f"{type(self).__name__} takes no options")
        return self


class FunctionSelector(Selector):
    """A plain function ``fn(key, policy, image, regions, instruction, config, **options)``
    as a selector, with ``options`` bound (one frame at a time)."""

    def __init__(self, fn: Callable[..., list[RegionResult]], **options: Any):
        self.fn, self.options = fn, options

    def __call__(self, key, policy, image, regions, instruction, config) -> list[RegionResult]:
        """``fn`` on one frame, with the bound options."""
        return self.fn(key, policy, image, regions, instruction, config, **self.options)

    def with_options(self, **options: Any) -> FunctionSelector:
        """The function with ``options`` bound too; TypeError when its signature does not
        take them."""
        merged = {**self.options, **options}
        inspect.signature(self.fn).bind_partial(**merged)
        return FunctionSelector(self.fn, **merged)
