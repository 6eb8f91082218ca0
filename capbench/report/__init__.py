"""Reports of runs: per-template success tables beside the published numbers.

    runs = [load_run("results/a"), load_run("results/b")]
    report = build_report(runs, paper="fig2")
    print(to_markdown(report))

`build_report` counts once; `to_text`/`to_rich`, `to_markdown`, `to_csv`, `to_json`,
`render_html` and `plot_png` only format the resulting `Report`.
"""

from capbench.report.html import render_html, select_gallery
from capbench.report.images import EpisodeImages, Imager, SimImager
from capbench.report.load import Run, RunLoadError, load_run
from capbench.report.paper import PAPERS, Paper, load_paper
from capbench.report.plot import noise_plot_png, plot_png, write_noise_plot, write_plot
from capbench.report.render import to_csv, to_json, to_markdown, to_rich, to_text
from capbench.report.stats import Interval, mcnemar_exact, wilson_interval
from capbench.report.tables import CellStat, PairStat, Report, build_report, choose_paper

__all__ = [
    "PAPERS",
    "CellStat",
    "EpisodeImages",
    "Imager",
    "Interval",
    "PairStat",
    "Paper",
    "Report",
    "Run",
    "RunLoadError",
    "SimImager",
    "build_report",
    "choose_paper",
    "load_paper",
    "load_run",
    "mcnemar_exact",
    "noise_plot_png",
    "plot_png",
    "render_html",
    "select_gallery",
    "to_csv",
    "to_json",
    "to_markdown",
    "to_rich",
    "to_text",
    "wilson_interval",
    "write_noise_plot",
    "write_plot",
]
