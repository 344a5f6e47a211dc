"""Clear errors: without the extra one line says how to install it; without a GL backend
one line names MUJOCO_GL and what to install. These run with or without the extra."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from byovla_jax.libero import suites
from tests.libero.conftest import LIBERO_ABSENT, run_python

# ``sys.modules[name] = None`` makes ``import name`` fail, as in an environment without it.
_WITHOUT = "import sys; sys.modules['libero'] = None; sys.modules['mujoco'] = None\n"


def test_package_imports_without_the_extra():
    done = run_python(_WITHOUT + "import byovla_jax.libero.environment, byovla_jax.libero.collect")
    assert done.returncode == 0, done.stderr


@pytest.mark.parametrize(
    "call",
    [
        "from byovla_jax.libero.suites import task_spec; task_spec('libero_object', 0)",
        "from byovla_jax.libero.vector import LiberoBatch, Trial\n"
        "LiberoBatch().reset([Trial('libero_object', 0, init_state=0)])",
    ],
    ids=["task_spec", "LiberoBatch.reset"],
)
def test_without_the_extra_one_line_says_how_to_install_it(call):
    done = run_python(_WITHOUT + call)
    assert done.returncode != 0
    (line,) = [x for x in done.stderr.splitlines() if x.startswith("byovla_jax.libero.")]
    assert line.startswith("byovla_jax.libero.backend.LiberoMissing: LIBERO is not installed")
    assert "pip install 'byovla-jax[libero]'" in line
    assert line == done.stderr.strip().splitlines()[-1]  # and nothing after it


def test_unknown_suite_names_the_closest():
    with pytest.raises(ValueError, match=r"did you mean \['libero_object'"):
        suites.horizon("libero_objects")
    assert suites.horizon("libero_spatial_with_mug") == 220
    assert suites.base_suite("libero_goal_with_milk") == "libero_goal"


@pytest.mark.skipif(LIBERO_ABSENT is not None, reason=LIBERO_ABSENT or "")
@pytest.mark.parametrize("backend", ["bogus", "osmesa", "glfw"])
def test_without_a_gl_backend_one_line_names_mujoco_gl(backend):
    code = (
        "from byovla_jax.libero.env import LiberoEnv\n"
        "from byovla_jax.libero.suites import task_spec\n"
        "LiberoEnv(task_spec('libero_object', 0))"
    )
    done = run_python(code, MUJOCO_GL=backend, DISPLAY="", PYOPENGL_PLATFORM="")
    if done.returncode == 0:
        pytest.skip(f"MUJOCO_GL={backend} works on this machine")
    # the exception's line (MuJoCo's EGL/OSMesa contexts may print more at exit)
    (line,) = [x for x in done.stderr.splitlines() if x.startswith("byovla_jax.libero.")]
    assert line.startswith("byovla_jax.libero.backend.LiberoGLError: MuJoCo found no working")
    assert f"MUJOCO_GL={backend!r}" in line and "MUJOCO_GL=egl (apt-get install libegl1)" in line


def test_importing_the_package_defaults_mujoco_gl_to_egl_and_keeps_a_choice():
    code = "import os, byovla_jax.libero.suites; print(os.environ['MUJOCO_GL'])"
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | {"PYTHONPATH": root}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert done.stdout.strip() == "egl", done.stderr
    assert run_python(code, MUJOCO_GL="osmesa").stdout.strip() == "osmesa"
