"""The replay's HTML report (``vvcast replay --report``, ``vvcast report``): the runs read back from their JSON
(:mod:`.runs`), the page with its summary table (:mod:`.page`), the figures drawn with matplotlib
(:mod:`.figures`, loaded only when a page is written) and the ``vvcast report`` command (:mod:`.cli`)."""

from headset.report.page import FIGURES, ROWS, Row, summary_table, write_report
from headset.report.runs import ReportError, Run, Timeline, label_runs, load_run, run_from_json, timeline

__all__ = [
    "FIGURES",
    "ROWS",
    "ReportError",
    "Row",
    "Run",
    "Timeline",
    "label_runs",
    "load_run",
    "run_from_json",
    "summary_table",
    "timeline",
    "write_report",
]
