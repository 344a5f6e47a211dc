"""Step 3 of Algorithm 1: edit sensitive task-irrelevant regions.

Objects are removed by an ``ObjectEditor`` (``OBJECT_EDITORS``: OpenCV inpainting by
default); backgrounds are recoloured by a ``BackgroundEditor``, a bounded neutral-colour
search by default (``BACKGROUND_EDITORS``). The contracts are in ``base.py``.
"""

from byovla_jax.editors.base import (
    OBJECT_EDITORS,
    BackgroundEditor,
    FunctionBackgroundEditor,
    ObjectEditor,
)
from byovla_jax.editors.inpaint import OpenCVInpainter
from byovla_jax.editors.lama_torch import LamaEditor  # torch is imported when one is built
from byovla_jax.editors.recolor import BACKGROUND_EDITORS, NeutralRecolor, RecolorConfig

__all__ = [
    "BACKGROUND_EDITORS",
    "BackgroundEditor",
    "FunctionBackgroundEditor",
    "LamaEditor",
    "OBJECT_EDITORS",
    "NeutralRecolor",
    "ObjectEditor",
    "OpenCVInpainter",
    "RecolorConfig",
]
