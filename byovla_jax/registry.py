"""Name -> factory registries for swappable parts, and the one table of the built-in parts.

A config names a part by string; an unknown name fails with the closest known names. Every
built-in part is listed once as ``"module:attribute"``, in ``BUILTINS`` below (the policies
in ``byovla_jax.factory.POLICY_BUILTINS``, beside their builders): the module
is imported the first time the name is used, so no module registers itself as a side
effect of being imported, and a part with heavy or optional dependencies (torch, the
simulator, GradCAM's Octo plumbing) costs nothing until it is chosen. Code outside the
package adds parts at run time with ``REGISTRY.register(name)``.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator, Mapping
from typing import Generic, TypeVar

T = TypeVar("T")

# registry name -> {part name: "module:attribute"}. The one place parts are registered.
BUILTINS: Mapping[str, Mapping[str, str]] = {
    "selector": {
        "probe": "byovla_jax.byovla:probe_selector",
        "all": "byovla_jax.byovla:all_selector",
        "gradcam": "byovla_jax.gradcam.selector:gradcam_selector",
    },
    "object editor": {
        "opencv_telea": "byovla_jax.editors.inpaint:opencv_telea",
        "opencv_ns": "byovla_jax.editors.inpaint:opencv_ns",
        "lama": "byovla_jax.editors.lama_torch:lama",
    },
    "background editor": {
        "neutral_search": "byovla_jax.editors.recolor:neutral_search",
    },
    "localizer": {
        "fixed": "byovla_jax.localize.base:FixedLocalizer",
        "client_regions": "byovla_jax.localize.client_regions:ClientRegionsLocalizer",
        "grid": "byovla_jax.localize.grid:GridLocalizer",
        "vlm_grounded": "byovla_jax.localize.grounded:VlmGroundedLocalizer",
        "vlm_sam3": "byovla_jax.localize.sam3:VlmSam3Localizer",
        "oracle": "byovla_jax.kitchenette.oracle:OracleLocalizer",
    },
    "frame source": {
        "rlds": "byovla_jax.sweep.frames:iter_frames",
        "kitchenette": "byovla_jax.kitchenette.frames:kitchenette_frames",
    },
}


def resolve(target: str):
    """The object named by ``"package.module:attribute"`` (imports the module)."""
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    """A string -> factory table with helpful errors; built-ins resolve lazily by name.

    Args:
      what: the registry's name ("selector", "localizer", ...).
      builtins: its built-in parts as ``"module:attribute"`` strings (default:
        ``BUILTINS[what]``; a table declared beside its registry, such as the policies of
        ``byovla_jax.factory``, is passed here).
    """

    def __init__(self, what: str, builtins: Mapping[str, str] | None = None):
        self._what = what
        table = BUILTINS.get(what, {}) if builtins is None else builtins
        self._table: dict[str, Callable[..., T] | str] = dict(table)

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        def deco(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self._table:
                raise ValueError(f"{self._what} {name!r} is registered twice")
            self._table[name] = factory
            return factory

        return deco

    def get(self, name: str) -> Callable[..., T]:
        try:
            entry = self._table[name]
        except KeyError:
            close = difflib.get_close_matches(name, list(self._table), n=3, cutoff=0.3)
            hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
            raise KeyError(
                f"unknown {self._what} {name!r}{hint} (known: {', '.join(sorted(self._table))})"
            ) from None
        if isinstance(entry, str):
            try:
                entry = resolve(entry)
            except ImportError as e:
                raise ValueError(
                    f"{self._what} {name!r} needs {entry.partition(':')[0]}, "
                    f"which cannot be imported: {e}"
                ) from e
            self._table[name] = entry
        return entry

    def create(self, name: str, *args, **kwargs) -> T:
        return self.get(name)(*args, **kwargs)

    def names(self) -> list[str]:
        return sorted(self._table)

    def __contains__(self, name: object) -> bool:
        return name in self._table

    def __iter__(self) -> Iterator[str]:
        return iter(sorted(self._table))
