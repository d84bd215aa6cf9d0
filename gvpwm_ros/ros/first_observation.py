"""The first observation of a task, for a node that starts its work from it (video_node's generated source).

Observations arrive as image + proprioception pairs (matched by stamp, StampPairs); only the proprioception names
the task. A task's first observation is its earliest-stamped one at or after the Task's stamp: a simulator
publishes the Task before the episode's first observation, a re-issued task (same id, new stamp) must not take an
earlier episode's frame, and an observation that arrives before its Task (two subscriptions, either callback
first) is kept until the Task comes. Memory is bounded: the last ``keep`` observations are kept, whatever their
ids or stamps.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class FirstObservations:
    """Recent observations, and the first one of a task once it is known."""

    def __init__(self, keep: int = 8) -> None:
        self.recent: deque[tuple[int, str, np.ndarray]] = deque(maxlen=keep)  # (stamp ns, task id, pixels)

    def add(self, stamp_ns: int, task_id: str, pixels: np.ndarray) -> None:
        self.recent.append((stamp_ns, task_id, pixels))

    def first(self, task_id: str, task_stamp_ns: int) -> np.ndarray | None:
        """The pixels of `task_id`'s earliest observation stamped at or after `task_stamp_ns`; None if none came."""
        matches = [(stamp, pixels) for stamp, tid, pixels in self.recent if tid == task_id and stamp >= task_stamp_ns]
        return min(matches, key=lambda match: match[0])[1] if matches else None
