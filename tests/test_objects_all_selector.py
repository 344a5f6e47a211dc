"""The "objects_all" selector: every object edited, the backgrounds left to the probe; and
kitchenette v4's candidate rows built from it (``benchmark.methods.CANDIDATES``)."""

import jax
import numpy as np
from scene_utils import CountingPolicy

from byovla_jax.benchmark import methods
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.editors.reference import ReferenceBackgroundEditor, ReferenceObjectEditor
from byovla_jax.episode import make_parts
from byovla_jax.localize.base import FixedLocalizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.selectors import SELECTORS, probe_select
from byovla_jax.types import Region

SHAPE = (23, 29)
CONFIG = ByovlaConfig(probe=ProbeConfig(num_samples=2), tau_background=0.0)


def _box(r0, r1, c0, c1):
    m = np.zeros(SHAPE, bool)
    m[r0:r1, c0:c1] = True
    return m


REGIONS = [
    Region("cup", "object", _box(1, 6, 1, 6)),
    Region("wall", "background", _box(12, 20, 0, 29)),
    Region("towel", "object", _box(2, 7, 20, 27)),
]


def test_objects_are_selected_and_backgrounds_probed_alone():
    image = np.random.default_rng(0).integers(0, 256, (*SHAPE, 3), np.uint8)
    policy, key = BoxStatisticPolicy("bottom_left"), jax.random.key(4)
    chosen = SELECTORS.get("objects_all")(key, policy, image, REGIONS, "wipe", CONFIG)
    assert [c.name for c in chosen] == ["cup", "wall", "towel"]
    assert chosen[0].sensitive and chosen[2].sensitive and chosen[0].delta is None
    assert "objects_all" in chosen[0].why
    (alone,) = probe_select(policy, [key], [image], [[REGIONS[1]]], ["wipe"], CONFIG)
    assert chosen[1].delta == alone[0].delta and chosen[1].sensitive == alone[0].sensitive
    assert chosen[1].delta > 0  # the policy reads the bottom left: the wall matters


def test_a_frame_without_backgrounds_makes_no_policy_call():
    image = np.zeros((*SHAPE, 3), np.uint8)
    policy = CountingPolicy(BoxStatisticPolicy("top_left"), host=True)
    objects = [REGIONS[0], REGIONS[2]]
    chosen = SELECTORS.get("objects_all")(jax.random.key(0), policy, image, objects, "x", CONFIG)
    assert all(c.sensitive for c in chosen) and policy.batches == []


def test_the_candidate_rows_build_and_are_not_declared_methods(tmp_path):
    from byovla_jax.editors.align import Reference, save_reference
    from experiments.configs import kitchenette_eval as eval_configs

    c = eval_configs.get_config()
    assert not set(methods.CANDIDATES) & set(methods.METHODS)
    assert set(methods.CANDIDATE_LABELS) == set(methods.CANDIDATES)
    path = save_reference(tmp_path / "r.npz", Reference(np.zeros((8, 8, 3), np.uint8)))
    c.references = (str(path),)
    for name in methods.CANDIDATES:
        config = methods.byovla_config(name, c)
        parts = make_parts(BoxStatisticPolicy(), FixedLocalizer([]), config)
        spec = methods.CANDIDATES[name]
        assert config.selector.name == spec.selector and config.probe.group == spec.group_probe
        if spec.reference_edit:
            assert isinstance(parts.object_editor, ReferenceObjectEditor)
            assert isinstance(parts.background_editor, ReferenceBackgroundEditor)
            assert parts.object_editor.fallback_spec.name == "opencv_telea"
            assert not parts.object_editor.needs_frame_info  # the references are files
    assert methods.byovla_config("byovla_objects_all_group", c).recolor.shading == "keep"
