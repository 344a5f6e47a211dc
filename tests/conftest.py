"""Test setup: CPU unless an accelerator is asked for, a key fixture, skip markers."""

from __future__ import annotations

import os
import pathlib

# Force CPU before JAX initialises (tests are hermetic; set BYOVLA_TEST_PLATFORM=gpu to opt in).
os.environ.setdefault("JAX_PLATFORMS", os.environ.get("BYOVLA_TEST_PLATFORM", "cpu"))
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import jax  # noqa: E402
import pytest  # noqa: E402
from fixture_paths import FIXTURES, REPO, missing_file_skip  # noqa: E402,F401


def _has_accelerator() -> bool:
    try:
        return any(d.platform != "cpu" for d in jax.devices())
    except RuntimeError:
        return False


def pytest_collection_modifyitems(config, items):
    if not _has_accelerator():
        skip_gpu = pytest.mark.skip(reason="needs a GPU/TPU; this machine has only a CPU")
        for item in items:
            if "gpu" in item.keywords:
                item.add_marker(skip_gpu)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and isinstance(report.longrepr, tuple):
        reason = str(report.longrepr[2])
        if missing_file_skip(reason):
            report.outcome = "failed"
            report.longrepr = (
                f"skipped for a missing file (fixtures belong in tests/fixtures): {reason}"
            )


MAX_MAPS = 30_000  # half of Linux's default vm.max_map_count (65,530)


def _memory_maps() -> int:
    try:
        with open("/proc/self/maps", "rb") as f:
            return sum(1 for _ in f)
    except OSError:  # not Linux
        return 0


@pytest.fixture(autouse=True, scope="module")
def _bounded_compiled_programs():
    """Frees the compiled programs (``jax.clear_caches``) when a module ends with the
    process holding over ``MAX_MAPS`` memory maps.

    The suite runs ~750 tests in one process, and XLA's CPU runtime keeps every compiled
    program alive (memory maps each). Left alone, the count passed 30,000 at 40% of the
    suite, and the runtime crashed (SIGSEGV) in its last module on two full runs, where
    the kernel's limit (``vm.max_map_count``) is reached. Clearing after every module
    would recompile shared programs module after module (a far slower suite).
    """
    yield
    if _memory_maps() > MAX_MAPS:
        jax.clear_caches()


@pytest.fixture
def key():
    """A fresh PRNG key per test (typed key)."""
    return jax.random.key(0)


def _fixture(*parts: str) -> pathlib.Path:
    p = FIXTURES.joinpath(*parts)
    if not p.exists():  # only an incomplete checkout gets here; the hook above fails it
        pytest.skip(f"fixture not found at {p}")
    return p


@pytest.fixture(scope="session")
def octo_fixture_dir() -> pathlib.Path:
    """Octo golden data, tiny checkpoint, parameter trees and configs (tests/fixtures/octo)."""
    return _fixture("octo")


@pytest.fixture(scope="session")
def bridge_debug_dir() -> pathlib.Path:
    """The 25-episode BridgeV2 RLDS slice (tests/fixtures/bridge_debug)."""
    return _fixture("bridge_debug")


@pytest.fixture(scope="session")
def bridge_dir(bridge_debug_dir) -> pathlib.Path:
    """The BridgeV2 debug slice's version folder (features.json, TFRecord shard)."""
    return _fixture("bridge_debug", "1.0.0", "features.json").parent
