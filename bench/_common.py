"""Helpers shared by the benchmark scripts (run them as ``python bench/<script>.py``)."""

from __future__ import annotations

import platform
import subprocess
from pathlib import Path


def git_state() -> dict[str, str]:
    """Commit of the rail_ocp that is imported (it may not be this checkout's)."""
    import rail_ocp

    where = Path(rail_ocp.__file__).resolve().parent.parent

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], capture_output=True, text=True, cwd=where, check=True
            ).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return "unknown"

    return {
        "rail_ocp": str(where),
        "commit": git("rev-parse", "HEAD"),
        "dirty_files": git("status", "--porcelain", "--", "rail_ocp"),
    }


def cpu_model() -> str:
    """The processor's model name (Linux), to tell machines apart in the reports: timings
    from different machines of the same kind have differed threefold."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
