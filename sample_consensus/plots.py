"""Figures: disagreement over the samples (as in the paper) and the sigma_max heatmap."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def disagreement_figure(disagreement: np.ndarray, gain, path: str | Path, title: str = "") -> None:
    """max_ij |x_i(t_k) - x_j(t_k)| against k for every run, log scale (the paper's Figures 1-2)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    k = np.arange(disagreement.shape[1])
    for run in disagreement:
        ax.semilogy(k, run, linewidth=0.6, alpha=0.6)
    ax.set_xlabel("sample k")
    ax.set_ylabel(r"$\max_{ij} |x_i(t_k) - x_j(t_k)|_\infty$")
    ax.set_title(title or f"{len(disagreement)} runs, K = [{gain[0]:.4f}, {gain[1]:.4f}]")
    ax.grid(True, which="both", linewidth=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def heatmap_figure(hs: np.ndarray, lams: np.ndarray, values: np.ndarray, path: str | Path, title: str) -> None:
    """sigma_max(T^-1 S(h, lambda) T) over the region; the contour at 1 would mark a failure."""
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    mesh = ax.pcolormesh(hs, lams, values, shading="auto", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=r"$\bar\sigma(T^{-1} S(h,\lambda) T)$")
    if values.max() >= 1.0:
        ax.contour(hs, lams, values, levels=[1.0], colors="red")
    ax.set_xlabel("sampling interval h [s]")
    ax.set_ylabel(r"Laplacian eigenvalue $\lambda$")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
