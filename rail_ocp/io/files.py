"""Atomic files: every file is written to a temporary file beside its target and renamed into place.

A failed or interrupted run never leaves a half-written file and never damages an earlier
result. Commands compute everything first and write last.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["clean_json", "write_atomic", "write_csv", "write_json"]


def write_atomic(path: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it into place.

    The temporary file is ``.<name>.<pid>.<random>.tmp``;
    :func:`rail_ocp.io.results.clean_stale` removes those of dead processes.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        raise IsADirectoryError(f"{path} is a directory, cannot write a file there")
    # the process id in the name lets a later run remove the file if this process dies
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_csv(frame: pd.DataFrame | Mapping[str, np.ndarray], path: Path) -> Path:
    """Write a table atomically, numbers to 10 significant digits.

    ``frame``: a DataFrame, or a mapping of column names to numeric arrays of one length
    (written by numpy, without importing pandas: 0.4-0.7 s of a short command's start).
    """

    def write_numeric(tmp: Path, names: list[str], values: np.ndarray) -> None:
        # numpy's writer is 4-6x faster than pandas' for an all-numeric table
        with tmp.open("w") as fh:
            fh.write(",".join(names) + "\n")
            np.savetxt(fh, values, fmt="%.10g", delimiter=",")

    if isinstance(frame, Mapping):
        names = list(frame)
        values = np.column_stack([np.asarray(frame[n], dtype=float) for n in names])
        return write_atomic(path, lambda tmp: write_numeric(tmp, names, values))

    import pandas as pd

    def write(tmp: Path) -> None:
        numeric = all(
            pd.api.types.is_numeric_dtype(dt) and not pd.api.types.is_bool_dtype(dt) for dt in frame.dtypes
        )
        if numeric:
            write_numeric(tmp, list(frame.columns), frame.to_numpy(dtype=float))
        else:
            frame.to_csv(tmp, index=False, float_format="%.10g")

    return write_atomic(path, write)


def write_json(data: dict[str, Any], path: Path) -> Path:
    """Write a JSON document atomically."""
    return write_atomic(path, lambda tmp: tmp.write_text(json.dumps(clean_json(data), indent=2) + "\n"))


def clean_json(value: Any) -> Any:
    """The value with NumPy scalars as Python numbers and non-finite floats as ``None`` (JSON null)."""
    if isinstance(value, float | np.floating):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, dict):
        return {k: clean_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean_json(v) for v in value]
    return value
