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

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"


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


@pytest.fixture
def key():
    """A fresh PRNG key per test (typed key)."""
    return jax.random.key(0)


@pytest.fixture(scope="session")
def shared_dir() -> pathlib.Path:
    """The ../shared folder beside the checkout (fixtures, data, paper)."""
    if not SHARED.is_dir():
        pytest.skip(f"shared folder not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def octo_fixture_dir(shared_dir) -> pathlib.Path:
    return shared_dir / "fixtures" / "octo"


@pytest.fixture(scope="session")
def bridge_debug_dir(shared_dir) -> pathlib.Path:
    return shared_dir / "data" / "bridge_debug"


@pytest.fixture(scope="session")
def bridge_dir(bridge_debug_dir) -> pathlib.Path:
    """The BridgeV2 debug slice's version folder (features.json, TFRecord shard)."""
    d = bridge_debug_dir / "1.0.0"
    if not (d / "features.json").is_file():
        pytest.skip(f"BridgeV2 slice not found at {d}")
    return d
