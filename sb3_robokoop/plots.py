"""Figures: eigenvalues in the complex plane, learning curves, robustness curves."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def eigenvalue_figure(eigenvalues: dict[str, np.ndarray], title: str = ""):
    """Discrete eigenvalues of each model in the complex plane, with the unit circle."""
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


def curves_figure(curves: dict[str, tuple[np.ndarray, np.ndarray]], xlabel: str, ylabel: str, title: str,
                  reference: dict[str, float] | None = None):
    """Mean and spread (min-max over seeds) of several runs: ``{name: (x (T,), y (seeds, T))}``."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, (x, y) in curves.items():
        y = np.atleast_2d(y)
        line = ax.plot(x, y.mean(axis=0), marker="o", ms=3, label=f"{name} ({y.shape[0]} seed{'s' if y.shape[0] > 1 else ''})")
        if y.shape[0] > 1:
            ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=line[0].get_color(), alpha=0.2)
    names_at: dict[float, list[str]] = {}
    for name, value in (reference or {}).items():
        names_at.setdefault(value, []).append(name)
    for value, names in names_at.items():  # one line and one label per value: equal references would overprint
        ax.axhline(value, ls=":", lw=1, color="grey")
        ax.annotate(", ".join(names), (ax.get_xlim()[0], value), fontsize=7, color="grey", va="bottom")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
