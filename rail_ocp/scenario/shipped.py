"""Where the scenarios shipped with rail_ocp live, and their names."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["known_routes", "known_trains", "scenario_dir"]


def scenario_dir() -> Path:
    """Directory of the scenarios shipped with rail_ocp.

    In a wheel they are package data (``rail_ocp/scenarios``); in a source checkout they
    are the top-level ``scenarios/`` folder.
    """
    packaged = Path(str(resources.files("rail_ocp"))) / "scenarios"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "scenarios"


def known_routes() -> list[str]:
    """Names of the routes shipped with the package."""
    return sorted(p.stem for p in (scenario_dir() / "routes").glob("*.toml"))


def known_trains() -> list[str]:
    """Names of the trains shipped with the package."""
    return sorted(p.stem for p in (scenario_dir() / "trains").glob("*.toml"))
