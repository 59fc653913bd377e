"""Picking a few of many, for what a person looks at: robots by index, records in time."""
from __future__ import annotations

import numpy as np


def evenly(count: int, most: int) -> np.ndarray:
    """At most `most` indices of range(count), evenly spaced, the first and the last included
    (int64; none when `most` <= 0)."""
    if most <= 0:
        return np.zeros(0, np.int64)
    if count <= most:
        return np.arange(count, dtype=np.int64)
    return np.unique(np.round(np.linspace(0, count - 1, most)).astype(np.int64))
