"""Served policies by name, BYOVLA settings in the metadata, localizers (no sockets)."""

from __future__ import annotations

import numpy as np
import pytest
from serving_utils import observation

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.editors.base import OBJECT_EDITORS, ObjectEditor
from byovla_jax.factory import LOCALIZERS, create_policy
from byovla_jax.kitchenette.policy import SHIPPED_CHECKPOINT
from byovla_jax.localize.base import Localizer
from byovla_jax.probe import ProbeConfig
from byovla_jax.serving import policies, wire
from byovla_jax.serving.session import ByovlaSpec, ServedPolicy, spec_from_metadata
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec


def test_octo_checkpoint_folder_by_name():
    served = policies.build_served(
        "octo", str(SHIPPED_CHECKPOINT), policy_options={"dataset": "kitchenette"}
    )
    meta = served.metadata()
    assert meta["policy"] == {
        "name": "octo",
        "class": "OctoPolicy",
        "checkpoint": str(SHIPPED_CHECKPOINT),
        "dataset": "kitchenette",
    }
    assert meta["action_shape"] == [4, 7] and meta["byovla"] == {"enabled": False}


def test_metadata_announces_the_config_and_a_client_reads_it_back():
    spec = ByovlaSpec(
        ByovlaConfig(
            tau_object=0.004,
            selector="all",
            probe_every=3,
            probe=ProbeConfig(num_samples=3, mode="k_observations"),
            object_editor=PartSpec("opencv_ns", {"dilation": 4}),
        ),
        {"name": "grid", "options": {"rows": 2, "cols": 3}},
    )
    meta = wire.unpack(wire.pack(spec.metadata()))  # as a robot receives it
    assert meta["config"] == wire.unpack(wire.pack(spec.config.to_dict()))
    assert meta["localizer"] == {"name": "grid", "options": {"rows": 2, "cols": 3}}
    assert meta["regions_key"] == wire.REGIONS
    assert spec_from_metadata(meta) == spec
    assert spec_from_metadata({"enabled": False}) is None
    served = policies.build_served("analytic", byovla=True)
    assert served.metadata()["byovla"]["config"] == ByovlaConfig().to_dict()
    assert served.metadata()["byovla"]["localizer"]["name"] == "client_regions"


@pytest.mark.parametrize(
    "call, error, message",
    [
        (lambda: policies.build_served("nope"), KeyError, "unknown policy 'nope'"),
        (lambda: policies.build_served("octo"), ValueError, "octo policy needs a checkpoint"),
        (
            lambda: ByovlaSpec(localizer="oracle"),
            ValueError,
            "the localizer 'oracle' reads what the frame carries in process",
        ),
        (lambda: ByovlaSpec(localizer="gird"), KeyError, "did you mean 'grid'"),
        (lambda: ByovlaSpec({"tau": 1.0}), ValueError, r"unknown ByovlaConfig fields \['tau'\]"),
    ],
)
def test_clear_errors(call, error, message):
    with pytest.raises(error, match=message):
        call()


@pytest.mark.slow
def test_server_side_localizer_ignores_client_regions_and_says_so():
    spec = ByovlaSpec(
        ByovlaConfig(probe=ProbeConfig(num_samples=1)),
        PartSpec("grid", {"rows": 2, "cols": 2}),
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
    served = ServedPolicy(create_policy("analytic").policy, "analytic", byovla=ByovlaSpec())
    obs = wire.parse_observation({**observation(), "regions": None, "return_edited": True})
    reply = served.new_session().step(obs)
    assert any("carries no 'regions'" in n for n in reply["byovla"]["notes"])
    np.testing.assert_array_equal(reply["edited_image"], obs.image)


class _PeekingLocalizer(Localizer):
    """A localizer that reads what the frame carries in process, under a name of its own."""

    needs_frame_info = True

    def localize(self, image, instruction):
        return []


class _PeekingEditor(ObjectEditor):
    """An object editor that declares it reads what the frame carries."""

    needs_frame_info = True

    def __call__(self, image, mask):
        raise AssertionError("never called: the spec is refused first")


def test_serving_refuses_any_part_that_needs_frame_info_whatever_its_name():
    LOCALIZERS.register("peeking_localizer_for_a_test")(_PeekingLocalizer)
    OBJECT_EDITORS.register("peeking_editor_for_a_test")(_PeekingEditor)
    with pytest.raises(ValueError, match="the localizer 'peeking_localizer_for_a_test' reads"):
        ByovlaSpec(localizer="peeking_localizer_for_a_test")
    config = ByovlaConfig(object_editor="peeking_editor_for_a_test")
    with pytest.raises(ValueError, match="the object editor 'peeking_editor_for_a_test' reads"):
        ByovlaSpec(config)
    assert ByovlaSpec(localizer="grid").localizer == PartSpec("grid")  # others are served


def test_a_served_policy_is_the_policy_of_a_run_spec():
    config = ByovlaConfig(probe=ProbeConfig(num_samples=1))
    spec = RunSpec(PartSpec("analytic", {"noise_std": 0.0}), PartSpec("grid", {"rows": 2}), config)
    assert ByovlaSpec.of(spec) == ByovlaSpec(config, PartSpec("grid", {"rows": 2}))
    assert ByovlaSpec.of(spec).run_spec(spec.policy) == spec
    assert ByovlaSpec.of(spec.replace(byovla=None)) is None
    served = policies.serve(spec, seed=5)
    old = policies.build_served(
        "analytic", byovla=ByovlaSpec.of(spec), seed=5, policy_options={"noise_std": 0.0}
    )
    assert served.metadata() == old.metadata()
    obs = wire.parse_observation(observation())
    a, b = served.new_session().step(obs), old.new_session().step(obs)
    np.testing.assert_array_equal(a["actions"], b["actions"])
    raw = policies.serve(spec.replace(byovla=None))
    assert raw.byovla is None and raw.metadata()["byovla"] == {"enabled": False}
