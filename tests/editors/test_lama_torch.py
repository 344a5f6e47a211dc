"""LaMa editor: a tiny TorchScript module with big-lama's signature; a real file when present."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

# big-lama ships as TorchScript; torch 2.13 marks the jit entry points deprecated
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit:DeprecationWarning")

from byovla_jax.editors import OBJECT_EDITORS, lama_torch  # noqa: E402
from byovla_jax.editors.inpaint import dilate  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]


class ColumnFill(torch.nn.Module):
    """Fills the mask with x / W (the column over the padded width); refuses unpadded sizes."""

    def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        h, w = image.shape[2], image.shape[3]
        if h % 8 != 0 or w % 8 != 0:
            raise RuntimeError("frame not padded to a multiple of 8")
        xs = torch.arange(w, dtype=image.dtype, device=image.device) / w
        fill = xs.view(1, 1, 1, w).expand(1, 3, h, w)
        return image * (1.0 - mask) + fill * mask


class WrongShape(torch.nn.Module):
    def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return image[:, :, ::2]


def _save(module: torch.nn.Module, path) -> str:
    torch.jit.save(torch.jit.script(module), str(path))
    return str(path)


@pytest.fixture
def column_file(tmp_path):
    return _save(ColumnFill(), tmp_path / "column.pt")


def _scene(h=37, w=45):
    image = np.full((h, w, 3), (30, 60, 90), np.uint8)
    mask = np.zeros((h, w), bool)
    mask[18, 20] = True  # one pixel: the dilated disc shows the 10 px growth
    image[mask] = (255, 0, 0)
    return image, mask


def test_fills_dilated_mask_at_frame_resolution_and_keeps_the_rest(column_file):
    editor = OBJECT_EDITORS.create("lama", path=column_file, device="cpu", dilation=10)
    image, mask = _scene()
    out = editor(image, mask)
    assert out.shape == image.shape and out.dtype == np.uint8
    changed = np.any(out != image, axis=-1)
    # an explicit 10 px dilation (elliptical, as the OpenCV editor): 10 px away is filled,
    # 11 px is not
    assert changed[18, 20] and changed[18, 30] and changed[28, 20] and changed[18, 10]
    assert not changed[18, 31] and not changed[29, 20] and not changed[18, 9]
    assert not changed[0, 0] and not changed[36, 44]
    # filled value is x / 48: the module saw the full-resolution frame padded 45 -> 48 wide
    ys, xs = np.nonzero(changed)
    np.testing.assert_array_equal(out[ys, xs, 0], np.round(255 * xs / 48).astype(np.uint8))
    np.testing.assert_array_equal(out[~changed], image[~changed])


def test_a_frame_and_its_downscale_lose_the_same_fraction_to_the_fill(column_file):
    from scene_utils import edit_tolerance, paper_and_small_frames

    editor = OBJECT_EDITORS.create("lama", path=column_file, device="cpu")
    fractions = []
    for image, mask in paper_and_small_frames():
        changed = np.any(editor(image, mask) != image, axis=-1)
        grown = dilate(mask, editor.dilation_scale.at(image.shape[1]))
        assert not (changed & ~grown).any()  # only the dilated mask is filled
        fractions.append(changed.mean())
    # 10 px of dilation at 640 px, 1 px at 64 px: the same share of the frame is filled, up
    # to one 64-px pixel's width along the grown disc's boundary (1.9% of the frame); a
    # dilation of 10 px at 64 px would fill 34% of it, not 8%.
    (_, mask_small) = paper_and_small_frames()[1]
    assert abs(fractions[0] - fractions[1]) <= edit_tolerance(mask_small, 1)
    assert editor.dilation_scale.at(640) == 10 and editor.dilation_scale.at(64) == 1


def test_explicit_pixels_override_the_fraction_and_both_are_refused(column_file):
    assert lama_torch.LamaEditor(column_file, device="cpu", dilation=4).dilation_scale.at(640) == 4
    assert lama_torch.LamaEditor(column_file, device="cpu", dilation_frac=0.1).dilation is None
    with pytest.raises(ValueError, match="not both"):
        lama_torch.LamaEditor(column_file, device="cpu", dilation=4, dilation_frac=0.1)
    with pytest.raises(ValueError, match="dilation must be"):
        lama_torch.LamaEditor(column_file, device="cpu", dilation=2.5)


def test_module_is_loaded_once(column_file, monkeypatch):
    real_load = torch.jit.load
    calls = []

    def counting_load(*args, **kwargs):
        calls.append(args[0])
        return real_load(*args, **kwargs)

    monkeypatch.setattr(torch.jit, "load", counting_load)
    editor = lama_torch.LamaEditor(column_file, device="cpu")
    image, mask = _scene()
    for _ in range(3):
        editor(image, mask)
    assert calls == [column_file]


def test_empty_mask_returns_a_copy(column_file):
    editor = lama_torch.LamaEditor(column_file, device="cpu")
    image = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    out = editor(image, np.zeros((16, 16), bool))
    np.testing.assert_array_equal(out, image)
    assert out is not image


def test_path_from_environment(column_file, monkeypatch):
    monkeypatch.setenv(lama_torch.LAMA_PATH_ENV, column_file)
    editor = OBJECT_EDITORS.create("lama", device="cpu")
    assert str(editor.path) == column_file


def test_relative_and_home_paths(column_file, monkeypatch):
    folder = pathlib.Path(column_file).parent
    monkeypatch.chdir(folder.parent)
    editor = lama_torch.LamaEditor(f"{folder.name}/column.pt", device="cpu")
    assert editor.path == folder / "column.pt"
    monkeypatch.setenv("HOME", str(folder))
    monkeypatch.setenv(lama_torch.LAMA_PATH_ENV, "~/column.pt")
    assert OBJECT_EDITORS.create("lama", device="cpu").path == folder / "column.pt"


def test_registry_import_does_not_import_torch():
    code = (
        "import sys, byovla_jax.editors as e; "
        "assert 'lama' in e.OBJECT_EDITORS; assert 'torch' not in sys.modules, 'torch imported'"
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120, cwd=REPO
    )
    assert done.returncode == 0, done.stderr[-2000:]


def test_pad_to_multiple_by_hand():
    x = np.arange(6, dtype=np.float32).reshape(1, 2, 3)
    y = lama_torch.pad_to_multiple(x, 4)
    assert y.shape == (1, 4, 4)
    np.testing.assert_array_equal(y[0], [[0, 1, 2, 2], [3, 4, 5, 5], [3, 4, 5, 5], [0, 1, 2, 2]])


def test_bad_input(tmp_path, column_file, monkeypatch):
    monkeypatch.delenv(lama_torch.LAMA_PATH_ENV, raising=False)
    with pytest.raises(ValueError, match=lama_torch.LAMA_PATH_ENV):
        OBJECT_EDITORS.create("lama")
    with pytest.raises(FileNotFoundError, match=r"LaMa TorchScript file .*lama.pt does not exist"):
        lama_torch.LamaEditor(tmp_path / "big-lama.pt")
    with pytest.raises(IsADirectoryError, match=r"LaMa TorchScript file .* is a folder"):
        lama_torch.LamaEditor(tmp_path)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a loadable TorchScript file"):
        lama_torch.LamaEditor(junk)
    editor = lama_torch.LamaEditor(column_file, device="cpu")
    image, mask = _scene()
    with pytest.raises(ValueError, match="shape"):
        editor(image, mask[:-1])
    with pytest.raises(ValueError, match="uint8"):
        editor(image.astype(np.float32), mask)
    wrong = lama_torch.LamaEditor(_save(WrongShape(), tmp_path / "wrong.pt"), device="cpu")
    with pytest.raises(ValueError, match=r"expected a tensor of shape \(1, 3, 40, 48\)"):
        wrong(image, mask)


@pytest.mark.weights
def test_real_big_lama_removes_an_object():
    path = os.environ.get(lama_torch.LAMA_PATH_ENV)
    if not path or not os.path.isfile(path):
        pytest.skip(f"no big-lama TorchScript file (set {lama_torch.LAMA_PATH_ENV})")
    editor = lama_torch.LamaEditor(path)
    h, w = 120, 164
    yy, xx = np.mgrid[:h, :w]
    image = np.stack([80 + yy // 4, 90 + xx // 8, np.full_like(yy, 100)], -1).astype(np.uint8)
    mask = np.zeros((h, w), bool)
    mask[40:70, 60:100] = True
    image[mask] = (230, 20, 20)  # a red box on a smooth table
    out = editor(image, mask)
    assert out.shape == image.shape
    redness = out[mask][:, 0].astype(int) - out[mask][:, 1].astype(int)
    assert redness.mean() < 40  # the red box is gone
    grown = dilate(mask, editor.dilation_scale.at(w))  # 10 px at 640 px: 3 px at 164 px
    np.testing.assert_array_equal(out[~grown], image[~grown])
