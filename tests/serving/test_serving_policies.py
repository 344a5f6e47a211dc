"""Policies by name, BYOVLA settings and localizers for serving (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest
from serving_utils import observation

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.serving import policies, wire
from byovla_jax.serving.session import ServedPolicy, spec_from_metadata
from byovla_jax.kitchenette.training import SHIPPED_CHECKPOINT


def test_octo_checkpoint_folder_by_name():
    served = policies.build_served(
        "octo", str(SHIPPED_CHECKPOINT), policy_options={"dataset": "kitchenette"}
    )
    meta = served.metadata()
    assert meta["policy"]["class"] == "OctoPolicy" and meta["policy"]["dataset"] == "kitchenette"
    assert meta["action_shape"] == [4, 7] and meta["byovla"] == {"enabled": False}


def test_byovla_settings_defaults_overrides_and_metadata_round_trip():
    spec = policies.byovla_spec("kitchenette", num_samples=3, tau_object=None)
    assert spec.config.tau_object == ByovlaConfig().tau_object
    assert spec.config.probe.num_samples == 3
    assert spec.object_editor == "opencv_telea" and spec.localizer == "client_regions"
    back = spec_from_metadata(spec.metadata())
    assert back.config == spec.config and back.object_editor == spec.object_editor
    assert spec_from_metadata({"enabled": False}) is None
    with pytest.raises(ValueError, match="unknown BYOVLA settings"):
        policies.byovla_spec("analytic", tau=1.0)


@pytest.mark.parametrize(
    "call, message",
    [
        (lambda: policies.load_policy("nope"), "unknown policy 'nope'"),
        (lambda: policies.load_policy("octo"), "needs --checkpoint"),
        (lambda: policies.load_policy("openvla"), "needs --checkpoint"),
        (lambda: policies.localizer_factory("oracle"), "send the oracle's regions"),
    ],
)
def test_clear_errors(call, message):
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.slow
def test_server_side_localizer_ignores_client_regions_and_says_so():
    spec = policies.byovla_spec(
        "analytic", localizer="grid", localizer_options={"rows": 2, "cols": 2}, num_samples=1
    )
    served = policies.build_served("analytic", byovla=spec)
    session = served.new_session()
    mask = np.ones((64, 64), bool)
    obs = wire.parse_observation(
        observation(regions=[{"name": "cup", "kind": "object", "mask": mask}])
    )
    reply = session.step(obs)
    assert [r["name"] for r in reply["byovla"]["regions"]] == ["r0c0", "r0c1", "r1c0", "r1c1"]
    assert any("regions were ignored" in n for n in reply["byovla"]["notes"])


def test_missing_regions_fall_back_to_the_unedited_frame():
    served = ServedPolicy(
        policies.load_policy("analytic")[0], "analytic", byovla=policies.byovla_spec("analytic")
    )
    obs = wire.parse_observation({**observation(), "regions": None, "return_edited": True})
    reply = served.new_session().step(obs)
    assert any("carries no 'regions'" in n for n in reply["byovla"]["notes"])
    np.testing.assert_array_equal(reply["edited_image"], obs.image)
