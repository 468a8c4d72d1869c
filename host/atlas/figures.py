"""The figures of ``armhost atlas report --figures`` (PNG, matplotlib on the Agg backend, as
:mod:`host.figures`):

- ``atlas_saving_map.png`` — per method, the saving against linear over the goals: a heat map over
  the goal grid when the atlas is a goal grid from one start, else a scatter over the goal poses;
- ``atlas_saving_vs_length.png`` — the saving against the move's length in joint space;
- ``atlas_paper_vs_optimal.png`` — per move, the paper's method's saving against the optimal one's
  (points below the diagonal: the optimum saves more; left of zero: the paper's method loses).
"""

from __future__ import annotations

from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from host.experiment import BASELINE
from host.figures import STYLE, pyplot, write_figures
from host.optimal import OPTIMAL

__all__ = ["FIGURES", "save_figures"]

FIGURES = ("atlas_saving_map.png", "atlas_saving_vs_length.png", "atlas_paper_vs_optimal.png")
PAPER = ("paper", "exact", "equal-time")  # the paper's method drawn against the optimum: the first present


def _savings(rows: list[dict[str, Any]], method: str) -> list[dict[str, Any]]:
    return [r for r in rows if r["method"] == method and r["saving_pct"] is not None]


def _norm(values: list[float]) -> Any:
    """A colour scale centred on 0 (no saving), as far either way: a small loss looks small."""
    from matplotlib.colors import CenteredNorm

    return CenteredNorm(vcenter=0.0, halfrange=max([abs(v) for v in values] + [1e-6]))


def _map(plt: Any, rows: list[dict[str, Any]], manifest: dict[str, Any]) -> Any:
    methods = [m for m in manifest["settings"]["methods"] if m != BASELINE]
    cols = min(2, len(methods)) or 1
    lines = -(-len(methods) // cols) or 1
    fig, axes = plt.subplots(
        lines, cols, figsize=(5.6 * cols, 3.8 * lines), dpi=110, squeeze=False, layout="constrained"
    )
    values = [float(r["saving_pct"]) for m in methods for r in _savings(rows, m)]
    norm = _norm(values)
    source = manifest.get("source") or {}
    grid_atlas = source.get("kind") == "goals"
    image = None
    for ax, method in zip(axes.flat, methods, strict=False):
        mine = _savings(rows, method)
        g1 = np.array([r["goal_theta1_deg"] for r in mine], dtype=float)
        g2 = np.array([r["goal_theta2_deg"] for r in mine], dtype=float)
        v = np.array([r["saving_pct"] for r in mine], dtype=float)
        if grid_atlas and len(mine):
            a1, a2 = np.unique(g1), np.unique(g2)
            heat = np.full((len(a1), len(a2)), np.nan)
            heat[np.searchsorted(a1, g1), np.searchsorted(a2, g2)] = v
            step = float(source["goal_step_deg"])
            extent = (a2[0] - step / 2, a2[-1] + step / 2, a1[0] - step / 2, a1[-1] + step / 2)
            image = ax.imshow(heat, origin="lower", extent=extent, aspect="auto", cmap="RdBu", norm=norm)
            s1, s2 = (float(x) for x in source["start_deg"])
            ax.plot([s2], [s1], marker="o", ms=9, mfc="white", mec="k", ls="none", label="start")
            ax.legend(loc="upper right", fontsize=7)
        else:
            image = ax.scatter(g2, g1, c=v, cmap="RdBu", norm=norm, s=18, edgecolors="0.3", linewidths=0.3)
        ax.set_title(f"{method}: saving against {BASELINE} ({len(mine)} moves)", fontsize=9)
        ax.set_xlabel("goal θ2 (°)")
        ax.set_ylabel("goal θ1 (°)")
    for ax in list(axes.flat)[len(methods) :]:
        ax.set_visible(False)
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), label="saving of supply energy (%)")
    what = "over the goal grid from one start" if grid_atlas else "by goal pose (each point one move)"
    fig.suptitle(f"Saving against {BASELINE} {what}; red: loses", fontsize=10)
    return fig


def _length(plt: Any, rows: list[dict[str, Any]], manifest: dict[str, Any]) -> Any:
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    for method in (m for m in manifest["settings"]["methods"] if m != BASELINE):
        mine = _savings(rows, method)
        style = STYLE.get(method, {"color": "k", "marker": "o"})
        ax.scatter(
            [r["move_length_deg"] for r in mine],
            [r["saving_pct"] for r in mine],
            s=12,
            color=style["color"],
            marker=style["marker"] or "o",
            alpha=0.7,
            label=method,
        )
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("move length in joint space, √(Δθ1² + Δθ2²) (°)")
    ax.set_ylabel(f"saving against {BASELINE} (%)")
    ax.set_title("Saving against move length")
    ax.legend(fontsize=8)
    return fig


def _paper(plt: Any, rows: list[dict[str, Any]], manifest: dict[str, Any]) -> Any:
    methods = manifest["settings"]["methods"]
    fig, ax = plt.subplots(figsize=(5.2, 4.6), dpi=110)
    paper = next((m for m in PAPER if m in methods), None)
    if paper is None or OPTIMAL not in methods:
        ax.text(
            0.5, 0.5, f"needs {OPTIMAL} and one of {', '.join(PAPER)}", ha="center", transform=ax.transAxes
        )
        ax.set_axis_off()
        return fig
    best = {int(r["move_id"]): float(r["saving_pct"]) for r in _savings(rows, OPTIMAL)}
    pairs = [
        (float(r["saving_pct"]), best[int(r["move_id"])])
        for r in _savings(rows, paper)
        if int(r["move_id"]) in best
    ]
    x = np.array([p[0] for p in pairs])
    y = np.array([p[1] for p in pairs])
    ax.scatter(x, y, s=14, color=STYLE[paper]["color"], alpha=0.75)
    if len(pairs):
        lo, hi = float(min(x.min(), y.min())), float(max(x.max(), y.max()))
        ax.plot([lo, hi], [lo, hi], color="0.5", lw=0.8, ls="--", label="same saving")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.axhline(0.0, color="k", lw=0.8)
    loses = int(np.sum(x < 0)) if len(pairs) else 0
    ax.set_xlabel(f"{paper}: saving against {BASELINE} (%)")
    ax.set_ylabel(f"{OPTIMAL}: saving against {BASELINE} (%)")
    ax.set_title(f"{paper} vs {OPTIMAL}, per move ({paper} loses on {loses} of {len(pairs)})", fontsize=9)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def save_figures(directory: Path, rows: list[dict[str, Any]], manifest: dict[str, Any]) -> list[str]:
    """Write :data:`FIGURES` into ``directory`` (created if needed); returns the paths written.
    Raises :class:`HostError` if matplotlib is missing or a file cannot be written."""
    plt = pyplot()
    makers = (_map, _length, _paper)
    return write_figures(
        plt,
        directory,
        [(name, partial(make, plt, rows, manifest)) for name, make in zip(FIGURES, makers, strict=True)],
    )
