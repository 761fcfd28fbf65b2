"""Figures: disagreement over the samples (as in the paper) and the sigma_max heatmap."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import optional

optional("matplotlib", "plots").use("Agg")
plt = optional("matplotlib.pyplot", "plots")


def disagreement_figure(disagreement: np.ndarray, gain, path: str | Path, title: str = "") -> None:
    """Plot max_ij |x_i(t_k) - x_j(t_k)| against k for every run, log scale (Figures 1-2)."""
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


#: The top of the heatmap's colour scale: sigma_max >= 1 already fails.
SIGMA_SHOWN_MAX = 2.0


def heatmap_figure(
    hs: np.ndarray, lams: np.ndarray, values: np.ndarray, path: str | Path, title: str
) -> None:
    """
    sigma_max(T^-1 S(h, lambda) T) over the region; the contour at 1 would mark a failure.

    Values above SIGMA_SHOWN_MAX share the colour bar's end (they fail by far; up to inf, where
    the closed loop overflowed float64, which no colour scale can span).
    """
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=120)
    clipped = values.max() > SIGMA_SHOWN_MAX
    shown = np.minimum(values, SIGMA_SHOWN_MAX)
    scale = dict(vmin=min(float(shown.min()), 1.0), vmax=SIGMA_SHOWN_MAX) if clipped else {}
    mesh = ax.pcolormesh(hs, lams, shown, shading="auto", cmap="viridis", **scale)
    fig.colorbar(mesh, ax=ax, label=r"$\bar\sigma(T^{-1} S(h,\lambda) T)$",
                 extend="max" if clipped else "neither")
    if shown.max() >= 1.0 and shown.min() < 1.0:
        ax.contour(hs, lams, shown, levels=[1.0], colors="red")
    ax.set_xlabel("sampling interval h [s]")
    ax.set_ylabel(r"Laplacian eigenvalue $\lambda$")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def recorded_run_figure(stamps_ns: np.ndarray, position: np.ndarray, disagreement: np.ndarray,
                        lyapunov: np.ndarray, path: str | Path, title: str) -> None:
    """Disagreement and V against k, and the agents' positions over time (paths in 2-D or 3-D)."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), dpi=110)
    k = np.arange(len(disagreement))
    axes[0].semilogy(k, disagreement)
    axes[0].set_xlabel("sample k")
    axes[0].set_ylabel(r"$\max_{ij} |x_i - x_j|_\infty$")
    axes[1].semilogy(k, lyapunov, color="tab:orange")
    axes[1].set_xlabel("sample k")
    axes[1].set_ylabel(r"$V(x_k)$")
    t = stamps_ns * 1e-9
    if position.shape[2] == 1:
        for agent in range(position.shape[1]):
            axes[2].plot(t, position[:, agent, 0], linewidth=0.8)
        axes[2].set_xlabel("t [s]")
        axes[2].set_ylabel("position [m]")
    else:
        for agent in range(position.shape[1]):
            axes[2].plot(position[:, agent, 0], position[:, agent, 1], linewidth=0.8)
            axes[2].plot(
                position[0, agent, 0], position[0, agent, 1], "o", markersize=3, color="gray"
            )
        axes[2].set_xlabel("x [m]")
        axes[2].set_ylabel("y [m]")
        axes[2].set_aspect("equal", adjustable="datalim")
    for ax in axes:
        ax.grid(True, which="both", linewidth=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def lyapunov_figure(lyapunov: np.ndarray, t: np.ndarray, rate: float, path: str | Path) -> None:
    """V(t_k) / V(0) of every run against t_k, under the certified bound exp(-alpha t)."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for run_t, run_v in zip(t, lyapunov, strict=True):
        ax.semilogy(run_t, run_v / run_v[0], linewidth=0.6, alpha=0.6)
    span = np.linspace(0.0, t.max(), 200)
    ax.semilogy(
        span,
        np.exp(-rate * span),
        "k--",
        linewidth=1.5,
        label=rf"certified bound $e^{{-{rate:.4g} t}}$",
    )
    ax.set_xlabel("t [s]")
    ax.set_ylabel(r"$V(x(t_k)) / V(x(0))$")
    ax.legend()
    ax.grid(True, which="both", linewidth=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def comparison_figure(runs: dict, path: str | Path, title: str) -> None:
    """Median and 10-90 % band of the disagreement against t for each gain, same schedules."""
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    for name, (disagreement, times) in runs.items():
        t = np.median(times, axis=0)
        low, mid, high = np.percentile(disagreement, [10, 50, 90], axis=0)
        ax.semilogy(t, mid, label=name)
        ax.fill_between(t, low, high, alpha=0.25)
    ax.set_xlabel("t [s] (median over runs)")
    ax.set_ylabel(r"$\max_{ij} |x_i - x_j|_\infty$")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, which="both", linewidth=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def delay_rate_figure(panels: dict, path: str | Path) -> None:
    """Certified rate against the delay bound tau_max, a panel per example, a line per gain."""
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4), dpi=120)
    for ax, (title, curves) in zip(np.atleast_1d(axes), panels.items()):
        for label, (taus, rates) in curves.items():
            ax.plot(np.asarray(taus) * 1e3, rates, marker="o", markersize=3, label=label)
        ax.set_xlabel(r"input delay bound $\tau_{max}$ [ms]")
        ax.set_ylabel(r"certified rate $\alpha$ [1/s] (0: not certified)")
        ax.set_title(title)
        ax.grid(True, linewidth=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def robots_figure(measured: dict, ideal, kinds: list[str], path: str | Path) -> None:
    """
    Robot paths in the plane against the ideal simulator's, and the disagreement of both.

    ``measured`` is a robot run's trajectories (run's schema), ``ideal`` simulate's result for
    the same config; ``kinds`` names each robot's kind for the legend.
    """
    position = measured["position"][0]                      # (samples, agents, 2)
    samples = position.shape[0]
    ideal_position = ideal.position[0, :samples]
    t = np.concatenate([[0.0], np.cumsum(measured["h"][0])])[:samples]
    fig, (paths, error) = plt.subplots(1, 2, figsize=(11, 4.5), dpi=120)
    for i in range(position.shape[1]):
        line, = paths.plot(position[:, i, 0], position[:, i, 1], linewidth=1.2,
                           label=f"robot {i} ({kinds[i]})")
        paths.plot(ideal_position[:, i, 0], ideal_position[:, i, 1], "--", linewidth=0.8,
                   color=line.get_color())
        paths.plot(*position[0, i], "o", color=line.get_color(), markersize=4)
    paths.set_xlabel("x [m] (map)")
    paths.set_ylabel("y [m]")
    paths.set_aspect("equal")
    paths.set_title("sampled positions (solid) and the ideal simulator (dashed)")
    paths.legend(fontsize=7)
    error.semilogy(t, measured["disagreement"][0], label="robots: disagreement")
    error.semilogy(t, ideal.disagreement[0, :samples], "--", label="simulator: disagreement")
    error.semilogy(t, np.abs(position - ideal_position).max(axis=(1, 2)),
                   label="max |robot - simulator| position")
    error.set_xlabel("t_k [s]")
    error.set_ylabel("m")
    error.grid(True, which="both", linewidth=0.3)
    error.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
