"""Settings as plain data: parts named with options, and the configs' dict round trips."""

import dataclasses
import json

import ml_collections
import pytest

from byovla_jax.byovla import ByovlaConfig
from byovla_jax.editors.recolor import RecolorConfig
from byovla_jax.probe import ProbeConfig
from byovla_jax.runs.components import settings_config
from byovla_jax.serving import wire
from byovla_jax.settings import PartSpec

NON_DEFAULT = ByovlaConfig(
    tau_object=0.004,
    tau_background=0.0005,
    selector="all",
    probe_every=3,
    probe=ProbeConfig(
        num_samples=2,
        weights=(1.0, 0.5, 1.0, 0.0, 0.0, 0.0, 1.0),
        mode="k_observations",
        horizon=2,
        buckets=None,
    ),
    object_editor=PartSpec("opencv_ns", {"dilation": 4, "radius": 5.0}),
    background_editor=PartSpec("neutral_search", {"shading": "keep", "base_range": [10, 200]}),
    fold_in_step=True,
    fallback_on_error=False,
)


def test_a_part_is_a_name_with_hashable_options():
    spec = PartSpec("vlm_sam3", {"segmenter": {"model": "sam3", "sizes": [1, 2]}, "k": 3})
    assert spec.kwargs == {"segmenter": {"model": "sam3", "sizes": (1, 2)}, "k": 3}
    assert hash(spec) == hash(PartSpec.of(spec.to_dict()))  # lists are tuples, dicts frozen
    assert PartSpec.of("grid") == PartSpec("grid")
    assert PartSpec.of(ml_collections.ConfigDict({"name": "grid", "options": {"rows": 2}})) == (
        PartSpec("grid", {"rows": 2})
    )
    assert spec.with_options(k=4).kwargs["k"] == 4 and spec.kwargs["k"] == 3


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: PartSpec(""), "non-empty string"),
        (lambda: PartSpec("grid", {"rows": {1, 2}}), "option 'rows' of 'grid' must be plain"),
        (lambda: PartSpec.of({"name": "grid", "rows": 2}), r"\{name, options\}"),
        (lambda: PartSpec.of(3, "selector"), "selector must be a mapping"),
        (lambda: ByovlaConfig(object_editor={"options": {}}), "object_editor must be a name"),
    ],
)
def test_bad_parts_are_clear_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_byovla_config_round_trips_through_plain_types():
    for config in (ByovlaConfig(), NON_DEFAULT):
        d = config.to_dict()
        assert ByovlaConfig.from_dict(d) == config
        # What a server's metadata and a results file do to it: msgpack, JSON (lists).
        assert ByovlaConfig.from_dict(wire.unpack(wire.pack(d))) == config
        assert ByovlaConfig.from_dict(json.loads(json.dumps(d))) == config
        assert ByovlaConfig.from_dict(settings_config(config)) == config
        assert hash(ByovlaConfig.from_dict(d)) == hash(config)
    assert NON_DEFAULT.to_dict()["object_editor"] == {
        "name": "opencv_ns",
        "options": {"dilation": 4, "radius": 5.0},
    }
    assert NON_DEFAULT.to_dict()["probe"]["buckets"] is None


def test_probe_config_round_trips_and_missing_fields_keep_defaults():
    probe = NON_DEFAULT.probe
    assert ProbeConfig.from_dict(probe.to_dict()) == probe
    assert ProbeConfig.from_dict({"num_samples": 3}) == ProbeConfig(num_samples=3)
    assert ByovlaConfig.from_dict({"tau_object": 0.01}) == ByovlaConfig(tau_object=0.01)
    with pytest.raises(ValueError, match=r"unknown ProbeConfig fields \['k'\]"):
        ProbeConfig.from_dict({"k": 5})
    with pytest.raises(ValueError, match=r"unknown ByovlaConfig fields \['num_samples'\]"):
        ByovlaConfig.from_dict({"num_samples": 5})
    with pytest.raises(ValueError, match="num_samples must be a positive int"):
        ByovlaConfig.from_dict({"probe": {"num_samples": 0}})


def test_the_default_background_editor_is_the_colour_search_with_every_field():
    config = ByovlaConfig()
    assert config.object_editor == PartSpec("opencv_telea")
    assert config.background_editor == PartSpec(
        "neutral_search", dataclasses.asdict(RecolorConfig())
    )
    assert config.recolor == RecolorConfig()
    assert NON_DEFAULT.recolor == RecolorConfig(shading="keep", base_range=(10, 200))


def test_a_config_file_overrides_every_field_including_the_none_ones():
    c = settings_config(ByovlaConfig())
    c.probe_every = 4  # a None field: a typed placeholder, so flags can set it
    c.probe.horizon = 2
    c.background_editor.options.shading = "keep"
    c.object_editor.name = "opencv_ns"
    got = ByovlaConfig.from_dict(c)
    assert (got.probe_every, got.probe.horizon, got.recolor.shading) == (4, 2, "keep")
    assert got.object_editor == PartSpec("opencv_ns")
    with pytest.raises(TypeError):
        c.probe_every = "often"
