"""Stage 3, references: the speed the train is asked to follow (Eq. (18), steps, ramps, speed limits)."""

from rail_ocp.reference.profiles import PROFILES, Reference, ReferenceSettings

__all__ = ["PROFILES", "Reference", "ReferenceSettings"]
