"""Input checks shared by the simulators: bad actions raise a clear error instead of producing garbage."""

from __future__ import annotations

import numpy as np


def check_action(action: object, dim: int) -> np.ndarray:
    """Return `action` as a float64 array of shape (dim,), or raise ValueError saying what is wrong."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"action must be {dim} numbers, got {action!r}") from exc
    if a.shape != (dim,):
        raise ValueError(f"action must have shape ({dim},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    return a
