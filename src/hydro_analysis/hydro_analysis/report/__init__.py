"""Reports of experiments: PNG figures after the thesis' (``figures``), one HTML page
(``html``) and the thesis' published values shown beside ours (``published``)."""

from __future__ import annotations

from hydro_analysis.report.figures import FigureInfo, experiment_figures, run_figures
from hydro_analysis.report.html import describe_reference, write_report
from hydro_analysis.report.published import PUBLISHED, published

__all__ = ["FigureInfo", "PUBLISHED", "describe_reference", "experiment_figures", "published",
           "run_figures", "write_report"]
