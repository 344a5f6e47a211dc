"""Kitchenette v4's settings (``eval_config.get_config("v4")``): the coarse padding and the
committed reference, while the default config stays the v3 table's."""

import numpy as np
import pytest

from byovla_jax import padding
from byovla_jax.benchmark.methods import byovla_config
from byovla_jax.editors.align import load_references
from byovla_jax.kitchenette import eval_config
from byovla_jax.kitchenette import reference as kref


def test_the_default_config_keeps_the_v3_tables_padding():
    c = eval_config.get_config()
    settings = byovla_config("byovla", c)
    assert settings.probe.buckets == padding.DEFAULT_BUCKETS
    assert settings.recolor.search_buckets == padding.SEARCH_BUCKETS
    assert "references" not in c


@pytest.mark.parametrize("method", ["byovla", "byovla_shade", "byovla_full", "byovla_plus"])
def test_v4_pads_every_methods_probe_and_search_to_the_coarse_buckets(method):
    settings = byovla_config(method, eval_config.get_config("v4"))
    assert settings.probe.buckets == padding.COARSE_BUCKETS
    assert settings.recolor.search_buckets == padding.COARSE_BUCKETS


def test_v4s_reference_editor_reads_the_committed_file_with_the_coarse_search():
    settings = byovla_config("byovla_reference", eval_config.get_config("v4"))
    options = settings.background_editor.kwargs
    assert settings.background_editor.name == "reference"
    assert tuple(options["references"]) == (str(kref.REFERENCE_FILE),)
    assert options["fallback"]["options"]["search_buckets"] == padding.COARSE_BUCKETS
    assert settings.object_editor.kwargs["references"] == options["references"]


def test_v4_smoke_is_the_smoke_run_with_v4s_settings():
    smoke, v4_smoke = eval_config.get_config("smoke"), eval_config.get_config("v4_smoke")
    assert v4_smoke.trials == smoke.trials and v4_smoke.max_steps == smoke.max_steps
    assert v4_smoke.byovla.probe.buckets == padding.COARSE_BUCKETS
    with pytest.raises(ValueError, match="unknown kitchenette_eval config 'v5'; known: smoke"):
        eval_config.get_config("v5")


def test_the_committed_reference_is_what_the_code_makes():
    """The file cannot go stale silently: re-made from the training scene, pixel for pixel."""
    assert kref.REFERENCE_FILE.stat().st_size < 16_000  # a few KB
    (saved,) = load_references([kref.REFERENCE_FILE])
    made = kref.reference(0)
    np.testing.assert_array_equal(saved.image, made.image)
    np.testing.assert_array_equal(saved.occluded, made.occluded)
    assert saved.name == made.name == "train 0 (nominal, no clutter)"
    assert 0.02 < saved.occluded.mean() < 0.2  # the task pair and the gripper
