"""Name -> factory registries for swappable parts.

A config names a part by string; an unknown name fails with the closest known names. Each
registry is declared beside the parts it holds, with its built-in parts as a table of
``"module:attribute"`` strings:

    SELECTORS           byovla_jax.selectors          probe, all, gradcam
    OBJECT_EDITORS      byovla_jax.editors.base       opencv_telea, opencv_ns, lama, oracle,
                                                      reference
    BACKGROUND_EDITORS  byovla_jax.editors.recolor    neutral_search, oracle, reference
    LOCALIZERS          byovla_jax.localize.base      fixed, client_regions, grid, vlm_grounded,
                                                      vlm_sam3, oracle (the oracle parts read a
                                                      simulator's truth from the frame:
                                                      byovla_jax.benchmark.oracle)
    POLICIES            byovla_jax.factory            analytic, octo, kitchenette, openvla
    FRAME_SOURCES       byovla_jax.sweep.frames       rlds, kitchenette

A module is imported the first time one of its names is used, so no module registers itself
as a side effect of being imported, and a part with heavy or optional dependencies (torch,
the simulator, GradCAM's Octo plumbing) costs nothing until it is chosen. The strings obey
the package's layers like imports do (``tests/test_layers.py`` reads them): a registry names
only parts at or below its own layer; a higher layer that adds parts makes a child registry
(``Registry(what, table, parent=LOCALIZERS)``) that also answers its parent's names. Code
outside the package adds parts at run time with ``REGISTRY.register(name)``.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable, Iterator, Mapping
from typing import Generic, TypeVar

T = TypeVar("T")


def resolve(target: str):
    """The object named by ``"package.module:attribute"`` (imports the module)."""
    module, _, attr = target.partition(":")
    return getattr(importlib.import_module(module), attr)


class Registry(Generic[T]):
    """A string -> factory table with helpful errors; built-ins resolve lazily by name.

    Args:
      what: the registry's name ("selector", "localizer", ...).
      builtins: its built-in parts as ``"module:attribute"`` strings.
      parent: a registry whose names this one also answers (its own names come first and
        may not repeat the parent's).
    """

    def __init__(
        self,
        what: str,
        builtins: Mapping[str, str] | None = None,
        *,
        parent: Registry[T] | None = None,
    ):
        self._what = what
        self._parent = parent
        self._table: dict[str, Callable[..., T] | str] = dict(builtins or {})
        clash = sorted(set(self._table) & set(parent or ()))
        if clash:
            raise ValueError(f"{what} {clash} already in the parent registry")

    def register(self, name: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
        """A decorator that adds its factory as ``name`` (ValueError if ``name`` is taken)."""

        def deco(factory: Callable[..., T]) -> Callable[..., T]:
            if name in self:
                raise ValueError(f"{self._what} {name!r} is registered twice")
            self._table[name] = factory
            return factory

        return deco

    def check(self, name: str) -> None:
        """Nothing if ``name`` is known (imports nothing); else a KeyError that lists the
        close names and the known ones."""
        if name in self:
            return
        known = self.names()
        close = difflib.get_close_matches(str(name), known, n=3, cutoff=0.3)
        hint = f"; did you mean {', '.join(map(repr, close))}?" if close else ""
        raise KeyError(f"unknown {self._what} {name!r}{hint} (known: {', '.join(known)})")

    def get(self, name: str) -> Callable[..., T]:
        """The factory of ``name`` (a built-in's module is imported on first use).

        Raises:
          KeyError: an unknown name (the message lists the close and the known names).
          ValueError: the module of a built-in cannot be imported (says which).
        """
        self.check(name)
        if name not in self._table:
            return self._parent.get(name)
        entry = self._table[name]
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
        """``get(name)(*args, **kwargs)``: the part ``name`` built with these arguments."""
        return self.get(name)(*args, **kwargs)

    def names(self) -> list[str]:
        """Every name this registry answers (its own and its parent's), sorted."""
        inherited = self._parent.names() if self._parent is not None else []
        return sorted({*self._table, *inherited})

    def __contains__(self, name: object) -> bool:
        """True for a name this registry (or its parent) answers."""
        return name in self._table or (self._parent is not None and name in self._parent)

    def __iter__(self) -> Iterator[str]:
        """The names, sorted (as ``names()``)."""
        return iter(self.names())
