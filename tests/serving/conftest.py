"""One kitchenette BYOVLA server for the serving tests (127.0.0.1, any free port)."""

from __future__ import annotations

import pytest

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.probe import ProbeConfig
from byovla_jax.serving.policies import build_served
from byovla_jax.serving.server import PolicyServer
from byovla_jax.serving.session import ByovlaSpec

MAX_FRAME_BYTES = 2**20  # small, so the oversize test sends little


@pytest.fixture(scope="session")
def byovla_served():
    """The shipped kitchenette Octo in BYOVLA (probe K = 2 to keep the tests short)."""
    spec = ByovlaSpec(ByovlaConfig(probe=ProbeConfig(num_samples=2)))
    return build_served("kitchenette", byovla=spec)


@pytest.fixture(scope="session")
def server(byovla_served):
    srv = PolicyServer(byovla_served, "127.0.0.1", 0, max_frame_bytes=MAX_FRAME_BYTES).start()
    yield srv
    srv.stop()
