"""The persistent compilation cache: a second process reads back what the first compiled,
and the counter says so."""

import os
import re
import subprocess
import sys

SCRIPT = """
import sys
import jax, jax.numpy as jnp
from byovla_jax.runs import compile_cache
compile_cache.enable(sys.argv[1])
counter = compile_cache.CompileCounter().start()
f = jax.jit(lambda x: jnp.sin(x) * 3 + 1)
f(jnp.ones(7)).block_until_ready()
jax.jit(lambda x: x @ x.T)(jnp.ones((5, 3))).block_until_ready()
f(jnp.ones(7)).block_until_ready()  # the same program: not compiled again
counter.stop()
names = counter.by_name()
assert sum(n for n, _ in names.values()) == counter.programs, names
assert abs(sum(s for _, s in names.values()) - counter.seconds) < 1e-6, names
assert names["jit(<lambda>)"][0] == 2 and counter.seconds > 0, names  # the two jits
assert counter.summary(top=1).splitlines()[1].split()[-1] == next(iter(names)), names
print(counter.programs, counter.cache_hits, counter.summary())
"""


def _run(folder):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(folder)], capture_output=True, text=True, env=env
    )
    assert out.returncode == 0, out.stderr
    programs, hits, *words = out.stdout.split()
    return int(programs), int(hits), " ".join(words)


def _without_seconds(summary: str) -> str:
    return re.sub(r", \d+ s backend compile", "", summary)


def test_a_warm_process_reads_the_programs_back(tmp_path):
    folder = tmp_path / "cache"
    cold = _run(folder)
    programs, hits, _ = cold
    assert programs >= 2 and hits == 0 and any(folder.iterdir())  # the two jits, jnp.ones'
    warm = _run(folder)
    assert warm[:2] == (programs, programs)  # the same programs, every one read back
    assert re.search(rf"^{programs} programs compiled, \d+ s backend compile \(", warm[2])
    assert (
        _without_seconds(warm[2])
        == f"{programs} programs compiled ({programs} from the persistent cache, 0 by XLA)"
    )
