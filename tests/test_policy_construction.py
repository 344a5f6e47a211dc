"""No policy is built outside the factory: read from the AST of every module of the package
and of ``experiments/`` (``ast``, nothing runs), like ``tests/test_layers.py``.

The policy classes are the ``Policy`` subclasses that ``byovla_jax/policies/`` defines
(``OctoPolicy``, ``BoxStatisticPolicy``, ``OpenVLAPolicy``, ...), found by walking the class
bases there, so a new adapter is covered without editing this test. Only
``byovla_jax/factory.py`` and the adapters' own package may call them; everyone else asks
``create_policy`` (or a ``RunSpec``).
"""

from __future__ import annotations

import ast
import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
POLICIES_DIR = REPO / "byovla_jax" / "policies"
ALLOWED = {REPO / "byovla_jax" / "factory.py"}
ROOTS = ("Policy", "JaxPolicy")  # the contract's base classes (byovla_jax/policies/base.py)


def _base_names(node: ast.ClassDef) -> set[str]:
    out = set()
    for b in node.bases:
        if isinstance(b, ast.Name):
            out.add(b.id)
        elif isinstance(b, ast.Attribute):
            out.add(b.attr)
    return out


def policy_classes() -> set[str]:
    """The names of the concrete policy classes defined under ``byovla_jax/policies/``."""
    classes = {}
    for path in POLICIES_DIR.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ClassDef):
                classes[node.name] = _base_names(node)
    found, grew = set(), True
    while grew:
        new = {n for n, bases in classes.items() if bases & (found | set(ROOTS))} - found
        grew, found = bool(new), found | new
    return found - set(ROOTS)


def _called_name(node: ast.Call) -> str | None:
    if isinstance(node.func, ast.Name):
        return node.func.id
    if isinstance(node.func, ast.Attribute):
        return node.func.attr
    return None


def constructions(path: pathlib.Path, names: set[str]) -> list[str]:
    """``file:line Name(`` for every call of one of ``names`` in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    where = path.relative_to(REPO) if REPO in path.parents else path.name
    return [
        f"{where}:{node.lineno} {_called_name(node)}("
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and _called_name(node) in names
    ]


def _checked_files() -> list[pathlib.Path]:
    files = [p for d in ("byovla_jax", "experiments") for p in sorted((REPO / d).rglob("*.py"))]
    return [p for p in files if p not in ALLOWED and POLICIES_DIR not in p.parents]


def test_the_walk_finds_the_policy_classes():
    assert {"OctoPolicy", "BoxStatisticPolicy", "OpenVLAPolicy"} <= policy_classes()
    assert "Policy" not in policy_classes()


def test_the_check_sees_a_construction(tmp_path):
    bad = tmp_path / "script.py"  # parsed only, never imported
    bad.write_text("from byovla_jax.policies import octo\np = octo.OctoPolicy(model)\n")
    assert constructions(bad, policy_classes()) == ["script.py:2 OctoPolicy("]


def test_no_module_outside_the_factory_constructs_a_policy():
    names = policy_classes()
    found = [hit for path in _checked_files() for hit in constructions(path, names)]
    assert found == []
