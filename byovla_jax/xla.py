"""``jax.jit`` with the XLA options the package compiles its models under.

On CPU, XLA (jaxlib 0.10) hands dots, and the elementwise work around them, to YNNPACK
fusions. In Octo's attention it fuses the softmax into the weights-times-values dot, which
then runs at a tenth of the matmul rate; the two batched dots and the softmax run faster as
XLA's own kernels. With the YNNPACK fusions off, one Octo-Small pass on R + 1 = 6 rows takes
about 0.8x the time, Octo-Base about 0.9x (paired rounds on a 2-core CPU; see
``experiments/results/bench_probe_cpu/README.md``); outputs move by float rounding only
(a few 1e-6 on the transformer's tokens). What it gives up: identical rows of one batch
are no longer bit-identical, as XLA's kernels may round a row by its place in the batch
(up to about 1e-5 on the tiny test model's actions).

The option is set per compiled program (``jax.jit(..., compiler_options=...)``), so it
needs no ``XLA_FLAGS`` and touches no other JAX code in the process. :func:`jit` decides
the options at the first call, on the backend then in use: importing the package never
initialises a backend, and ``jax_platforms`` may still be set after import. Other backends
compile with XLA's defaults. ``BYOVLA_XLA_DEFAULTS=1`` in the environment keeps XLA's
defaults everywhere (for a CPU where YNNPACK's fusions win).

Used for the programs that run a policy (sampler, probe, colour search, GradCAM, sweeps,
benchmarks). Training and the simulator compile with XLA's defaults.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from typing import Any

import jax
from jax._src import core as _jax_core  # trace_state_clean: no public twin

# An empty list of YNNPACK fusion types: XLA's own CPU kernels for every dot.
CPU_OPTIONS: dict[str, str] = {"xla_cpu_experimental_ynn_fusion_type": ""}
DEFAULTS_ENV = "BYOVLA_XLA_DEFAULTS"


def compiler_options(backend: str | None = None) -> dict[str, str]:
    """The options :func:`jit` compiles with on ``backend`` (default: JAX's default backend)."""
    if os.environ.get(DEFAULTS_ENV, "").strip() not in ("", "0"):
        return {}
    if (backend or jax.default_backend()) != "cpu":
        return {}
    return dict(CPU_OPTIONS)


class _Jit:
    """A ``jax.jit`` built at its first use, with :func:`compiler_options` of that moment.

    Called under a trace (inside another jit, ``grad``, ``vmap``) it is part of the outer
    program, whose options count: JAX refuses options on a nested jit, so that call goes
    to a plain ``jax.jit`` of the same function.
    """

    def __init__(self, fun: Callable, jit_kwargs: dict[str, Any]):
        functools.update_wrapper(self, fun)
        self._fun, self._jit_kwargs = fun, jit_kwargs
        self._jitted = self._nested = None

    @property
    def jitted(self):
        if self._jitted is None:
            options = compiler_options() or None
            self._jitted = jax.jit(self._fun, compiler_options=options, **self._jit_kwargs)
        return self._jitted

    def __call__(self, *args, **kwargs):
        if _under_trace(args, kwargs):
            if self._nested is None:
                self._nested = jax.jit(self._fun, **self._jit_kwargs)
            return self._nested(*args, **kwargs)
        return self.jitted(*args, **kwargs)

    def __get__(self, obj, objtype=None):  # as a method: ``self`` is the first argument
        return self if obj is None else functools.partial(self, obj)

    def __getattr__(self, name: str):  # lower, trace, eval_shape, clear_cache, ...
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.jitted, name)


def _under_trace(args, kwargs) -> bool:
    clean = getattr(_jax_core, "trace_state_clean", None)  # exact where JAX has it
    if clean is not None:
        return not clean()
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((args, kwargs)))


def jit(fun: Callable | None = None, /, **jit_kwargs):
    """``jax.jit(fun, **jit_kwargs)`` compiled with :func:`compiler_options`.

    A drop-in for ``jax.jit`` as a call or a decorator (``functools.partial(jit,
    static_argnums=0)`` included). Only the outermost program's options count: called
    inside another jit (or under ``grad``, ``vmap``), it is compiled as part of that.
    """
    if fun is None:
        return functools.partial(jit, **jit_kwargs)
    if "compiler_options" in jit_kwargs:
        raise TypeError("byovla_jax.xla.jit sets compiler_options itself; use jax.jit")
    return _Jit(fun, jit_kwargs)
