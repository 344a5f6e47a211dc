"""GradCAM of an ``OctoPolicy``: the attention slice, the target and one jitted grad.

Octo's own plumbing does the model side: the policy's ``model_inputs`` (resize, history,
language), ``OctoModel.token_layout`` (where each token group sits), the sown attention
weights and their zero ``perturbations`` (``models.octo.attention``) and the policy's
``shared_noise`` draws; this module picks the task x image block and takes the gradient.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from byovla_jax import xla
from byovla_jax.gradcam.maps import (
    UPSAMPLE_METHODS,
    GradCamMap,
    token_map,
    top_quarter_mask,
    upsample_and_blur,
)
from byovla_jax.models.octo import attention
from byovla_jax.validate import check_images

DIRECTIONS = ("auto", "task_to_image", "image_to_task")


@dataclasses.dataclass(frozen=True)
class GradCamConfig:
    """Settings of the GradCAM baseline.

    The scalar whose gradient is taken is the action the policy would output:
    target = mean over ``num_samples`` fixed diffusion-noise draws of
    sum_{d in action_dims} a[action_index, d], un-normalised with the policy's statistics
    (by default the x + y + z translation of the first action of the chunk), through the
    whole DDPM loop of the head given that noise.

    Attributes:
      layer: transformer block whose attention is used, or None for the paper's choice
        scaled to the model's depth: block ceil(L / 2) - 1 of L blocks, which is
        ``encoderblock_5`` of the 12-block released Octo models (this project reads the
        paper's "layer 6" 1-based: the 6th block) and block 0 of a 2-block model. The last
        block is refused: after it only the readout token reaches the action head, so the
        gradient on every task and image row there is exactly zero.
      direction: which attention entries link task tokens i and image tokens j.
        "task_to_image": queries = the repeated language tokens ``obs_task_language`` of the
        last window step, keys = that step's ``obs_primary`` tokens (v1.5; the prefix
        ``task_language`` tokens never attend to images, so their rows are exactly 0).
        "image_to_task": queries = the last step's ``obs_primary`` tokens, keys = the prefix
        ``task_language`` tokens (the only non-zero task-image entries in v1.0).
        "auto": "task_to_image" when the model repeats task tokens, else "image_to_task".
        In both, all language positions count as task tokens, T5 padding included: Octo
        keeps padded positions as tokens (its language mask is per instruction).
      image_group: the image token group (``obs_primary``).
      action_index: which action of the chunk enters the target (0 = the first).
      action_dims: which action dimensions are summed (x, y, z translation by default).
      num_samples: diffusion noise draws; the target is averaged over them (1 = one draw).
      sigma_cells: Gaussian blur std in token cells (a cell is image_size / grid pixels of
        the frame); 0.5 blurs by half a cell.
      upsample: ``jax.image.resize`` method for the token grid.
      fraction: the kept top part of the (max - min) range (0.25 = top quarter).
      min_overlap: a region is edited when more than this fraction of its pixels lies in
        the kept mask (0 = any pixel).
    """

    layer: int | None = None
    direction: str = "auto"
    image_group: str = "obs_primary"
    action_index: int = 0
    action_dims: tuple[int, ...] = (0, 1, 2)
    num_samples: int = 1
    sigma_cells: float = 0.5
    upsample: str = "linear"
    fraction: float = 0.25
    min_overlap: float = 0.0

    def __post_init__(self):
        if self.layer is not None and (
            isinstance(self.layer, bool) or not isinstance(self.layer, int) or self.layer < 0
        ):
            raise ValueError(f"layer must be None or a block index >= 0, got {self.layer!r}")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if not self.action_dims:
            raise ValueError("action_dims must name at least one action dimension")
        if self.num_samples < 1:
            raise ValueError(f"num_samples must be >= 1, got {self.num_samples}")
        if self.sigma_cells < 0:
            raise ValueError(f"sigma_cells must be >= 0, got {self.sigma_cells}")
        if self.upsample not in UPSAMPLE_METHODS:
            raise ValueError(f"upsample must be one of {UPSAMPLE_METHODS}, got {self.upsample!r}")
        if not 0.0 < self.fraction <= 1.0:
            raise ValueError(f"fraction must be in (0, 1], got {self.fraction}")
        if not 0.0 <= self.min_overlap < 1.0:
            raise ValueError(f"min_overlap must be in [0, 1), got {self.min_overlap}")

    def block(self, num_layers: int) -> int:
        """The block index used on a model with ``num_layers`` blocks (see ``layer``)."""
        layer = math.ceil(num_layers / 2) - 1 if self.layer is None else self.layer
        if layer >= num_layers:
            raise ValueError(
                f"GradCAM layer {layer} does not exist: the model has {num_layers} blocks "
                f"(encoderblock_0 .. encoderblock_{num_layers - 1})"
            )
        if layer == num_layers - 1:
            raise ValueError(
                f"GradCAM layer {layer} is the last block: there only the readout token reaches "
                "the action head, so the map is identically zero; choose an earlier block"
            )
        return layer


@dataclasses.dataclass(frozen=True)
class AttentionSlice:
    """Where the task x image attention entries sit in one block's [B, H, N, N] weights.

    Attributes:
      layer: block name (``encoderblock_<k>``).
      rows: [start, end) of the query tokens; cols: [start, end) of the key tokens.
      task_axis: 1 when the task tokens are the rows (queries), 2 when they are the columns.
      direction: "task_to_image" or "image_to_task".
      grid: (h, w) token grid of the image group (token = row * w + col).
    """

    layer: str
    rows: tuple[int, int]
    cols: tuple[int, int]
    task_axis: int
    direction: str
    grid: tuple[int, int]


def attention_slice(
    layout: dict[str, list[tuple[int, int]]],
    image_hw: tuple[int, int],
    num_layers: int,
    config: GradCamConfig,
) -> AttentionSlice:
    """Picks the task x image block of the attention matrix from the token layout.

    Args:
      layout: {group name: [(start, end), ...]} as ``OctoModel.token_layout`` returns it
        (one range for prefix groups, one per window step for timestep groups).
      image_hw: (H, W) of the model's input image for ``config.image_group``.
      num_layers: number of transformer blocks (to check ``config.layer``).
      config: the GradCAM settings.
    """
    layer = config.block(num_layers)
    if config.image_group not in layout:
        raise ValueError(
            f"the model has no image group {config.image_group!r} (groups: {sorted(layout)})"
        )
    image = layout[config.image_group][-1]  # the last window step: the frame being acted on
    direction = config.direction
    if direction == "auto":
        direction = "task_to_image" if "obs_task_language" in layout else "image_to_task"
    if direction == "task_to_image":
        if "obs_task_language" not in layout:
            raise ValueError(
                "direction 'task_to_image' needs repeated task tokens (obs_task_language, "
                "Octo v1.5); this model has none: use 'image_to_task' or 'auto'"
            )
        rows, cols, task_axis = layout["obs_task_language"][-1], image, 1
    else:
        if "task_language" not in layout:
            raise ValueError(f"the model has no language task tokens (groups: {sorted(layout)})")
        rows, cols, task_axis = image, layout["task_language"][0], 2
    n = image[1] - image[0]
    h, w = image_hw
    cell = math.sqrt(h * w / n)
    grid = (int(round(h / cell)), int(round(w / cell)))
    if grid[0] * grid[1] != n:
        raise ValueError(f"{n} image tokens do not form a grid over a {h}x{w} image")
    return AttentionSlice(
        f"encoderblock_{layer}", tuple(rows), tuple(cols), task_axis, direction, grid
    )


def freeze_stats(stats: dict | None, normalization_type: str = "normal"):
    """Action statistics as a hashable key for ``octo_target_fns`` (None: normalised units)."""
    if stats is None:
        return None
    items = tuple(
        (k, tuple(np.asarray(v).reshape(-1).tolist())) for k, v in sorted(stats.items())
    )
    return normalization_type, items


def _thaw_stats(frozen):
    kind, items = frozen
    stats = {k: np.asarray(v, bool if k == "mask" else np.float32) for k, v in items}
    return kind, stats


@functools.lru_cache(maxsize=32)
def octo_target_fns(
    module,
    sl: AttentionSlice,
    action_index: int,
    action_dims: tuple[int, ...],
    frozen_stats=None,
):
    """Builds the jitted GradCAM computation for one Octo module and slice (cached).

    The scalar target is
        target = mean_k sum_{d in action_dims} action_k[action_index, d]
    of the batch-1 action chunk sampled with the given (fixed) diffusion noise, in the
    policy's output units (un-normalised with the statistics ``frozen_stats``, see
    ``freeze_stats``; None keeps normalised units). It is differentiable end to end: the
    transformer, the readout embedding and all DDPM steps of the head (the noise is an
    input, not drawn inside; the clip to +-max_action has derivative 0 where it binds).

    Args:
      module: the ``OctoModule``.
      sl: where the task x image entries sit (``attention_slice``).
      action_index, action_dims: which action and dimensions enter the target.
      frozen_stats: ``freeze_stats(stats, normalization_type)`` or None.

    Returns:
      (grad_fn, target_fn):
      ``grad_fn(params, observations, tasks, pad, noise_init, noise_steps)`` -> dict with
      ``tokens`` f32[J] (the GradCAM scores L), ``target`` f32[], ``weights`` and ``grads``
      (the [H, rows, cols] slices of A and dA for batch row 0);
      ``target_fn(params, perturbation, observations, tasks, pad, noise_init, noise_steps)``
      -> f32[] the target with an additive ``perturbation`` f32[B, H, N, N] on the block's
      attention weights (for finite differences).
    """
    layer_path = attention.layer_path(sl.layer)
    r0, r1 = sl.rows
    c0, c1 = sl.cols
    target_and_weights = _target_and_weights(module, sl, action_index, action_dims, frozen_stats)

    @xla.jit
    def grad_fn(params, observations, tasks, pad, n0, ns):
        zeros = attention.zero_perturbations(module, observations, tasks, pad)
        (target, weights), grads = jax.value_and_grad(target_and_weights, has_aux=True)(
            attention.get(zeros, layer_path), zeros, params, observations, tasks, pad, n0, ns
        )
        a = weights[0, :, r0:r1, c0:c1]  # [H, rows, cols]
        da = grads[0, :, r0:r1, c0:c1]
        return {"tokens": token_map(a, da, task_axis=sl.task_axis), "target": target,
                "weights": a, "grads": da}

    @xla.jit
    def target_fn(params, perturbation, observations, tasks, pad, n0, ns):
        zeros = attention.zero_perturbations(module, observations, tasks, pad)
        return target_and_weights(perturbation, zeros, params, observations, tasks, pad, n0, ns)[0]

    return grad_fn, target_fn


def _target_and_weights(module, sl: AttentionSlice, action_index, action_dims, frozen_stats):
    """``(pert_layer, zeros, params, observations, tasks, pad, n0, ns) -> (target, weights)``:
    the GradCAM target (``octo_target_fns``) with ``pert_layer`` added to the attention
    weights of ``sl.layer`` (``zeros`` elsewhere), and that block's weights f32[B, H, N, N]."""
    from byovla_jax.models.octo import OctoModule, unnormalize

    layer_path = attention.layer_path(sl.layer)
    dims = jnp.asarray(action_dims)
    if frozen_stats is not None:
        kind, stats = _thaw_stats(frozen_stats)
        embodiment_action_dim = int(stats["mask"].shape[0]) if "mask" in stats else None
    else:
        embodiment_action_dim = None

    def target_and_weights(pert_layer, zeros, params, observations, tasks, pad, n0, ns):
        pert = attention.put(zeros, layer_path, pert_layer)
        actions, state = module.apply(
            {"params": params, "perturbations": pert},
            observations, tasks, pad, n0, ns, embodiment_action_dim,
            method=OctoModule.sample, mutable=["intermediates"],
        )  # [K, B, T, A] normalised
        if frozen_stats is not None:
            actions = unnormalize(actions, stats, kind)
        target = jnp.mean(jnp.sum(actions[:, 0, action_index, dims], axis=-1))
        weights = attention.layer_weights(state["intermediates"], sl.layer)  # [B, H, N, N]
        return target, weights

    return target_and_weights


@functools.partial(xla.jit, static_argnames=("out_hw", "sigma_px", "method", "fraction"))
def _frame_map(grid, *, out_hw, sigma_px, method, fraction):
    score = upsample_and_blur(grid, out_hw, sigma_px=sigma_px, method=method)
    return score, top_quarter_mask(score, fraction)


def octo_gradcam(
    key: jax.Array,
    policy,
    image: np.ndarray,
    instruction: str,
    config: GradCamConfig = GradCamConfig(),
) -> GradCamMap:
    """GradCAM of an ``OctoPolicy`` on one frame (one forward + one backward pass, jitted).

    Args:
      key: draws the fixed diffusion noise (``shared_noise``, as the policy's sampler does,
        so with the same key the target is the policy's own first action).
      policy: an ``OctoPolicy``.
      image: uint8[H, W, 3] camera frame.
      instruction: language instruction.
      config: ``GradCamConfig``.

    Returns:
      ``GradCamMap`` with the token map, the frame-sized score and its top-quarter mask.
    """
    from byovla_jax.models.octo import shared_noise
    from byovla_jax.policies.octo import OctoPolicy

    if not isinstance(policy, OctoPolicy):
        raise ValueError(
            "GradCAM reads Octo's attention weights and needs an OctoPolicy, "
            f"got {type(policy).__name__}"
        )
    check_images(image, name="image", batched=False)
    model = policy.model
    oc = model.octo_config
    h = oc.head
    if max(config.action_dims) >= h.action_dim or config.action_index >= h.action_horizon:
        raise ValueError(
            f"action_dims {config.action_dims} / action_index {config.action_index} do not fit "
            f"the model's chunk [{h.action_horizon}, {h.action_dim}]"
        )
    # The sampler's own inputs (resize, history, blank goals, language): the target below
    # is the action the policy would take on this frame.
    observations, tasks, pad = policy.model_inputs(np.asarray(image)[None], instruction)
    layout = model.token_layout(observations, tasks, pad)
    size = tuple(observations["image_primary"].shape[2:4])  # [1, W, S, S, 3]
    sl = attention_slice(layout, size, oc.num_layers, config)
    n0, ns = shared_noise(key, config.num_samples, 1, policy.window,
                          h.action_dim * h.action_horizon, h.diffusion_steps)
    grad_fn, _ = octo_target_fns(
        model.module, sl, config.action_index, tuple(config.action_dims),
        freeze_stats(policy.stats, policy.normalization_type),
    )
    out = grad_fn(model.params, observations, tasks, pad, n0, ns)
    grid = out["tokens"].reshape(sl.grid)  # row-major tokens -> [h, w]
    hw = tuple(int(s) for s in image.shape[:2])
    cell = 0.5 * (hw[0] / sl.grid[0] + hw[1] / sl.grid[1])  # frame pixels per token cell
    score, keep = _frame_map(grid, out_hw=hw, sigma_px=float(config.sigma_cells * cell),
                             method=config.upsample, fraction=float(config.fraction))
    return GradCamMap(
        tokens=np.asarray(grid), score=np.asarray(score), keep=np.asarray(keep),
        target=float(out["target"]), layer=int(sl.layer.rsplit("_", 1)[1]),
        direction=sl.direction,
    )
