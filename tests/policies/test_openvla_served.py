"""``--policy=openvla`` as the server builds it: ``create_policy("openvla", folder)``.

The folder is a tiny openvla-7b-shaped checkpoint (``openvla_utils``, built offline).
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from openvla_utils import SIZE, TOY_STATS, tokenizer, write_tiny_checkpoint  # noqa: E402

from byovla_jax import paths  # noqa: E402
from byovla_jax.factory import create_policy  # noqa: E402
from byovla_jax.policies import openvla as ov  # noqa: E402
from byovla_jax.serving import policies, wire  # noqa: E402
from byovla_jax.serving.session import step_key  # noqa: E402

# What a server's config can hold (plain values): CPU, float32, the checkpoint's statistics.
OPTIONS = {"device": "cpu", "dtype": "float32", "unnorm_key": "toy", "image_size": SIZE}


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory):
    root = tmp_path_factory.mktemp("openvla_served")
    return root, write_tiny_checkpoint(root)


@pytest.mark.slow
def test_the_served_openvla_is_the_checkpoint_in_the_folder(tiny_folder):
    root, reference = tiny_folder
    served = policies.build_served("openvla", str(root), policy_options=OPTIONS)
    meta = served.metadata()
    assert meta["policy"] == {
        "name": "openvla",
        "class": "OpenVLAPolicy",
        "checkpoint": str(root),
        "unnorm_key": "toy",
    }
    assert meta["action_shape"] == [1, 7] and meta["image_size"] == [SIZE, SIZE]
    frame = np.random.default_rng(3).integers(0, 256, (SIZE, SIZE, 3), dtype=np.uint8)
    obs = wire.parse_observation({wire.OBS_IMAGE: frame, wire.PROMPT: "pick up the cup"})
    reply = served.new_session().step(obs)
    expected = ov.OpenVLAPolicy(
        reference,
        tokenizer=tokenizer("right"),
        image_size=SIZE,
        action_stats=ov.resolve_action_stats("toy", TOY_STATS),
    )
    want = np.asarray(expected.sample_actions(step_key(0, 0), frame[None], "pick up the cup", 1))
    np.testing.assert_allclose(reply["actions"], want[0, 0], atol=1e-6)


def test_a_missing_folder_is_a_path_error_naming_it(tmp_path, tiny_folder):
    missing = tmp_path / "openvla-7b"
    with pytest.raises(paths.PathError, match=f"OpenVLA model folder {missing} does not exist"):
        create_policy("openvla", str(missing))
    with pytest.raises(ValueError, match="openvla policy needs a checkpoint"):
        create_policy("openvla")
    with pytest.raises(ValueError, match="dtype 'float33' is not a torch dtype"):
        create_policy("openvla", str(tiny_folder[0]), dtype="float33")
