"""A campaign's figures from its summary: survival against each numeric axis per law with the Wilson band, and
heat maps of survival over pairs of axes, one panel per law."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from quadftc.lab.law_colors import law_colors

MAX_HEATMAPS = 3


def _numeric(values: list[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_survival_curves(doc: dict[str, Any], out: Path) -> list[Path]:
    paths = []
    for axis, per_law in doc["marginals"].items():
        values = [e["value"] for e in next(iter(per_law.values()))]
        if len(values) < 3 or not _numeric(values) or (all(isinstance(v, int) for v in values) and len(values) <= 8):
            continue  # a few whole numbers (motors) read better as a heat map than as a curve
        fig, ax = plt.subplots(figsize=(8, 4.5))
        colors = law_colors(doc.get("laws") or per_law)  # every law of the campaign: the same in each figure
        for law, entries in per_law.items():
            x = np.array([e["value"] for e in entries], dtype=float)
            p = np.array([e["survival"] for e in entries], dtype=float)
            lo = np.array([e["wilson95"][0] for e in entries])
            hi = np.array([e["wilson95"][1] for e in entries])
            color = colors[law]
            n = entries[0]["n"]
            ax.plot(x, p, color=color, lw=1.4, label=f"{law} ({n} flights per point)")
            ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
        ax.set_xlabel(axis)
        ax.set_ylabel("survival probability")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend()
        ax.set_title(f"survival against {axis} (band: Wilson 95 %), pooled over the other axes")
        fig.tight_layout()
        path = out / f"survival_vs_{axis}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_heatmaps(doc: dict[str, Any], out: Path) -> list[Path]:
    axes = [a for a in doc["grid_axes"] if len({c[a] for c in doc["cells"]}) > 1]
    laws = list(doc["laws"])
    paths = []
    for xa, ya in list(itertools.combinations(axes, 2))[:MAX_HEATMAPS]:
        xs = list(dict.fromkeys(c[xa] for c in doc["cells"]))
        ys = list(dict.fromkeys(c[ya] for c in doc["cells"]))
        fig, panels = plt.subplots(1, len(laws), figsize=(4.2 * len(laws) + 1.2, 4), squeeze=False, sharey=True,
                                   layout="constrained")
        image = None
        for ax, law in zip(panels[0], laws, strict=True):
            k = np.zeros((len(ys), len(xs)))
            n = np.zeros((len(ys), len(xs)))
            xi, yi = {v: i for i, v in enumerate(xs)}, {v: i for i, v in enumerate(ys)}
            for c in doc["cells"]:
                if c["law"] == law:
                    k[yi[c[ya]], xi[c[xa]]] += c["survived"]
                    n[yi[c[ya]], xi[c[xa]]] += c["n"]
            with np.errstate(invalid="ignore", divide="ignore"):
                surv = np.where(n > 0, k / n, np.nan)
            image = ax.pcolormesh(_cell_edges(xs), _cell_edges(ys), surv, vmin=0, vmax=1, cmap="RdYlGn",
                                  shading="flat")
            if not _sorted_numeric(xs):
                _ticks(ax.set_xticks, xs)
            if not _sorted_numeric(ys):
                _ticks(ax.set_yticks, ys)
            ax.set_title(law)
            ax.set_xlabel(xa)
        panels[0][0].set_ylabel(ya)
        fig.colorbar(image, ax=panels[0].tolist(), label="survival probability")
        fig.suptitle(f"survival over {xa} and {ya}, pooled over the other axes")
        path = out / f"heatmap_{xa}_{ya}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _ticks(set_ticks: Any, values: list[Any], most: int = 11) -> None:
    every = -(-len(values) // most)
    idx = list(range(0, len(values), every))
    set_ticks(idx, [f"{values[i]:g}" if _numeric([values[i]]) else str(values[i]) for i in idx])


def _sorted_numeric(values: list[Any]) -> bool:
    """A continuous axis (drawn to scale); a few values, or any not in order, are drawn as categories."""
    return len(values) > 8 and _numeric(values) and values == sorted(values)


def _cell_edges(values: list[Any]) -> np.ndarray:
    """To scale for a long sorted numeric axis, one cell per value (ticks set apart) otherwise."""
    return _edges(values) if _sorted_numeric(values) else np.arange(len(values) + 1) - 0.5


def _edges(values: list[Any]) -> np.ndarray:
    """Cell edges half-way between the axis values (sorted grids)."""
    v = np.array(values, dtype=float)
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
