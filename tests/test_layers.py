"""The package's layer rules, read from the imports of every module (``ast``, nothing runs).

Bottom to top (see docs/architecture.md); a module may import its own layer and the layers
below it, never one above:

    shared      types, registry, validate, paths, stats, rng, xla, settings, padding
    data        reading datasets
    seam        the benchmark's environment interface (``benchmark.environment``: what a
                simulator implements)
    pieces      perturb, probe (its program, its memo), batched, models, policies, localize,
                editors, gradcam, config (ByovlaConfig), selection (the selector contract),
                ``benchmark.oracle`` (the oracle's generic parts, on the parts' contracts)
    algorithm   episode (parts, state), selectors, stages, algorithm (Algorithm 1), byovla
                (its one-episode facade), step, viz
    simulator   a simulator behind that interface: the kitchenette (every module of
                ``byovla_jax.kitchenette`` but its training and its bindings named above it)
    factory     the policy factory, the run spec, the public API (``byovla_jax/__init__.py``)
    training    the trainer (``byovla_jax.training``) and each simulator's binding to it
    runners     runs, sweep, bench, the benchmark (methods, closed loop, report, removal)
    serving     the policy server, the kitchenette and LIBERO as robots
    scripts     experiments/ (never imported by the package)

A registry names its built-in parts as ``"module:attribute"`` strings, resolved on first
use; those strings count as imports of the module that holds them, so a registry cannot
reach above its own layer unseen.
"""

from __future__ import annotations

import ast
import importlib
import pathlib
import re

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = REPO / "byovla_jax"
MAX_LINES = 450
MAX_FUNCTION_LINES = 60  # body lines, docstring excluded

_K = "byovla_jax.kitchenette"
LAYERS: dict[str, tuple[str, ...]] = {
    "shared": tuple(
        f"byovla_jax.{m}"
        for m in (
            "types", "registry", "validate", "paths", "stats", "rng", "xla", "settings", "padding"
        )
    ),
    "data": ("byovla_jax.data",),
    "seam": ("byovla_jax.benchmark.environment",),
    "pieces": tuple(
        f"byovla_jax.{m}"
        for m in (
            "perturb", "probe", "probe_program", "probe_memo", "batched", "models", "policies",
            "localize", "editors", "gradcam", "config", "selection", "benchmark.oracle",
        )
    ),
    "algorithm": tuple(
        f"byovla_jax.{m}"
        for m in ("episode", "selectors", "stages", "algorithm", "byovla", "step", "viz")
    ),
    "simulator": (_K, "byovla_jax.libero"),
    "factory": ("byovla_jax.factory", "byovla_jax.spec", "byovla_jax"),
    "training": ("byovla_jax.training", f"{_K}.training", "byovla_jax.libero.training"),
    "runners": (
        "byovla_jax.runs", "byovla_jax.sweep", "byovla_jax.bench", "byovla_jax.benchmark",
        # the kitchenette's bindings to the runners: the benchmark run, the training curve,
        # the sweep's frame source
        f"{_K}.evaluation", f"{_K}.curve", f"{_K}.frames",
        # its main job's entry point and settings (``python -m byovla_jax.kitchenette``)
        f"{_K}.main_job", f"{_K}.__main__", f"{_K}.eval_config",
        # LIBERO's: the benchmark run, its settings, its main job
        "byovla_jax.libero.evaluation", "byovla_jax.libero.eval_config",
        "byovla_jax.libero.calibration",
        "byovla_jax.libero.main_job", "byovla_jax.libero.__main__",
    ),
    "serving": ("byovla_jax.serving", f"{_K}.robot", "byovla_jax.libero.robot"),
    "scripts": ("experiments",),
}
ORDER = list(LAYERS)
TARGET = re.compile(r"^(byovla_jax(?:\.\w+)*):(\w+)$")


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _targets(tree: ast.AST) -> set[str]:
    """The ``"module:attribute"`` strings of a module (registry tables)."""
    return {
        node.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Constant) and isinstance(node.value, str)
        and TARGET.match(node.value)
    }


def _imports(path: pathlib.Path) -> set[str]:
    """Every module ``path`` imports, at the top or inside functions (absolute names), and
    the modules its registry strings name."""
    tree = ast.parse(path.read_text(), str(path))
    out = {t.partition(":")[0] for t in _targets(tree)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module != "byovla_jax":  # ``from byovla_jax import paths``: the module only
                out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in ("byovla_jax", "experiments")}


FILES = sorted(PACKAGE.rglob("*.py"))
MODULES = {_module_name(p): _imports(p) for p in FILES}
TARGETS = {_module_name(p): _targets(ast.parse(p.read_text())) for p in FILES}


def _layer(module: str) -> int | None:
    """The layer of ``module``: its longest matching prefix (``byovla_jax`` alone is the API;
    a name may be an attribute, ``byovla_jax.selectors.SELECTORS``, and counts as its module)."""
    best, best_len = None, -1
    for i, name in enumerate(ORDER):
        for prefix in LAYERS[name]:
            exact_only = prefix == "byovla_jax"
            hit = module == prefix or (not exact_only and module.startswith(prefix + "."))
            if hit and len(prefix) > best_len:
                best, best_len = i, len(prefix)
    return best


def _in(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def test_the_walk_sees_the_package_and_its_registry_strings():
    assert "byovla_jax.byovla" in MODULES and "byovla_jax.sweep.runner" in MODULES
    assert "byovla_jax.probe" in MODULES["byovla_jax.config"]
    # the selector table names GradCAM's selector: a string the walk reads as an import
    assert "byovla_jax.gradcam.selector" in MODULES["byovla_jax.selectors"]


def test_every_module_has_a_layer():
    assert sorted(m for m in MODULES if _layer(m) is None) == []


def test_no_module_imports_a_layer_above_its_own():
    bad = []
    for module, imports in MODULES.items():
        own = _layer(module)
        for imported in imports:
            theirs = _layer(imported)
            if theirs is None:
                bad.append(f"{module} imports {imported}, which has no layer")
            elif theirs > own:
                bad.append(f"{module} ({ORDER[own]}) imports {imported} ({ORDER[theirs]})")
    assert sorted(bad) == []


def test_every_registry_string_names_an_existing_attribute():
    missing = []
    for module, targets in TARGETS.items():
        for target in sorted(targets):
            name, _, attr = target.partition(":")
            try:
                found = hasattr(importlib.import_module(name), attr)
            except ImportError as e:
                missing.append(f"{module}: {target} ({e})")
                continue
            if not found:
                missing.append(f"{module}: {target} (no attribute {attr!r})")
    assert missing == []


def test_localize_and_the_core_know_nothing_of_the_kitchenette():
    below = LAYERS["shared"] + LAYERS["data"] + LAYERS["pieces"] + LAYERS["algorithm"]
    bad = sorted(
        f"{m} imports {i}"
        for m, imports in MODULES.items()
        if _in(m, *below)
        for i in imports
        if _in(i, _K)
    )
    assert bad == []


def test_inference_never_imports_training():
    """Serving, the evaluation and the factory load the checkpoint without optax."""
    users = ("byovla_jax.serving", "byovla_jax.factory", f"{_K}.evaluation", f"{_K}.policy")
    bad = sorted(
        f"{m} imports {i}"
        for m, imports in MODULES.items()
        if _in(m, *users)
        for i in imports
        if _in(i, "byovla_jax.training", f"{_K}.training", "byovla_jax.libero.training")
    )
    assert bad == []


def test_the_package_never_imports_experiments():
    bad = sorted(
        f"{m} imports {i}"
        for m, imports in MODULES.items()
        for i in imports
        if _in(i, "experiments")
    )
    assert bad == []


def test_no_package_file_is_long():
    lines = {str(p.relative_to(REPO)): len(p.read_text().splitlines()) for p in FILES}
    assert {f: n for f, n in lines.items() if n > MAX_LINES} == {}


def _function_lengths(path: pathlib.Path):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            first = node.body[0]
            docstring = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            if docstring:
                n -= first.end_lineno - first.lineno + 1
            yield node.name, node.lineno, n


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_package_function_is_long(path):
    long = [
        f"{name} (line {line}): {n} lines"
        for name, line, n in _function_lengths(path)
        if n > MAX_FUNCTION_LINES
    ]
    assert long == []
