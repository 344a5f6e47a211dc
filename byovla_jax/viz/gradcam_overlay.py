"""GradCAM figure like the paper's appendix figure: the map over the frame, and the mask.

Three panels: the frame with the blurred GradCAM score as a translucent heat map; the
top-quarter mask over a dimmed frame; and, when regions are given, the task-irrelevant
regions (outlined; the ones selected for editing filled) with the mask's outline dashed.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence

import numpy as np

from byovla_jax.types import Region
from byovla_jax.validate import check_images


def plot_gradcam(
    image: np.ndarray,
    score: np.ndarray,
    keep: np.ndarray,
    path: str | pathlib.Path,
    *,
    regions: Sequence[Region] = (),
    selected: Sequence[bool] = (),
    title: str = "",
    alpha: float = 0.5,
    dpi: int = 120,
) -> pathlib.Path:
    """Writes the GradCAM overlay figure to ``path`` (PNG) and returns the path.

    Args:
      image: uint8[H, W, 3] frame the map was computed on.
      score: f32[H, W] upsampled, blurred GradCAM map.
      keep: bool[H, W] top-quarter mask.
      path: output file; parent folders are created.
      regions: optional task-irrelevant regions to draw in a third panel.
      selected: one flag per region (True: GradCAM picked it for editing).
      title: figure title (for example the instruction).
      alpha: heat-map opacity over the frame.
      dpi: output resolution.
    """
    check_images(image, name="image", batched=False)
    score = np.asarray(score, np.float32)
    keep = np.asarray(keep, bool)
    hw = image.shape[:2]
    if score.shape != hw or keep.shape != hw:
        raise ValueError(
            f"score {score.shape} and keep {keep.shape} must match the image's [H, W] = {hw}"
        )
    if selected and len(selected) != len(regions):
        raise ValueError(f"selected has {len(selected)} flags for {len(regions)} regions")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ncols = 3 if regions else 2
    fig, axes = plt.subplots(1, ncols, figsize=(3.6 * ncols, 3.8), squeeze=False)
    axes = axes[0]
    axes[0].imshow(image)
    hm = axes[0].imshow(score, cmap="jet", alpha=alpha)
    fig.colorbar(hm, ax=axes[0], fraction=0.046, pad=0.04)
    axes[0].set_title("GradCAM")

    dim = (image.astype(np.float32) * 0.35).astype(np.uint8)
    shown = np.where(keep[..., None], image, dim)
    axes[1].imshow(shown)
    axes[1].set_title(f"top quarter ({keep.mean():.0%} of pixels)")

    if regions:
        flags = list(selected) if selected else [False] * len(regions)
        _regions_panel(axes[2], dim, keep, regions, flags, plt.get_cmap("tab10"))

    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _regions_panel(ax, dim: np.ndarray, keep: np.ndarray, regions, flags, cmap) -> None:
    """The third panel: every region outlined and named (filled when selected), and the
    mask's outline dashed, over the dimmed frame."""
    ax.imshow(dim)
    for n, (r, sel) in enumerate(zip(regions, flags, strict=True)):
        colour = cmap(n % 10)
        if sel:
            fill = np.zeros((*dim.shape[:2], 4), np.float32)
            fill[r.mask] = (*colour[:3], 0.55)
            ax.imshow(fill)
        if r.mask.any():
            ax.contour(r.mask.astype(np.float32), levels=[0.5], colors=[colour], linewidths=1.2)
            rr, cc = np.nonzero(r.mask)
            label = f"{r.name}{' (edit)' if sel else ''}"
            ax.text(cc.mean(), rr.mean(), label, color="white", fontsize=7, ha="center",
                    bbox=dict(facecolor=colour, alpha=0.7, pad=1, linewidth=0))
    if keep.any() and not keep.all():
        ax.contour(keep.astype(np.float32), levels=[0.5], colors="white",
                   linewidths=1.0, linestyles="dashed")
    ax.set_title("irrelevant regions x mask (dashed)")
