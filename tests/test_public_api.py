"""``import byovla_jax``: the public names, loaded lazily, and an import that stays light."""

import subprocess
import sys

import jax
import numpy as np
import pytest
from fixture_paths import REPO

import byovla_jax


def _run(code: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def test_the_import_loads_nothing_and_the_names_load_no_heavy_module():
    code = (
        "import sys, byovla_jax; "
        "before = sorted(m for m in sys.modules if m.startswith(('byovla_jax.', 'jax'))); "
        "[getattr(byovla_jax, n) for n in byovla_jax.__all__]; "
        "heavy = ('torch', 'transformers', 'matplotlib', 'optax', 'orbax', 'tensorflow'); "
        "print(before, sorted(m for m in heavy if m in sys.modules))"
    )
    assert _run(code) == "[] []"


def test_every_public_name_is_the_object_of_its_module():
    from byovla_jax.byovla import Byovla
    from byovla_jax.factory import create_policy
    from byovla_jax.localize.base import LOCALIZERS

    assert byovla_jax.Byovla is Byovla and byovla_jax.create_policy is create_policy
    assert byovla_jax.LOCALIZERS is LOCALIZERS
    assert set(dir(byovla_jax)) >= set(byovla_jax.__all__)
    with pytest.raises(AttributeError, match="no attribute 'Byovls'"):
        byovla_jax.Byovls  # noqa: B018


def test_the_readme_example_runs_through_the_public_api():
    bv = byovla_jax
    trained = bv.create_policy("analytic", box=[0.0, 0.5, 0.0, 1.0])
    frame = np.full((32, 32, 3), 128, np.uint8)
    frame[4:12, 4:12] = 255  # a bright patch the analytic policy reacts to
    mask = np.zeros((32, 32), bool)
    mask[4:12, 4:12] = True
    regions = [bv.Region("towel", "object", mask)]
    config = bv.ByovlaConfig(object_editor=bv.PartSpec("opencv_telea", {"dilation": 1}))
    byovla = bv.Byovla(trained.policy, bv.LOCALIZERS.create("client_regions"), config)
    actions, edited, report = byovla.act(
        jax.random.key(0), bv.annotate(frame, regions=regions), "put the cup away"
    )
    assert actions.shape[0] == 1 and np.isfinite(actions).all()
    assert report.probed and [r.name for r in report.regions] == ["towel"]
    assert isinstance(report, bv.ProbeReport)
