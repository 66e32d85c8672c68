"""The reports' texts, as ``str.format`` templates shipped with the package.

A template is Markdown with ``{field:spec}`` replacement fields (``{{`` and ``}}`` for
literal braces). A field may index and take attributes (``{facts[stall_voltage_flat_V]:.3f}``,
``{fb[flat1].voltage_V:.2f}``, ``{m[time_share][braking]:pct}``). Two additions to the
format specification: ``pct`` writes a fraction as a percentage (``0.123`` -> ``12.3 %``),
and a missing value (``None``) under a format spec is written ``–``. The numbers and tables
are computed by the report module that renders the template.
"""

from __future__ import annotations

import string
from collections.abc import Mapping
from importlib.resources import files
from typing import Any

__all__ = ["render_template"]

MISSING = "–"


class _ReportFormatter(string.Formatter):
    def format_field(self, value: Any, format_spec: str) -> str:
        if value is None and format_spec:
            return MISSING
        if format_spec == "pct":
            return f"{100.0 * value:.1f} %"
        return format(value, format_spec)


def render_template(name: str, fields: Mapping[str, Any]) -> str:
    """The template ``name`` of this package with its replacement fields filled in.

    Parameters
    ----------
    name
        File name of the template, e.g. ``"paper_reproduction.md"``.
    fields
        The value of every field the template names.

    Returns
    -------
    str
        The rendered text.
    """
    text = files(__package__).joinpath(name).read_text(encoding="utf-8")
    return _ReportFormatter().vformat(text, (), fields)
