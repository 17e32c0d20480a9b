"""Solve reports (`marionette solve --report DIR`): figures and an index page of one solved take.

A leaf package on plain arrays: it knows no tracker or pipeline, only angles, limits, marker
residuals and gaps, so any solver's result can be reported. Importing it imports matplotlib,
which only `--report` pays for (docs/solving-takes.md, "Reports").
"""

from marionette_lang.report.folder import is_report, problem
from marionette_lang.report.writer import chains, write_report

__all__ = ["chains", "is_report", "problem", "write_report"]
