"""The models of the probe benchmark (``probe.py``): what it times, behind one interface.

    BenchModel      a model as the benchmark sees it: the project's policy, a plain forward
                    pass (the limit), the release's sampler, and the pieces of the probe
    analytic_model  the analytic policy (a quick check)
    octo_model      an Octo-Small / Octo-Base sized ``OctoPolicy`` with random weights,
                    primary camera only, window 1 or a full history of ``window`` frames
    build_model     one of the two by name

Every model is driven with ``INSTRUCTION``; Octo's tokenizer is a stand-in that gives every
text the same ids (random weights).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import numpy as np

from byovla_jax import xla
from byovla_jax.bench.probe_step import compiled_flops
from byovla_jax.policies.base import Policy
from byovla_jax.settings import PartSpec
from byovla_jax.spec import RunSpec

INSTRUCTION = "put the carrot on the plate"


@dataclasses.dataclass
class BenchModel:
    """What the benchmark needs from a model.

    policy: the project's policy (pure sampler, common random numbers across rows).
    forward: images uint8[B, H, W, 3] -> a plain forward pass per row (the limit).
    release_sample: (key, images[B]) -> f32[B, T, A], one sample per row with its own noise
      (the released sampler's behaviour on a batch of identical images).
    forward_t5: like ``forward`` with the language encoder run inside on every row (models
      with one; None otherwise).
    forward_shared: like ``forward`` as the policy's sampler runs it (the instruction's and
      the history's tokens once for all rows); None: the same as ``forward``.
    limit_flops: images -> XLA's FLOP count of ``forward`` on them (None: unknown).
    head: (K, key, images) -> a function that runs the diffusion head alone for K samples on
      the readout tokens of ``images`` (computed once, outside it); None: no separate head.
    """

    name: str
    policy: Policy
    forward: Callable[[jax.Array], jax.Array]
    release_sample: Callable[[jax.Array, jax.Array], jax.Array]
    params_m: float
    forward_t5: Callable[[jax.Array], jax.Array] | None = None
    limit_flops: Callable[[jax.Array], float | None] | None = None
    head: Callable[[int, jax.Array, jax.Array], Callable[[], jax.Array]] | None = None
    forward_shared: Callable[[jax.Array], jax.Array] | None = None


def _policy(name: str, **options) -> Policy:
    """The raw policy ``name`` with ``options``, built by the factory (through a RunSpec)."""
    return RunSpec(PartSpec(name, options), byovla=None).create_policy().policy


def analytic_model() -> BenchModel:
    """The analytic policy (top-left box, gain 1, noise 0.01) as a ``BenchModel``."""
    policy = _policy("analytic", box="top_left", gain=1.0, noise_std=0.01)
    s1 = policy.pure_sampler(INSTRUCTION, 1)
    key0 = jax.random.key(0)
    forward = xla.jit(lambda x: s1.fn(s1.params, key0, x))
    release = xla.jit(lambda k, x: s1.fn(s1.params, k, x)[:, 0])
    return BenchModel("analytic", policy, forward, release, 0.0)


def octo_model(name: str, image_size: int, seed: int, window: int = 1) -> BenchModel:
    """An Octo-sized ``OctoPolicy`` with random weights (primary camera only). With
    ``window`` > 1 the policy has observed ``window - 1`` past frames (a full history)."""
    model, policy, head = _octo_policy(name, image_size, seed, window)
    _forward = _octo_forward(model, policy, head, window)
    _release = _octo_release(model, policy, head, window)

    def forward(images):
        return _forward(True, False, model.params, images)

    def forward_t5(images):
        return _forward(False, False, model.params, images)

    def forward_shared(images):
        return _forward(True, True, model.params, images)

    def release_sample(key, images):
        return _release(model.params, key, images)

    def limit_flops(images):
        return compiled_flops(_forward, True, False, model.params, images)

    head_fn = _octo_head(model, policy, head, window, forward)
    n = sum(x.size for x in jax.tree.leaves(model.params)) / 1e6
    return BenchModel(
        name, policy, forward, release_sample, n, forward_t5, limit_flops, head_fn, forward_shared
    )


def _octo_policy(name: str, image_size: int, seed: int, window: int):
    """(OctoModel with random weights as device arrays, its OctoPolicy with a full history,
    the diffusion head's config)."""
    policy = _policy(
        "octo_random",
        config=name,
        image_size=image_size,
        window=window,
        seed=seed,
        dataset="bench",
        gripper=False,  # every action dimension un-normalised
        tokenizer="fixed",
    )
    rng = np.random.default_rng(seed + 1)
    for _ in range(window - 1):  # the past frames, before any trace bakes the history in
        policy.observe(rng.integers(0, 256, (image_size, image_size, 3), dtype=np.uint8))
    return policy.model, policy, policy.model.octo_config.head


def _octo_forward(model, policy, head, window: int):
    """The limit: the transformer on given inputs, jitted; (encoded, shared) are static.

    encoded: the sampler's own inputs (cached T5 output); else token ids (T5 inside).
    shared: the instruction's (and history's) tokens once for all rows, as in the sampler.
    """
    @functools.partial(xla.jit, static_argnums=(0, 1))
    def _forward(encoded, shared, params, images):
        obs, tasks, pad = policy.model_inputs(images, INSTRUCTION, encoded_language=encoded)
        steps = window - 1 if shared else 0

        def transformer(m):
            return m.octo_transformer(obs, tasks, pad, shared_prefix=shared, shared_steps=steps)

        out = model.module.apply({"params": params}, method=transformer)
        return out[head.readout_key].tokens

    return _forward


def _octo_release(model, policy, head, window: int):
    """(params, key, images) -> actions with Octo's own key plumbing: every row its own noise."""
    from byovla_jax.models.octo import octo_noise
    from byovla_jax.models.octo.octo_module import OctoModule

    @xla.jit
    def _release(params, key, images):
        # Token ids, as the release passes them: T5 runs inside, on every row of every call.
        obs, tasks, pad = policy.model_inputs(images, INSTRUCTION, encoded_language=False)
        shape = (images.shape[0], window, head.action_dim * head.action_horizon)
        n0, ns = octo_noise(key, shape, head.diffusion_steps)
        return model.module.apply(
            {"params": params}, obs, tasks, pad, n0, ns, None, method=OctoModule.sample
        )

    return _release


def _octo_head(model, policy, head, window: int, forward):
    """``BenchModel.head``: the sampler's diffusion head alone, K samples per row."""
    from byovla_jax.models.octo import shared_noise, unnormalize
    from byovla_jax.models.octo.octo_module import OctoModule

    flat = head.action_dim * head.action_horizon

    @functools.partial(xla.jit, static_argnums=0)
    def _head(k, params, stats, key, tokens):
        n0, ns = shared_noise(key, k, tokens.shape[0], window, flat, head.diffusion_steps)
        a = model.module.apply(
            {"params": params},
            tokens,
            n0,
            ns,
            head.action_dim,
            method=OctoModule.sample_from_readout,
        )
        return unnormalize(a, stats, "normal")

    def head_fn(k, key, images):
        tokens = forward(images)
        stats = policy.pure_sampler(INSTRUCTION, k).params["stats"]
        return lambda: _head(k, model.params, stats, key, tokens)

    return head_fn


def build_model(name: str, image_size: int, seed: int, window: int = 1) -> BenchModel:
    """The ``BenchModel`` of ``name``: "analytic" or an Octo config name (random weights)."""
    if name == "analytic":
        return analytic_model()
    if name.startswith("octo"):
        return octo_model(name, image_size, seed, window)
    raise ValueError(f"unknown model {name!r}: use analytic or an Octo config name")
