"""Fixtures for the LIBERO tests: they skip, saying why, where the ``libero`` extra or a
GL backend is absent (the shared Python has neither; the extra's own environment has both).

One environment per task is made once per test session (12-20 s each on 2 cores).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from byovla_jax.libero.backend import LiberoGLError, LiberoMissing, require_libero


def _libero_reason() -> str | None:
    try:
        require_libero()
    except LiberoMissing as e:
        return f"the libero extra is not installed ({e})"
    except LiberoGLError as e:
        return str(e)
    return None


LIBERO_ABSENT = _libero_reason()
needs_libero = pytest.mark.skipif(LIBERO_ABSENT is not None, reason=LIBERO_ABSENT or "")


def run_python(code: str, **env: str) -> subprocess.CompletedProcess:
    """Runs ``code`` in a fresh interpreter of this Python, from the repository root."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    full_env = {**os.environ, "PYTHONPATH": root, **env}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=full_env, timeout=300
    )


@pytest.fixture(scope="session")
def libero_envs():
    """A cache of LiberoEnv by (suite, task_id), closed at the end of the session."""
    from byovla_jax.libero.env import LiberoEnv
    from byovla_jax.libero.suites import task_spec

    made: dict[tuple[str, int], LiberoEnv] = {}

    def get(suite: str, task_id: int) -> LiberoEnv:
        if (suite, task_id) not in made:
            made[suite, task_id] = LiberoEnv(task_spec(suite, task_id), image_size=128)
        return made[suite, task_id]

    yield get
    for env in made.values():
        env.close()
