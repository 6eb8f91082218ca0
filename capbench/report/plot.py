"""The grouped bar chart: one group per template, one bar per run with its Wilson interval
as an error bar and its chance floor as a dash, and the published values as markers; and
the noise plot: success against the σ of the perception-noise suites (docs/suites.md).

matplotlib is imported inside `plot_png` with the Agg backend, so reports that do not
plot never pay for it and no display is ever needed.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from capbench.core.errors import CapbenchError
from capbench.report.tables import Report, RunColumn, run_suite
from capbench.tasks.suites import STANDARD_SUITES, noise_sigma

_SPLIT_SHORT = {  # SA/SI: seen attributes, seen instructions; and so on
    "seen_attributes_seen_instructions": "SA/SI",
    "unseen_attributes_seen_instructions": "UA/SI",
    "unseen_attributes_unseen_instructions": "UA/UI",
}
_MARKERS = ("D", "^", "s", "v", "P", "X")


def _pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:
        raise CapbenchError(f"plotting needs matplotlib ({exc}): pip install matplotlib") from None
    return plt


def plot_png(report: Report, dpi: int = 110) -> bytes:
    """The chart as PNG bytes."""
    plt = _pyplot()
    rows = [row for split in report.splits for row in report.rows_of(split)]
    positions = list(range(len(rows)))
    n_runs = max(len(report.runs), 1)
    width = 0.7 / n_runs
    fig, ax = plt.subplots(figsize=(min(22.0, 1.5 + len(rows) * (0.3 + 0.22 * n_runs)), 4.0))
    for i, column in enumerate(report.runs):
        stats = [column.cells[row.key] for row in rows]
        xs = [x - 0.4 + width * (i + 0.5) for x in positions]  # bars span [x-0.4, x+0.3]
        heights = [100 * s.rate if s.rate is not None else 0.0 for s in stats]
        low = [h - 100 * s.ci_low if s.ci_low is not None else 0.0
               for h, s in zip(heights, stats, strict=True)]
        high = [100 * s.ci_high - h if s.ci_high is not None else 0.0
                for h, s in zip(heights, stats, strict=True)]
        run = column.run
        label = column.label if run.complete else f"{column.label} ({run.state_label})"
        ax.bar(xs, heights, width=width, yerr=[low, high], capsize=2, label=label)
        floors = [] if column.floor is None else [
            (x, 100 * f.rate) for x, row in zip(xs, rows, strict=True)
            if (f := column.floor.cells[row.key]).rate is not None]
        if floors:  # the chance floor of each bar, on the bar's own episodes
            ax.scatter([x for x, _ in floors], [y for _, y in floors], marker="_",
                       s=max(60.0, 500 * width), color="#d62728", linewidths=2.5, zorder=4,
                       label="chance floor" if i == 0 else None)
    for marker, paper in zip(_MARKERS, report.paper_columns, strict=False):
        # Published values sit in the gap right of their group, clear of the bars.
        points = [(x + 0.42, v) for x, row in zip(positions, rows, strict=True)
                  if (v := paper.values[row.key]) is not None]
        if points:
            ax.scatter([p[0] for p in points], [p[1] for p in points], marker=marker, s=28,
                       color="black", edgecolor="white", linewidths=0.5, zorder=3,
                       label=f"{paper.label} (published)")
    ax.set_xticks(positions)
    ax.set_xticklabels([f"{row.template} ({_SPLIT_SHORT.get(row.split, row.split)})"
                        for row in rows], rotation=45, ha="right", rotation_mode="anchor",
                       fontsize=7)
    ax.set_ylim(0, 105)
    ax.set_ylabel("success rate (%), 95 % Wilson interval")
    ax.set_title(f"Success by template ({report.paper.name} layout)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def write_plot(report: Report, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(plot_png(report))


def noise_points(report: Report) -> dict[str, list[tuple[float, RunColumn]]]:
    """Per run label (strategy and model), its runs of the standard suites (σ = 0) and the
    noise suites, by σ in mm; only labels with at least one noise run."""
    found: dict[str, list[tuple[float, RunColumn]]] = {}
    for column in report.runs:
        suite = run_suite(column.run)
        sigma = noise_sigma(suite)
        if sigma or suite in STANDARD_SUITES:
            found.setdefault(column.run.label, []).append((1000 * sigma, column))
    return {label: sorted(points, key=lambda p: p[0]) for label, points in found.items()
            if any(sigma for sigma, _ in points)}


def noise_plot_png(report: Report, dpi: int = 110) -> bytes:
    """Overall success against the σ of perception noise, one line per strategy and model,
    with 95 % Wilson intervals, and each run's chance floor as a dashed line."""
    lines = noise_points(report)
    if not lines:
        raise CapbenchError("the noise plot needs a run of a noise suite (tasks.suite "
                            "noise_5mm, noise_10mm or noise_20mm), best with its table6 run")
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for label, points in lines.items():
        xs = [sigma for sigma, _ in points]
        stats = [c.overall for _, c in points]
        ys = [100 * s.rate if s.rate is not None else float("nan") for s in stats]
        low = [y - 100 * s.ci_low if s.ci_low is not None else 0.0
               for y, s in zip(ys, stats, strict=True)]
        high = [100 * s.ci_high - y if s.ci_high is not None else 0.0
                for y, s in zip(ys, stats, strict=True)]
        drawn = ax.errorbar(xs, ys, yerr=[low, high], marker="o", capsize=3, label=label)
        floors = [(x, 100 * f.rate) for x, (_, c) in zip(xs, points, strict=True)
                  if c.floor is not None and (f := c.floor.overall).rate is not None]
        if floors:
            ax.plot([x for x, _ in floors], [y for _, y in floors], linestyle="--",
                    color=drawn[0].get_color(), alpha=0.6, label=f"{label}: chance floor")
    ax.set_xlabel("perception noise σ per axis (mm)")
    ax.set_ylabel("success rate (%), 95 % Wilson interval")
    ax.set_ylim(0, 105)
    ax.set_title("Success against perception noise (all cells)")
    ax.legend(fontsize=7, loc="lower left", frameon=False)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def write_noise_plot(report: Report, path: Path) -> None:
    data = noise_plot_png(report)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
