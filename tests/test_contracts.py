"""Structural promises of the package, read from its source (``ast``; nothing runs).

* No import circle between the package's modules, counting the imports a module makes
  only for type checkers (``if TYPE_CHECKING:``) and those inside functions: a circle is a
  design knot whether or not Python happens to resolve it at run time.
* No module reaches into another module's object through a private attribute
  (``other._method(...)``, ``other._field = ...``): parts talk through their public
  contracts. ``self``/``cls`` and a module's own private names are fine; so are namedtuple's
  public ``_replace``/``_asdict``/``_fields``.
* Every public module-level function and class, and every public method or property of a
  public class, has a docstring.
"""

from __future__ import annotations

import ast
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = REPO / "byovla_jax"
FILES = sorted(PACKAGE.rglob("*.py"))
# attributes with a leading underscore that are public API of the standard library
_PUBLIC_UNDERSCORE = {"_replace", "_asdict", "_fields", "_make", "_field_defaults"}


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULE_NAMES = {_module_name(p) for p in FILES}


def _resolve(name: str) -> str | None:
    """The package module that ``name`` (a module or ``module.attribute``) lives in."""
    while name:
        if name in MODULE_NAMES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(source: str, me: str) -> set[str]:
    """The package modules that module ``me`` (its ``source``) imports anywhere in its body,
    ``if TYPE_CHECKING:`` blocks and function bodies included. ``from pkg import name``
    counts as an import of ``pkg.name`` when that is a module and of ``pkg`` otherwise."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names]
        for name in names:
            target = _resolve(name)
            if target is not None and target != me:
                out.add(target)
    return out


def _graph() -> dict[str, set[str]]:
    graph = {_module_name(p): _imports(p.read_text(), _module_name(p)) for p in FILES}
    # the lazy public API (byovla_jax/__init__.py) names modules in strings, not imports;
    # a package __init__ that re-exports its submodules is the package's front door, so an
    # edge into a package's own submodule from its __init__ is not a circle of design
    for module, targets in graph.items():
        graph[module] = {t for t in targets if not t.startswith(module + ".")}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_graph_sees_type_checking_and_function_imports():
    source = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n"
        "    from byovla_jax.probe import ProbeConfig\n"
        "def f():\n"
        "    import byovla_jax.selectors\n"
    )
    found = _imports(source, "byovla_jax.step")
    assert found == {"byovla_jax.probe", "byovla_jax.selectors"}


def test_cycle_finder_finds_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_the_package_has_no_import_circle():
    assert _cycles(_graph()) == []


def _package_private_attributes() -> dict[str, set[str]]:
    """Private attribute names each package module defines on its classes (methods, and
    fields it assigns on ``self``): what another module must not reach into."""
    out: dict[str, set[str]] = {}
    for path in FILES:
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                        names.add(item.name)
            elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
                if isinstance(node.value, ast.Name) and node.value.id == "self":
                    names.add(node.attr)
        out[_module_name(path)] = {
            n for n in names if n.startswith("_") and not n.startswith("__")
        }
    return out


def _reaches(source: str) -> list[tuple[int, str, str]]:
    """``(line, expression, attribute)`` of every ``x._name`` in ``source`` where ``x`` is not
    ``self``, ``cls`` or ``super()`` (dunders and namedtuple's ``_replace`` & co. aside)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Attribute):
            continue
        attr = node.attr
        if not attr.startswith("_") or attr.startswith("__") or attr in _PUBLIC_UNDERSCORE:
            continue
        base = node.value
        if isinstance(base, ast.Name) and base.id in ("self", "cls"):
            continue
        if isinstance(base, ast.Call) and isinstance(base.func, ast.Name):
            if base.func.id == "super":
                continue
        out.append((node.lineno, ast.unparse(node), attr))
    return out


def _foreign_reaches(source: str, module: str, private: dict[str, set[str]]) -> list[str]:
    """The reaches of ``module`` into a private attribute that another package module
    defines and ``module`` itself does not (a third-party object's private attribute is
    that library's business, not this test's)."""
    own = private.get(module, set())
    others = set().union(*(names for m, names in private.items() if m != module))
    return [
        f"{module}:{line}: {expr}"
        for line, expr, attr in _reaches(source)
        if attr in others and attr not in own
    ]


def test_the_reach_finder_flags_another_modules_private_method():
    private = {"pkg.a": {"_begin"}, "pkg.b": set()}
    source = "def f(w, self):\n    w._begin()\n    self._begin()\n    w._data\n"
    assert _foreign_reaches(source, "pkg.b", private) == ["pkg.b:2: w._begin"]
    assert _foreign_reaches(source, "pkg.a", private) == []


def test_no_module_reaches_into_another_modules_private_attributes():
    private = _package_private_attributes()
    bad = []
    for path in FILES:
        bad += _foreign_reaches(path.read_text(), _module_name(path), private)
    assert bad == []


def _undocumented(path: pathlib.Path) -> list[str]:
    tree = ast.parse(path.read_text(), str(path))
    rel = path.relative_to(REPO)
    out = []

    def walk(body, prefix):
        for node in body:
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                continue
            if node.name.startswith("_"):
                continue
            is_overload = any(
                isinstance(d, ast.Name) and d.id == "overload" for d in node.decorator_list
            )
            if ast.get_docstring(node) is None and not is_overload:
                out.append(f"{rel}: {prefix}{node.name} (line {node.lineno})")
            if isinstance(node, ast.ClassDef):
                walk(node.body, f"{prefix}{node.name}.")

    walk(tree.body, "")
    return out


def test_every_public_function_and_class_has_a_docstring():
    missing = [m for path in FILES for m in _undocumented(path)]
    assert missing == [], f"{len(missing)} public names without a docstring"
