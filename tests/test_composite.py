"""The composite mode (``ByovlaConfig.composite``): edit once per probe, then paste the
probe's clean pixels under each later frame's masks instead of editing every frame."""

import jax
import numpy as np

from byovla_jax.byovla import Byovla, ByovlaConfig
from byovla_jax.editors.inpaint import OpenCVInpainter
from byovla_jax.localize.base import Localizer
from byovla_jax.policies.analytic import BoxStatisticPolicy
from byovla_jax.probe import ProbeConfig
from byovla_jax.types import Region

SHAPE = (29, 31)
CUP = np.zeros(SHAPE, bool)
CUP[3:10, 4:12] = True
WALL = np.zeros(SHAPE, bool)
WALL[18:27, :] = True


class CountingInpainter(OpenCVInpainter):
    """OpenCV inpainting that counts its calls (the stage decides whether it runs)."""

    calls = 0

    def __call__(self, image, mask):
        CountingInpainter.calls += 1
        return super().__call__(image, mask)


class MovingCup(Localizer):
    """The cup one column further right on every frame (a tracked mask), the wall fixed."""

    def __init__(self):
        self.t = 0

    def localize(self, image, instruction):
        self.t += 1
        return [
            Region("cup", "object", np.roll(CUP, self.t - 1, 1)),
            Region("wall", "background", WALL),
        ]

    def reset(self):
        self.t = 0


def _frames(n):
    rng = np.random.default_rng(3)
    base = rng.integers(0, 256, (*SHAPE, 3), dtype=np.uint8)
    out = []
    for t in range(n):
        f = base.copy()
        f[12:15, t : t + 3] = 255  # something moves outside the regions
        out.append(f)
    return out


def _run(composite):
    config = ByovlaConfig(
        selector="all",
        probe=ProbeConfig(num_samples=2),
        background_editor={"name": "neutral_search", "options": {"max_rounds": 1}},
        composite=composite,
    )
    CountingInpainter.calls = 0
    robot = Byovla(
        BoxStatisticPolicy("top_left"),
        MovingCup(),
        config,
        object_editor=CountingInpainter(dilation=1),
    )
    outs = [robot.edit(jax.random.key(t), f, "wipe")[0] for t, f in enumerate(_frames(4))]
    return outs, CountingInpainter.calls, robot


def test_off_by_default_and_every_frame_edited():
    assert ByovlaConfig().composite is False
    assert ByovlaConfig.from_dict(ByovlaConfig(composite=True).to_dict()).composite is True
    _, calls, _ = _run(False)
    assert calls == 4


def test_compositing_edits_once_and_pastes_the_probes_pixels_under_the_tracked_masks():
    edited, _, _ = _run(False)
    outs, calls, robot = _run(True)
    assert calls == 1  # the probe frame only
    np.testing.assert_array_equal(outs[0], edited[0])  # the probe frame is edited as before
    clean = robot.state.clean
    np.testing.assert_array_equal(clean, outs[0])
    frames = _frames(4)
    for t in range(1, 4):
        cup = np.roll(CUP, t, 1)
        under = cup | WALL
        np.testing.assert_array_equal(outs[t][under], outs[0][under])
        np.testing.assert_array_equal(outs[t][~under], frames[t][~under])
    regions = robot.state.report.regions
    assert all(r.edited and "composited from the edit of step 0" in r.why for r in regions)
