"""One spec of a run's parts: round trips through plain types and JSON, clear errors, and
the same parts as the shapes it replaces."""

import json

import jax
import ml_collections
import numpy as np
import pytest

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.factory import LOCALIZERS, create_localizer, create_policy
from byovla_jax.localize.base import LOCALIZERS as LIBRARY_LOCALIZERS
from byovla_jax.localize.grid import GridLocalizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs.components import component_config
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec, policy_spec

INSTRUCTION = "put the carrot on the plate"

SPECS = [
    RunSpec(PartSpec("analytic")),
    RunSpec(
        PartSpec("octo", {"path": "hf://rail-berkeley/octo-small-1.5", "dataset": "bridge"}),
        PartSpec("grid", {"rows": 2, "cols": 3, "kind": "background"}),
        ByovlaConfig(
            tau_object=0.004,
            selector="all",
            probe_every=3,
            probe=ProbeConfig(num_samples=2, weights=(1.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0)),
            object_editor=PartSpec("opencv_ns", {"dilation": 4}),
        ),
    ),
    RunSpec(PartSpec("kitchenette", {"window": 2}), PartSpec("oracle", {"miss_prob": 0.1}), None),
    RunSpec(
        PartSpec("analytic", {"box": [0.0, 0.5, 0.0, 1.0], "noise_std": 0.0}),
        "fixed",
        ByovlaConfig(background_editor=PartSpec("neutral_search", {"base_range": [10, 200]})),
    ),
]


@pytest.mark.parametrize("spec", SPECS, ids=lambda s: s.policy.name)
def test_a_run_spec_round_trips_through_a_dict_and_json(spec):
    d = spec.to_dict()
    assert set(d) == {"policy", "localizer", "byovla"}
    assert RunSpec.from_dict(d) == spec
    back = RunSpec.from_dict(json.loads(json.dumps(d)))
    assert back == spec and hash(back) == hash(spec)
    assert RunSpec.from_dict(ml_collections.ConfigDict(json.loads(json.dumps(d)))) == spec


def test_missing_fields_take_the_defaults_and_the_policy_is_required():
    spec = RunSpec.from_dict({"policy": "analytic"})
    assert spec == RunSpec(PartSpec("analytic"), PartSpec("client_regions"), ByovlaConfig())
    assert spec.wraps and not RunSpec("analytic", byovla=None).wraps
    assert RunSpec.from_dict({"policy": {"name": "analytic"}, "byovla": None}).byovla is None
    with pytest.raises(ValueError, match="needs a policy"):
        RunSpec.from_dict({"localizer": "grid"})


def _localizer_with_a_path():
    return RunSpec("analytic", {"name": "grid", "path": "/x", "options": {"rows": 2}})


def _misspelt_option():
    return RunSpec("analytic", PartSpec("grid", {"rowz": 2})).create_localizer()


@pytest.mark.parametrize(
    "make, error, message",
    [
        (lambda: RunSpec("analytik"), KeyError, "unknown policy 'analytik'; did you mean"),
        (lambda: RunSpec("analytic", "gird"), KeyError, "unknown localizer 'gird'; did you mean"),
        (
            lambda: RunSpec.from_dict({"policy": "analytic", "localiser": "grid"}),
            ValueError,
            r"unknown run spec fields \['localiser'\]",
        ),
        (
            lambda: RunSpec("analytic", byovla={"tau": 1.0}),
            ValueError,
            r"unknown ByovlaConfig fields \['tau'\]",
        ),
        (_localizer_with_a_path, ValueError, "a localizer takes no path"),
        (
            _misspelt_option,
            ValueError,
            r"unknown option\(s\) 'rowz' of the localizer 'grid'; did you mean 'rows'",
        ),
        (
            lambda: RunSpec("analytic", byovla=None).create_byovla(None),
            ValueError,
            "runs the raw policy",
        ),
    ],
)
def test_unknown_names_fields_and_options_are_clear_errors(make, error, message):
    with pytest.raises(error, match=message):
        make()


def test_the_component_config_shape_folds_its_path_into_the_options():
    config = component_config("octo", "/ckpt", dataset="bridge")
    assert policy_spec(config) == PartSpec("octo", {"path": "/ckpt", "dataset": "bridge"})
    assert policy_spec(component_config("analytic")) == PartSpec("analytic")
    with pytest.raises(ValueError, match="path is given twice"):
        policy_spec({"name": "octo", "path": "/a", "options": {"path": "/b"}})


def test_every_localizer_is_one_registry_with_the_simulator_oracle():
    assert set(LIBRARY_LOCALIZERS.names()) <= set(LOCALIZERS.names())
    # the oracle is the library's generic part (benchmark.oracle), which a simulator's frames
    # serve: one "oracle" for every simulator, no child registry needed
    assert "oracle" in LOCALIZERS and "oracle" in LIBRARY_LOCALIZERS
    assert isinstance(create_localizer("grid", rows=2), GridLocalizer)


def _frame() -> np.ndarray:
    return np.random.default_rng(0).integers(0, 256, (24, 24, 3), dtype=np.uint8)


def test_the_spec_builds_the_parts_the_factory_and_the_registries_build():
    options = {"box": [0.0, 0.5, 0.0, 1.0], "gain": 1.0, "noise_std": 0.01}
    spec = RunSpec(PartSpec("analytic", options), PartSpec("grid", {"rows": 2, "cols": 2}))
    spec = RunSpec.from_dict(json.loads(json.dumps(spec.to_dict())))
    trained = spec.create_policy()
    assert isinstance(trained.policy, BoxStatisticPolicy)
    direct = create_policy("analytic", **options).policy
    key, frame = jax.random.key(3), _frame()
    np.testing.assert_array_equal(
        trained.policy.sample_actions(key, frame[None], INSTRUCTION, 3),
        direct.sample_actions(key, frame[None], INSTRUCTION, 3),
    )
    localizer = spec.create_localizer()
    assert isinstance(localizer, GridLocalizer) and (localizer.rows, localizer.cols) == (2, 2)
    wrapped = spec.create_byovla(trained.policy)
    old = Byovla(direct, LIBRARY_LOCALIZERS.create("grid", rows=2, cols=2), ByovlaConfig())
    assert isinstance(wrapped, Byovla) and wrapped.config == old.config
    actions, edited, _ = wrapped.act(key, frame, INSTRUCTION)
    old_actions, old_edited, _ = old.act(key, frame, INSTRUCTION)
    np.testing.assert_array_equal(actions, old_actions)
    np.testing.assert_array_equal(edited, old_edited)
    assert spec.create_acting(direct).config == old.config
    assert RunSpec("analytic", byovla=None).create_acting(direct) is direct
