"""The evaluation's methods and declared variants, and the removal analysis' counterfactuals."""

import dataclasses

import numpy as np
import pytest

from byovla_jax.benchmark import methods
from byovla_jax.byovla import ByovlaConfig
from byovla_jax.editors.recolor import RecolorConfig
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, protocol, removal, render
from byovla_jax.kitchenette.oracle_edit import OracleObjectEditor, OracleSurfaceEditor
from byovla_jax.probe import ProbeConfig
from byovla_jax.settings import PartSpec
from experiments.configs import kitchenette_eval as eval_configs


def test_every_declared_method_and_variant_is_runnable():
    assert set(methods.available_methods()) == set(protocol.METHODS) | set(protocol.VARIANTS)
    c = eval_configs.get_config()
    assert set(c.methods.split(",")) == set(methods.available_methods())
    with pytest.raises(ValueError, match="raw policy"):
        methods.byovla_config("vla", c)


def test_the_protocol_declares_the_benchmarks_methods():
    from byovla_jax.kitchenette.environment import KITCHENETTE

    assert set(methods.METHODS) == set(protocol.METHODS) | set(protocol.VARIANTS)
    assert methods.VARIANTS == tuple(protocol.VARIANTS) and KITCHENETTE.methods == tuple(
        methods.METHODS
    )


def test_variants_change_only_their_declared_setting():
    c = eval_configs.get_config()
    base = methods.byovla_config("byovla", c)
    assert (base.tau_object, base.tau_background) == (protocol.TAU_OBJECT, protocol.TAU_BACKGROUND)
    cal = methods.byovla_config("byovla_tau_cal", c, protocol.TAU_CAL)
    assert (cal.tau_object, cal.tau_background) == (
        protocol.TAU_CAL["object"],
        protocol.TAU_CAL["background"],
    )
    shade = methods.byovla_config("byovla_shade", c)
    assert shade.recolor.shading == "keep" and base.recolor.shading == "flat"
    for variant in ("byovla_tau_cal", "byovla_shade", "byovla_support_relevant"):
        cfg = methods.byovla_config(variant, c, protocol.TAU_CAL)
        assert cfg.selector.name == "probe" and cfg.probe == base.probe and cfg.probe_every is None
    support = methods.localizer_spec("byovla_support_relevant", c).kwargs
    assert support["relevant_surfaces"] == ("counter",)
    assert methods.localizer_spec("byovla", c).kwargs["relevant_surfaces"] == ()
    assert methods.byovla_config("byovla_full", c).probe_every == c.full_probe_every
    assert methods.byovla_config("byovla_nosens", c).selector.name == "all"
    plus = methods.byovla_config("byovla_plus", c)
    assert plus.probe.group and plus.probe.background_perturbation == "recolour"
    assert dataclasses.replace(plus, probe=base.probe) == shade  # only the probe differs


def _settings(
    tau, selector, probe_every=None, shading="flat", num_samples=5, group=False, bg="noise"
) -> ByovlaConfig:
    """A method's settings written out field by field: the committed episodes ran with them."""
    return ByovlaConfig(
        tau_object=tau[0],
        tau_background=tau[1],
        selector=PartSpec(selector),
        probe_every=probe_every,
        probe=ProbeConfig(num_samples=num_samples, group=group, background_perturbation=bg),
        object_editor=PartSpec("opencv_telea"),
        background_editor=PartSpec(
            "neutral_search",
            {
                "num_candidates": "auto",
                "max_rounds": 4,
                "base_range": (0, 254),
                "jitter": 30,
                "on_failure": "keep_best",
                "shading": shading,
                # the colour search's padding, a module constant when they ran
                "search_buckets": (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64),
            },
        ),
        fold_in_step=False,
        fallback_on_error=True,
    )


def _oracle(settings: ByovlaConfig) -> ByovlaConfig:
    oracle = PartSpec("oracle")
    return dataclasses.replace(settings, object_editor=oracle, background_editor=oracle)


def test_every_method_runs_with_the_settings_of_the_committed_episodes():
    tau = (0.002, 0.001)
    cal = (protocol.TAU_CAL["object"], protocol.TAU_CAL["background"])
    want = {
        "byovla": _settings(tau, "probe"),
        "byovla_nosens": _settings(tau, "all"),
        "byovla_full": _settings(tau, "probe", probe_every=4),
        "gradcam": _settings(tau, "gradcam"),
        "byovla_tau_cal": _settings(cal, "probe"),
        "byovla_support_relevant": _settings(tau, "probe"),
        "byovla_shade": _settings(tau, "probe", shading="keep"),
        # The config's settings with the oracle's editors, named like any editor.
        "byovla_oracle_edit": _oracle(_settings(tau, "probe")),
        "byovla_nosens_oracle_edit": _oracle(_settings(tau, "all")),
        # v3 part 2: the new probes, with the shading-keeping editor.
        "byovla_plus": _settings(tau, "probe", shading="keep", group=True, bg="recolour"),
        "byovla_plus_group": _settings(tau, "probe", shading="keep", group=True),
        "byovla_plus_recolour": _settings(tau, "probe", shading="keep", bg="recolour"),
    }
    c = eval_configs.get_config()
    assert set(want) | {"vla"} == set(methods.METHODS)
    for method, config in want.items():
        assert methods.byovla_config(method, c, protocol.TAU_CAL) == config, method
    assert methods.byovla_config("byovla_shade", c).recolor == RecolorConfig(shading="keep")
    smoke = eval_configs.get_config("smoke")  # K = 2, byovla_full probing every call
    assert methods.byovla_config("byovla_full", smoke) == _settings(
        tau, "probe", probe_every=1, num_samples=2
    )


def test_the_oracle_edit_variants_are_declared_and_build_with_the_oracles_editors():
    from byovla_jax.benchmark.oracle import OracleBackgroundEditor as FrameOracleBackgroundEditor
    from byovla_jax.benchmark.oracle import OracleObjectEditor as FrameOracleObjectEditor
    from byovla_jax.byovla import Byovla
    from byovla_jax.kitchenette import trials, truth
    from byovla_jax.kitchenette.evaluation import episode_localizer
    from byovla_jax.policies.analytic import BoxStatisticPolicy

    c = eval_configs.get_config()
    for method, selector in (("byovla_oracle_edit", "probe"), ("byovla_nosens_oracle_edit", "all")):
        assert method in protocol.VARIANTS and method in c.methods.split(",")
        assert "oracle" in protocol.VARIANTS[method] and method in methods.METHOD_LABELS
        config = methods.byovla_config(method, c)
        # the oracle's editors are registered parts, named like any other
        assert config.object_editor.name == "oracle" == config.background_editor.name
        byovla = Byovla(BoxStatisticPolicy("top_left"), episode_localizer(method, c), config)
        assert isinstance(byovla.object_editor, FrameOracleObjectEditor)
        assert isinstance(byovla.background_editor, FrameOracleBackgroundEditor)
        assert byovla.object_editor.needs_frame_info and byovla.background_editor.needs_frame_info
        assert byovla.config.selector.name == selector and byovla.config.probe_every is None
        # on a kitchenette frame they build the kitchenette's oracle editors
        frame = truth.frame(trials.trial_state("evaluation", 0, 0, "objects"), 64)
        byovla.object_editor(frame, np.zeros(frame.shape[:2], bool))
        byovla.background_editor.fill(frame, np.zeros(frame.shape[:2], bool))
        assert isinstance(byovla.object_editor._part, OracleObjectEditor)
        assert isinstance(byovla.background_editor._part, OracleSurfaceEditor)
    for method in ("byovla", "byovla_nosens", "byovla_shade"):
        config = methods.byovla_config(method, c)
        assert "oracle" not in (config.object_editor.name, config.background_editor.name)


def test_the_config_settings_reach_every_method():
    c = eval_configs.get_config()
    c.byovla.tau_object = 0.004
    c.byovla.probe.num_samples = 3
    c.byovla.object_editor.name = "opencv_ns"
    c.byovla.background_editor.options.max_rounds = 2
    for method in ("byovla", "byovla_nosens", "byovla_shade"):
        cfg = methods.byovla_config(method, c)
        assert cfg.tau_object == 0.004 and cfg.probe.num_samples == 3
        assert cfg.object_editor == PartSpec("opencv_ns") and cfg.recolor.max_rounds == 2
    cal = methods.byovla_config("byovla_tau_cal", c, protocol.TAU_CAL)
    assert cal.tau_object == protocol.TAU_CAL["object"]


def test_tau_cal_without_calibration_is_a_clear_error():
    with pytest.raises(ValueError, match="calibration sweep"):
        methods.byovla_config("byovla_tau_cal", eval_configs.get_config(), None)


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["objects", "background", "support"])
def test_counterfactual_changes_only_the_region(condition):
    key = protocol.episode_keys("evaluation", [3])[0]
    state = env.reset(key, protocol.sample_scene(key, 1, condition))
    image, labels = map(np.asarray, render.render_with_labels(state))
    changed = 0
    for label in range(cat.GRIPPER_LABEL):
        cf = removal.counterfactual(state, label)
        present = (labels == label).any()
        if label >= cat.NUM_BACKGROUNDS:
            if not bool(state.present[label - cat.NUM_BACKGROUNDS]):
                continue
        elif cf is None:  # a surface in its nominal look, the sink or the stove
            assert label in (cat.SINK, cat.STOVE) or condition != {
                cat.WALL: "background",
                cat.COUNTER: "support",
            }.get(label)
            continue
        diff = (np.asarray(render.render(cf)) != image).any(-1)
        # Pixels change only where the region was seen, up to a thin rim of its shadow.
        region = labels == label
        grown = np.zeros_like(region)
        for dy in range(-3, 4):
            for dx in range(-3, 4):
                grown |= np.roll(region, (dy, dx), axis=(0, 1))
        if present:
            assert diff[region].mean() > 0.5, (condition, label)
        assert not (diff & ~grown).sum() > 0.02 * diff.size, (condition, label)
        changed += 1
    assert changed >= (9 if condition == "objects" else 1)


def _cell(method, condition, successes, n=20):
    return {"method": method, "condition": condition, "successes": successes, "trials": n,
            "rate": successes / n, "ci_low": 0.0, "ci_high": 1.0}  # fmt: skip


def test_report_decomposes_the_gap_and_tests_the_oracle_rows():
    from byovla_jax.benchmark import report

    cells = [_cell("vla", "nominal", 18), _cell("byovla", "objects", 12),
             _cell("byovla_oracle_edit", "objects", 14),
             _cell("byovla_nosens_oracle_edit", "objects", 17),
             _cell("byovla", "background", 10)]  # fmt: skip
    (row,) = report.decomposition(cells, ["nominal", "objects", "background"])
    assert row["condition"] == "objects"  # background lacks its oracle rows: left out
    assert (row["gap"], row["editing"], row["selection"], row["rest"]) == pytest.approx(
        (30, 10, 15, 5)
    )
    table = report.format_decomposition([row])
    assert "| objects | +30 | +10 (33% of the gap) | +15 (50% of the gap) | +5 (17% of" in table
    methods_run = ["vla", "byovla", "byovla_oracle_edit", "byovla_nosens_oracle_edit"]
    episodes = {
        f"{m}/objects": [{"trial": i, "success": (i + k) % 3 > 0} for i in range(6)]
        for k, m in enumerate(methods_run)
    }
    pairs = {(t["a"], t["b"]) for t in report.paired_tests(episodes, methods_run, ["objects"])}
    for variant in ("byovla_oracle_edit", "byovla_nosens_oracle_edit"):
        assert (f"{variant}/objects", "byovla/objects") in pairs
        assert (f"{variant}/objects", "vla/objects") in pairs


def test_every_methods_parts_are_one_run_spec_that_round_trips():
    """A method's policy, localizer and BYOVLA settings are one ``RunSpec`` (what its
    episodes are built from); the raw policy's has no BYOVLA settings."""
    from byovla_jax.benchmark import evaluation
    from byovla_jax.kitchenette.environment import KITCHENETTE
    from byovla_jax.spec import RunSpec

    config = eval_configs.get_config("smoke")
    for method in KITCHENETTE.methods:
        spec = evaluation.run_spec(method, config, KITCHENETTE)
        assert RunSpec.from_dict(spec.to_dict()) == spec
        assert spec.policy.name == "kitchenette"
        assert spec.localizer == methods.localizer_spec(method, config)
        want = None if method == "vla" else methods.byovla_config(
            method, config, KITCHENETTE.calibrated_tau
        )
        assert spec.byovla == want
