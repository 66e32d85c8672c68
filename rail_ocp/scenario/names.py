"""Names in scenarios: near-miss suggestions and the names that may become file names."""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable
from pathlib import Path

from rail_ocp.scenario.types import ScenarioError

__all__ = ["SAFE_NAME", "did_you_mean", "safe_name"]

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
"""Route and train names: 1-64 letters, digits, ``_`` and ``-``, starting with a letter or
digit. A name is part of output file names (``route_<name>_profile.png``), so it holds no
path separator, no ``..`` and nothing a shell or a file system treats specially."""


def did_you_mean(word: str, known: Iterable[str]) -> str:
    """``" (did you mean 'x'?)"`` for the known names nearest to ``word``, or ``""``.

    Parameters
    ----------
    word
        The name that was not found.
    known
        The names that exist.

    Returns
    -------
    str
        A clause to append to an error message: close matches by
        :func:`difflib.get_close_matches`, then known names that start with ``word``.
    """
    names = list(known)
    close = difflib.get_close_matches(word, names, n=3, cutoff=0.6)
    close += [n for n in names if word and n.startswith(word) and n not in close]
    if not close:
        return ""
    return " (did you mean " + " or ".join(repr(n) for n in close[:3]) + "?)"


def safe_name(name: str, source: str | Path = "<name>", field_name: str = "name") -> str:
    """``name`` if it matches :data:`SAFE_NAME`, else a :class:`ScenarioError`.

    Parameters
    ----------
    name
        A route or train name about to be used in a file name.
    source, field_name
        Where the name came from, for the message.
    """
    if not isinstance(name, str) or not SAFE_NAME.match(name):
        raise ScenarioError(
            source,
            field_name,
            f"{str(name)[:80]!r} is not a safe name: use 1-64 letters, digits, '_' and '-', "
            "starting with a letter or digit",
        )
    return name
