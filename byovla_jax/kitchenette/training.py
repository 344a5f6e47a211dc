"""The kitchenette's policy: a small Octo trained by behaviour cloning on expert demos.

Data flow:
  ``collect_demos``  vmapped expert rollouts (noisy execution, clean labels: the expert's
                     action at every visited state, so the data shows recoveries) ->
                     frames uint8[N, H, W, 3], action chunks f32[N, T, 7] + pad masks,
                     task ids.
  ``action_stats``   Octo-format dataset statistics (translations normalised, the
                     gripper dimension masked out as in Bridge's statistics).
  ``build_model``    an Octo from ``octo_config`` (primary camera only, window 1, a
                     tiny random frozen T5, a word-level tokenizer built offline).
  ``train``          optax AdamW on Octo's diffusion loss (the T5 stays frozen).
  ``save``           ``OctoModel.save`` + ``tokenizer/``: a checkpoint ``load_octo``
                     reads like any released Octo.

The shipped checkpoint (``SHIPPED_CHECKPOINT``) is reproduced by
``experiments/train_kitchenette_policy.py``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import operator
import pathlib
import time

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
from tqdm.auto import tqdm

from byovla_jax import paths
from byovla_jax.kitchenette import catalogue as cat
from byovla_jax.kitchenette import env, expert, protocol, render, trials
from byovla_jax.kitchenette.policy import DATASET_NAME, SHIPPED_CHECKPOINT, load_model  # noqa: F401 - re-exported
from byovla_jax.models.octo import OctoModel, make_example_batch
from byovla_jax.models.octo.configs import (
    DiffusionHeadConfig,
    ImageTokenizerConfig,
    LanguageTokenizerConfig,
    OctoConfig,
    T5Config,
)
from byovla_jax.rng import named_keys

TEXT_LENGTH = 16
PAD, UNK, EOS = "<pad>", "<unk>", "</s>"


def build_tokenizer():
    """A word-level tokenizer over the task vocabulary (HF ``PreTrainedTokenizerFast``)."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers, processors
    from transformers import PreTrainedTokenizerFast

    words = sorted(
        {w for s in cat.INSTRUCTIONS for w in s.lower().split()}
        | {w for n in cat.OBJECT_NAMES for w in n.split()}
        | {"put", "the", "on", "in", "place", "move", "to", "into", "pick", "up"}
    )
    vocab = {PAD: 0, EOS: 1, UNK: 2}
    for w in words:
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab=vocab, unk_token=UNK))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    tok.post_processor = processors.TemplateProcessing(
        single=f"$A {EOS}", special_tokens=[(EOS, 1)]
    )
    tok.normalizer = normalizers.Lowercase()
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token=PAD,
        unk_token=UNK,
        eos_token=EOS,
        model_max_length=TEXT_LENGTH,
    )


# --------------------------------------------------------------------------------------
# Demonstrations


@functools.partial(jax.jit, static_argnames=("steps", "horizon", "size", "noise_std"))
def _demo_batch(keys, tasks, steps, horizon, size, noise_std):
    """Expert episodes: frames [B, T, H, W, 3], label chunks [B, T, h, 7], masks, success.

    Each episode's scene comes from the protocol's training distribution, drawn from the
    stream "scene" of its root key and reset with the stream "reset" (the shipped
    checkpoint's data; evaluation trials use the root key for both, ``trials.py``).
    """

    def one(key, task):
        k_scene, k_reset = trials.reset_keys(key, "streams")
        (k_noise,) = named_keys(key, "execution_noise")
        state = env.reset(k_reset, protocol.training_scene(k_scene, task))

        def body(s, k):
            label = expert.expert_action(k, s, 0.0)
            noisy = label.at[:3].add(noise_std * jax.random.normal(k, (3,)))
            return env.step(s, noisy), (render.render(s, size), label, env.success(s))

        final, (frames, labels, succ) = jax.lax.scan(body, state, jax.random.split(k_noise, steps))
        # Episode ends a few steps after first success (the rest is idle waiting).
        first = jnp.where(succ.any(), jnp.argmax(succ), steps)
        length = jnp.minimum(first + 3, steps)
        t = jnp.arange(steps)
        idx = jnp.minimum(t[:, None] + jnp.arange(horizon)[None], steps - 1)  # [T, h]
        chunks = labels[idx]  # [T, h, 7]
        chunk_mask = (t[:, None] + jnp.arange(horizon)[None]) < length
        return frames, chunks, chunk_mask, t < length, env.success(final)

    return jax.vmap(one)(keys, tasks)


def collect_demos(config: ml_collections.ConfigDict, batch: int = 32) -> dict:
    """Rolls out ``config.num_episodes`` noisy expert episodes (both tasks, alternating).

    Episode i uses the protocol's training seed ``episode_seed("train", i, config.seed)``,
    so the data is a function of the config alone (a resumed run sees the same data).

    Returns numpy arrays: ``images`` uint8[N, H, W, 3], ``actions`` f32[N, h, 7] (label
    chunks), ``action_mask`` bool[N, h], ``task`` int32[N], plus ``episode_success``.
    """
    out = {k: [] for k in ("images", "actions", "action_mask", "task")}
    succ = []
    n = config.num_episodes
    for start in tqdm(range(0, n, batch), desc="expert demos"):
        b = min(batch, n - start)
        idx = [min(i, n - 1) for i in range(start, start + batch)]  # pad the last batch
        keys = protocol.episode_keys("train", idx, config.seed)
        tasks = (jnp.asarray(idx) % len(cat.TASKS)).astype(jnp.int32)
        frames, chunks, cmask, valid, ok = jax.device_get(
            _demo_batch(
                keys,
                tasks,
                config.episode_steps,
                config.action_horizon,
                config.image_size,
                config.expert_noise,
            )
        )
        for i in range(b):
            v = valid[i]
            out["images"].append(frames[i][v])
            out["actions"].append(chunks[i][v])
            out["action_mask"].append(cmask[i][v])
            out["task"].append(np.full(v.sum(), int(tasks[i]), np.int32))
            succ.append(bool(ok[i]))
    data = {k: np.concatenate(v) for k, v in out.items()}
    data["episode_success"] = np.asarray(succ)
    return data


def cached_demos(config: ml_collections.ConfigDict, workdir=None) -> dict:
    """``collect_demos(config)``, cached as ``workdir/demos.npz`` (they depend on the config
    alone, so a resumed run reuses them); no cache without ``workdir``."""
    keys = ("images", "actions", "action_mask", "task", "episode_success")
    fields = ("seed", "num_episodes", "episode_steps", "expert_noise", "image_size")
    meta = json.dumps({k: config[k] for k in (*fields, "action_horizon")})
    cache = paths.local_path(workdir) / "demos.npz" if workdir is not None else None
    if cache is not None and cache.exists():
        with np.load(cache) as z:
            if str(z["meta"]) == meta:
                return {k: z[k] for k in keys}
    data = collect_demos(config)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        tmp = cache.with_suffix(".tmp.npz")
        np.savez(tmp, meta=meta, **data)
        tmp.replace(cache)
    return data


def action_stats(actions: np.ndarray, mask: np.ndarray) -> dict:
    """Octo-format action statistics over the valid actions [N, h, 7] (mask [N, h])."""
    a = actions[mask].astype(np.float64)  # [M, 7]
    stat_mask = np.array([True] * 6 + [False])
    return {
        "mean": a.mean(0).tolist(),
        "std": a.std(0).tolist(),
        "min": a.min(0).tolist(),
        "max": a.max(0).tolist(),
        "p01": np.quantile(a, 0.01, axis=0).tolist(),
        "p99": np.quantile(a, 0.99, axis=0).tolist(),
        "mask": stat_mask.tolist(),
    }


def normalize_actions(actions, stats):
    """f32 actions [..., 7] in Octo's scale: (a - mean) / std where ``stats["mask"]`` is on."""
    mean, std = np.asarray(stats["mean"], np.float32), np.asarray(stats["std"], np.float32)
    m = np.asarray(stats["mask"])
    return np.where(m, (actions - mean) / (std + 1e-8), actions).astype(np.float32)


# --------------------------------------------------------------------------------------
# Model


def octo_config(config: ml_collections.ConfigDict, vocab_size: int) -> OctoConfig:
    """The policy's ``OctoConfig``: primary camera, window 1, a tiny T5, a diffusion head."""
    t5 = T5Config(
        vocab_size=vocab_size,
        d_model=config.t5_d_model,
        d_kv=16,
        d_ff=2 * config.t5_d_model,
        num_layers=config.t5_layers,
        num_heads=2,
    )
    return OctoConfig(
        observation_tokenizers=(
            ImageTokenizerConfig("primary", ("image_primary",), ("image_primary",)),
        ),
        task_tokenizers=(LanguageTokenizerConfig("language", "kitchenette_t5", t5),),
        readouts=(("action", 1),),
        token_embedding_size=config.token_embedding_size,
        num_layers=config.num_layers,
        mlp_dim=config.mlp_dim,
        num_attention_heads=config.num_attention_heads,
        max_horizon=1,
        repeat_task_tokens=True,
        use_correct_attention=True,
        head=DiffusionHeadConfig(
            action_horizon=config.action_horizon,
            hidden_dim=config.head_hidden_dim,
            num_blocks=config.head_num_blocks,
            diffusion_steps=config.diffusion_steps,
            time_dim=16,
        ),
    )


def build_model(
    key: jax.Array, config: ml_collections.ConfigDict, tokenizer, stats: dict
) -> OctoModel:
    """A freshly initialised Octo of ``octo_config``, carrying ``stats`` and ``tokenizer``."""
    from byovla_jax.models.octo.text import from_hf

    oc = octo_config(config, len(tokenizer))
    eb = make_example_batch(
        oc, image_sizes={"image_primary": config.image_size}, window=1, text_length=TEXT_LENGTH
    )
    return OctoModel.from_config(
        oc,
        eb,
        key,
        dataset_statistics={DATASET_NAME: {"action": stats}},
        text_processor=from_hf(tokenizer, TEXT_LENGTH),
    )


def _frozen(path) -> bool:
    return any("task_tokenizers" in str(getattr(p, "key", p)) for p in path)


@dataclasses.dataclass
class TrainResult:
    """What ``train`` returns: the trained model, its (host) params and the loss log."""

    model: OctoModel
    params: dict
    losses: list[float]  # one per ``log_every`` steps, from step 0 (resumed runs included)
    seconds: float  # wall time of this run (a resumed run counts only its own part)
    log: list[dict]  # {"step", "loss", "elapsed_s"} rows of the whole run


def _optimizer(model: OctoModel, config: ml_collections.ConfigDict):
    schedule = optax.warmup_cosine_decay_schedule(
        0.0,
        config.learning_rate,
        config.warmup_steps,
        max(config.num_steps, config.warmup_steps + 1),
    )
    labels = jax.tree_util.tree_map_with_path(
        lambda p, _: "frozen" if _frozen(p) else "train", model.params
    )
    return optax.multi_transform(
        {
            "train": optax.chain(
                optax.clip_by_global_norm(config.grad_clip),
                optax.adamw(schedule, weight_decay=config.weight_decay),
            ),
            "frozen": optax.set_to_zero(),
        },
        labels,
    )


def batch_indices(seed: int, step: int, n: int, batch_size: int) -> np.ndarray:
    """The demonstration frames of training step ``step``: a function of (seed, step) only,
    so a resumed run draws exactly the batches an uninterrupted one would."""
    return np.random.default_rng([seed, step]).integers(0, n, batch_size)


def _update_fn(model: OctoModel, tx, lang):
    """The jitted training step ``(params, opt_state, key, images, actions, action_mask,
    task_ids) -> (params, opt_state, loss)``: Octo's diffusion loss, the task ids selecting
    rows of ``lang`` (the tokenized instructions)."""

    def loss_fn(params, key, obs, tasks, act, apm):
        loss, _ = model.diffusion_loss(params, key, obs, tasks, act[:, None], apm)
        return loss

    @jax.jit
    def update(params, opt_state, key, img, act, am, tid):
        b = img.shape[0]
        obs = {
            "image_primary": img[:, None],
            "timestep_pad_mask": jnp.ones((b, 1), bool),
            "pad_mask_dict": {"image_primary": jnp.ones((b, 1), bool)},
        }
        apm = jnp.broadcast_to(am[:, None, :, None], (b, 1, *act.shape[1:]))
        tasks = jax.tree.map(operator.itemgetter(tid), lang)
        loss, grads = jax.value_and_grad(loss_fn)(params, key, obs, tasks, act, apm)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), opt_state, loss

    return update


class _Saver:
    """The training state and loss log in ``workdir`` (orbax), and when they are due."""

    def __init__(self, workdir, config: ml_collections.ConfigDict):
        import orbax.checkpoint as ocp

        self.config = config
        options = ocp.CheckpointManagerOptions(
            max_to_keep=2, keep_period=config.milestone_every, create=True
        )
        self.manager = ocp.CheckpointManager(workdir / "state", options=options)
        self.workdir = workdir
        self.log_path = workdir / "train_log.json"
        self.last = time.time()

    def restore(self, state: dict) -> tuple[dict, int, list[dict]]:
        """(state, step, log rows before it) of the latest saved step."""
        import orbax.checkpoint as ocp

        latest = self.manager.latest_step()
        if latest is None:
            raise FileNotFoundError(f"no saved training state under {self.workdir}/state to resume")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, state)
        state = self.manager.restore(latest, args=ocp.args.StandardRestore(abstract))
        log = []
        if self.log_path.exists():
            log = [r for r in json.loads(self.log_path.read_text()) if r["step"] < latest]
        return state, latest, log

    def due(self, done: int) -> bool:
        """Every ``checkpoint_every`` and ``milestone_every`` steps, every
        ``checkpoint_minutes`` minutes, and at the last step."""
        c = self.config
        return (
            done % c.checkpoint_every == 0
            or done % c.milestone_every == 0
            or time.time() - self.last > 60 * c.checkpoint_minutes
            or done == c.num_steps
        )

    def save(self, step: int, state: dict, log: list[dict]) -> None:
        import orbax.checkpoint as ocp

        self.manager.save(step, args=ocp.args.StandardSave(state), force=True)
        self.manager.wait_until_finished()
        self.log_path.write_text(json.dumps(log))
        self.last = time.time()


def train(
    key: jax.Array,
    model: OctoModel,
    data: dict,
    config: ml_collections.ConfigDict,
    progress: bool = True,
    workdir=None,
    resume: bool = False,
) -> TrainResult:
    """Behaviour cloning with Octo's diffusion loss; returns the trained params.

    With ``workdir``, the training state (params, optimiser state, step) is saved there
    with orbax every ``checkpoint_every`` steps and every ``checkpoint_minutes`` minutes
    (the last two kept, plus every ``milestone_every``-th step for screening), and the loss
    log is written to ``workdir/train_log.json``. ``resume=True`` continues from the latest
    saved step; batches and diffusion noise depend on (seed, step) only, so a resumed run
    follows the uninterrupted one. ``workdir`` may be relative, ``~`` or a ``Path``.
    """
    stats = model.dataset_statistics[DATASET_NAME]["action"]
    actions = normalize_actions(data["actions"], stats)  # [N, h, 7]
    images, amask, task_ids = data["images"], data["action_mask"], data["task"]
    n = len(images)
    if n < config.batch_size:
        raise ValueError(f"only {n} demonstration frames for batch size {config.batch_size}")
    lang = jax.tree.map(jnp.asarray, model.create_tasks(texts=list(cat.INSTRUCTIONS)))  # row: task
    tx = _optimizer(model, config)
    state = {"params": jax.tree.map(jnp.asarray, model.params)}
    state["opt_state"] = tx.init(state["params"])
    saver = _Saver(paths.local_path(workdir), config) if workdir is not None else None
    start, log = 0, []
    if resume:
        if saver is None:
            raise ValueError("resume=True needs a workdir holding a saved training state")
        state, start, log = saver.restore(state)
    update = _update_fn(model, tx, lang)
    t0 = time.time()
    elapsed0 = log[-1]["elapsed_s"] if log else 0.0
    steps = range(start, config.num_steps)
    bar = tqdm(steps, desc="train", disable=not progress, initial=start, total=config.num_steps)
    for i in bar:
        idx = batch_indices(config.seed, i, n, config.batch_size)
        params, opt_state, loss = update(
            state["params"],
            state["opt_state"],
            jax.random.fold_in(key, i),
            images[idx],
            actions[idx],
            amask[idx],
            task_ids[idx],
        )
        state = {"params": params, "opt_state": opt_state}
        if i % config.log_every == 0 or i == config.num_steps - 1:
            log.append({"step": i, "loss": float(loss), "elapsed_s": elapsed0 + time.time() - t0})
            bar.set_postfix(loss=f"{log[-1]['loss']:.4f}")
        if saver is not None and saver.due(i + 1):
            saver.save(i + 1, state, log)
    model.params = jax.device_get(state["params"])
    return TrainResult(model, model.params, [r["loss"] for r in log], time.time() - t0, log)


def milestone_params(workdir, model: OctoModel, step: int) -> dict:
    """The params saved at ``step`` of a training run in ``workdir`` (for screening)."""
    import orbax.checkpoint as ocp

    state = paths.checked_folder(workdir, "training workdir") / "state"
    manager = ocp.CheckpointManager(state)
    if step not in manager.all_steps():
        raise paths.MissingPathError(
            f"no training state at step {step} under {state}; saved: {manager.all_steps()}; "
            "pick one of them as step="
        )
    restored = manager.restore(step, args=ocp.args.StandardRestore(None))
    return jax.device_get(restored["params"])


def save(model: OctoModel, directory, tokenizer) -> pathlib.Path:
    """Writes the checkpoint (Octo layout + ``tokenizer/``) that ``load_octo`` reads."""
    return model.save(directory, step=0, tokenizer=tokenizer)
