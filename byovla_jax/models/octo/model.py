"""``OctoModel``: a loaded (or freshly built) Octo with pure, jitted entry points.

    model = load_octo("/path/to/octo-base-1.5")          # or "hf://rail-berkeley/octo-base-1.5"
    groups = model.run_transformer(observations, tasks, timestep_pad_mask)
    groups["readout_action"].tokens                       # [B, W, 1, d]
    actions = model.sample_actions(observations, tasks, rng=key, sample_shape=(5,),
                                   unnormalization_statistics=model.dataset_statistics[
                                       "bridge_dataset"]["action"])   # [5, B, 4, 7]

Noise for sampling is explicit (``noise=(noise_init, noise_steps)``, Octo's layout
[*S, B, W, H*A] and [steps, *S, B, W, H*A]) or drawn from ``rng`` exactly as Octo does
(``octo_noise``; inside ``jax.threefry_partitionable(False)`` it gives the reference's random
bits, normals within one ulp, because JAX >= 0.5 changed the default bits a key produces).
``shared_noise`` draws common random numbers: one draw per sample, shared by every batch row.

Attention weights (GradCAM): ``attention_weights(...)`` returns f32[B, H, N, N] per chosen
layer (``encoderblock_<k>``); ``attention_perturbations(...)`` gives a zero tree to pass as
the ``perturbations`` collection of ``module.apply`` so that ``jax.grad`` with respect to it
is d(target)/d(attention weights). ``token_layout`` gives each group's index ranges in N
(primary image tokens are row-major, 16x16 for 256x256 inputs). The paper's GradCAM
"layer 6" is ambiguous (spec §5): ``encoderblock_5`` is the sixth block counted from 1,
``encoderblock_6`` the block with index 6; both are available. A typical map is
``relu(mean_heads(w * dtarget/dw))`` over rows ``obs_task_language`` and columns
``obs_primary``. ``OctoPolicy.model_inputs`` builds the exact inputs the policy samples from.

Training: ``diffusion_loss(params, key, observations, tasks, actions, ...)`` is Octo's
eps-prediction loss (actions already normalised); ``OctoModel.from_config`` builds a model
and ``save_octo``/``model.save`` write a directory that ``load_octo`` reads.
"""

from __future__ import annotations

import copy
import functools
import pathlib
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import xla
from byovla_jax.models.octo import attention
from byovla_jax.models.octo.configs import OctoConfig, get_config
from byovla_jax.models.octo.inputs import check_inputs, init_args, make_example_batch
from byovla_jax.models.octo.noise import octo_noise, shared_noise
from byovla_jax.models.octo.normalization import (
    NORMALIZATION_TYPES,
    action_statistics,
    unnormalize,
)
from byovla_jax.models.octo.octo_module import OctoModule
from byovla_jax.models.octo.text import TextProcessor
from byovla_jax.models.octo.tokenizers import TokenGroup

# Re-exported: the model's helpers, importable from here as before the split.
__all__ = [
    "NORMALIZATION_TYPES",
    "OctoModel",
    "abstract_params",
    "action_statistics",
    "check_inputs",
    "make_example_batch",
    "octo_noise",
    "shared_noise",
    "unnormalize",
]


# --------------------------------------------------------------------------------------
# Model


def abstract_params(name: str | OctoConfig, example_batch: dict | None = None) -> dict:
    """The abstract parameter tree (``jax.eval_shape`` of init, no memory) of a named config
    ("octo-small-1.5", "octo-base-1.5", "octo-base", ...) on the released input shapes."""
    config = get_config(name) if isinstance(name, str) else name
    eb = example_batch or make_example_batch(config)
    module = OctoModule(config)
    return jax.eval_shape(
        functools.partial(module.init, train=False), jax.random.PRNGKey(0), *init_args(eb)
    )["params"]


@functools.partial(xla.jit, static_argnums=0)
def _run_transformer(module: OctoModule, params, observations, tasks, pad):
    return module.apply(
        {"params": params}, observations, tasks, pad, method=OctoModule.run_transformer
    )


@functools.partial(xla.jit, static_argnums=(0, 5))
def _sample_head(
    module: OctoModule, params, readout_tokens, noise_init, noise_steps, embodiment_action_dim
):
    return module.apply(
        {"params": params},
        readout_tokens,
        noise_init,
        noise_steps,
        embodiment_action_dim,
        method=OctoModule.sample_from_readout,
    )


class OctoModel:
    """An Octo module with its params, config, example batch and dataset statistics."""

    def __init__(
        self,
        module: OctoModule,
        params: dict,
        config: dict,
        example_batch: dict,
        dataset_statistics: dict | None = None,
        text_processor: TextProcessor | None = None,
        directory: pathlib.Path | None = None,
    ):
        self.module = module
        self.params = params
        self.config = config
        self.example_batch = example_batch
        self.dataset_statistics = dataset_statistics or {}
        self.text_processor = text_processor
        self.directory = directory
        # Jitted entry points shared by every model with an equal module (config).
        self._run = functools.partial(_run_transformer, module)
        self._sample_head = functools.partial(_sample_head, module)

    # ---- construction --------------------------------------------------------------
    @property
    def octo_config(self) -> OctoConfig:
        """The parsed ``OctoConfig`` the module was built from."""
        return self.module.config

    @classmethod
    def from_config(
        cls,
        config: dict | OctoConfig | str,
        example_batch: dict | None,
        key: jax.Array,
        dataset_statistics: dict | None = None,
        text_processor: TextProcessor | None = None,
    ) -> OctoModel:
        """Builds a freshly initialised model.

        Args:
          config: a full ``config.json`` dict (with "model"), a ``config["model"]`` dict, an
            ``OctoConfig`` or a named config.
          example_batch: fixes the input shapes (image sizes, window, text length); None
            builds the released shapes (256/128 images, W=2, 16 tokens).
          key: init key.
        """
        if isinstance(config, str):
            config = get_config(config)
        if isinstance(config, OctoConfig):
            oc, full = config, {"model": config.to_model_dict(), "text_processor": None}
        else:
            full = copy.deepcopy(config) if "model" in config else {"model": copy.deepcopy(config)}
            full.setdefault("text_processor", None)
            oc = OctoConfig.from_model_dict(full["model"])
        eb = example_batch if example_batch is not None else make_example_batch(oc)
        module = OctoModule(oc)
        # The ~130 initialisers compile several times faster from an RBG key (XLA's
        # RngBitGenerator) than from threefry; the RBG key is derived from `key`.
        bits = jax.random.bits(key, (4,), jnp.uint32)
        init_key = jax.random.wrap_key_data(bits, impl="unsafe_rbg")
        variables = jax.jit(functools.partial(module.init, train=False))(init_key, *init_args(eb))
        params = jax.tree.map(np.asarray, variables["params"])
        return cls(module, params, full, eb, dataset_statistics, text_processor)

    # ---- tasks ---------------------------------------------------------------------
    def create_tasks(
        self,
        texts: list[str] | None = None,
        goals: dict | None = None,
        language: dict | None = None,
    ) -> dict:
        """Octo's ``create_tasks``: language and/or goal-image tasks for a batch.

        ``language`` may give pre-tokenized ``{input_ids, attention_mask}`` instead of texts.
        """
        ex = self.example_batch["task"]
        if texts is None and goals is None and language is None:
            raise ValueError("create_tasks needs texts, language or goals")
        if goals is not None:
            tasks = {k: np.asarray(v) for k, v in goals.items()}
            pad = {k: np.ones(np.shape(v)[:1], bool) for k, v in goals.items()}
            b = next(iter(pad.values())).shape[0]
        else:
            b = len(texts) if texts is not None else np.shape(language["input_ids"])[0]
            tasks = {
                k: np.zeros((b, *v.shape[1:]), v.dtype)
                for k, v in ex.items()
                if k not in ("pad_mask_dict", "language_instruction")
            }
            pad = {k: np.zeros((b,), bool) for k in tasks}
        if "language_instruction" in ex:
            # Goal-only tasks carry an empty instruction flagged as padding.
            lang_valid = texts is not None or language is not None
            if language is None:
                if texts is None:
                    texts = [""] * b
                if self.text_processor is None:
                    raise ValueError(
                        "this model has no text processor: pass language=... (token "
                        "ids) or build one with make_text_processor"
                    )
                language = self.text_processor(texts)
            tasks["language_instruction"] = {k: np.asarray(v) for k, v in language.items()}
            pad["language_instruction"] = np.full((b,), lang_valid)
        tasks["pad_mask_dict"] = pad
        return tasks

    # ---- transformer ---------------------------------------------------------------
    def _pad(self, observations, timestep_pad_mask):
        if timestep_pad_mask is None:
            if "timestep_pad_mask" not in observations:
                raise ValueError("pass timestep_pad_mask or put it in observations")
            timestep_pad_mask = observations["timestep_pad_mask"]
        return jnp.asarray(timestep_pad_mask).astype(bool)

    def run_transformer(
        self,
        observations: dict,
        tasks: dict,
        timestep_pad_mask=None,
        train: bool = False,
        params: dict | None = None,
    ) -> dict[str, TokenGroup]:
        """Token groups by name (``task_language``, ``obs_primary``, ..., ``readout_action``,
        plus ``task`` and ``obs``), each with ``.tokens`` [B, (W,) n, d] and ``.mask``."""
        if train:
            raise ValueError("run_transformer is inference only; use diffusion_loss for training")
        pad = self._pad(observations, timestep_pad_mask)
        check_inputs(observations, tasks, pad, self.example_batch, self.octo_config.max_horizon)
        return self._run(self.params if params is None else params, observations, tasks, pad)

    # ---- sampling ------------------------------------------------------------------
    def noise_shape(self, batch: int, window: int, sample_shape=()) -> tuple[int, ...]:
        """``noise_init``'s shape [*sample_shape, B, W, A*H]; ``noise_steps`` adds [steps, ...]."""
        h = self.octo_config.head
        return (*sample_shape, batch, window, h.action_dim * h.action_horizon)

    def sample_actions(
        self,
        observations: dict,
        tasks: dict,
        unnormalization_statistics=None,
        normalization_type: str = "normal",
        timestep_pad_mask=None,
        sample_shape: tuple[int, ...] = (),
        rng: jax.Array | None = None,
        noise: tuple[jax.Array, jax.Array] | None = None,
        params: dict | None = None,
    ) -> jax.Array:
        """Actions [*sample_shape, B, H, A] (Octo's ``sample_actions``).

        Exactly one of ``rng`` (Octo's key plumbing, see ``octo_noise``) or ``noise``
        (``(noise_init [*S, B, W, H*A], noise_steps [steps, *S, B, W, H*A])``) is used;
        when both are None, ``PRNGKey(0)``.
        """
        pad = self._pad(observations, timestep_pad_mask)
        check_inputs(observations, tasks, pad, self.example_batch, self.octo_config.max_horizon)
        b, w = pad.shape
        shape = self.noise_shape(b, w, tuple(sample_shape))
        if noise is None:
            noise = octo_noise(
                jax.random.PRNGKey(0) if rng is None else rng,
                shape,
                self.octo_config.head.diffusion_steps,
            )
        n0, ns = noise
        if tuple(n0.shape) != shape:
            raise ValueError(f"noise_init must have shape {shape}, got {tuple(n0.shape)}")
        ed = None
        if unnormalization_statistics is not None:
            ref = unnormalization_statistics.get("mean", unnormalization_statistics.get("p01"))
            ed = len(np.asarray(ref)) if ref is not None else None
        p = self.params if params is None else params
        readout = self._run(p, observations, tasks, pad)[self.octo_config.head.readout_key]
        a = self._sample_head(p, readout.tokens, jnp.asarray(n0), jnp.asarray(ns), ed)
        if unnormalization_statistics is not None:
            a = unnormalize(a, unnormalization_statistics, normalization_type)
        return a

    # ---- training ------------------------------------------------------------------
    def diffusion_loss(
        self,
        params: dict,
        key: jax.Array,
        observations: dict,
        tasks: dict,
        actions: jax.Array,
        action_pad_mask=None,
        timestep_pad_mask=None,
        train: bool = True,
    ):
        """Octo's diffusion training loss (pure in ``params``; jit/grad it).

        Args:
          params: the parameter tree.
          key: split into diffusion-time, noise and dropout keys.
          actions: NORMALISED actions [B, W, H, A] (normalise with the dataset statistics).
          action_pad_mask: bool[B, W, H, A] (default all True).
          timestep_pad_mask: bool[B, W] (default ``observations["timestep_pad_mask"]``).
        Returns:
          (loss, metrics): masked mean squared error between predicted and true noise,
          times ``action_dim`` (as Octo), with ``n_diffusion_samples`` draws per example.
        """
        h = self.octo_config.head
        pad = self._pad(observations, timestep_pad_mask)
        b, w = pad.shape
        if tuple(actions.shape) != (b, w, h.action_horizon, h.action_dim):
            raise ValueError(
                f"actions must be [B, W, H, A] = {(b, w, h.action_horizon, h.action_dim)}, "
                f"got {tuple(actions.shape)}"
            )
        if action_pad_mask is None:
            action_pad_mask = jnp.ones(actions.shape, bool)
        k_time, k_noise, k_drop = jax.random.split(key, 3)
        s = h.n_diffusion_samples
        time = jax.random.randint(k_time, (s, b, w, 1), 0, h.diffusion_steps)
        noise = jax.random.normal(k_noise, (s, b, w, h.action_horizon * h.action_dim))
        return self.module.apply(
            {"params": params},
            observations,
            tasks,
            pad,
            actions,
            action_pad_mask,
            time,
            noise,
            train,
            method=OctoModule.loss,
            rngs={"dropout": k_drop},
        )

    # ---- attention (GradCAM) -------------------------------------------------------
    def attention_weights(
        self,
        observations: dict,
        tasks: dict,
        timestep_pad_mask=None,
        layers: tuple[str, ...] | str | None = None,
        params: dict | None = None,
        perturbations: dict | None = None,
    ):
        """Attention weights {``encoderblock_<k>``: f32[B, H, N, N]} ([batch, head, query, key]).

        ``layers`` selects blocks (default: all). Under jit unselected layers cost nothing
        beyond the forward pass. Pure in ``params`` and ``perturbations`` (grad-able).
        """
        pad = self._pad(observations, timestep_pad_mask)
        check_inputs(observations, tasks, pad, self.example_batch, self.octo_config.max_horizon)
        if isinstance(layers, str):
            layers = (layers,)
        known = [f"encoderblock_{k}" for k in range(self.octo_config.num_layers)]
        for lname in layers or ():
            if lname not in known:
                raise ValueError(f"unknown layer {lname!r}; layers are {known}")
        variables = {"params": self.params if params is None else params}
        if perturbations is not None:  # flax needs every layer's entry once the collection exists
            variables["perturbations"] = attention.merge(
                self._zero_perturbations(observations, tasks, pad), perturbations
            )
        return self._attention(variables, observations, tasks, pad, tuple(layers or known))

    @functools.partial(xla.jit, static_argnums=(0, 5))
    def _attention(self, variables, observations, tasks, pad, layers):
        out, state = self.module.apply(
            variables,
            observations,
            tasks,
            pad,
            method=OctoModule.run_transformer,
            mutable=["intermediates"],
        )
        weights = {k: attention.layer_weights(state["intermediates"], k) for k in layers}
        return weights, out

    def _zero_perturbations(self, observations, tasks, pad) -> dict:
        return attention.zero_perturbations(self.module, observations, tasks, pad)

    def attention_perturbations(
        self,
        observations: dict,
        tasks: dict,
        timestep_pad_mask=None,
        layers: tuple[str, ...] | str | None = None,
    ) -> dict:
        """Zero ``perturbations`` tree (additive on the attention weights) for chosen layers.

        Use: ``jax.grad(lambda z: target(model.attention_weights(obs, tasks, pad,
        perturbations=z)[1]))(model.attention_perturbations(obs, tasks, pad, "encoderblock_5"))``
        gives d(target)/d(weights) of that layer (f32[B, H, N, N] under
        ``[...]["encoderblock_5"]["MultiHeadDotProductAttention_0"]["attention_weights"]``).
        A direct ``module.apply`` needs the full tree (all layers): ``layers=None``.
        """
        pad = self._pad(observations, timestep_pad_mask)
        if isinstance(layers, str):
            layers = (layers,)
        zeros = self._zero_perturbations(observations, tasks, pad)
        blocks = attention.get(zeros, attention.BLOCKS)
        if layers is not None:
            blocks = {k: v for k, v in blocks.items() if k in layers}
        return attention.put({}, attention.BLOCKS, blocks)

    def token_layout(
        self, observations: dict, tasks: dict, timestep_pad_mask=None
    ) -> dict[str, list[tuple[int, int]]]:
        """Index ranges of each group in the transformer sequence: {group: [(start, end), ...]}
        (one range for prefix groups, one per timestep for timestep groups)."""
        pad = self._pad(observations, timestep_pad_mask)
        out = jax.eval_shape(self._run, self.params, observations, tasks, pad)
        w = pad.shape[1]
        layout, o = {}, 0
        prefix = [
            f"task_{t.name}" for t in self.octo_config.task_tokenizers if f"task_{t.name}" in out
        ]
        for name in prefix:
            n = out[name].tokens.shape[1]
            layout[name] = [(o, o + n)]
            o += n
        step_names = [
            f"obs_{t.name}"
            for t in self.octo_config.observation_tokenizers
            if f"obs_{t.name}" in out
        ]
        if self.octo_config.repeat_task_tokens:
            step_names += [f"obs_{p}" for p in prefix]
        step_names += [f"readout_{r}" for r, _ in self.octo_config.readouts]
        sizes = [out[n].tokens.shape[2] for n in step_names]
        per = sum(sizes)
        for t in range(w):
            base = o + t * per
            for n, s in zip(step_names, sizes, strict=True):
                layout.setdefault(n, []).append((base, base + s))
                base += s
        return layout

    # ---- saving --------------------------------------------------------------------
    def save(
        self, directory, step: int = 0, tokenizer: Any = None, params: dict | None = None
    ) -> pathlib.Path:
        """Writes a checkpoint folder (``save.save_octo``); returns its absolute path."""
        from byovla_jax.models.octo.save import save_octo  # save.py needs no OctoModel

        return save_octo(self, directory, step=step, tokenizer=tokenizer, params=params)
