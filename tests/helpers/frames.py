"""Tracker frames made from poses, for the tests that write NDI-style CSV files (not a test module)."""

from __future__ import annotations

import numpy as np

from endolab import se3
from endolab.io.tracking import TrackerFrame


def tracker_frames(poses: dict, *, period_ns: int = 20_000_000) -> list[TrackerFrame]:
    """One frame per pose index holding every tool of ``poses`` (name -> (N, 4, 4) mm), all ``OK``."""
    names = tuple(poses)
    k = len(names)
    frames = []
    for i in range(len(next(iter(poses.values())))):
        qt = [se3.to_quat_wxyz(poses[name][i]) for name in names]
        frames.append(
            TrackerFrame(
                seq=i,
                t_tx_ns=i * period_ns,
                t_rx_ns=i * period_ns + 1000,
                dev="ndi0",
                tools=names,
                handles=tuple(range(1, k + 1)),
                state=("OK",) * k,
                q_wxyz=np.array([q for q, _ in qt]),
                t_mm=np.array([t for _, t in qt]),
                error=np.full(k, 0.1),
                port_status=np.zeros(k, np.int64),
                frame=np.full(k, i, np.int64),
                system_status=0,
                reply="BX",
                dup=np.zeros(k, bool),
            )
        )
    return frames
