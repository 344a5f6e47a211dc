"""Offline sensitivity sweeps: rows equal the probe's, resume after a kill, sharding.

Compilation of the probe dominates the time here, so one policy object (and thus one
compiled step) serves all in-process sweeps of this module.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from byovla_jax import probe
from byovla_jax.localize.grid import GridLocalizer, grid_masks
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.policies.base import PureSampler
from byovla_jax.runs.components import component_config
from byovla_jax.sweep.batching import frame_key
from byovla_jax.sweep.frames import FRAME_SOURCES, Frame, iter_frames, select_steps
from byovla_jax.sweep.results import read_rows, row_key
from byovla_jax.sweep.runner import probe_config, run_sweep
from byovla_jax.types import Region, annotate, frame_info
from experiments.configs.sensitivity_sweep import get_config as default_config

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]


class InstructionGainPolicy(BoxStatisticPolicy):
    """The analytic policy with a gain that depends on the instruction, so frames of one
    batch carry different sampler params (as Octo's instruction tokens do)."""

    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler:
        s = super().pure_sampler(instruction, num_samples)
        params = dict(s.params, gain=s.params["gain"] * (1.0 + len(instruction) % 3))
        return PureSampler(s.fn, params, num_samples)


def test_grid_masks_tile_the_frame():
    masks = grid_masks(13, 11, 3, 4)
    assert masks.shape == (12, 13, 11)
    np.testing.assert_array_equal(masks.sum(0), np.ones((13, 11)))  # a partition
    assert masks[0, 0, 0] and masks[11, 12, 10] and masks[4 + 1, 6, 4]
    regions = GridLocalizer(2, 3, "background").localize(np.zeros((13, 11, 3), np.uint8), "x")
    assert [r.name for r in regions] == ["r0c0", "r0c1", "r0c2", "r1c0", "r1c1", "r1c2"]
    assert {r.kind for r in regions} == {"background"}
    with pytest.raises(ValueError, match="finer"):
        grid_masks(4, 4, 5, 1)
    with pytest.raises(ValueError, match="kind"):
        GridLocalizer(2, 2, "wall")


def test_select_steps():
    assert select_steps("first", 10) == [0]
    assert select_steps("every:4", 10) == [0, 4, 8]
    assert select_steps("0, 3, 12", 10) == [0, 3]
    assert select_steps("all", 3) == [0, 1, 2]
    with pytest.raises(ValueError, match="every:N"):
        select_steps("last", 10)


def _config(bridge_dir, out, **kw):
    c = default_config()
    c.dataset.data_dir = str(bridge_dir)
    c.image_size = 32
    c.localizer.options.rows = 2
    c.localizer.options.cols = 2
    c.probe.num_samples = 3
    c.batch_frames = 4
    c.results_path = str(out)
    c.progress = False
    for k, v in kw.items():
        node = c
        *path, leaf = k.split(".")
        for p in path:
            node = node[p]
        node[leaf] = v
    return c


@pytest.fixture(scope="module")
def policy():
    return InstructionGainPolicy("top_left", statistic="std", noise_std=0.01)


@pytest.fixture(scope="module")
def full_sweep(bridge_dir, policy, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "full.jsonl"
    config = _config(bridge_dir, out)
    summary = run_sweep(config, policy=policy)
    return config, summary, list(read_rows(out))


def _by_key(rows):
    return {row_key(r): r for r in rows}


@pytest.mark.slow
def test_one_row_per_frame_and_region(full_sweep):
    config, summary, rows = full_sweep
    assert summary["frames_computed"] == 25 and summary["rows_written"] == 100
    assert len(_by_key(rows)) == 100  # no duplicates
    assert {(r["episode"], r["step"]) for r in rows} == {(e, 0) for e in range(25)}
    assert {r["region"] for r in rows} == {"r0c0", "r0c1", "r1c0", "r1c1"}
    r = rows[0]
    assert r["dataset"] == "bridge_dataset" and r["policy"] == "analytic"
    assert r["kind"] == "object" and r["config_hash"] == summary["config_hash"]
    assert r["area"] == 16 * 16
    deltas = np.array([r["delta"] for r in rows])
    assert np.isfinite(deltas).all()
    # The box is the top-left quadrant: only region r0c0 overlaps it.
    assert all(r["delta"] == 0.0 for r in rows if r["region"] != "r0c0")
    assert all(r["delta"] > 0.0 for r in rows if r["region"] == "r0c0")


@pytest.mark.slow
def test_rows_equal_the_probe_per_frame(full_sweep, policy):
    """Batched, param-stacked sweep Deltas are the probe's Deltas of each frame alone."""
    config, _, rows = full_sweep
    by_key = _by_key(rows)
    _, _, frames = iter_frames(config)
    loc = GridLocalizer(2, 2, "object")
    seen = set()
    for f in frames:
        if len(f.instruction) % 3 in seen:
            continue  # one frame per distinct gain
        seen.add(len(f.instruction) % 3)
        regions = loc.localize(f.image, f.instruction)
        want = probe.sensitivity(
            policy,
            frame_key(0, f.episode, f.step),
            f.image,
            regions,
            f.instruction,
            probe_config(config),
        )
        got = [
            by_key[(f.dataset, f.episode, 0, r.name, r.kind, rows[0]["config_hash"])]["delta"]
            for r in regions
        ]
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-9)
    assert len(seen) >= 2  # frames of one batch had different params


@pytest.mark.slow
def test_interrupted_sweep_resumes_without_duplicates_or_gaps(
    full_sweep, bridge_dir, policy, tmp_path
):
    _, _, full_rows = full_sweep
    out = tmp_path / "resumed.jsonl"
    first = run_sweep(_config(bridge_dir, out, max_frames=9), policy=policy)
    assert first["frames_computed"] == 9 and len(list(read_rows(out))) == 36
    # A kill in the middle of a write: the last frame lost two rows, the file ends mid-row.
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:-2]) + lines[-2][: len(lines[-2]) // 2])
    second = run_sweep(_config(bridge_dir, out), policy=policy)
    assert second["frames_skipped"] == 8 and second["frames_computed"] == 17
    assert second["rows_written"] == 100 - 34
    rows = list(read_rows(out))
    assert len(rows) == 100 and len(_by_key(rows)) == 100
    full = _by_key(full_rows)
    for k, r in _by_key(rows).items():
        assert r["delta"] == pytest.approx(full[k]["delta"], rel=1e-6, abs=1e-12)
    third = run_sweep(_config(bridge_dir, out), policy=policy)
    assert third["rows_written"] == 0 and third["frames_skipped"] == 25
    # A different probe setting is a different sweep: new config hash, new rows.
    other = _config(bridge_dir, out, seed=1)
    assert run_sweep(other, policy=policy)["config_hash"] != first["config_hash"]


def _toy_frames(config, *, shard_index=0, num_shards=1):
    """Three 32x32 frames carrying their regions (as kitchenette frames carry the oracle's)."""
    rng = np.random.default_rng(3)

    def frames():
        for e in range(shard_index, 3, num_shards):
            img = rng.integers(0, 256, (32, 32, 3), dtype=np.uint8)
            m = np.zeros((4, 32, 32), bool)
            m[0, 2:10, 2:10] = m[1, 20:30, 20:30] = m[3, 24:, :8] = True
            m[2, :16, :16] = True
            regions = [
                Region("cup", "object", m[0]),
                Region("cup", "object", m[1]),
                Region("wall", "background", m[2]),
                Region("mat", "background", m[3]),
            ]
            if config.dataset.name != "no_regions":
                img = annotate(img, regions=regions)
            yield Frame("toy", e, 0, img, "pick up the cup")

    return "toy", 3, frames()


if "toy_truth" not in FRAME_SOURCES:
    FRAME_SOURCES.register("toy_truth")(_toy_frames)


@pytest.mark.slow
def test_frame_source_with_its_own_regions(policy, tmp_path):
    config = _config("", tmp_path / "toy.jsonl", source="toy_truth")
    config.localizer = component_config("client_regions")
    summary = run_sweep(config, policy=policy)
    rows = list(read_rows(tmp_path / "toy.jsonl"))
    assert summary["frames_computed"] == 3 and len(rows) == 12
    assert [r["region"] for r in rows[:4]] == ["cup", "cup#2", "wall", "mat"]
    _, _, frames = _toy_frames(config)
    for f in frames:
        want = probe.sensitivity(
            policy,
            frame_key(0, f.episode, 0),
            f.image,
            frame_info(f.image)["regions"],
            f.instruction,
            probe_config(config),
        )
        got = [r["delta"] for r in rows if r["episode"] == f.episode]
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-9)
        assert got[0] > 0 and got[2] > 0 and got[1] == 0 and got[3] == 0  # box: top-left
    config.dataset.name = "no_regions"
    with pytest.raises(ValueError, match="carries no 'regions'") as e:
        run_sweep(config, policy=policy)
    assert "source 'toy_truth', episode 0, step 0" in " ".join(e.value.__notes__)


def test_localizer_source_is_no_localizer(policy, tmp_path):
    config = _config("", tmp_path / "toy.jsonl", source="toy_truth", **{"localizer.name": "source"})
    with pytest.raises(ValueError, match="localizer.name = 'client_regions'"):
        run_sweep(config, policy=policy)
    assert not (tmp_path / "toy.jsonl").exists()


_SHARDED_SCRIPT = """
import json, sys
import jax
from test_sweep import InstructionGainPolicy, _config
from byovla_jax.sweep.runner import run_sweep
policy = InstructionGainPolicy("top_left", statistic="std", noise_std=0.01)
bridge, out = sys.argv[1], sys.argv[2]
summaries = [
    run_sweep(_config(bridge, out + ".one", num_devices=1, batch_frames=6,
                      **{"dataset.stop": 11}), policy=policy),
    run_sweep(_config(bridge, out + ".four", num_devices=0, batch_frames=2,
                      **{"dataset.stop": 11}), policy=policy),
]
print(json.dumps([len(jax.devices())] + summaries))
"""


@pytest.mark.slow
def test_sharded_and_unsharded_sweeps_give_the_same_rows(bridge_dir, tmp_path):
    env = dict(
        os.environ,
        XLA_FLAGS="--xla_force_host_platform_device_count=4",
        JAX_PLATFORMS="cpu",
        PYTHONPATH=os.pathsep.join([str(REPO), str(REPO / "tests"), str(HERE)]),
    )
    out = str(tmp_path / "s.jsonl")
    proc = subprocess.run(
        [sys.executable, "-c", _SHARDED_SCRIPT, str(bridge_dir), out],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    n_devices, one, four = json.loads(proc.stdout.strip().splitlines()[-1])
    assert n_devices == 4 and one["devices"] == 1 and four["devices"] == 4
    assert one["config_hash"] == four["config_hash"]
    rows_one = _by_key(read_rows(out + ".one"))
    rows_four = _by_key(read_rows(out + ".four"))
    assert len(rows_one) == 11 * 4 and rows_one.keys() == rows_four.keys()
    for k in rows_one:
        assert rows_four[k]["delta"] == pytest.approx(rows_one[k]["delta"], rel=1e-6, abs=1e-12)


def test_components_by_name():
    from byovla_jax.factory import create_policy
    from byovla_jax.runs.components import build_localizer

    assert isinstance(build_localizer("grid", {"rows": 2, "cols": 5}), GridLocalizer)
    assert isinstance(
        create_policy("analytic", "", box=[0.0, 0.5, 0.0, 1.0]).policy, BoxStatisticPolicy
    )
    with pytest.raises(KeyError, match="did you mean 'analytic'"):
        create_policy("analytik")
    with pytest.raises(ValueError, match="needs a checkpoint"):
        create_policy("octo")
    with pytest.raises(KeyError, match="unknown localizer"):
        build_localizer("no_such_localizer")


@pytest.mark.slow
def test_kitchenette_source_gives_oracle_regions():
    from byovla_jax.kitchenette.frames import kitchenette_frames

    config = default_config()
    config.kitchenette.num_episodes = 3
    config.kitchenette.size = 48
    name, n, frames = kitchenette_frames(config)
    frames = list(frames)
    assert name == "kitchenette-objects" and n == 3 and [f.episode for f in frames] == [0, 1, 2]
    for f in frames:
        assert f.image.shape == (48, 48, 3) and f.image.dtype == np.uint8
        regions = frame_info(f.image)["regions"]
        kinds = {r.kind for r in regions}
        names = {r.name for r in regions}
        assert kinds == {"object", "background"} and len(names) == len(regions)
        # The task's own object and goal are never listed as irrelevant.
        assert not names & {"carrot", "yellow plate", "eggplant", "pot"}, names
        assert all(r.mask.shape == (48, 48) and r.area > 0 for r in regions)
    assert frames[0].instruction != frames[1].instruction  # tasks alternate
    # Host 1 of 2 gets episode 1, rendered identically.
    _, n1, share = kitchenette_frames(config, shard_index=1, num_shards=2)
    (f1,) = list(share)
    assert n1 == 1 and f1.episode == 1
    np.testing.assert_array_equal(f1.image, frames[1].image)


@pytest.mark.slow
def test_kitchenette_config_probes_the_oracle_regions_its_frames_carry(policy, tmp_path):
    from byovla_jax.kitchenette.frames import kitchenette_frames
    from byovla_jax.validate import unique_region_names

    config = default_config("kitchenette")
    assert config.source == "kitchenette" and config.localizer.name == "client_regions"
    config.kitchenette.update(num_episodes=2, size=32)
    config.probe.num_samples = 3
    config.results_path = str(tmp_path / "k.jsonl")
    config.progress = False
    summary = run_sweep(config, policy=policy)
    rows = list(read_rows(tmp_path / "k.jsonl"))
    _, _, frames = kitchenette_frames(config)
    n = 0
    for f in frames:
        regions = unique_region_names(frame_info(f.image)["regions"])
        want = probe.sensitivity(
            policy, frame_key(0, f.episode, 0), f.image, regions, f.instruction,
            probe_config(config),
        )  # fmt: skip
        got = [r for r in rows if r["episode"] == f.episode]
        assert [r["region"] for r in got] == [r.name for r in regions]
        np.testing.assert_allclose([r["delta"] for r in got], want, rtol=1e-5, atol=1e-9)
        n += len(regions)
    assert summary["frames_computed"] == 2 and summary["rows_written"] == len(rows) == n
    with pytest.raises(ValueError, match="unknown sweep config 'kitchen'"):
        default_config("kitchen")


def test_split_params_shares_common_leaves_and_stacks_the_rest():
    from byovla_jax.batched import split_params as _split_params

    weights = np.ones((3, 5), np.float32)
    params = [
        {"w": weights, "tokens": np.array([i, i + 1]), "scale": np.float32(2.0)} for i in range(3)
    ]
    treedef, shared, stacked, is_stacked = _split_params(params)
    assert is_stacked == (False, True, False)  # leaves in key order: scale, tokens, w
    assert shared[1] is weights and len(stacked) == 1
    np.testing.assert_array_equal(stacked[0], [[0, 1], [1, 2], [2, 3]])
    _, shared, stacked, is_stacked = _split_params(params, frozenset({0}))
    assert is_stacked == (True, True, False) and stacked[0].shape == (3,)
    with pytest.raises(ValueError, match="structure"):
        _split_params([{"a": 1}, {"b": 1}])


@pytest.mark.slow
def test_kitchenette_calibration_split_gives_the_protocols_training_scenes():
    from byovla_jax.kitchenette import env, protocol, render
    from byovla_jax.kitchenette.frames import kitchenette_frames

    config = default_config()
    config.kitchenette.update(num_episodes=2, size=32, split="calibration", seed=0)
    name, n, frames = kitchenette_frames(config)
    frames = list(frames)
    assert name == "kitchenette-calibration" and n == 2
    for e, f in enumerate(frames):  # the calibration split's episode e, reset as evaluated
        key = protocol.episode_keys("calibration", [e], 0)[0]
        state = env.reset(key, protocol.training_scene(key, e % 2))
        np.testing.assert_array_equal(f.image, np.asarray(render.render(state, 32)))
    config.kitchenette.split = "tuning"
    with pytest.raises(ValueError, match="unknown kitchenette.split 'tuning'"):
        kitchenette_frames(config)
