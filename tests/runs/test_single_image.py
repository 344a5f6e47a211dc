"""run_byovla on one image: outputs written, the sensitive region edited, others kept."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import numpy as np
import pytest

from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.runs.single_image import read_rgb, run_on_image
from experiments.configs.run_byovla import get_config as default_config

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _scene(path, h=36, w=44):
    """Flat grey frame with a checkerboard in the top-left quadrant (the policy's box)."""
    img = np.full((h, w, 3), 128, np.uint8)
    yy, xx = np.mgrid[: h // 2, : w // 2]
    img[: h // 2, : w // 2] = np.where(((yy // 2 + xx // 2) % 2)[..., None] == 1, 230, 20)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return img


def test_sensitive_cell_is_edited_and_reported(tmp_path):
    img = _scene(tmp_path / "frame.png")
    config = default_config()
    config.localizer.options.rows = 2
    config.localizer.options.cols = 2
    config.byovla.probe.num_samples = 2
    config.byovla.tau_object = 0.001
    policy = BoxStatisticPolicy("top_left", statistic="std", noise_std=0.01)
    out = run_on_image(
        config, str(tmp_path / "frame.png"), "pick up the cup", str(tmp_path / "out"), policy=policy
    )
    report = json.loads(open(out["report"]).read())
    by_name = {r["name"]: r for r in report["regions"]}
    assert set(by_name) == {"r0c0", "r0c1", "r1c0", "r1c1"}
    assert by_name["r0c0"]["edited"] and by_name["r0c0"]["delta"] >= 0.001
    for name in ("r0c1", "r1c0", "r1c1"):
        assert by_name[name]["delta"] == 0.0 and not by_name[name]["edited"]
    edited = read_rgb(out["edited"])
    assert edited.shape == img.shape
    np.testing.assert_array_equal(edited[18:, :], img[18:, :])  # untouched cells unchanged
    np.testing.assert_array_equal(edited[:, 22:], img[:, 22:])
    assert edited[:18, :22].std() < img[:18, :22].std() / 2  # the texture was inpainted away
    assert cv2.imread(out["heatmap"]) is not None


def test_bad_inputs_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        read_rgb(str(tmp_path / "missing.png"))
    (tmp_path / "x.png").write_bytes(b"not an image")
    with pytest.raises(ValueError, match="cannot decode"):
        read_rgb(str(tmp_path / "x.png"))
    _scene(tmp_path / "ok.png")
    with pytest.raises(ValueError, match="instruction is empty"):
        run_on_image(default_config(), str(tmp_path / "ok.png"), "  ", str(tmp_path / "o"))


@pytest.mark.slow
def test_cli_writes_the_three_outputs(tmp_path):
    # Selector "all" (BYOVLA without the probe) keeps this run free of probe compilation.
    _scene(tmp_path / "frame.png")
    proc = subprocess.run(
        [
            sys.executable,
            os.path.join(REPO, "experiments", "run_byovla.py"),
            f"--image={tmp_path / 'frame.png'}",
            "--instruction=pick up the cup",
            f"--output_dir={tmp_path / 'cli'}",
            "--config.localizer.options.rows=1",
            "--config.byovla.selector.name=all",
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": REPO, "JAX_PLATFORMS": "cpu"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for name in ("edited.png", "report.json", "heatmap.png"):
        assert (tmp_path / "cli" / name).stat().st_size > 0
    regions = json.loads((tmp_path / "cli" / "report.json").read_text())["regions"]
    assert len(regions) == 3 and all(r["edited"] for r in regions)
