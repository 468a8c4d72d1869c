"""Reports of a comparison: the table people read and the JSON machines read.

``armhost run`` prints them from a :class:`~host.experiment.Comparison`; ``armhost replay`` prints
the same from a recording (:class:`Report` is what both have), so the two agree exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from host.baselines import SLOWED, honest_baseline
from host.experiment import (
    BASELINE,
    PREDICTION_BOUND_PCT,
    Comparison,
    prediction_error_pct,
    prediction_ok,
    saving_pct,
    spent_j,
)
from host.streaming import PathSummary
from host.window import HOLD_S

__all__ = [
    "Report",
    "not_followed",
    "off_prediction",
    "paths_json",
    "paths_table",
    "report_of",
    "summary_json",
]


@dataclass(frozen=True)
class Report:
    """The figures a report prints: per path its summary, grid moves and grid cost (``None`` for a
    motion that is not a grid path); the deadline, and the methods that arrived after it."""

    summaries: list[PathSummary]
    moves: list[int | None]
    grid_costs: list[float | None]
    deadline_s: float
    late: list[str]
    predicted_j: list[float | None] | None = None  # the energy model's supply energy, per path

    @property
    def baseline(self) -> str:
        """The baseline the saving is given against first: the cheaper straight line measured
        (:func:`host.baselines.honest_baseline`)."""
        return honest_baseline(spent_j(self.summaries, self.late))

    def saving_pct(self, *, copper: bool = False, baseline: str | None = None) -> float | None:
        """The first path's saving against ``baseline`` (default: :attr:`baseline`), percent."""
        return saving_pct(
            self.summaries,
            self.late,
            copper=copper,
            baseline=baseline or self.baseline,
            predicted_j=self.predicted_j,
        )


def report_of(comparison: Comparison) -> Report:
    return Report(
        comparison.summaries,
        [m.moves for m in comparison.motions],
        [m.grid_cost for m in comparison.motions],
        comparison.deadline_s,
        comparison.late,
        [p.supply_j for p in comparison.predicted] if comparison.predicted else None,
    )


def paths_json(report: Report) -> list[dict[str, object]]:
    """Per path: its summary (:meth:`PathSummary.to_json`), the model's prediction and whether the
    measurement is within :data:`~host.experiment.PREDICTION_BOUND_PCT` of it, moves, grid cost and
    whether it arrived by the deadline."""
    predicted = report.predicted_j or [None] * len(report.summaries)
    return [
        {
            **s.to_json(),
            "predicted_energy_j": p,
            "prediction_error_pct": prediction_error_pct(s.energy_j, p),
            "prediction_ok": prediction_ok(s.energy_j, p),
            "moves": m,
            "grid_cost": c,
            "arrives_by_deadline": s.method not in report.late,
        }
        for s, p, m, c in zip(report.summaries, predicted, report.moves, report.grid_costs, strict=True)
    ]


def summary_json(report: Report) -> dict[str, object]:
    """The comparison's figures as JSON: paths, savings, deadline and the shared window.

    ``saving_pct`` and ``copper_saving_pct`` are against ``baseline``, the cheaper straight line
    measured (:func:`host.baselines.honest_baseline`): ``linear-slowed`` (slowed to the deadline,
    where the comparison has it) or ``linear`` (the paper's, at the velocity limit);
    ``linear_saving_pct`` and ``slowed_saving_pct`` (and their copper figures) against each, ``None``
    where it was not measured."""
    compared = [s.window_s for s in report.summaries if s.method not in report.late]
    return {
        "paths": paths_json(report),
        "deadline_s": report.deadline_s,
        "window_s": compared[0] if compared else None,
        "baseline": report.baseline,
        "saving_pct": report.saving_pct(),
        "copper_saving_pct": report.saving_pct(copper=True),
        "linear_saving_pct": report.saving_pct(baseline=BASELINE),
        "linear_copper_saving_pct": report.saving_pct(copper=True, baseline=BASELINE),
        "slowed_saving_pct": report.saving_pct(baseline=SLOWED),
        "slowed_copper_saving_pct": report.saving_pct(copper=True, baseline=SLOWED),
    }


def paths_table(report: Report) -> list[str]:
    """The table of paths, the saving line and how the window was chosen."""
    predicted = report.predicted_j or [None] * len(report.summaries)
    width = max([11, *(len(s.method) + 1 for s in report.summaries)])
    lines = [
        f"{'path':<{width}}{'moves':>6}{'duration':>10}{'supply energy':>15}{'predicted':>11}"
        f"{'copper loss':>13}{'max error':>11}"
    ]
    for s, m, p in zip(report.summaries, report.moves, predicted, strict=True):
        moves = "—" if m is None else str(m)
        late = "  late: not compared" if s.method in report.late else ""
        if s.tracking_ok is False:
            late += f"  NOT FOLLOWED (bound {np.degrees(s.tracking_bound_rad):.2f}°)"
        if s.saturated_s > 0:
            late += f"  saturated {s.saturated_s:.2f} s"
        if s.over_range_s > 0:
            late += f"  analyzer over range {s.over_range_s:.2f} s"
        if prediction_ok(s.energy_j, p) is False:
            assert p is not None
            off, way = abs(100 * (s.energy_j / p - 1)), "ABOVE" if s.energy_j > p else "BELOW"
            late += f"  MEASURED {off:.1f}% {way} PREDICTED (bound {PREDICTION_BOUND_PCT:g}%)"
        guess = "—" if p is None else f"{p:.4f} J"
        lines.append(
            f"{s.method:<{width}}{moves:>6}{s.duration_s:>9.3f}s{s.energy_j:>13.4f} J{guess:>11}"
            f"{s.copper_loss_j:>11.4f} J{np.degrees(s.max_tracking_error_rad):>10.3f}°{late}"
        )
    first = report.summaries[0].method if report.summaries else None
    clipped = [s.method for s in report.summaries if s.over_range_s > 0 and s.method not in report.late]
    caveat = f" (under-read: the analyzer was over range on {', '.join(clipped)})" if clipped else ""
    both = {s.method for s in report.summaries} >= {SLOWED, BASELINE}
    other = SLOWED if report.baseline == BASELINE else BASELINE
    for baseline in (report.baseline, other) if both else (report.baseline,):  # the cheaper first
        saving = report.saving_pct(baseline=baseline)
        if saving is None:
            continue
        against = baseline
        if both:
            how = "slowed to the deadline" if baseline == SLOWED else "at the velocity limit, then holding"
            against = (
                f"{'the cheaper straight line, ' if baseline == report.baseline else ''}{baseline} ({how})"
            )
        lines.append(
            f"saving of {first} against {against}: {saving:.1f}% of the supply energy, "
            f"{report.saving_pct(copper=True, baseline=baseline):.1f}% of the copper loss{caveat}"
        )
    compared = [s for s in report.summaries if s.method not in report.late]
    if compared:
        lines.append(
            f"(every path measured over the same window from its start: the {report.deadline_s:.2f} s "
            f"deadline plus at least {HOLD_S:g} s of holding, in whole analyzer updates: "
            f"{compared[0].window_s:.2f} s)"
        )
    for slow in (x for x in report.summaries if x.method in report.late):
        lines.append(
            f"({slow.method} takes {slow.duration_s:.2f} s, after the {report.deadline_s:.2f} s deadline: "
            f"measured over a window of its own, {slow.window_s:.2f} s, and not compared; --deadline "
            f"{math.ceil(slow.duration_s * 100 - 1e-9) / 100:.2f} compares it)"
        )
    return lines


def not_followed(report: Report) -> list[str]:
    """One sentence per path the arm did not follow within its tracking bound."""
    return [
        f"{s.method} did not follow its path: max tracking error {np.degrees(s.max_tracking_error_rad):.2f}° "
        f"> bound {np.degrees(s.tracking_bound_rad):.2f}°"
        + (f", the actuators saturated for {s.saturated_s:.2f} s" if s.saturated_s > 0 else "")
        for s in report.summaries
        if s.tracking_ok is False
    ]


def off_prediction(report: Report) -> list[str]:
    """One sentence per path whose measured energy is beyond the model's accuracy of its prediction."""
    predicted = report.predicted_j or [None] * len(report.summaries)
    return [
        f"{s.method}: the analyzer measured {s.energy_j:.4f} J, {abs(100 * (s.energy_j / p - 1)):.1f}% "
        f"{'above' if s.energy_j > p else 'below'} the {p:.4f} J the model predicts, beyond its "
        f"{PREDICTION_BOUND_PCT:g}% accuracy: not a measurement of this motion alone (another host on the "
        "controller? another arm than the robot file's?)"
        for s, p in zip(report.summaries, predicted, strict=True)
        if p is not None and prediction_ok(s.energy_j, p) is False
    ]
