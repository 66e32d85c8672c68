"""Stage 6, reports: tables, summaries, plots, the paper reproduction and the real-line report.

The reports' texts are templates in ``templates/`` (package data), filled in by
:func:`rail_ocp.reports.templates.render_template`.
"""
