"""``OctoPolicy``: Octo behind the project's policy contract (a ``JaxPolicy``).

One jitted call samples K action chunks for B images::

    images uint8[B, H, W, 3] --(warm filter, optional)--> resize to the model's own size
    (256x256 for the released models, from the example batch) --> observation window
    [history..., current] with the timestep pad mask --> transformer ONCE per image -->
    diffusion head K times from the readout (noise of sample k shared by all B rows:
    common random numbers) --> un-normalise with the chosen dataset's action statistics
    (gripper mask respected) --> f32[B, K, action_horizon, action_dim].

Window 2 (or more): the policy keeps the previous frames; call ``observe(image)`` after
acting on a frame to push it into the history, and ``reset()`` at the start of an episode.
Missing history frames repeat the current frame and are marked padded (Octo's
``HistoryWrapper``). The history is part of the sampler's params, so the probe's perturbed
copies all share the same (unperturbed) past.

Language is encoded once per instruction: ``pure_sampler`` runs the checkpoint's T5 encoder
eagerly on the instruction's tokens (batch 1), caches the output per instruction (for the
current weights) and carries it in the sampler's params as ``language_encoded``
f32[1, L, D]; the jitted sampler feeds it, broadcast over the B rows, to the transformer in
place of the token ids. The R + 1 rows of a probe and every call of an episode therefore
share one T5 pass instead of running it per row and per call; actions equal the
token-id path to float rounding. ``encoder_runs`` counts the T5 passes the policy made.
Since every row carries the same instruction and the same history, the sampler also runs
their tokens through the transformer once for all B rows (``shared_prefix``,
``shared_steps``: no token attends to a later timestep's); only the current frame's image
and readout tokens run per row. A missing history frame is masked in every row, so one
row's copy stands in for all.

Tokenizer: ``tokenizer`` may be a callable ``str -> (input_ids, attention_mask)``, an HF
tokenizer object or folder; otherwise ``<checkpoint>/tokenizer/`` or the config's
``t5-base`` from the local Hugging Face cache (see ``models.octo.text``).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax.models.octo import OctoModel, shared_noise, unnormalize
from byovla_jax.models.octo.normalization import NORMALIZATION_TYPES, action_statistics
from byovla_jax.models.octo.octo_module import OctoModule, encode_language, language_tokenizer
from byovla_jax.models.octo.text import make_text_processor
from byovla_jax.policies.base import JaxPolicy, PureSampler
from byovla_jax.policies.images import (  # noqa: F401 - re-exported
    WARM_CURVE_BLUE,
    WARM_CURVE_RED,
    WARM_CURVE_X,
    apply_lut,
    preprocess_images,
    resize_images,
    warm_filter_lut,
)
from byovla_jax.validate import check_images, check_num_samples


def _check_settings(window, normalization_type: str, max_horizon: int) -> None:
    if isinstance(window, bool) or not isinstance(window, int) or not 1 <= window <= max_horizon:
        raise ValueError(f"window must be an int in [1, {max_horizon}], got {window!r}")
    if normalization_type not in NORMALIZATION_TYPES:
        raise ValueError(
            f"normalization_type must be one of {NORMALIZATION_TYPES}, got {normalization_type!r}"
        )


class OctoPolicy(JaxPolicy):
    """Octo as a policy. See the module docstring for the data flow.

    Built by ``byovla_jax.factory.create_policy`` ("octo": a checkpoint by path or
    ``hf://`` name; "kitchenette"; "octo_random"), which loads the model; the adapter
    itself never reads a checkpoint.

    Args:
      model: a loaded ``OctoModel`` (``models.octo.load_octo`` or ``OctoModel.from_config``).
      tokenizer: callable, HF tokenizer (object or folder) or None (checkpoint/config).
      dataset: name in ``model.dataset_statistics`` used to un-normalise actions.
      window: observation history length (1 = the paper's setting; <= max_horizon).
      use_wrist: feed a blank, padded wrist camera (the models were trained with missing
        wrist images); False drops the wrist tokens altogether (the paper's setting).
      warm_filter: apply the paper's warm tone curve before resizing.
      normalization_type: "normal" (mean/std) or "bounds" (p01/p99).
      resize_method: ``jax.image.resize`` method, or "area" (block means, integer factors).
    """

    deterministic = False

    def __init__(
        self,
        model: OctoModel,
        *,
        tokenizer: Any = None,
        dataset: str = "bridge_dataset",
        window: int = 1,
        use_wrist: bool = False,
        warm_filter: bool = False,
        normalization_type: str = "normal",
        resize_method: str = "lanczos3",
    ):
        if not isinstance(model, OctoModel):
            raise ValueError(
                f"model must be a loaded OctoModel, got {type(model).__name__}: load a "
                "checkpoint with byovla_jax.create_policy('octo', path) (folders and hf://)"
            )
        self.model = model
        _check_settings(window, normalization_type, model.octo_config.max_horizon)
        self.window = window
        self.dataset = dataset
        self.normalization_type = normalization_type
        self.warm_filter = warm_filter
        self.resize_method = resize_method
        self.stats = _check_stats(
            action_statistics(model.dataset_statistics, dataset), normalization_type, dataset
        )
        self._read_example_batch(use_wrist)
        self.text_processor = self._make_text_processor(tokenizer)
        self._lut = warm_filter_lut() if warm_filter else None
        self._fns: dict[int, Any] = {}
        self._tokens: dict[str, dict[str, np.ndarray]] = {}
        # instruction -> (the weights it was encoded with, T5 output f32[1, L, D])
        self._encoded: dict[str, tuple[Any, jax.Array]] = {}
        self.encoder_runs = 0  # T5 encoder passes made by this policy (one per instruction)
        # The sampler's params on the device: (host weights, device weights) and, per
        # instruction, (the history list they were built from, params).
        self._weights: tuple[Any, Any] | None = None
        self._params: dict[str, tuple[list, dict]] = {}
        self.reset()

    def _read_example_batch(self, use_wrist: bool) -> None:
        """Input sizes, the text length and the task template from the model's example batch."""
        ex_obs, ex_task = self.model.example_batch["observation"], self.model.example_batch["task"]
        if "image_primary" not in ex_obs:
            raise ValueError(
                f"the model's example batch has no image_primary (keys {sorted(ex_obs)})"
            )
        self.image_size = tuple(int(s) for s in ex_obs["image_primary"].shape[2:4])
        self.use_wrist = bool(use_wrist)
        if self.use_wrist and "image_wrist" not in ex_obs:
            raise ValueError("use_wrist=True but the model has no image_wrist input")
        self.wrist_size = (
            tuple(int(s) for s in ex_obs["image_wrist"].shape[2:4]) if self.use_wrist else None
        )
        lang = ex_task.get("language_instruction")
        self.text_length = int(lang["input_ids"].shape[-1]) if isinstance(lang, dict) else None
        # Zero goal entries (Octo's create_tasks with texts only): fixed shapes and dtypes.
        self._task_template = {
            k: (tuple(v.shape[1:]), np.dtype(v.dtype))
            for k, v in ex_task.items()
            if k not in ("pad_mask_dict", "language_instruction")
        }

    def _make_text_processor(self, tokenizer: Any):
        """The model's own text processor, or one made from ``tokenizer`` (None: no text)."""
        model = self.model
        if tokenizer is None and model.text_processor is not None:
            return model.text_processor
        if not self.text_length:
            return None
        return make_text_processor(
            tokenizer, checkpoint_dir=model.directory, config=model.config, length=self.text_length
        )

    # ---- episode state -------------------------------------------------------------
    def reset(self) -> None:
        """Clears the frame history (the start of an episode)."""
        self._history: list[np.ndarray] = []  # preprocessed frames, oldest first

    def observe(self, image: Any) -> None:
        """Pushes the frame just acted on into the history (used when ``window > 1``)."""
        check_images(image, name="image", batched=False)
        if self.window == 1:
            return
        frame = np.asarray(self.preprocess(jnp.asarray(image)[None]))[0]
        self._history = (self._history + [frame])[-(self.window - 1) :]

    # ---- pieces --------------------------------------------------------------------
    def preprocess(self, images: jax.Array) -> jax.Array:
        """uint8[B, H, W, 3] -> the model's primary input size (warm filter, then resize)."""
        return preprocess_images(images, self.image_size, self._lut, self.resize_method)

    def tokenize(self, instruction: str) -> dict[str, np.ndarray]:
        """The instruction's tokens {input_ids, attention_mask} int32[1, L], cached ({} for a
        model without language input)."""
        if not isinstance(instruction, str):
            raise ValueError(f"instruction must be a str, got {type(instruction).__name__}")
        if self.text_length is None:
            return {}
        if instruction not in self._tokens:
            if self.text_processor is None:
                raise FileNotFoundError(
                    "no language tokenizer: pass tokenizer=... (see "
                    "byovla_jax.models.octo.text.make_text_processor)"
                )
            out = self.text_processor([instruction])
            self._tokens[instruction] = {
                k: np.asarray(out[k], np.int32) for k in ("input_ids", "attention_mask")
            }
        return self._tokens[instruction]

    def encode_instruction(self, instruction: str) -> jax.Array | None:
        """The T5 encoder's output f32[1, L, D] for ``instruction``, computed once and cached
        (recomputed only when ``model.params`` is replaced). None when the model has no
        single language tokenizer (the sampler then runs the encoder from the token ids)."""
        tokens = self.tokenize(instruction)
        if not tokens or language_tokenizer(self.model.octo_config) is None:
            return None
        hit = self._encoded.get(instruction)
        if hit is None or hit[0] is not self.model.params:
            # Eager even when called while tracing (e.g. model_inputs inside a jit), so the
            # cache never holds a tracer.
            with jax.ensure_compile_time_eval():
                enc = encode_language(self.model.octo_config, self.model.params, tokens)
            if isinstance(enc, jax.core.Tracer):  # traced weights: nothing to cache
                return enc
            self._encoded[instruction] = hit = (self.model.params, enc)
            self.encoder_runs += 1
        return hit[1]

    def _history_params(self):
        h = self.window - 1
        frames = np.zeros((h, *self.image_size, 3), np.uint8)
        valid = np.zeros((h,), bool)
        for i, f in enumerate(self._history[::-1][:h]):  # newest goes last in the window
            frames[h - 1 - i], valid[h - 1 - i] = f, True
        return frames, valid

    # ---- contract ------------------------------------------------------------------
    def pure_sampler(self, instruction: str, num_samples: int) -> PureSampler:
        """The jittable sampler and its params, which live on the device: put there once
        per (weights, instruction, history), so a jitted call moves only its images."""
        k = check_num_samples(num_samples)
        if k not in self._fns:
            self._fns[k] = self._make_fn(k)
        return PureSampler(self._fns[k], self._device_params(instruction), k)

    def _device_params(self, instruction: str) -> dict:
        weights = self.model.params
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(weights)):
            return {"weights": weights, **self._host_params(instruction)}  # traced: no cache
        # Eager even when called while tracing (e.g. model_inputs inside a jit), so the
        # cache never holds a tracer.
        with jax.ensure_compile_time_eval():
            if self._weights is None or self._weights[0] is not weights:
                self._weights = (weights, jax.device_put(weights))  # once per set of weights
                self._params.clear()
            hit = self._params.get(instruction)
            if hit is not None and hit[0] is self._history:
                return hit[1]
            params = {"weights": self._weights[1], **jax.device_put(self._host_params(instruction))}
        self._params[instruction] = (self._history, params)
        return params

    def _host_params(self, instruction: str) -> dict:
        """The sampler's params but its weights, as host arrays (the T5 output as cached)."""
        frames, valid = self._history_params()
        params = {
            "language": self.tokenize(instruction),  # token ids (the release's inputs)
            "stats": {
                n: np.asarray(v, np.float32 if n != "mask" else bool) for n, v in self.stats.items()
            },
            "history": frames,
            "history_valid": valid,
        }
        encoded = self.encode_instruction(instruction)
        if encoded is not None:
            params["language_encoded"] = encoded  # what the sampler feeds the transformer
        return params

    def _spec(self, num_samples: int) -> _SamplerSpec:
        return _SamplerSpec(
            module=self.model.module,
            num_samples=num_samples,
            window=self.window,
            image_size=self.image_size,
            wrist_size=self.wrist_size,
            lut=None if self._lut is None else self._lut.tobytes(),
            resize_method=self.resize_method,
            normalization_type=self.normalization_type,
            embodiment_dim=int(np.asarray(self.stats["mask"]).shape[0]),
            task_template=tuple(sorted((k, s, d.str) for k, (s, d) in self._task_template.items())),
        )

    def _make_fn(self, num_samples: int):
        # Policies with equal settings share one function object, so jit caches hit across
        # policy instances (e.g. one per episode).
        spec = self._spec(num_samples)
        if spec not in _FN_CACHE:
            _FN_CACHE[spec] = _build_sampler(spec)
        return _FN_CACHE[spec]

    def model_inputs(self, images: Any, instruction: str, encoded_language: bool = True):
        """The exact model inputs the sampler builds: ``(observations, tasks,
        timestep_pad_mask)`` for uint8[B, H, W, 3] frames (current history included).

        ``tasks["language_instruction"]`` is the cached T5 output f32[B, L, D], as the sampler
        feeds it; ``encoded_language=False`` gives the token ids ``{input_ids,
        attention_mask}`` int[B, L] instead (the released model's inputs: the encoder then
        runs inside every forward pass; same outputs to float rounding).

        For attention maps / GradCAM on what the policy sees::

            obs, tasks, pad = policy.model_inputs(images, instruction)
            weights, groups = policy.model.attention_weights(obs, tasks, pad, "encoderblock_5")
        """
        check_images(images)
        params = self.pure_sampler(instruction, 1).params
        if not encoded_language:
            params = {k: v for k, v in params.items() if k != "language_encoded"}
        return _model_inputs(self._spec(1), params, jnp.asarray(images))


@dataclasses.dataclass(frozen=True)
class _SamplerSpec:
    module: OctoModule
    num_samples: int
    window: int
    image_size: tuple[int, int]
    wrist_size: tuple[int, int] | None
    lut: bytes | None
    resize_method: str
    normalization_type: str
    embodiment_dim: int
    task_template: tuple


_FN_CACHE: dict[_SamplerSpec, Any] = {}


def _model_inputs(spec: _SamplerSpec, params, images):
    """uint8[B, H, W, 3] frames -> (observations, tasks, timestep_pad_mask) in Octo's layout."""
    if images.ndim != 4 or images.shape[-1] != 3 or images.dtype != jnp.uint8:
        raise ValueError(f"images must be uint8[B, H, W, 3], got {images.dtype}{images.shape}")
    b, w = images.shape[0], spec.window
    lut = None if spec.lut is None else np.frombuffer(spec.lut, np.uint8).reshape(3, 256)
    x = preprocess_images(images, spec.image_size, lut, spec.resize_method)  # [B, S, S, 3]
    valid = params["history_valid"]  # [W-1]
    # Missing history frames repeat the current frame (and are marked padded).
    hist = jnp.where(valid[None, :, None, None, None], params["history"][None], x[:, None])
    obs_img = jnp.concatenate([hist, x[:, None]], axis=1)  # [B, W, S, S, 3]
    pad = jnp.concatenate([jnp.broadcast_to(valid, (b, w - 1)), jnp.ones((b, 1), bool)], 1)
    observations = {
        "image_primary": obs_img,
        "timestep_pad_mask": pad,
        "pad_mask_dict": {"image_primary": jnp.ones((b, w), bool)},
    }
    if spec.wrist_size is not None:
        observations["image_wrist"] = jnp.zeros((b, w, *spec.wrist_size, 3), jnp.uint8)
        observations["pad_mask_dict"]["image_wrist"] = jnp.zeros((b, w), bool)
    tasks = {k: jnp.zeros((b, *s), np.dtype(d)) for k, s, d in spec.task_template}
    tasks["pad_mask_dict"] = {k: jnp.zeros((b,), bool) for k, _, _ in spec.task_template}
    if "language_encoded" in params:  # the T5 output, computed once per instruction
        enc = params["language_encoded"]  # [1, L, D]
        tasks["language_instruction"] = jnp.broadcast_to(enc, (b, *enc.shape[1:]))
        tasks["pad_mask_dict"]["language_instruction"] = jnp.ones((b,), bool)
    elif params["language"]:
        tasks["language_instruction"] = {
            k: jnp.broadcast_to(v, (b, v.shape[-1])) for k, v in params["language"].items()
        }
        tasks["pad_mask_dict"]["language_instruction"] = jnp.ones((b,), bool)
    return observations, tasks, pad


def _build_sampler(spec: _SamplerSpec):
    h = spec.module.config.head
    flat = h.action_dim * h.action_horizon

    def fn(params, key, images):
        # images: uint8[B, H, W, 3] -> actions f32[B, K, H, A]
        observations, tasks, pad = _model_inputs(spec, params, images)
        b = images.shape[0]
        n0, ns = shared_noise(key, spec.num_samples, b, spec.window, flat, h.diffusion_steps)
        a = spec.module.apply(
            {"params": params["weights"]},
            observations,
            tasks,
            pad,
            n0,
            ns,
            spec.embodiment_dim,
            # One instruction and one history for every row: their tokens run once.
            shared_prefix=True,
            shared_steps=spec.window - 1,
            method=OctoModule.sample,
        )  # [K, B, H, A]: transformer once per image, K head samples
        a = unnormalize(a, params["stats"], spec.normalization_type)
        return jnp.swapaxes(a, 0, 1).astype(jnp.float32)

    return fn


def _check_stats(stats: dict, normalization_type: str, dataset: str) -> dict:
    need = ("mean", "std") if normalization_type == "normal" else ("p01", "p99")
    missing = [k for k in need if k not in stats]
    if missing:
        raise ValueError(
            f"action statistics of {dataset!r} lack {missing} needed for "
            f"{normalization_type!r} un-normalisation (have {sorted(stats)})"
        )
    n = np.asarray(stats[need[0]]).shape
    out = {k: np.asarray(stats[k]) for k in need}
    out["mask"] = np.asarray(stats.get("mask", np.ones(n, bool))).astype(bool)
    for k, v in out.items():
        if v.shape != n:
            raise ValueError(
                f"action statistics of {dataset!r}: {k} has shape {v.shape}, expected {n}"
            )
    return out
