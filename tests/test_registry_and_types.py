import numpy as np
import pytest

from byovla_jax.localize import FixedLocalizer
from byovla_jax.policies import check_images
from byovla_jax.registry import Registry
from byovla_jax.types import ProbeReport, Region, RegionResult


def test_registry_suggests_close_names():
    reg = Registry("editor")
    reg.register("opencv_telea")(lambda: 1)
    reg.register("lama")(lambda: 2)
    assert reg.create("lama") == 2
    with pytest.raises(KeyError, match="did you mean 'opencv_telea'"):
        reg.get("opencv_tela")


def test_region_validates_mask():
    Region("cup", "object", np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="kind"):
        Region("cup", "thing", np.zeros((4, 5), bool))
    with pytest.raises(ValueError, match="2-D"):
        Region("cup", "object", np.zeros((4, 5, 1), bool))
    with pytest.raises(ValueError, match="boolean"):
        Region("cup", "object", np.zeros((4, 5), np.uint8))


@pytest.mark.parametrize(
    "arr, msg",
    [
        (np.zeros((2, 8, 8, 3), np.float32), "uint8"),
        (np.zeros((8, 8, 3), np.uint8), "shape"),
        (np.zeros((2, 8, 8, 4), np.uint8), "3 \\(RGB\\) channels"),
        (np.zeros((0, 8, 8, 3), np.uint8), "empty"),
        ([1, 2, 3], "must be an array"),
    ],
)
def test_check_images_errors(arr, msg):
    with pytest.raises(ValueError, match=msg):
        check_images(arr)


def test_fixed_localizer_checks_mask_shape():
    img = np.zeros((6, 7, 3), np.uint8)
    good = Region("towel", "object", np.zeros((6, 7), bool))
    assert FixedLocalizer([good]).localize(img, "x") == [good]
    bad = Region("towel", "object", np.zeros((7, 6), bool))
    with pytest.raises(ValueError, match="does not match image"):
        FixedLocalizer([bad]).localize(img, "x")


def test_report_round_trips_to_json():
    result = RegionResult("a", "object", np.float32(0.5), 0.002, True, True, "delta >= tau")
    rep = ProbeReport(step=0, probed=True, regions=[result])
    assert '"delta": 0.5' in rep.to_json()
    assert rep.edited_names == ["a"]
