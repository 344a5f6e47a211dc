"""GradCAM on Octo's task-image attention: the paper's baseline to the sensitivity probe.

Data flow (paper appendix "GradCAM Calculation"):

    frame uint8[H, W, 3] --(policy resize)--> Octo forward pass with fixed diffusion noise
      A[h, i, j]   attention weights of block ``layer`` between task tokens i and the
                   primary-image tokens j of the last window step              (forward)
      dA[h, i, j]  d target / d A, by ``jax.grad`` through the rest of the transformer
                   and the diffusion head, given the fixed noise               (backward)
      L[j] = 1/H sum_h mean_i(dA[h, i, j]) * mean_i(A[h, i, j])     -> [h_tok * w_tok] = 16 x 16
      upsample L to [H, W] and Gaussian-blur it                      -> score f32[H, W]
      keep pixels with score >= max - 0.25 * (max - min)             -> bool[H, W]
      intersect with the localizer's task-irrelevant regions         -> regions to edit

The map functions below (``token_map``, ``upsample_and_blur``, ``top_quarter_mask``,
``overlap_fractions``) are pure and model-free; the Octo part and the selector follow
at the end of the module.

Importing this module registers the selector "gradcam" in ``byovla.SELECTORS``, so
``Byovla(policy, ..., config=ByovlaConfig(selector="gradcam"))`` runs the baseline with
the same localizer and editors as BYOVLA: the selected regions are edited, the others
kept. The policy must be an ``OctoPolicy``; anything else fails inside the selector and
``Byovla`` then acts on the unedited frame and says why (its documented fallback).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from byovla_jax.byovla import SELECTORS
from byovla_jax.types import Region, RegionResult

UPSAMPLE_METHODS = ("nearest", "linear", "cubic")


# ----------------------------------------------------------------------------- the map


def token_map(
    weights: Float[Array, "heads queries keys"],
    grads: Float[Array, "heads queries keys"],
    *,
    task_axis: int,
) -> Float[Array, " image_tokens"]:
    """Eq. (GradCAM) of the paper: L[j] = 1/H sum_h mean_i(dA[h,i,j]) * mean_i(A[h,i,j]).

    The task-token average is taken separately for the weights and for their gradients,
    then multiplied, exactly as the appendix writes it (not the mean of the products).

    Args:
      weights: attention weights of one layer restricted to task x image tokens.
      grads: d target / d weights, same shape.
      task_axis: which of the last two axes indexes task tokens: 1 when task tokens are
        the queries (rows, ``[H, task, image]``), 2 when they are the keys
        (``[H, image, task]``).

    Returns:
      f32[image_tokens], one score per image token (no ReLU, as in the paper).
    """
    if weights.shape != grads.shape or weights.ndim != 3:
        raise ValueError(
            "weights and grads must both be [heads, queries, keys]; "
            f"got {weights.shape} and {grads.shape}"
        )
    if task_axis not in (1, 2):
        raise ValueError(
            f"task_axis must be 1 (task tokens are queries) or 2 (keys), got {task_axis}"
        )
    a = jnp.mean(weights, axis=task_axis)  # [H, J]
    da = jnp.mean(grads, axis=task_axis)  # [H, J]
    return jnp.mean(da * a, axis=0)  # [J]


def _gaussian_kernel(sigma: float) -> np.ndarray:
    radius = max(1, int(math.ceil(3.0 * sigma)))
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return (k / k.sum()).astype(np.float32)


def gaussian_blur(x: Float[Array, "H W"], sigma: float) -> Float[Array, "H W"]:
    """Separable Gaussian blur of a float map, edges padded by replication.

    ``sigma`` is in pixels and must be a Python float (it fixes the kernel size, so it is
    static under jit); ``sigma <= 0`` returns the map unchanged.
    """
    if sigma <= 0:
        return x
    k = jnp.asarray(_gaussian_kernel(float(sigma)), x.dtype)
    r = (k.shape[0] - 1) // 2
    xp = jnp.pad(x, r, mode="edge")  # [H + 2r, W + 2r]
    # Rows then columns; each 1-D pass is a 'valid' convolution over the padded axis.
    rows = jax.vmap(lambda v: jnp.convolve(v, k, mode="valid"))(xp)  # [H + 2r, W]
    return jax.vmap(lambda v: jnp.convolve(v, k, mode="valid"), in_axes=1, out_axes=1)(rows)


def upsample_and_blur(
    grid: Float[Array, "h w"],
    out_hw: tuple[int, int],
    *,
    sigma_px: float,
    method: str = "linear",
) -> Float[Array, "H W"]:
    """Resizes a token-grid map to the frame size, then Gaussian-blurs it.

    The token grid covers the whole frame (the policy resizes the full frame to its input
    size without cropping), so cell (r, c) maps to the frame block it was computed on.

    Args:
      grid: f32[h, w] scores, row-major token layout (token = row * w + col).
      out_hw: (H, W) of the frame.
      sigma_px: blur standard deviation in frame pixels (0 disables the blur).
      method: ``jax.image.resize`` method, one of ``UPSAMPLE_METHODS``.

    Returns:
      f32[H, W].
    """
    if grid.ndim != 2:
        raise ValueError(f"grid must be a 2-D [h, w] map, got shape {grid.shape}")
    if method not in UPSAMPLE_METHODS:
        raise ValueError(f"unknown upsample method {method!r}; choose one of {UPSAMPLE_METHODS}")
    h, w = (int(s) for s in out_hw)
    if h < 1 or w < 1:
        raise ValueError(f"out_hw must be positive, got {out_hw}")
    up = jax.image.resize(grid.astype(jnp.float32), (h, w), method=method)
    return gaussian_blur(up, sigma_px)


def top_quarter_mask(
    score: Float[Array, "H W"], fraction: float = 0.25
) -> Bool[Array, "H W"]:
    """Pixels whose score lies in the top ``fraction`` of the (max - min) range.

    keep = score >= max - fraction * (max - min). A flat map (max == min) carries no
    information about where the policy looks, so it selects nothing (rather than every
    pixel): the safe outcome is to leave the frame unedited. Jittable.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    lo, hi = jnp.min(score), jnp.max(score)
    cut = hi - fraction * (hi - lo)
    return (score >= cut) & (hi > lo)


def overlap_fractions(keep: np.ndarray, regions: Sequence[Region]) -> np.ndarray:
    """For each region, the fraction of its pixels inside the kept (top-quarter) mask.

    Args:
      keep: bool[H, W] top-quarter mask.
      regions: task-irrelevant regions with masks of the same [H, W].

    Returns:
      f32[R]; 0 for an empty region.
    """
    keep = np.asarray(keep, bool)
    out = np.zeros(len(regions), np.float32)
    for n, r in enumerate(regions):
        if r.mask.shape != keep.shape:
            raise ValueError(
                f"region {r.name!r}: mask shape {r.mask.shape} "
                f"does not match the map's {keep.shape}"
            )
        area = r.area
        out[n] = (np.logical_and(r.mask, keep).sum() / area) if area else 0.0
    return out


@dataclasses.dataclass(frozen=True)
class GradCamMap:
    """One frame's GradCAM result (host arrays), for selection and figures.

    Attributes:
      tokens: f32[h, w] the token-grid map L.
      score: f32[H, W] upsampled and blurred to the frame.
      keep: bool[H, W] top-quarter mask of ``score``.
      target: the scalar whose gradient was taken.
      layer: the transformer block the weights came from.
      direction: "task_to_image" or "image_to_task" (which tokens were the queries).
    """

    tokens: np.ndarray
    score: np.ndarray
    keep: np.ndarray
    target: float
    layer: int
    direction: str


# ----------------------------------------------------------------------------- Octo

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


_BLOCKS = ("octo_transformer", "BlockTransformer_0", "Transformer_0")
_ATTN = ("MultiHeadDotProductAttention_0", "attention_weights")


def _get(tree, path):
    for k in path:
        tree = tree[k]
    return tree


def _set(tree, path, value):
    """A copy of nested dict ``tree`` with ``path`` replaced by ``value`` (others shared)."""
    if not path:
        return value
    out = dict(tree)
    out[path[0]] = _set(tree[path[0]], path[1:], value)
    return out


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
    from byovla_jax.models.octo import OctoModule, unnormalize

    layer_path = (*_BLOCKS, sl.layer, *_ATTN)
    r0, r1 = sl.rows
    c0, c1 = sl.cols
    dims = jnp.asarray(action_dims)
    if frozen_stats is not None:
        kind, stats = _thaw_stats(frozen_stats)
        embodiment_action_dim = int(stats["mask"].shape[0]) if "mask" in stats else None
    else:
        embodiment_action_dim = None

    def zero_perturbations(params, observations, tasks, pad):
        # One zero entry per block: flax's perturb raises if the collection lacks any block.
        shapes = jax.eval_shape(
            lambda: module.init(jax.random.PRNGKey(0), observations, tasks, pad)
        )["perturbations"]
        dtype = jax.tree.leaves(params)[0].dtype
        return jax.tree.map(lambda s: jnp.zeros(s.shape, dtype), shapes)

    def target_and_weights(pert_layer, zeros, params, observations, tasks, pad, n0, ns):
        pert = _set(zeros, layer_path, pert_layer)
        actions, state = module.apply(
            {"params": params, "perturbations": pert},
            observations, tasks, pad, n0, ns, embodiment_action_dim,
            method=OctoModule.sample, mutable=["intermediates"],
        )  # [K, B, T, A] normalised
        if frozen_stats is not None:
            actions = unnormalize(actions, stats, kind)
        target = jnp.mean(jnp.sum(actions[:, 0, action_index, dims], axis=-1))
        weights = _get(state["intermediates"], layer_path)[0]  # [B, H, N, N], before perturb
        return target, weights

    @jax.jit
    def grad_fn(params, observations, tasks, pad, n0, ns):
        zeros = zero_perturbations(params, observations, tasks, pad)
        (target, weights), grads = jax.value_and_grad(target_and_weights, has_aux=True)(
            _get(zeros, layer_path), zeros, params, observations, tasks, pad, n0, ns
        )
        a = weights[0, :, r0:r1, c0:c1]  # [H, rows, cols]
        da = grads[0, :, r0:r1, c0:c1]
        return {"tokens": token_map(a, da, task_axis=sl.task_axis), "target": target,
                "weights": a, "grads": da}

    @jax.jit
    def target_fn(params, perturbation, observations, tasks, pad, n0, ns):
        zeros = zero_perturbations(params, observations, tasks, pad)
        return target_and_weights(perturbation, zeros, params, observations, tasks, pad, n0, ns)[0]

    return grad_fn, target_fn


# ----------------------------------------------------------------------------- OctoPolicy


@functools.partial(jax.jit, static_argnames=("out_hw", "sigma_px", "method", "fraction"))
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
    from byovla_jax.policies.base import check_images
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


def select_regions(
    cam: GradCamMap, regions: Sequence[Region], min_overlap: float = 0.0
) -> list[RegionResult]:
    """GradCAM's decision per region: edit it when more than ``min_overlap`` of its pixels
    lie in the top-quarter mask. Non-finite or flat maps edit nothing (safe fallback).

    ``delta`` stays None (no Eq. 1 value is computed); ``tau`` holds ``min_overlap``; the
    overlap fraction is in ``extra["gradcam_overlap"]``.
    """
    if not np.all(np.isfinite(cam.score)):
        why = "GradCAM map is not finite (non-finite gradients); not edited"
        return [RegionResult(r.name, r.kind, None, min_overlap, False, False, why) for r in regions]
    if not cam.keep.any():
        # Flat map: typically a zero gradient, e.g. every target action clipped at
        # +-max_action inside the sampler, where the clip has derivative 0.
        why = "GradCAM map is flat (zero gradient: no pixel stands out); not edited"
        return [RegionResult(r.name, r.kind, None, min_overlap, False, False, why) for r in regions]
    fractions = overlap_fractions(cam.keep, regions)
    out = []
    for r, f in zip(regions, fractions.tolist(), strict=True):
        hit = f > min_overlap
        why = (f"GradCAM top quarter covers {f:.0%} of the region "
               f"({'>' if hit else '<='} {min_overlap:.0%})")
        extra = {"gradcam_overlap": f, "gradcam_layer": cam.layer,
                 "gradcam_direction": cam.direction}
        out.append(RegionResult(r.name, r.kind, None, min_overlap, hit, False, why, extra))
    return out


def make_gradcam_selector(config: GradCamConfig = GradCamConfig()):
    """A ``Byovla`` selector ``(key, policy, image, regions, instruction, byovla_config)``
    that edits the task-irrelevant regions hit by the GradCAM top-quarter mask."""

    def gradcam_selector(key, policy, image, regions, instruction, byovla_config):
        del byovla_config  # GradCAM's settings come from ``config``
        cam = octo_gradcam(key, policy, image, instruction, config)
        return select_regions(cam, regions, config.min_overlap)

    gradcam_selector.gradcam_config = config
    return gradcam_selector


def register_gradcam_selector(name: str, config: GradCamConfig):
    """Registers a GradCAM selector with non-default settings in ``SELECTORS`` under
    ``name`` (for example another layer) and returns it; ``ByovlaConfig(selector=name)``
    then uses it."""
    return SELECTORS.register(name)(make_gradcam_selector(config))


# "gradcam": the paper's baseline with the defaults above (encoderblock_5 of the released
# 12-block models, the middle block in general; top quarter; any overlap).
register_gradcam_selector("gradcam", GradCamConfig())
