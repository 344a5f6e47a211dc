"""The editors' contracts (step 3 of Algorithm 1) and the object editors' registry.

    ObjectEditor        editor(image uint8[H, W, 3], mask bool[H, W]) -> uint8[H, W, 3]
                        editor.edit_regions(image, masks) -> (image, [report] per mask)
    BackgroundEditor    editor(key, policy, image, mask, instruction, *, tau, probe)
                            -> (uint8[H, W, 3], info)
                        editor.fill(image, mask, colour, shading=...)   between probes
                        editor.search_batch(keys, policy, images, masks, instruction, taus,
                                            probe)                       many searches
                        editor.batch_key()    which searches may share one search_batch

Both are small base classes with defaults; an editor subclasses the one it implements and
overrides what it does better (the neutral-colour search, ``recolor.NeutralRecolor``,
overrides ``fill``, ``search_batch`` and ``batch_key``). ``needs_frame_info`` declares an
editor that reads what the frame carries (``types.frame_info``: a simulator's state, true
regions), so it cannot run on frames that arrive over the network.

Object editors are chosen by name from ``OBJECT_EDITORS`` (OpenCV inpainting by default,
LaMa through the torch adapter), background editors from ``BACKGROUND_EDITORS`` (the
neutral-colour search by default; ``recolor.BACKGROUND_EDITORS`` is the same registry).
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Hashable, Sequence
from typing import Any

import jax
import numpy as np

from byovla_jax.editors.paint import fill_colour
from byovla_jax.policies.base import Policy
from byovla_jax.probe import ProbeConfig
from byovla_jax.registry import Registry


class ObjectEditor(abc.ABC):
    """Removes objects from a frame: ``editor(image, mask) -> image``.

    Any callable of that shape is accepted where an object editor is expected; subclass
    this one to declare ``needs_frame_info``.
    """

    #: True when the editor reads what the frame carries (``types.frame_info``), so it
    #: cannot run on frames that arrive over the network.
    needs_frame_info: bool = False

    @abc.abstractmethod
    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """A copy of ``image`` (uint8[H, W, 3]) with the ``mask`` area (bool[H, W], the union
        of the objects to remove) filled in; the pixels outside the (dilated) mask unchanged."""

    def edit_regions(
        self, image: np.ndarray, masks: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """(the frame with every object of ``masks`` (bool[H, W] each, one per region)
        removed, a JSON-ready report per mask). The default is one call on their union
        and empty reports; an editor that can say what it did per region (the reference
        editor) overrides it. The step puts a non-empty report in the region's
        ``extra["editor"]``."""
        return self(image, np.logical_or.reduce([np.asarray(m) for m in masks])), [{}] * len(masks)


class BackgroundEditor(abc.ABC):
    """Edits a sensitive background region on a probe frame, and repaints it between probes.

    ``__call__`` runs on a probe frame: typically a search for an edit to which the policy
    is insensitive (Delta < ``tau``). It returns the edited frame and an ``info`` dict
    (JSON-serialisable) that the step reads through these keys:

      edited (bool, default True): whether the frame was changed;
      why (str): the outcome in words (appended to the region's ``why``);
      outcome (str): "passed" (or absent) for a plain success; any other value puts ``why``
        in the frame's notes ("kept_best", "left_unedited", "empty_mask", ...);
      colour (3 ints, or None): what ``fill`` paints on the frames until the next probe
        (None: the region is left alone there).

    The whole ``info`` lands in the region's ``RegionResult.extra["recolor"]``.
    """

    #: True when the editor reads what the frame carries (``types.frame_info``), so it
    #: cannot run on frames that arrive over the network.
    needs_frame_info: bool = False

    @abc.abstractmethod
    def __call__(
        self,
        key: jax.Array,
        policy: Policy,
        image: np.ndarray,
        mask: np.ndarray,
        instruction: str,
        *,
        tau: float,
        probe: ProbeConfig,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """(a copy of ``image`` uint8[H, W, 3] with the region ``mask`` bool[H, W] edited,
        info); ``tau`` is the region's threshold (metres), ``probe`` the probe's settings."""

    def fill(
        self, image: np.ndarray, mask: np.ndarray, colour, *, shading: str = "flat"
    ) -> np.ndarray:
        """Between probes: ``image`` (uint8[H, W, 3]) with ``mask`` (bool[H, W]) painted the
        ``colour`` (3 ints) a probe's call reported. The default is ``paint.fill_colour`` with
        ``shading`` (the step passes ``ByovlaConfig.recolor.shading``); an editor with a
        fill of its own may ignore ``shading``."""
        return fill_colour(image, mask, colour, shading)

    def search_batch(
        self,
        keys: Sequence[jax.Array],
        policy: Policy,
        images: Sequence[np.ndarray],
        masks: Sequence[np.ndarray],
        instruction: str,
        taus: Sequence[float],
        probe: ProbeConfig,
    ) -> list[tuple[np.ndarray, dict[str, Any]]]:
        """The calls of J regions (one per key, image, mask and tau) with one policy and
        instruction: ``[(image, info)] * J``. The default runs them one by one; an editor
        that batches them (one policy call per round) overrides it."""
        return [
            self(k, policy, image, mask, instruction, tau=tau, probe=probe)
            for k, image, mask, tau in zip(keys, images, masks, taus, strict=True)
        ]

    def batch_key(self) -> Hashable | None:
        """Which searches may share one ``search_batch`` call: those of editors of the same
        type whose keys are equal (and with the same policy, instruction and probe
        settings). None (the default): every search of this editor runs alone."""
        return None


class FunctionBackgroundEditor(BackgroundEditor):
    """A plain callable with ``BackgroundEditor.__call__``'s signature as a background
    editor (the defaults for the rest: ``fill_colour``, searches one by one)."""

    def __init__(self, fn: Callable[..., tuple[np.ndarray, dict[str, Any]]]):
        self.fn = fn

    def __call__(self, key, policy, image, mask, instruction, *, tau, probe):
        """``fn(key, policy, image, mask, instruction, tau=tau, probe=probe)``."""
        return self.fn(key, policy, image, mask, instruction, tau=tau, probe=probe)


OBJECT_EDITORS: Registry[ObjectEditor] = Registry(
    "object editor",
    {
        "opencv_telea": "byovla_jax.editors.inpaint:opencv_telea",
        "opencv_ns": "byovla_jax.editors.inpaint:opencv_ns",
        "lama": "byovla_jax.editors.lama_torch:lama",
        "oracle": "byovla_jax.benchmark.oracle:OracleObjectEditor",  # a simulator's re-render
        "reference": "byovla_jax.editors.reference:ReferenceObjectEditor",  # a clean view
    },
)
BACKGROUND_EDITORS: Registry[BackgroundEditor] = Registry(
    "background editor",
    {
        "neutral_search": "byovla_jax.editors.recolor:neutral_search",
        "oracle": "byovla_jax.benchmark.oracle:OracleBackgroundEditor",  # a simulator's re-render
        "reference": "byovla_jax.editors.reference:ReferenceBackgroundEditor",  # a clean view
    },
)
