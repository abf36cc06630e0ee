"""Fault soak: the NDI emulator injects the fault catalogue at random under a recording (issue 16, item 7).

``run(minutes=10.0)`` records a Polaris Spectra emulated over a pty (frame rate 250 Hz, 4 static,
noise-free passive tools, polled at 250 Hz by :func:`endolab.acquire.record_session`) while a second
thread injects one fault at a time through the emulator's control channel, waits until the recording
has recovered from it, lets it run quietly for 0.3-1 s, and injects the next. A clock drift of
150 ppm runs in the background. ``python -m benchmarks faults --minutes 1`` for a quick look.

What is counted, per fault kind and in total:

* **injected** / **fired**: rules added, and rules the emulator reports having fired.
* **recovered**: within 30 s of the injection, 5 polls in a row with every tool OK (after the
  fault's own duration, for the faults that last).
* **reported**: the recording or the driver shows the fault: the driver's events (CRC error,
  timeout, resync, retry, reconnect, alerts, late bytes ...) or counters (garbage bytes), or the
  recorded frames (tools MISSING, a frame number that stands still, jumps or wraps, a quaternion
  with q0 < 0). **absorbed**: faults with nothing to report when handled (a fragmented reply, a
  reply late but in time, a garbage prefix skipped), counted apart.
* **drift reported**: the driver's frame-clock fit at the end finds the background drift within
  3 standard errors (the fit restarts at each reconnect, so the time since the last one sets its
  precision).
* **poses wrong**: recorded OK poses that differ from the truth by more than 1e-3 mm or 1e-3 deg
  (BX float32); the tools are static and noise-free, so every OK pose is checked. Target 0.
* **polls lost beyond span**: per fault, BX requests the emulator answered minus polls recorded
  (what the fault cost), less the fault's own span in polls (1 for a reply it damages or withholds, k
  for ``no_reply`` of count k, 0 for faults that damage no reply); summed over positive excesses.
  Counted on the emulator's and the recorder's counters, so the host's load cannot change it.
  Target 0.

Faults of the catalogue (spec B.8) not injected, and why: ``wrong_baud`` (on a pty nothing can
bring the device back: a pty carries no BREAK, spec B.3), ``baud_alias_19200`` (the driver never
offers 19 200 baud), ``monitor_conflict`` (Vega over TCP; the driver raises at once by design),
``tool_unplug``/``tool_plug``/``fg_disconnect`` (Aurora, wired tools), ``error_reply`` codes other
than ``0C`` (configuration errors that end a recording by design; ``C5``/``01``/``33`` on BX would
move it to TX for good), ``warning_reply`` (no OKAY among tracking replies). ``ignore_comm`` fires
only on a ``COMM``, so it is injected together with a ``disconnect``.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
from collections import Counter, defaultdict

import numpy as np

from endolab.acquire import LiveTrackerSource, record_session
from endolab.io.emulator_process import EmulatorProcess
from endolab.io.ndi import Timeouts, ToolSpec
from endolab.se3 import random_T, rot_err_deg, to_quat_wxyz, trans_err_mm
from endolab.sim.ndi_device import PROFILES
from endolab.sim.ndi_device.world import Trajectory

RATE_HZ = 250.0
POSE_TOL_MM, POSE_TOL_DEG = 1e-3, 1e-3
RECOVER_TIMEOUT_S = 30.0
DRIFT_PPM = 150.0

#: fault kind -> (rules to inject given (rng, device time s, tool name), lost-poll span, evidence)
#: evidence: "events:<type>|<type>", "stats:<counter>", "missing", "stands_still", "jump", "wraps",
#: "q0_negative", or "" (absorbed: nothing to report)


def _bx(fault, **params):
    return lambda rng, t, tool: [{"fault": fault, "when": {"cmd": "BX"}, **params}]


def _world(fault, **params):
    def rules(rng, t, tool):
        rule = {"fault": fault, "when": {"after_s": t + 0.02}, "duration_s": float(rng.uniform(0.1, 0.6))}
        return [{**rule, "tool": tool, **params}]

    return rules


def _menu():
    return {
        "crc_corrupt": (_bx("crc_corrupt"), 1, "events:ReplyCRCError"),
        "crc_corrupt_header": (_bx("crc_corrupt", part="header"), 1, "events:ReplyCRCError"),
        "drop_bytes": (
            lambda rng, t, tool: [
                {"fault": "drop_bytes", "when": {"cmd": "BX"}, "n": int(rng.integers(1, 9))}
            ],
            1,
            "events:ReplyTimeout|ReplyCRCError|FramingError",
        ),
        "truncate": (
            lambda rng, t, tool: [
                {"fault": "truncate", "when": {"cmd": "BX"}, "n": int(rng.integers(0, 150))}
            ],
            1,
            "events:ReplyTimeout|ReplyCRCError|FramingError",
        ),
        "line_noise": (
            lambda rng, t, tool: [
                {"fault": "line_noise", "when": {"cmd": "BX"}, "n": int(rng.integers(1, 6))}
            ],
            1,
            "events:ReplyCRCError|ReplyTimeout|FramingError",
        ),
        "garbage_prefix": (
            lambda rng, t, tool: [
                {"fault": "garbage_prefix", "when": {"cmd": "BX"}, "n": int(rng.integers(1, 40))}
            ],
            0,
            "stats:garbage_bytes",
        ),
        "duplicate_reply": (_bx("duplicate_reply"), 0, "events:late_bytes_discarded"),
        "stale_reply": (
            lambda rng, t, tool: [
                {"fault": "stale_reply", "when": {"cmd": "BX"}, "delay_s": float(rng.uniform(0.001, 0.05))}
            ],
            0,
            "events:late_bytes_discarded",
        ),
        "fragment": (_bx("fragment", n=7), 0, ""),
        "coalesce": (_bx("coalesce"), 1, "events:ReplyTimeout"),
        "cmd_crc_reject": (_bx("cmd_crc_reject"), 1, "events:retry"),
        "error_reply_0C": (_bx("error_reply", code="0C"), 1, "events:state_lost"),
        "no_reply": (None, None, "events:ReplyTimeout"),  # count k: span k (see _rules)
        "slow_reply_in_time": (_bx("slow_reply", delay_s=0.1), 0, ""),
        "slow_reply_late": (_bx("slow_reply", delay_s=1.0), 1, "events:ReplyTimeout"),
        "device_reset": (_bx("device_reset"), 1, "events:reset"),
        "disconnect": (_bx("disconnect"), 1, "events:disconnect"),
        "usb_replug": (
            lambda rng, t, tool: [
                {"fault": "usb_replug", "when": {"cmd": "BX"}, "absent_s": float(rng.uniform(0.2, 1.0))}
            ],
            1,
            "events:disconnect|replug",
        ),
        "ignore_comm_on_reconnect": (
            lambda rng, t, tool: [
                {"fault": "ignore_comm", "when": {"cmd": "COMM"}},
                {"fault": "device_reset", "when": {"cmd": "BX"}},  # back at 9600: the reconnect sends COMM
            ],
            1,
            "events:comm_failed",
        ),
        "occlude": (_world("occlude"), 0, "missing"),
        "tool_out_of_volume": (_world("tool_out_of_volume"), 0, "missing"),
        "partial_out_of_volume": (_world("partial_out_of_volume"), 0, "missing"),
        "ir_interference": (_world("ir_interference"), 0, "missing"),
        "quat_sign_flip": (_world("quat_sign_flip"), 0, "q0_negative"),
        "frame_repeat": (_world("frame_repeat"), 0, "stands_still"),
        "diagnostic_pending": (_world("diagnostic_pending"), 0, "events:alerts"),
        "frame_skip": (
            lambda rng, t, tool: [
                {"fault": "frame_skip", "when": {"after_s": t + 0.02}, "n": int(rng.integers(50, 500))}
            ],
            0,
            "jump",
        ),
        "frame_wrap": (_frame_wrap, 0, "wraps"),
    }


def _frame_wrap(rng, t, tool):
    n = int(rng.integers(3, 50))  # the counter wraps n frames on: the slot lasts until then
    return [{"fault": "frame_wrap", "when": {"after_s": t + 0.02}, "n": n, "duration_s": n / RATE_HZ + 0.05}]


def _rules(kind, rng, t_s, tool):
    """The rules of one injection of ``kind``, and its span in lost polls."""
    make, span, _ = _menu()[kind]
    if kind == "no_reply":
        k = int(rng.integers(1, 6))
        return [{"fault": "no_reply", "when": {"cmd": "BX"}, "count": k}], k
    return make(rng, t_s, tool), span


def _scenario(seed: int) -> tuple[dict, dict]:
    """4 static passive tools with distinct rotations near the middle of the Spectra's volume."""
    depth = PROFILES["spectra"].tracker_spec.volume.mid_depth_mm
    q, _ = to_quat_wxyz(random_T(np.random.default_rng(seed), 4, max_trans_mm=1.0))
    tools, truth = [], {}
    for i in range(4):
        pose = {"t_mm": [80.0 * (i - 1.5), 10.0 * i, -depth], "q": [float(v) for v in q[i]]}
        name = f"tool{i}"
        tools.append(
            {
                "name": name,
                "kind": "passive",
                "part_number": f"SOAK-{i}",
                "geometry": "generic_scope_marker" if i == 0 else "generic_4_marker",
                "trajectory": {"type": "static", "pose": pose},
            }
        )
        truth[name] = Trajectory.from_spec({"type": "static", "pose": pose}).pose(0.0)[0]
    sc = {
        "frame_rate_hz": RATE_HZ,
        "noise": False,
        "seed": seed,
        "tools": tools,
        "faults": [{"fault": "clock_drift", "ppm": DRIFT_PPM}],
    }
    return sc, truth


class _Probe(LiveTrackerSource):
    """The recorded source, watched: every poll is checked against the truth and noted (one lock)."""

    def __init__(self, url, tools, truth, **options):
        super().__init__(url, tools, **options)
        self.truth, self.lock = truth, threading.Lock()
        self.polls = self.poses_checked = self.poses_wrong = self.ok_streak = 0
        self.log: list[tuple] = []  # (t_rx_ns, frames, states, q0 < 0 per tool)
        self.events: list[dict] = []

    def poll(self):
        with self.lock:
            f = super().poll()
            self.polls += 1
            ok = [s == "OK" for s in f.state]
            for i, name in enumerate(f.tools):
                if ok[i]:
                    T = f.pose(name)
                    self.poses_checked += 1
                    wrong = (
                        trans_err_mm(T, self.truth[name]) > POSE_TOL_MM
                        or rot_err_deg(T, self.truth[name]) > POSE_TOL_DEG
                    )
                    self.poses_wrong += bool(wrong)
            self.ok_streak = self.ok_streak + 1 if all(ok) and len(ok) == len(self.truth) else 0
            self.log.append((f.t_rx_ns, tuple(int(v) for v in f.frame), f.state, tuple(f.q_wxyz[:, 0] < 0)))
        return f

    def drain_events(self):
        events = super().drain_events()
        self.events.extend(events)
        return events

    def stop(self) -> None:
        if self.tracker is not None:  # what the driver says at the end, before it is closed
            self.final_fit, self.final_stats = self.tracker.clock_fit(), dict(self.tracker.stats.__dict__)
        super().stop()


def _inject_loop(emu, probe, rng, t_end, slots, done) -> None:
    """One fault at a time until ``t_end`` (module docstring); each slot's counters under the lock."""
    kinds = sorted(_menu())
    while probe.polls == 0 and not done.is_set():
        time.sleep(0.05)
    names = sorted(probe.truth)
    while not done.is_set() and time.monotonic() < t_end - 5.0:
        time.sleep(float(rng.uniform(0.3, 1.0)))
        kind = kinds[int(rng.integers(len(kinds)))]
        with probe.lock:
            state = emu.control("get_state")
            rules, span = _rules(kind, rng, state["t_s"], names[int(rng.integers(len(names)))])
            slot = {
                "kind": kind,
                "span": span,
                "t0_ns": time.monotonic_ns(),
                "bx0": state["commands"].get("BX", 0),
                "polls0": probe.polls,
                "fired0": sum(state["faults"].values()),
                "garbage0": probe.tracker.stats.garbage_bytes if probe.tracker else 0,
            }
            for rule in rules:
                emu.control("inject", **rule)
        slot["recovered"], slot["fired"] = _await_recovery(emu, probe, rules, slot, done)
        with probe.lock:
            state = emu.control("get_state")
            slot.update(
                t1_ns=time.monotonic_ns(),
                bx1=state["commands"].get("BX", 0),
                polls1=probe.polls,
                garbage1=probe.tracker.stats.garbage_bytes if probe.tracker else 0,
            )
            emu.control("clear_faults")
        slots.append(slot)


def _await_recovery(emu, probe, rules, slot, done) -> tuple[bool, bool]:
    """Wait until the fault fired (and its duration ended) and 5 polls in a row were all OK."""
    t0 = time.monotonic()
    lasts = max((float(r.get("duration_s", 0.0)) for r in rules), default=0.0)
    fired = False
    while time.monotonic() - t0 < RECOVER_TIMEOUT_S and not done.is_set():
        if not fired:
            fired = sum(emu.control("get_state")["faults"].values()) > slot["fired0"]
            if fired:
                t_fired, streak_at_fire = time.monotonic(), probe.polls
        elif (
            time.monotonic() - t_fired >= lasts + 0.05
            and probe.polls > streak_at_fire + 5
            and probe.ok_streak >= 5
        ):
            return True, True
        time.sleep(0.02)
    return False, fired


def _evidence(slot, probe, events_by_type) -> bool | None:
    """Whether a slot's fault shows in what the recording and the driver report (None: absorbed)."""
    kind = _menu()[slot["kind"]][2]
    if not kind:
        return None
    t0, t1 = slot["t0_ns"], slot["t1_ns"]
    if kind.startswith("events:"):
        return any(
            t0 <= t <= t1 for typ in kind.split(":", 1)[1].split("|") for t in events_by_type.get(typ, ())
        )
    if kind.startswith("stats:"):
        return slot["garbage1"] > slot["garbage0"]
    rows = [r for r in probe.log if t0 <= r[0] <= t1]
    if kind == "missing":
        return any("MISSING" in r[2] for r in rows)
    if kind == "q0_negative":
        return any(any(r[3]) for r in rows)
    frames = np.array([r[1][0] for r in rows], np.int64)
    t = np.array([r[0] for r in rows], np.int64)
    if len(frames) < 2:
        return False
    if kind == "wraps":
        return bool(np.any(np.diff(frames) < 0))
    if kind == "jump":
        return bool(np.max(np.diff(frames)) >= 50)
    # stands_still: one frame number held for >= 50 ms (a frame lasts 4 ms)
    change = np.flatnonzero(np.diff(frames) != 0)
    edges = np.concatenate([[0], change + 1, [len(frames)]])
    held = max((t[e - 1] - t[s]) for s, e in zip(edges[:-1], edges[1:], strict=True))
    return bool(held >= 50e6)


def soak(duration_s: float, seed: int = 0) -> list[dict]:
    """Record for ``duration_s`` under random faults; rows per fault kind and a total (module docstring)."""
    sc, truth = _scenario(seed)
    rng = np.random.default_rng([seed, 0x50AC])
    slots: list[dict] = []
    done = threading.Event()
    ended_by = "the end of the run"
    with EmulatorProcess("spectra", "pty", scenario=sc, realtime=True, start_timeout_s=120) as emu:
        tools = [ToolSpec(n, rom=emu.roms[n]) for n in emu.tools]
        probe = _Probe(emu.url, tools, truth, timeouts=Timeouts(), port_finder=emu.comports, dev="ndi0")
        t_end = time.monotonic() + duration_s
        injector = threading.Thread(
            target=_inject_loop, args=(emu, probe, rng, t_end, slots, done), daemon=True, name="faults"
        )
        injector.start()
        with tempfile.TemporaryDirectory() as tmp:
            try:
                summary = record_session(tmp, probe, duration_s=duration_s, poll_rate_hz=RATE_HZ)
                polls, seconds = summary.n_polls, summary.duration_s
            except Exception as exc:  # noqa: BLE001 -- a recording that ends on an error is a result here
                ended_by, polls, seconds = f"{type(exc).__name__}: {exc}", probe.polls, duration_s
            finally:
                done.set()
                injector.join(RECOVER_TIMEOUT_S + 10)
    fit, stats = getattr(probe, "final_fit", None), getattr(probe, "final_stats", {})
    return _rows(slots, probe, polls, seconds, ended_by, fit, stats)


def _rows(slots, probe, polls, seconds, ended_by, fit, stats) -> list[dict]:
    events_by_type = defaultdict(list)
    for e in probe.events:
        events_by_type[e["type"]].append(e["t_ns"])
    per = defaultdict(Counter)
    for s in slots:
        c = per[s["kind"]]
        lost = (s["bx1"] - s["bx0"]) - (s["polls1"] - s["polls0"])
        reported = _evidence(s, probe, events_by_type)
        c["injected"] += 1
        c["fired"] += s["fired"]
        c["recovered"] += s["recovered"]
        c["reported"] += bool(reported)
        c["absorbed"] += reported is None
        c["polls_lost"] += lost
        c["own_span_polls"] += s["span"]
        c["lost_beyond_span"] += max(0, lost - s["span"])
    rows = [{"fault": k, **dict(v)} for k, v in sorted(per.items())]
    total = Counter()
    for r in rows:
        total.update({k: v for k, v in r.items() if k != "fault"})
    # the driver's frame-clock fit restarts at every reconnect: the last one's span sets its precision
    se = fit.drift_se_ppm if fit is not None else None
    drift_ok = se is not None and abs(fit.drift_ppm - DRIFT_PPM) <= 3 * se
    rows.append(
        {
            "fault": f"total ({len(slots)} faults of {len(per)} kinds; clock drift {DRIFT_PPM:g} ppm)",
            **dict(total),
            "poses_checked": probe.poses_checked,
            "poses_wrong": probe.poses_wrong,
            "polls": polls,
            "minutes": seconds / 60,
            "fit_drift_ppm": fit.drift_ppm if fit else float("nan"),
            "fit_drift_se_ppm": se if se is not None else float("nan"),
            "drift_reported": drift_ok,
            "reconnects": stats.get("reconnects", 0),
            "crc_errors": stats.get("crc_errors", 0),
            "timeouts": stats.get("timeouts", 0),
            "ended_by": ended_by,
            "load_avg_1min": os.getloadavg()[0],
            "target": "poses wrong 0, lost beyond span 0, every fault recovered",
            "met": probe.poses_wrong == 0
            and total["lost_beyond_span"] == 0
            and total["recovered"] == total["injected"]
            and ended_by == "the end of the run",
        }
    )
    return rows


def run(minutes: float = 10.0) -> list[dict]:
    """The fault soak for ``minutes`` (``python -m benchmarks faults --minutes M``)."""
    return soak(60.0 * minutes)


if __name__ == "__main__":
    import sys

    for row in run(float(sys.argv[1]) if len(sys.argv) > 1 else 10.0):
        print(row)
