"""The trainer's loop: AdamW on Octo's diffusion loss over a ``Demos`` set, resumable.

train             the loop: batches a function of (seed, step), the T5 frozen, the
                  state saved with orbax every few minutes and every milestone
random_shift      the augmentation ``config.random_shift`` turns on: each frame moved by
                  up to that many pixels (edge padding)
milestone_params  the params saved at a step (for screening)
save              ``OctoModel.save`` + ``tokenizer/``: a checkpoint ``load_octo`` reads
"""

from __future__ import annotations

import dataclasses
import json
import operator
import pathlib
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import ml_collections
import numpy as np
import optax
from tqdm.auto import tqdm

from byovla_jax import paths
from byovla_jax.models.octo import OctoModel
from byovla_jax.training.model import Demos, normalize_actions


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


def random_shift(key: jax.Array, images: jax.Array, pad: int) -> jax.Array:
    """uint8[B, H, W, C] frames, each moved by an independent offset of up to ``pad``
    pixels in both axes (the frame padded with its edge pixels, then cropped back)."""
    b, h, w, c = images.shape
    padded = jnp.pad(images, ((0, 0), (pad, pad), (pad, pad), (0, 0)), mode="edge")
    offsets = jax.random.randint(key, (b, 2), 0, 2 * pad + 1)
    crop = lambda im, o: jax.lax.dynamic_slice(im, (o[0], o[1], 0), (h, w, c))  # noqa: E731
    return jax.vmap(crop)(padded, offsets)


def _update_fn(model: OctoModel, tx, lang, shift: int = 0):
    """The jitted training step ``(params, opt_state, key, images, actions, action_mask,
    task_ids) -> (params, opt_state, loss)``: Octo's diffusion loss, the task ids selecting
    rows of ``lang`` (the tokenized instructions). ``shift`` > 0 moves each frame by up to
    that many pixels first (``random_shift``, its key folded from the step's)."""

    def loss_fn(params, key, obs, tasks, act, apm):
        loss, _ = model.diffusion_loss(params, key, obs, tasks, act[:, None], apm)
        return loss

    @jax.jit
    def update(params, opt_state, key, img, act, am, tid):
        b = img.shape[0]
        if shift:
            img = random_shift(jax.random.fold_in(key, 1 << 30), img, shift)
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
    data: Demos,
    config: ml_collections.ConfigDict,
    *,
    instructions: Sequence[str],
    dataset_name: str,
    progress: bool = True,
    workdir=None,
    resume: bool = False,
) -> TrainResult:
    """Behaviour cloning with Octo's diffusion loss; returns the trained params.

    ``data["task"]`` indexes ``instructions`` (the language each frame is conditioned on);
    the actions are normalised with the model's statistics of ``dataset_name``.

    With ``workdir``, the training state (params, optimiser state, step) is saved there
    with orbax every ``checkpoint_every`` steps and every ``checkpoint_minutes`` minutes
    (the last two kept, plus every ``milestone_every``-th step for screening), and the loss
    log is written to ``workdir/train_log.json``. ``resume=True`` continues from the latest
    saved step; batches and diffusion noise depend on (seed, step) only, so a resumed run
    follows the uninterrupted one. ``workdir`` may be relative, ``~`` or a ``Path``.
    """
    stats = model.dataset_statistics[dataset_name]["action"]
    actions = normalize_actions(data["actions"], stats)  # [N, h, A]
    images, amask, task_ids = data["images"], data["action_mask"], data["task"]
    n = len(images)
    if n < config.batch_size:
        raise ValueError(f"only {n} demonstration frames for batch size {config.batch_size}")
    lang = jax.tree.map(jnp.asarray, model.create_tasks(texts=list(instructions)))  # row: task
    tx = _optimizer(model, config)
    state = {"params": jax.tree.map(jnp.asarray, model.params)}
    state["opt_state"] = tx.init(state["params"])
    saver = _Saver(paths.local_path(workdir), config) if workdir is not None else None
    start, log = 0, []
    if resume:
        if saver is None:
            raise ValueError("resume=True needs a workdir holding a saved training state")
        state, start, log = saver.restore(state)
    update = _update_fn(model, tx, lang, config.get("random_shift", 0))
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
