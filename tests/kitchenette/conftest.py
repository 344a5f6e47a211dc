"""Fixtures of the kitchenette tests."""

import pytest

from byovla_jax.factory import create_policy
from byovla_jax.kitchenette import policy as sim_policy


@pytest.fixture(scope="module")
def shipped_policy():
    """The policy the repository ships (``kitchenette.policy.SHIPPED_CHECKPOINT``)."""
    if not (sim_policy.SHIPPED_CHECKPOINT / "config.json").is_file():
        pytest.skip("the shipped kitchenette checkpoint is absent")
    return create_policy("kitchenette", str(sim_policy.SHIPPED_CHECKPOINT)).policy
