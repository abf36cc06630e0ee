"""NDI-style CSV of tracker polls [NDI CAPI sample ``example.csv``] (spec C.10).

One row per poll,
``#Tools,ToolInfo,Frame#,PortHandle,Face#,TransformStatus,Q0,Qx,Qy,Qz,Tx,Ty,Tz,Error,Markers`` with
the tool group repeated per tool, ``TransformStatus`` in ``Enabled``/``Missing``/``Disabled``,
empty fields without a transform, and an extra ``t_rx_ns`` column at the end. Numbers are written
with ``repr`` precision, so a round trip is exact.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ...errors import InputError
from ..tracking import TrackerFrame

__all__ = ["write_ndi_csv", "read_ndi_csv"]


_GROUP = [
    "ToolInfo",
    "Frame#",
    "PortHandle",
    "Face#",
    "TransformStatus",
    "Q0",
    "Qx",
    "Qy",
    "Qz",
    "Tx",
    "Ty",
    "Tz",
    "Error",
    "Markers",
]
_STATUS = {
    "OK": "Enabled",
    "OOV": "Enabled",
    "MISSING": "Missing",
    "DISABLED": "Disabled",
    "UNOCCUPIED": "Disabled",
}


def _cell(v: float) -> str:
    return "" if not np.isfinite(v) else repr(float(v))


def write_ndi_csv(path, frames) -> Path:
    """Write tracker frames as NDI-style CSV (one row per poll; see the module docstring)."""
    frames = list(frames)
    k = max((len(f) for f in frames), default=0)
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["#Tools", *(_GROUP * k), "t_rx_ns"])
        for f in frames:
            row = [len(f)]
            for i, tool in enumerate(f.tools):
                row += [
                    tool,
                    int(f.frame[i]) if f.frame[i] >= 0 else "",
                    f"Port:{f.handles[i]}",
                    0,
                    _STATUS[f.state[i]],
                    *map(_cell, f.q_wxyz[i]),
                    *map(_cell, f.t_mm[i]),
                    _cell(f.error[i]),
                    "",
                ]
            row += [""] * (len(_GROUP) * (k - len(f))) + [f.t_rx_ns]
            w.writerow(row)
    return path


def read_ndi_csv(path, *, dev: str = "ndi0") -> list[TrackerFrame]:
    """Read NDI-style CSV rows back into tracker frames (state ``OK``/``MISSING``/``DISABLED``)."""
    frames = []
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows or not rows[0] or rows[0][0] != "#Tools":
        raise InputError(f"{path}: the first row must start with '#Tools' (NDI-style CSV)")
    has_t = rows[0][-1] == "t_rx_ns"
    for seq, row in enumerate(rows[1:]):
        n = int(row[0])
        groups = [row[1 + j * len(_GROUP) : 1 + (j + 1) * len(_GROUP)] for j in range(n)]
        t_rx = int(row[-1]) if has_t and row[-1] else 0
        state = tuple({"Enabled": "OK", "Missing": "MISSING", "Disabled": "DISABLED"}[g[4]] for g in groups)
        num = [[float(x) if x != "" else np.nan for x in g[5:13]] for g in groups]
        arr = np.array(num, float).reshape(n, 8)
        frames.append(
            TrackerFrame(
                seq=seq,
                t_tx_ns=t_rx,
                t_rx_ns=t_rx,
                dev=dev,
                tools=tuple(g[0] for g in groups),
                handles=tuple(int(g[2].split(":")[-1]) for g in groups),
                state=state,
                q_wxyz=arr[:, :4],
                t_mm=arr[:, 4:7],
                error=arr[:, 7],
                port_status=np.full(n, -1, np.int64),
                frame=np.array([int(g[1]) if g[1] else -1 for g in groups], np.int64),
                system_status=0,
                reply="CSV",
                dup=np.zeros(n, bool),
            )
        )
    return frames
