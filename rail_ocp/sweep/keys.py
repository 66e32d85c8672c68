"""The keys a sweep's scenario may set: model keys, command settings, model parameters."""

from __future__ import annotations

__all__ = ["MODEL_KEYS", "SETTING_TYPES", "is_parameter"]

# The settings every command takes: they choose the model (built once per worker and key).
MODEL_KEYS: dict[str, type] = {"route": str, "train": str, "wagons": int, "load": str, "fidelity": str}

# Every setting a command may take, with its type; a command declares which of them it uses.
SETTING_TYPES: dict[str, type] = {
    **MODEL_KEYS,
    "voltage": float,
    "gain": float,
    "sigma": float,
    "v_des": float,
    "profile": str,
    "tracking": str,
    "clip": bool,
    "dt": float,
    "compile": bool,
    "interval": float,
    "window": float,
    "degree": int,
    "voltage_profile": str,
    "regularisation": float,
    "linear_solver": str,
    "tol": float,
    "max_iter": int,
    "trip_time": float,
    "time_reserve": float,
    "minimum_time": bool,
    "section": str,
    "check": bool,
}


def is_parameter(key: str) -> bool:
    """Whether an axis names a model parameter (every parameter name ends in ``[unit]``)."""
    return key.endswith("]") and "[" in key
