"""OpenIGTLink client: 4 tools at 250 Hz and 1280x720 RGB at 30 fps through the client at once.

A :class:`~endolab.io.igtl.PlusPeer` in its own process (a PlusServer stand-in: header v2, a message ID per
device from 1) streams for ``duration_s``; the client process reads it through endolab's sources
(``igtl_sources``: a tracker loop polling frames on the main thread, a video loop reading images on
another, as ``record_session`` runs them), then again through pyigtl's own ``OpenIGTLinkClient`` for
comparison (its consumer calls ``get_latest_messages()`` and sleeps 10 ms when nothing is new, the cadence
of pyigtl's ``wait_for_message``). What is measured:

* drops: a message ID the peer logged as sent that the client never delivered (per device: sent minus
  received; gaps in the received IDs are the same drops seen from the client's side);
* added latency: from the peer's ``time.monotonic_ns()`` just before its ``sendall`` to the moment the
  sample is in endolab (``poll()`` / ``read()`` returned it; for pyigtl, the consumer picked it up); both
  processes read CLOCK_MONOTONIC, so the difference needs no clock model;
* the client process's CPU time, the clock-offset estimate and its spread, and which CRC-64 path ran.

Targets (the transforms, endolab's client): no drop over 60 s (images included), median latency < 5 ms and
p99 < 20 ms on loopback. A client that loses messages is broken rather than slow, so unlike the other
benchmarks this one is a gate: ``python -m benchmarks igtl`` exits non-zero when a target is missed.
``--minutes 0.2`` (or ``ENDOLAB_IGTL_BENCH_S=12``) makes a short run; the default is 60 s.
"""

from __future__ import annotations

import gc
import multiprocessing
import os
import threading
import time

import numpy as np

from benchmarks.bench_ndi import normal_priority
from endolab.io.emulator import raise_priority

#: ``python -m benchmarks`` exits non-zero when a row of this module has ``met`` False.
GATE = True
TOOLS = ("ProbeToReference", "StylusToReference", "NeedleToReference", "GridToReference")
IMAGE = "Image_Reference"
RATE_HZ, FPS, WIDTH, HEIGHT = 250.0, 30.0, 1280, 720
TARGET_MEDIAN_MS, TARGET_P99_MS = 5.0, 20.0


def _pose(i: int):
    """Tool ``i`` circling at 0.2 Hz, 100 mm from the reference (mm)."""

    def at(t_s: float) -> np.ndarray:
        a = 2 * np.pi * 0.2 * t_s + i
        T = np.eye(4)
        T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        T[:3, 3] = [100 * np.cos(a), 100 * np.sin(a), 50.0 * i]
        return T

    return at


def _frames(n: int = 4) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    return [np.roll(base, 16 * k, axis=1) for k in range(n)]


def _peer_main(conn, duration_s: float) -> None:
    """The peer process, at real-time priority: report the port, stream, then send back the send log."""
    from endolab.io.emulator import raise_priority
    from endolab.io.igtl import PlusPeer

    priority = raise_priority()  # threads started from here on (the peer's) inherit it

    frames = _frames()
    peer = PlusPeer(
        {name: _pose(i) for i, name in enumerate(TOOLS)},
        rate_hz=RATE_HZ,
        image=lambda t: frames[int(round(t * FPS)) % len(frames)],
        fps=FPS,
        duration_s=duration_s,
        header_version=2,  # pyigtl's client never sends, so it would get v1 (no message IDs) otherwise
        wait_for_client_s=60.0,
        start_delay_s=0.2,
    )
    peer.start()
    conn.send(peer.port)
    peer.join(10 * duration_s + 60)
    peer.stop()
    conn.send((peer.devices, peer.log, repr(peer.error) if peer.error else None, priority))


def _receive(conn, proc, timeout_s: float):
    """The next object from the peer process, unless it dies or ``timeout_s`` passes."""
    t_end = time.monotonic() + timeout_s
    while not conn.poll(0.5):
        if not proc.is_alive() or time.monotonic() > t_end:
            raise RuntimeError(
                f"the peer process {'ended' if not proc.is_alive() else 'hangs'} (exit {proc.exitcode})"
            )
    return conn.recv()


def _with_peer(duration_s: float, client, realtime_client: bool = False):
    """Run ``client(address) -> received`` against a fresh peer process; ``(devices, log, received, cpu)``
    with ``received["priority"]`` the peer's and the client's scheduling."""
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe()
    proc = ctx.Process(target=_peer_main, args=(theirs, duration_s), daemon=True)
    proc.start()
    try:
        address = f"127.0.0.1:{_receive(ours, proc, 60.0)}"
        client_priority = raise_priority() if realtime_client else "normal"
        cpu0 = time.process_time()
        try:
            received = client(address, duration_s)
        finally:
            if realtime_client:
                normal_priority()
        cpu_s = time.process_time() - cpu0
        devices, log, error, peer_priority = _receive(ours, proc, 10 * duration_s + 90)
        received["priority"] = f"peer {peer_priority}, client {client_priority}"
    finally:
        proc.join(30)
        if proc.is_alive():
            proc.kill()
    if error:
        raise RuntimeError(f"the peer failed: {error}")
    return devices, log, received, cpu_s


def _endolab_client(address: str, duration_s: float) -> dict:
    """Read everything through ``igtl_sources``; ``{device: [(message_id, t_ns), ...]}`` and extras."""
    from endolab.acquire import igtl_sources
    from endolab.io.igtl import crc64_path
    from endolab.io.tracking import EndOfStream

    tracker, video = igtl_sources(address, {name: name for name in TOOLS}, image=IMAGE, timeout_s=30.0)
    got = {name: [] for name in (*TOOLS, IMAGE)}
    errors = []

    def video_loop():
        try:
            while True:
                video.read()
                got[IMAGE].append((video.last_message_id, time.monotonic_ns()))
        except EndOfStream:
            return
        except Exception as exc:  # noqa: BLE001 -- reported in the row
            errors.append(repr(exc))

    tracker.start()
    video.start()
    gc.collect()
    gc.freeze()  # what a real-time acquisition process would do after its set-up (as bench_ndi)
    thread = threading.Thread(target=video_loop, daemon=True)
    thread.start()
    fit = None
    try:
        while True:
            f = tracker.poll()
            t = time.monotonic_ns()
            for name, mid in zip(TOOLS, f.frame.tolist(), strict=True):
                if mid > 0:
                    got[name].append((mid, t))
            if f.seq % 500 == 0:
                fit = tracker.clock_fit()
    except EndOfStream:
        pass
    finally:
        thread.join(30)
        events = tracker.drain_events()
        stats = tracker.client.stats() if tracker.client else {}
        tracker.stop()
        video.stop()
    body = 12 + 72 + WIDTH * HEIGHT * 3 + 2
    return {
        **got,
        "errors": errors
        + [e["type"] for e in events if e["type"] in ("crc_error", "damaged", "image_dropped")],
        "clock": fit,
        "crc_paths": f"image {crc64_path(body)}, transform {crc64_path(12 + 48 + 60)}",
        "stats": stats,
    }


def _pyigtl_client(address: str, duration_s: float) -> dict:
    """pyigtl's OpenIGTLinkClient, its consumer polling every 10 ms (module docstring)."""
    import pyigtl

    host, port = address.rsplit(":", 1)
    got = {name: [] for name in (*TOOLS, IMAGE)}
    client = pyigtl.OpenIGTLinkClient(host=host, port=int(port))
    t_end = time.monotonic() + duration_s + 5.0
    quiet_since = None
    try:
        while time.monotonic() < t_end:
            msgs = client.get_latest_messages()
            t = time.monotonic_ns()
            for m in msgs:
                if m.device_name in got:
                    got[m.device_name].append((m.message_id, t))
            if msgs:
                quiet_since = None
            else:
                quiet_since = quiet_since or time.monotonic()
                if any(got.values()) and time.monotonic() - quiet_since > 2.0:
                    break  # the stream is over
                time.sleep(0.01)
    finally:
        client.stop()
    return {**got, "errors": [], "clock": None, "crc_paths": "", "stats": {}}


def _latencies(devices, log, received, names) -> tuple[int, int, np.ndarray]:
    """Sent, delivered and the latencies (ms) of the delivered messages of devices ``names``."""
    sent = delivered = 0
    lat = []
    for name in names:
        rows = log[log[:, 0] == devices.index(name)]
        t_send = dict(zip(rows[:, 1].tolist(), rows[:, 2].tolist(), strict=True))
        first = {}
        for mid, t in received[name]:
            first.setdefault(mid, t)
        sent += len(t_send)
        delivered += sum(1 for mid in first if mid in t_send)
        lat += [(t - t_send[mid]) * 1e-6 for mid, t in first.items() if mid in t_send]
    return sent, delivered, np.array(lat)


def _row(label: str, duration_s: float, devices, log, received, cpu_s: float, gate: bool) -> dict:
    n_trk, got_trk, lat = _latencies(devices, log, received, TOOLS)
    n_img, got_img, lat_img = _latencies(devices, log, received, (IMAGE,))
    pct = lambda a, q: float(np.percentile(a, q)) if len(a) else float("nan")  # noqa: E731
    clock = received["clock"]
    row = {
        "what": f"{label}: {len(TOOLS)} tools at {RATE_HZ:g} Hz + {WIDTH}x{HEIGHT} RGB at {FPS:g} fps",
        "duration_s": duration_s,
        "transforms_sent": n_trk,
        "transforms_dropped": n_trk - got_trk,
        "images_sent": n_img,
        "images_dropped": n_img - got_img,
        "latency_ms_p50": pct(lat, 50),
        "latency_ms_p99": pct(lat, 99),
        "latency_ms_max": pct(lat, 100),
        "image_latency_ms_p50": pct(lat_img, 50),
        "image_latency_ms_p99": pct(lat_img, 99),
        "client_cpu_pct": 100 * cpu_s / duration_s,
        "clock_spread_ms_p50": clock.spread_median_ns * 1e-6 if clock else float("nan"),
        "clock_spread_ms_p95": clock.spread_p95_ns * 1e-6 if clock else float("nan"),
        "priority": received["priority"],
        "crc64": received["crc_paths"],
        "errors": "; ".join(received["errors"]),
        "load_avg_1min": os.getloadavg()[0],
    }
    if gate:
        row["target"] = f"0 dropped, p50 < {TARGET_MEDIAN_MS:g} ms, p99 < {TARGET_P99_MS:g} ms"
        row["met"] = bool(
            n_trk > 0
            and row["transforms_dropped"] == 0
            and row["images_dropped"] == 0
            and not received["errors"]
            and row["latency_ms_p50"] < TARGET_MEDIAN_MS
            and row["latency_ms_p99"] < TARGET_P99_MS
        )
    return row


def duration_from(minutes: float | None) -> float:
    """The run length (s): ``minutes`` if given, else ``$ENDOLAB_IGTL_BENCH_S``, else 60 s."""
    if minutes is not None:
        return 60.0 * float(minutes)
    return float(os.environ.get("ENDOLAB_IGTL_BENCH_S", 60.0))


def run(minutes: float | None = None) -> list[dict]:
    """endolab's client at normal priority (the gate), again with its threads at real-time priority (what
    an acquisition process may be configured to do), and pyigtl's client for comparison."""
    duration_s = duration_from(minutes)
    rows = []
    for label, client, realtime, gate in (
        ("endolab", _endolab_client, False, True),
        ("endolab, real-time client", _endolab_client, True, False),
        ("pyigtl", _pyigtl_client, False, False),
    ):
        devices, log, received, cpu_s = _with_peer(duration_s, client, realtime)
        rows.append(_row(label, duration_s, devices, log, received, cpu_s, gate))
    return rows
