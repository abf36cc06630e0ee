"""NDI acquisition benchmarks: BX parsing throughput and 250 Hz tracking of 4 tools from the emulator.

``run(duration_s=60.0)`` returns one row per measurement. Targets (issue 4): parse >= 20 000 BX
frames/s of 4 tools on one core; track 4 tools at 250 Hz from the emulator for 60 s with no
dropped frames. ``make bench`` runs the full 60 s; pass a shorter ``duration_s`` for a quick look.

What is counted. A dropped frame is a device frame number that no reply carried: the driver's gap
count (:attr:`LinkStats.dropped_frames`, per tool, within a run and across recoveries; a row with a
reconnect does not meet the target either). The emulator numbers frames by its own clock (frame
``k`` is current from ``t0 + k/f`` to ``t0 + (k+1)/f``, samples precomputed) and a BX carries the
frame current when it is answered, as the device's does. A poller whose requests are answered less
than one frame period apart sees every frame number; a longer gap loses the frames inside it, and
is charged for each. With one request in flight (the Combined API's rule, spec A.2) no dating of
replies can hide a stall of either process: a late answer delays the next request by as much.

Each missed frame is attributed (:func:`_attribute_misses`) to the longest of the four intervals of
the round trip that spanned it: ``request_transit`` (the request took long to reach the emulator's
socket), ``emulator_late`` (it waited there for the emulator process), ``reply_transit`` (the reply
was sent but the client read it late), ``client_turnaround`` (the client took long to send the next
request). Arrival times are the kernel's receive timestamps over TCP; a pty has none (arrival =
processing, so emulator delays there count as request transit).

The emulator runs its protocol loop at real-time priority (``realtime_emulator``) because it stands
in for the tracker's own processor, which the host's load never delays; the driver runs at normal
priority unless ``realtime_client`` (what an acquisition process may be configured to do).

The Combined API has no BX option that returns the frames since the last poll (options 0001-2000,
spec A.6/A.9); the Vega's ``STREAM`` pushes every frame, but the spec documents only its name and
its reply header ``B5D4`` [VEGA p.8-9], not its syntax or framing, so it is not emulated.
"""

from __future__ import annotations

import gc
import os
import tempfile
import time

import numpy as np

from endolab.io.emulator import raise_priority
from endolab.io.emulator_process import EmulatorProcess
from endolab.io.ndi import NdiTracker, ToolSpec, decode_tx, parse_bx
from endolab.se3 import random_T, to_quat_wxyz
from endolab.sim.ndi_device.codec import EmuRecord, render_bx, render_tx


def _replies(n: int, n_tools: int = 4):
    rng = np.random.default_rng(0)
    bx, tx = [], []
    for k in range(n):
        q, t = to_quat_wxyz(random_T(rng, n_tools, max_trans_mm=1500))
        recs = [EmuRecord(i + 1, "valid", tuple(q[i]), tuple(t[i]), 0.1, 0x31, k) for i in range(n_tools)]
        bx.append(render_bx(recs, 0))
        tx.append(render_tx(recs, 0))
    return bx, tx


def bench_parse(n_frames: int = 20_000, repeats: int = 3) -> list[dict]:
    bx, tx = _replies(2000)
    rows = []
    for name, frames, fn in (
        ("parse BX 0801, 4 tools (CRCs + decode)", bx, lambda f: parse_bx(f, 0x0801)),
        ("decode TX 0801 text, 4 tools", tx, lambda f: decode_tx(f, 0x0801)),
    ):
        best = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(n_frames):
                fn(frames[i % len(frames)])
            best = min(best, time.perf_counter() - t0)
        rows.append(
            {
                "what": name,
                "frames": n_frames,
                "rate_hz": n_frames / best,
                "us_per_frame": 1e6 * best / n_frames,
                "target": ">= 20000 /s" if "BX" in name else "",
                "met": bool(n_frames / best >= 20_000) if "BX" in name else "",
            }
        )
    return rows


def _attribute_misses(polls: np.ndarray, served: np.ndarray, info: dict) -> dict:
    """Attribute the frames no request was answered with (module docstring).

    ``polls`` (n, 3): client ``t_tx_ns, t_rx_ns, frame``; ``served`` (n, 3): emulator ``arrival s,
    processing s, frame index k`` (device time) of the same requests, in order.
    """
    n = min(len(polls), len(served))
    t0_ns = info["t0_monotonic_s"] * 1e9
    f = info["frame_rate_hz"] * (1 + info.get("drift_ppm", 0.0) * 1e-6)
    t_arr = t0_ns + served[:n, 0] * 1e9
    t_proc = t0_ns + served[:n, 1] * 1e9
    k = served[:n, 2].astype(np.int64)
    tx, rx = polls[:n, 0].astype(float), polls[:n, 1].astype(float)
    names = ("request_transit", "emulator_late", "reply_transit", "client_turnaround")
    counts = dict.fromkeys(names, 0)
    present = np.zeros(k.max() - k.min() + 1, bool)
    present[k - k.min()] = True
    for km in np.flatnonzero(~present) + k.min():
        end_ns = t0_ns + (km + 1) / f * 1e9
        i = int(np.searchsorted(t_arr, end_ns))
        if i >= n or i == 0:
            continue
        spans = (
            t_arr[i] - tx[i],  # request i in flight
            t_proc[i - 1] - t_arr[i - 1],  # request i-1 waiting in the emulator
            rx[i - 1] - t_proc[i - 1],  # reply i-1 in flight / unread
            tx[i] - rx[i - 1],  # the client between reply i-1 and request i
        )
        counts[names[int(np.argmax(spans))]] += 1
    late = int(np.sum(np.floor(served[:n, 1] * f) > np.floor(served[:n, 0] * f)))
    offset = polls[:n, 2] - (k - k[0])
    return {
        **counts,
        "frames_unserved": int((~present).sum()),
        "served_after_frame_end": late,
        "emulator_wait_ms_p99": float(np.percentile((t_proc - t_arr) * 1e-6, 99)),
        "order_matched": bool(np.ptp(offset) == 0),
    }


def normal_priority() -> None:
    """Back to ordinary time sharing after :func:`raise_priority` (SCHED_OTHER, nice 0)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, 0)
    except (AttributeError, OSError):
        pass


def _poll_loop(trk, duration_s: float, polls_per_frame: float | None) -> np.ndarray:
    """Poll for ``duration_s``: as fast as possible (None) or on a fixed schedule of so many polls
    per device frame (absolute deadlines, so a late poll does not shift the ones after it)."""
    out = np.zeros((int(duration_s * 20_000) + 16, 3), np.int64)
    n = 0
    t0 = time.monotonic()
    t_end = t0 + duration_s
    dt = None if polls_per_frame is None else 1.0 / (trk.info.frame_rate_hz * polls_per_frame)
    while time.monotonic() < t_end:
        if dt is not None:
            wait = t0 + n * dt - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        f = trk.poll()
        out[n] = f.t_tx_ns, f.t_rx_ns, f.frame[0]
        n += 1
    return out[:n]


def bench_tracking(
    duration_s: float = 60.0,
    device: str = "vega",
    transport: str = "tcp:0",
    rate_hz: float = 250.0,
    n_tools: int = 4,
    polls_per_frame: float | None = None,
    realtime_emulator: bool = True,
    realtime_client: bool = False,
) -> dict:
    """Track for ``duration_s``; count frames missed and attribute each (module docstring)."""
    sc = {
        "frame_rate_hz": rate_hz,
        "n_tools": n_tools,
        "seed": 1,
        "precompute_s": duration_s + 10.0,
        "log_polls": True,
    }
    with EmulatorProcess(
        device, transport, scenario=sc, start_timeout_s=120 + 2 * duration_s, realtime=realtime_emulator
    ) as emu:
        tools = [ToolSpec(n, rom=emu.roms.get(n)) for n in emu.tools]
        with NdiTracker(emu.url, tools=tools, reply="BX") as trk:
            trk.connect()
            trk.setup_tools()
            trk.start()
            gc.collect()
            gc.freeze()  # what a real-time acquisition process would do after its set-up
            n_setup = emu.control("get_state")["commands"].get("BX", 0)
            cpu0 = time.process_time()
            load0 = os.getloadavg()[0]
            client_priority = raise_priority() if realtime_client else "normal"
            try:
                polls = _poll_loop(trk, duration_s, polls_per_frame)
            finally:
                if realtime_client:
                    normal_priority()
            cpu_s = time.process_time() - cpu0
            stats, fit = trk.stats, trk.clock_fit()
            with tempfile.TemporaryDirectory() as tmp:
                info = emu.control("serve_log", path=f"{tmp}/served.npy", timeout_s=60)
                served = np.load(f"{tmp}/served.npy")
    served = served[n_setup:]  # the log also holds the polls before the timed loop (none here)
    lat_ms = (polls[:, 1] - polls[:, 0]) * 1e-6
    seen = np.unique(polls[:, 2])
    pacing = "as fast as possible" if polls_per_frame is None else f"{polls_per_frame:g} polls/frame"
    return {
        "what": f"track {n_tools} tools at {rate_hz:g} Hz ({device}, {transport.split(':')[0]}, {pacing})",
        "duration_s": duration_s,
        "polls": len(polls),
        "poll_rate_hz": len(polls) / duration_s,
        "client_cpu_pct": 100 * cpu_s / duration_s,
        "emulator_priority": emu.priority,
        "client_priority": client_priority,
        "arrival_clock": info.get("arrival_clock"),
        "device_frames": int(seen[-1] - seen[0] + 1),
        "frames_seen": len(seen),
        "dropped_frames": stats.dropped_frames // n_tools,
        "dropped_pct": float(100 * stats.dropped_frames / n_tools / max(seen[-1] - seen[0] + 1, 1)),
        **_attribute_misses(polls, served, info),
        "latency_ms_p50": float(np.median(lat_ms)),
        "latency_ms_p99": float(np.percentile(lat_ms, 99)),
        "latency_ms_max": float(lat_ms.max()),
        "fit_drift_ppm": fit.drift_ppm if fit else float("nan"),
        "fit_jitter_ms": fit.resid_ns_rms * 1e-6 if fit else float("nan"),
        "crc_errors": stats.crc_errors,
        "timeouts": stats.timeouts,
        "reconnects": stats.reconnects,
        "load_avg_1min_start": load0,
        "load_avg_1min_end": os.getloadavg()[0],
        "target": "0 dropped",
        "met": stats.dropped_frames == 0 and stats.reconnects == 0,
    }


def run(duration_s: float = 60.0) -> list[dict]:
    """All NDI benchmark rows; ``duration_s`` is the length of each tracking run (s)."""
    rows = bench_parse()
    rows.append(bench_tracking(duration_s, "vega", "tcp:0"))
    rows.append(bench_tracking(duration_s, "spectra", "pty"))
    # paced polling, one request per millisecond (4 per 250 Hz frame): less CPU than polling flat out
    rows.append(bench_tracking(duration_s, "vega", "tcp:0", polls_per_frame=4.0))
    # the driver at real-time priority too, as an acquisition process may be configured
    rows.append(bench_tracking(duration_s, "vega", "tcp:0", realtime_client=True))
    return rows


if __name__ == "__main__":
    import sys

    for row in run(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0):
        print(row)
