"""Sweeps: studies of many runs on Dask distributed, from a laptop to a cluster.

Pipeline position: above ``ocp`` and ``reports``, below ``cli``. A spec (TOML,
:mod:`rail_ocp.sweep.spec`) names a command (:data:`rail_ocp.sweep.commands.COMMANDS`) and
its scenarios; :func:`run` runs them on a Dask cluster and returns one row per scenario.
:mod:`rail_ocp.sweep.eco_table` is a study made of two sweeps: the TTOBench reference table
(``railocp eco-table``).
"""

from rail_ocp.sweep.commands import COMMANDS, register
from rail_ocp.sweep.run import run
from rail_ocp.sweep.spec import Scenario, SpecError, SweepSpec, load_spec, parse_spec

__all__ = ["COMMANDS", "Scenario", "SpecError", "SweepSpec", "load_spec", "parse_spec", "register", "run"]
