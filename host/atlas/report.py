"""The atlas's report: per method the distribution of its saving against linear over the moves, the
share of moves on which it loses, its worst moves and its gap to the energy-optimal motion.

A move counts for a method when both the method and linear were measured, arrived by the deadline
and were followed within their tracking bound (:func:`host.experiment.saving_pct`'s rule); the
others are counted by why they do not (infeasible, late, not followed, failed).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from host.experiment import BASELINE
from host.optimal import OPTIMAL

__all__ = ["WORST", "atlas_summary", "render"]

WORST = 3  # moves listed per method


def _quantiles(values: list[float]) -> dict[str, float] | None:
    if not values:
        return None
    q = np.quantile(np.asarray(values, dtype=np.float64), [0.0, 0.25, 0.5, 0.75, 1.0])
    return dict(zip(("min", "q1", "median", "q3", "max"), (float(x) for x in q), strict=True))


def _compared(row: dict[str, Any] | None) -> bool:
    """Whether ``row`` was measured over the shared window and followed."""
    return row is not None and row["status"] == "ok" and not row["late"] and row["tracking_ok"] is not False


def atlas_summary(
    rows: list[dict[str, Any]], manifest: dict[str, Any], *, worst: int = WORST
) -> dict[str, Any]:
    """The report's figures as JSON, from the stored rows (:func:`host.atlas.store.read_table`)."""
    methods = list(manifest["settings"]["methods"])
    moves = len(manifest["moves"])
    by: dict[tuple[int, str], dict[str, Any]] = {(int(r["move_id"]), str(r["method"])): r for r in rows}
    stored = sorted({k[0] for k in by})
    per_method = []
    for method in methods:
        mine = [by[(m, method)] for m in stored if (m, method) in by]
        savings = [r for r in mine if r["saving_pct"] is not None]
        values = [float(r["saving_pct"]) for r in savings]
        entry: dict[str, Any] = {
            "method": method,
            "moves": len(mine),
            "compared": len(savings),
            "infeasible": sum(1 for r in mine if r["status"] == "infeasible"),
            "failed": sum(1 for r in mine if r["status"] == "failed"),
            "late": sum(1 for r in mine if r["status"] == "ok" and r["late"]),
            "not_followed": sum(1 for r in mine if r["status"] == "ok" and r["tracking_ok"] is False),
            "energy_j": _quantiles([float(r["energy_j"]) for r in mine if r["status"] == "ok"]),
        }
        if method != BASELINE:
            lines = [float(r["line_saving_pct"]) for r in mine if r.get("line_saving_pct") is not None]
            entry["line_saving_pct"] = _quantiles(lines)  # against the cheaper straight line
            entry["loses_line_share"] = sum(1 for v in lines if v < 0) / len(lines) if lines else None
            entry["line_compared"] = len(lines)
            entry["saving_pct"] = _quantiles(values)
            entry["mean_saving_pct"] = float(np.mean(values)) if values else None
            entry["loses_share"] = sum(1 for v in values if v < 0) / len(values) if values else None
            entry["worst"] = [
                {
                    "move_id": int(r["move_id"]),
                    "start_deg": [r["start_theta1_deg"], r["start_theta2_deg"]],
                    "goal_deg": [r["goal_theta1_deg"], r["goal_theta2_deg"]],
                    "saving_pct": float(r["saving_pct"]),
                }
                for r in sorted(savings, key=lambda r: (float(r["saving_pct"]), int(r["move_id"])))[:worst]
            ]
        if OPTIMAL in methods and method != OPTIMAL:
            gaps = []
            for r in mine:
                best = by.get((int(r["move_id"]), OPTIMAL))
                if best is not None and _compared(r) and _compared(best):
                    gaps.append(100.0 * (float(r["energy_j"]) / float(best["energy_j"]) - 1.0))
            entry["over_optimal_pct"] = _quantiles(gaps)  # supply energy above the optimal motion's
            entry["beats_optimal_share"] = sum(1 for g in gaps if g < 0) / len(gaps) if gaps else None
        per_method.append(entry)
    versions = sorted({str(r["code_version"]) for r in rows})
    return {
        "moves": moves,
        "stored_moves": len(stored),
        "complete": len(stored) == moves,
        "baseline": BASELINE,
        "source": manifest.get("source"),
        "settings": manifest["settings"],
        "robot_digest": manifest.get("robot_digest"),
        "code_versions": versions,
        "methods": per_method,
    }


def _pct(value: float | None) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{value:+.1f}%"


def render(doc: dict[str, Any]) -> list[str]:
    """The report for people."""
    lines = [
        f"atlas of {doc['stored_moves']} of {doc['moves']} moves"
        + ("" if doc["complete"] else " (incomplete: --resume continues it)")
        + f", saving of supply energy against {doc['baseline']} over each move's shared window",
        f"{'method':<11}{'compared':>9}{'min':>8}{'q1':>8}{'median':>8}{'q3':>8}{'max':>8}{'loses':>7}"
        f"{'over optimal (median, max)':>28}",
    ]
    for m in doc["methods"]:
        if m["method"] == doc["baseline"]:
            continue
        q = m["saving_pct"] or {}
        gap = m.get("over_optimal_pct")
        gap_text = "—" if gap is None else f"{_pct(gap['median'])}, {_pct(gap['max'])}"
        if m["method"] == OPTIMAL:
            gap_text = "(the optimum)"
        loses = "—" if m["loses_share"] is None else f"{m['loses_share']:.1%}"  # 1 of 200: 0.5%, not 0%
        lines.append(
            f"{m['method']:<11}{m['compared']:>9}"
            + "".join(f"{_pct(q.get(k)):>8}" for k in ("min", "q1", "median", "q3", "max"))
            + f"{loses:>7}{gap_text:>28}"
        )
    lines += [
        "the same against the cheaper straight line of each move: linear, or linear slowed uniformly to "
        "the deadline",
        f"{'method':<11}{'compared':>9}{'min':>8}{'q1':>8}{'median':>8}{'q3':>8}{'max':>8}{'loses':>7}",
    ]
    for m in doc["methods"]:
        if m["method"] == doc["baseline"]:
            continue
        q = m.get("line_saving_pct") or {}
        share = m.get("loses_line_share")
        loses = "—" if share is None else f"{share:.1%}"
        lines.append(
            f"{m['method']:<11}{m.get('line_compared', 0):>9}"
            + "".join(f"{_pct(q.get(k)):>8}" for k in ("min", "q1", "median", "q3", "max"))
            + f"{loses:>7}"
        )
    for m in doc["methods"]:
        why = [
            f"{m[k]} {k.replace('_', ' ')}" for k in ("infeasible", "late", "not_followed", "failed") if m[k]
        ]
        if why:
            lines.append(f"{m['method']}: not compared on {', '.join(why)} move(s)")
    for m in doc["methods"]:
        if m["method"] == doc["baseline"] or not m["worst"]:
            continue
        worst = "; ".join(
            f"#{w['move_id']} ({w['start_deg'][0]:g}°, {w['start_deg'][1]:g}°) → "
            f"({w['goal_deg'][0]:g}°, {w['goal_deg'][1]:g}°) {_pct(w['saving_pct'])}"
            for w in m["worst"]
        )
        lines.append(f"worst for {m['method']}: {worst}")
    if len(doc["code_versions"]) > 1:
        lines.append(f"note: rows from several code versions: {', '.join(doc['code_versions'])}")
    return lines
