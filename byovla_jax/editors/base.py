"""Editor interfaces and registries.

An object editor removes an object: ``edit(image uint8[H,W,3], mask bool[H,W]) -> image``.
Object editors are chosen by name from ``OBJECT_EDITORS`` (OpenCV inpainting by default,
LaMa through the torch adapter).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from byovla_jax.registry import Registry


@runtime_checkable
class ObjectEditor(Protocol):
    def __call__(self, image: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Returns a copy of ``image`` (uint8[H, W, 3]) with the ``mask`` area filled."""
        ...


OBJECT_EDITORS: Registry[ObjectEditor] = Registry(
    "object editor",
    {
        "opencv_telea": "byovla_jax.editors.inpaint:opencv_telea",
        "opencv_ns": "byovla_jax.editors.inpaint:opencv_ns",
        "lama": "byovla_jax.editors.lama_torch:lama",
        "oracle": "byovla_jax.benchmark.oracle:OracleObjectEditor",  # a simulator's re-render
    },
)
