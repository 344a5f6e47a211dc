"""The package as a user installs it: the wheel and the sdist carry every data file, and an
installed copy loads the shipped policies from outside the checkout.

The wheel is built by setuptools' PEP 517 backend (what ``pip install .`` runs), unpacked
onto a folder of its own (what installing a pure-Python wheel amounts to) and imported by a
fresh interpreter whose working directory is outside the repository, with that folder first
on ``sys.path``; the test checks that the module really came from there.
"""

from __future__ import annotations

import json
import os
import pathlib
import shutil
import subprocess
import sys
import tarfile
import zipfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = REPO / "byovla_jax"
# the folders whose every file is data the package reads at run time
DATA_FOLDERS = sorted({*PACKAGE.rglob("assets"), PACKAGE / "localize" / "exemplars"})


def _data_files() -> set[str]:
    """Every file under the data folders, as a path relative to the repository."""
    out = set()
    for folder in DATA_FOLDERS:
        for f in folder.rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts:
                out.add(f.relative_to(REPO).as_posix())
    return out


def _source_copy(dest: pathlib.Path) -> pathlib.Path:
    """What a build reads (pyproject, README, MANIFEST.in, the package), copied to ``dest``,
    so that no ``build/`` or ``*.egg-info`` left in the checkout leaks into the result."""
    for name in ("pyproject.toml", "README.md", "MANIFEST.in", "LICENSE"):
        if (REPO / name).exists():
            shutil.copy2(REPO / name, dest / name)
    shutil.copytree(PACKAGE, dest / "byovla_jax", ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def _build(kind: str, out: pathlib.Path) -> pathlib.Path:
    """Builds a wheel or an sdist into ``out`` with setuptools' PEP 517 backend, from a
    clean copy of the sources."""
    (out / "src").mkdir()
    src = _source_copy(out / "src")
    code = (
        "import sys; from setuptools import build_meta as b; "
        f"print(b.build_{kind}(sys.argv[1]))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(out)], cwd=src, capture_output=True, text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out / done.stdout.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    return _build("wheel", tmp_path_factory.mktemp("wheel"))


def test_the_data_folders_exist_and_hold_the_shipped_checkpoint():
    files = _data_files()
    assert any(f.endswith("0/default/_CHECKPOINT_METADATA") for f in files)
    assert any("/ocdbt.process_0/d/" in f for f in files)  # extensionless orbax shards
    assert any(f.startswith("byovla_jax/localize/exemplars/") for f in files)


def test_the_wheel_carries_every_data_file(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(_data_files() - names)
    assert missing == []


def test_the_sdist_carries_every_data_file(tmp_path):
    sdist = _build("sdist", tmp_path)
    with tarfile.open(sdist) as tar:
        root = tar.getnames()[0].split("/")[0]
        names = {n.removeprefix(root + "/") for n in tar.getnames()}
    assert sorted(_data_files() - names) == []


_LOAD_SHIPPED = """
import json, sys
sys.path.insert(0, sys.argv[1])
import jax, numpy as np
import byovla_jax as bv
trained = bv.create_policy("kitchenette")
policy = trained.policy
frame = np.zeros((1, *policy.image_size, 3), np.uint8) if policy.image_size else None
actions = np.asarray(policy.sample_actions(jax.random.key(0), frame, "put the cup on the plate", 2))
print(json.dumps({"module": bv.__file__, "shape": list(actions.shape),
                  "finite": bool(np.isfinite(actions).all())}))
"""


@pytest.mark.slow
def test_an_installed_wheel_loads_the_shipped_policy_outside_the_checkout(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    done = subprocess.run(
        [sys.executable, "-c", _LOAD_SHIPPED, str(site)], cwd=elsewhere, capture_output=True,
        text=True, timeout=600, env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert pathlib.Path(out["module"]).is_relative_to(site)
    assert out["shape"][:2] == [1, 2] and out["finite"]


def test_the_wheel_declares_the_main_job_console_script(wheel):
    z = zipfile.ZipFile(wheel)
    entry = next(n for n in z.namelist() if n.endswith(".dist-info/entry_points.txt"))
    text = z.read(entry).decode()
    assert "byovla-kitchenette = byovla_jax.kitchenette.main_job:run" in text


@pytest.mark.slow
def test_the_installed_main_job_runs_outside_the_checkout(wheel, tmp_path):
    """``python -m byovla_jax.kitchenette`` from the unpacked wheel: a one-cell smoke run."""
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    out = tmp_path / "out"
    args = [
        "--smoke", "--methods=vla", "--conditions=nominal", "--config.removal_analysis=False",
        f"--output_dir={out}",
    ]
    done = subprocess.run(
        [sys.executable, "-m", "byovla_jax.kitchenette", *args], cwd=tmp_path,
        capture_output=True, text=True, timeout=900,
        env={**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(site)},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads((out / "results.json").read_text())
    assert [(r["method"], r["condition"]) for r in results["results"]] == [("vla", "nominal")]
    assert results["results"][0]["trials"] == 2
