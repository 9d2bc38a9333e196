"""Figures: eigenvalues in the complex plane, learning curves against steps and against training time."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def eigenvalue_figure(eigenvalues: dict[str, np.ndarray], title: str = ""):
    """Discrete eigenvalues of each model in the complex plane, with the unit circle.

    :param eigenvalues: each model's complex eigenvalues, by label.
    :param title: the figure's title.
    """
    fig, ax = plt.subplots(figsize=(5, 5))
    angle = np.linspace(0, 2 * np.pi, 256)
    ax.plot(np.cos(angle), np.sin(angle), color="grey", lw=0.8, ls="--", label="unit circle")
    for name, values in eigenvalues.items():
        values = np.asarray(values)
        if values.dtype.kind != "c":
            values = values.astype(np.complex128)
        # The spectral model keeps one eigenvalue per complex mode; show its conjugate too (real system).
        points = np.concatenate([values, values.conj()]) if np.all(values.imag >= 0) and np.any(values.imag > 0) else values
        ax.scatter(points.real, points.imag, s=10, alpha=0.7, label=name)
    ax.axhline(0, color="black", lw=0.5)
    ax.axvline(0, color="black", lw=0.5)
    ax.set_xlabel("Re")
    ax.set_ylabel("Im")
    ax.set_aspect("equal")
    ax.set_title(title or "Koopman eigenvalues")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig


#: Line styles, each over the ten tab10 colours in turn: 30 curves before a (colour, style) pair repeats.
LINE_STYLES = ("-", "--", "-.")


def _draw_curves(ax, curves: dict[str, tuple[np.ndarray, np.ndarray]], bands: dict | None) -> None:
    """Draw each run's mean over seeds (hollow markers where not every seed reached it), its seeds as thin lines and
    its band, as ``curves_figure`` describes."""
    colours = plt.get_cmap("tab10").colors
    for index, (name, (x, y)) in enumerate(curves.items()):
        y = np.atleast_2d(np.asarray(y, dtype=float))
        reached = (~np.isnan(y)).sum(axis=0)
        kept = reached > 0
        x, y, reached = np.asarray(x)[kept], y[:, kept], reached[kept]
        seeds = f"{y.shape[0]} seed{'s' if y.shape[0] > 1 else ''}"
        if reached.min() < y.shape[0]:
            seeds += f", {reached[-1]} to {x[-1]:g}"
        mean, style = np.nanmean(y, axis=0), dict(color=colours[index % len(colours)], marker="o", ms=3,
                                                   ls=LINE_STYLES[index // len(colours) % len(LINE_STYLES)])
        ax.plot(x, mean, label=f"{name} ({seeds})", **style)
        partial = reached < y.shape[0]
        if partial.any():
            ax.plot(x[partial], mean[partial], markerfacecolor="white", **{**style, "ls": "none"})
        if y.shape[0] > 1:
            for seed_curve in y:
                ax.plot(x, seed_curve, color=style["color"], lw=0.6, alpha=0.35, label="_seed")
        if bands and name in bands:
            low, high = (np.asarray(edge, dtype=float)[kept] for edge in bands[name])
            ax.fill_between(x, low, high, where=~np.isnan(low), color=style["color"], alpha=0.15, lw=0)


def curves_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], xlabel: str, ylabel: str, title: str,
                  reference: dict[str, float] | None = None, bands: dict[str, tuple[np.ndarray, np.ndarray]] | None = None):
    """The mean over seeds of several runs, each seed as a thin line beside it and, where given, a band around the
    mean (a confidence interval the caller computes): ``{name: (x (T,), y (seeds, T))}``.

    ``y`` is NaN where a seed has no value (a run still going): the mean at each x is over the seeds that reached
    it, drawn with hollow markers where that is not every seed, and the label says how many seeds reach the end.

    :param curves: each run's ``(x (T,), y (seeds, T))``, by name; NaN where a seed has no evaluation.
    :param xlabel: the x axis's label.
    :param ylabel: the y axis's label.
    :param title: the figure's title.
    :param reference: horizontal reference lines, value by label.
    :param bands: each run's band ``(low (T,), high (T,))`` on the same x, by name; NaN where it has none.
    """
    fig, ax = plt.subplots(figsize=(9, 4.8))
    _draw_curves(ax, curves, bands)
    names_at: dict[float, list[str]] = {}
    for name, value in (reference or {}).items():
        names_at.setdefault(value, []).append(name)
    for value in names_at:
        ax.axhline(value, ls=":", lw=1, color="grey")
    if names_at:  # labelled right of the axes, pushed apart where references lie close (797, 812, 864)
        values = sorted(names_at)
        low, high = ax.get_ylim()
        low, high = min(low, values[0]), max(high, values[-1])
        ax.set_ylim(low, high)
        positions = reference_label_positions(values, gap=0.045 * (high - low))
        for value, position in zip(values, positions):
            ax.annotate(", ".join(names_at[value]), xy=(1.0, value), xycoords=("axes fraction", "data"),
                        xytext=(1.02, position), textcoords=("axes fraction", "data"), fontsize=7, color="dimgrey",
                        va="center", arrowprops=dict(arrowstyle="-", color="lightgrey", lw=0.8))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=3, frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def panels_figure(panels: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]], xlabel: str, ylabel: str, title: str,
                  bands: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] | None = None, columns: int = 3):
    """Small multiples: one panel per title, each with its own few runs drawn as in ``curves_figure`` (the first run of
    every panel in the same colour, so that a baseline repeated in each reads alike).

    :param panels: each panel's runs ``{name: (x (T,), y (seeds, T))}``, by the panel's title.
    :param xlabel: the x axes' label.
    :param ylabel: the y axes' label.
    :param title: the figure's title.
    :param bands: each panel's bands ``{name: (low (T,), high (T,))}``, by the panel's title.
    :param columns: panels per row.
    """
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(4.2 * columns, 3.2 * rows), sharex=True, sharey=True, squeeze=False)
    for ax, (panel_title, curves) in zip(axes.flat, panels.items()):
        _draw_curves(ax, curves, (bands or {}).get(panel_title))
        ax.set_title(panel_title, fontsize=8)
        ax.legend(fontsize=6, loc="upper left", frameon=False)
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel(xlabel)
    for ax in axes[:, 0]:
        ax.set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def wall_clock_figure(runs: dict[str, list[tuple[list[float], list[float]]]], title: str):
    """Evaluation return against hours of training: each seed a thin line, each arm's mean over seeds at each
    evaluation (at the seeds' mean time) a thick one.

    :param runs: each arm's seeds as ``(hours (T,), returns (T,))``, by name.
    :param title: the figure's title.
    """
    fig, ax = plt.subplots(figsize=(9, 4.8))
    colours = plt.get_cmap("tab10").colors
    for index, (name, seeds) in enumerate(runs.items()):
        colour = colours[index % len(colours)]
        for hours, returns in seeds:
            ax.plot(hours, returns, color=colour, lw=0.6, alpha=0.35)
        length = min(len(hours) for hours, _ in seeds)
        mean_hours = np.mean([hours[:length] for hours, _ in seeds], axis=0)
        mean_returns = np.mean([returns[:length] for _, returns in seeds], axis=0)
        ax.plot(mean_hours, mean_returns, color=colour, marker="o", ms=3,
                label=f"{name} ({len(seeds)} seed{'s' if len(seeds) > 1 else ''})")
    ax.set_xlabel("hours of training (evaluation included)")
    ax.set_ylabel("evaluation return (10 episodes)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper left", frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def robustness_figure(results: dict[str, dict[str, np.ndarray]], axes_info: dict[str, tuple[str, list[str]]], title: str):
    """A panel per perturbation: each variant's mean over models of a score at every level, with the models' min-max
    as error bars where there are several, and a line at 1.

    :param results: each perturbation's ``{variant: scores (models, levels)}``, by the perturbation's name.
    :param axes_info: each perturbation's ``(x label, tick labels)``.
    :param title: the figure's title.
    """
    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.8), sharey=True, squeeze=False)
    for ax, (kind, by_variant) in zip(axes[0], results.items()):
        xlabel, ticks = axes_info[kind]
        for variant, scores in by_variant.items():
            mean = scores.mean(axis=0)
            spread = np.stack([mean - scores.min(axis=0), scores.max(axis=0) - mean]) if len(scores) > 1 else None
            ax.errorbar(range(len(ticks)), mean, yerr=spread, marker="o", capsize=3,
                        label=f"{variant} ({len(scores)} model{'s' if len(scores) > 1 else ''})")
        ax.axhline(1.0, color="grey", lw=0.8, ls=":")
        ax.set_xticks(range(len(ticks)), ticks, fontsize=7)
        ax.set_xlabel(xlabel, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("return / unperturbed return")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def reference_label_positions(values: list[float], gap: float) -> list[float]:
    """Heights for the labels of sorted reference ``values``, at least ``gap`` apart: a run of values closer than
    ``gap`` is spread upwards at that spacing, then centred on the values it labels; values further apart keep
    their own height.

    :param values: the sorted values of the reference lines.
    :param gap: the least distance between two labels, in the axis's units.
    """
    clusters: list[list[float]] = []
    for value in values:
        if clusters and value - clusters[-1][-1] < gap:
            clusters[-1].append(value)
        else:
            clusters.append([value])
    positions: list[float] = []
    for cluster in clusters:
        spread = [cluster[0] + gap * i for i in range(len(cluster))]
        centred = [p - (np.mean(spread) - np.mean(cluster)) for p in spread]
        offset = max(0.0, positions[-1] + gap - centred[0]) if positions else 0.0  # never into the cluster below
        positions += [float(p + offset) for p in centred]
    return positions
