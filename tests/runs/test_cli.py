"""The scripts' manners (``cli.run``): quiet logs, ``--help`` exits 0, one-line usage errors."""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys

REPO = pathlib.Path(__file__).resolve().parents[2]

# A script as experiments/*.py write them, logging what orbax, JAX and the user would.
_SCRIPT = '''"""A tiny script."""
import logging
from absl import app, flags
from absl import logging as absl_logging
from byovla_jax.runs import cli

_N = flags.DEFINE_integer("n", 1, "a number")

def main(argv):
    if _N.value < 0:
        raise app.UsageError("n must be >= 0")
    absl_logging.info("orbax-style INFO line")
    logging.getLogger("jax._src.xla_bridge").info("Unable to initialize backend 'tpu': no")
    absl_logging.warning("a real warning")
    print("done")

if __name__ == "__main__":
    cli.run(main)
'''


def _run(tmp_path, *flags):
    script = tmp_path / "tiny_script.py"
    script.write_text(_SCRIPT)
    return subprocess.run(
        [sys.executable, str(script), *flags],
        env={**os.environ, "PYTHONPATH": str(REPO)},
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_info_lines_off_by_default_and_back_with_verbosity(tmp_path):
    quiet = _run(tmp_path)
    assert quiet.returncode == 0 and quiet.stdout == "done\n"
    assert "a real warning" in quiet.stderr
    assert "INFO line" not in quiet.stderr and "initialize backend" not in quiet.stderr
    loud = _run(tmp_path, "--verbosity=0")
    assert loud.returncode == 0 and "orbax-style INFO line" in loud.stderr
    assert "initialize backend" not in loud.stderr  # the TPU probe is never shown


def test_help_exits_zero_and_usage_errors_are_one_line(tmp_path):
    for flag in ("--help", "-h", "--helpfull"):
        r = _run(tmp_path, flag)
        assert r.returncode == 0 and "--n" in r.stdout, (flag, r.stderr)
    for flags, msg in [
        (["--n=-1"], "n must be >= 0"),
        (["--n=abc"], "--n"),
        (["--nope"], "nope"),
    ]:
        r = _run(tmp_path, *flags)
        lines = r.stderr.strip().splitlines()
        assert r.returncode != 0 and len(lines) == 2, (flags, r.stderr)
        assert lines[0].startswith("tiny_script.py: error: ") and "--help" in lines[1]
        assert msg in lines[0]
