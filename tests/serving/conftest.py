"""One kitchenette BYOVLA server for the serving tests (127.0.0.1, any free port)."""

from __future__ import annotations

import pytest

from byovla_jax.serving.policies import build_served, byovla_spec
from byovla_jax.serving.server import PolicyServer

MAX_FRAME_BYTES = 2**20  # small, so the oversize test sends little


@pytest.fixture(scope="session")
def byovla_served():
    """The shipped kitchenette Octo in BYOVLA (probe K = 2 to keep the tests short)."""
    return build_served("kitchenette", byovla=byovla_spec("kitchenette", num_samples=2))


@pytest.fixture(scope="session")
def server(byovla_served):
    srv = PolicyServer(byovla_served, "127.0.0.1", 0, max_frame_bytes=MAX_FRAME_BYTES).start()
    yield srv
    srv.stop()
