"""The package's layer rules, read from the imports of every module (``ast``, nothing runs).

Bottom to top (see docs/architecture.md):

    types, registry, validate, paths, stats    shared types, checks and paths
    data                                        reading datasets only
    perturb, probe, models, policies,
    localize, editors                           the pieces of Algorithm 1
    byovla                                      Algorithm 1
    gradcam, viz                                the GradCAM baseline and figures
    sim, training                               the simulator, training its policy
    runs, serving                               sweeps, calibration, the benchmark; serving
    experiments/                                absl scripts and config files
"""

from __future__ import annotations

import ast
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = REPO / "byovla_jax"
MAX_LINES = 450


def _module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: pathlib.Path) -> set[str]:
    """Every module ``path`` imports, at the top or inside functions (absolute names)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return {m for m in out if m.split(".")[0] in ("byovla_jax", "experiments")}


MODULES = {_module_name(p): _imports(p) for p in sorted(PACKAGE.rglob("*.py"))}


def _in(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _violations(below: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    return sorted(
        f"{m} imports {i}"
        for m, imports in MODULES.items()
        if _in(m, *below)
        for i in imports
        if _in(i, *forbidden)
    )


CORE = tuple(
    f"byovla_jax.{m}"
    for m in (
        "types", "registry", "validate", "paths", "stats", "data", "perturb", "probe", "models",
        "policies", "localize", "editors", "byovla",
    )
)


def test_the_walk_sees_the_package():
    assert "byovla_jax.byovla" in MODULES and "byovla_jax.sweep.runner" in MODULES
    assert "byovla_jax.probe" in MODULES["byovla_jax.byovla"]


def test_core_imports_no_simulator_runner_or_experiment():
    forbidden = (
        "byovla_jax.sim", "byovla_jax.runs", "byovla_jax.serving", "byovla_jax.training",
        "experiments",
    )
    assert _violations(CORE, forbidden) == []


def test_below_byovla_nothing_imports_byovla_or_gradcam():
    below = tuple(m for m in CORE if m != "byovla_jax.byovla")
    assert _violations(below, ("byovla_jax.byovla", "byovla_jax.gradcam")) == []


def test_localize_does_not_import_sim():
    assert _violations(("byovla_jax.localize",), ("byovla_jax.sim",)) == []


def test_data_imports_nothing_above_itself():
    allowed = ("byovla_jax.data", "byovla_jax.types", "byovla_jax.registry", "byovla_jax.validate")
    bad = sorted(
        f"{m} imports {i}"
        for m, imports in MODULES.items()
        if _in(m, "byovla_jax.data")
        for i in imports
        if not _in(i, *allowed) and i != "byovla_jax"
    )
    assert bad == []


BOTTOM = ("byovla_jax.types", "byovla_jax.registry", "byovla_jax.validate", "byovla_jax.paths")


@pytest.mark.parametrize("bottom", BOTTOM)
def test_bottom_layer_imports_only_the_bottom(bottom):
    allowed = BOTTOM
    assert sorted(i for i in MODULES[bottom] if not _in(i, *allowed)) == []


def test_the_package_never_imports_experiments():
    assert _violations(("byovla_jax",), ("experiments",)) == []


def test_sim_is_only_the_simulator():
    forbidden = ("byovla_jax.runs", "byovla_jax.training", "byovla_jax.byovla")
    assert _violations(("byovla_jax.sim",), forbidden) == []


def test_no_package_file_is_long():
    lines = {
        str(p.relative_to(REPO)): len(p.read_text().splitlines())
        for p in PACKAGE.rglob("*.py")
    }
    assert {f: n for f, n in lines.items() if n > MAX_LINES} == {}
