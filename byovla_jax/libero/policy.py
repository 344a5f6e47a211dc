"""The LIBERO policy shipped with the package: where its checkpoint is.

The small Octo trained by ``experiments/train_libero_policy.py`` on the 500 scripted
``libero_object`` demonstrations (``docs/libero.md``: how to make it again, its training
curve). It loads through the factory: ``create_policy("libero", SHIPPED_CHECKPOINT)`` (the
default path). Imports neither LIBERO nor MuJoCo.
"""

from __future__ import annotations

import pathlib

SHIPPED_CHECKPOINT = pathlib.Path(__file__).resolve().parent / "assets" / "libero_octo"
