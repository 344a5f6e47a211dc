"""The package's jit: XLA options per backend, decided at the first call."""

import functools
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from byovla_jax import xla


def _attention(q, k, v):
    return jax.nn.softmax(q @ jnp.swapaxes(k, -1, -2), -1) @ v


def _args():
    r = np.random.default_rng(0)
    return tuple(jnp.asarray(r.normal(size=(2, 3, 17, 8)), jnp.float32) for _ in range(3))


def _library_fusions(jitted, *args) -> set[str]:
    return set(re.findall(r"__(\w+)_fusion", jitted.lower(*args).compile().as_text()))


@pytest.mark.skipif(jax.default_backend() != "cpu", reason="the options are CPU's")
def test_cpu_programs_compile_without_ynnpack_fusions_and_give_the_same_values(monkeypatch):
    monkeypatch.delenv(xla.DEFAULTS_ENV, raising=False)
    args = _args()
    ours, plain = xla.jit(_attention), jax.jit(_attention)
    assert "ynn" not in _library_fusions(ours, *args)
    np.testing.assert_allclose(ours(*args), plain(*args), rtol=1e-5, atol=1e-6)
    # XLA's defaults are back with the environment switch (read at the first call)
    monkeypatch.setenv(xla.DEFAULTS_ENV, "1")
    assert xla.compiler_options() == {}
    if "ynn" in _library_fusions(plain, *args):  # this jaxlib fuses by default
        assert "ynn" in _library_fusions(xla.jit(_attention), *args)


def test_other_backends_keep_xla_defaults(monkeypatch):
    monkeypatch.delenv(xla.DEFAULTS_ENV, raising=False)
    assert xla.compiler_options("gpu") == {} and xla.compiler_options("tpu") == {}
    assert xla.compiler_options("cpu") == xla.CPU_OPTIONS


def test_jit_is_a_drop_in_for_jax_jit():
    @xla.jit
    def plain(x):
        return x * 2

    def scale(x, n):
        return x * n

    scaled = xla.jit(scale, static_argnums=1)
    assert plain.__name__ == "plain" and scaled.__wrapped__ is scale
    assert float(plain(jnp.float32(2))) == 4.0
    assert float(scaled(jnp.float32(2), 3)) == 6.0
    assert scaled.lower(jnp.float32(1), 3).compile() is not None  # jax.jit's API passes through

    class Scaler:  # as a method, ``self`` static (as with jax.jit)
        n = 5

        @functools.partial(xla.jit, static_argnums=0)
        def __call__(self, x):
            return x * self.n

    assert float(Scaler()(jnp.float32(2))) == 10.0
    with pytest.raises(TypeError, match="compiler_options"):
        xla.jit(scale, compiler_options={})


def test_nested_calls_compile_as_part_of_the_outer_program():
    inner = xla.jit(_attention)
    args = _args()
    outer = jax.jit(lambda q, k, v: inner(q, k, v) + 1)  # options on a nested jit would raise
    np.testing.assert_allclose(outer(*args), inner(*args) + 1, rtol=1e-5, atol=1e-6)
    g = jax.grad(lambda q: inner(q, *args[1:]).sum())(args[0])
    assert g.shape == args[0].shape and bool(jnp.isfinite(g).all())
    batched = jax.vmap(inner)(*args)
    np.testing.assert_allclose(batched, inner(*args), rtol=1e-5, atol=1e-6)
