"""The NDI driver against the emulated device: bring-up, tracking, and every fault of the catalogue.

Most tests run the device model in-process behind a pyserial-like loopback port (the model's
virtual clock makes delays of seconds take milliseconds, and the host's clock is virtual too, so the
counts do not depend on the machine's load: ``HostClock``); a few run the emulator as a separate
process over a real pty and TCP socket. Tolerances are the protocol's quantisation: TX 0.01 mm and
1e-4 per quaternion component (half an LSB each), BX float32.
"""

import heapq
import itertools
import time
from dataclasses import replace

import numpy as np
import pytest
import serial

from endolab.errors import DeviceError, InputError
from endolab.io.emulator_process import EmulatorProcess
from endolab.io.ndi import NdiTracker, Timeouts, ToolSpec
from endolab.se3 import rot_err_deg, trans_err_mm
from endolab.sim.ndi_device import PROFILES, build_device
from endolab.sim.ndi_device.scenario import tool_roms
from tests.helpers.tolerances import TOL

FAST = Timeouts().scaled(0.05)  # the loopback answers at once; delays below are virtual (scale 1000)
TX_POS_MM, TX_ROT_DEG = 0.005 * np.sqrt(3), 0.03
BX_POS_MM, BX_ROT_DEG = TOL.bx_trans_mm, TOL.bx_rot_deg


class HostClock:
    """The host's ``time.monotonic`` and ``time.sleep`` in a loopback test: virtual, never the wall clock.

    Host time moves only when the host waits: in ``time.sleep`` or in a port read that finds nothing to
    read (:class:`LoopbackPort`). A reply ``d`` device seconds after its command then arrives ``d / scale``
    host seconds later, and the driver's deadlines count those seconds, however slowly the test process
    runs: a loaded machine changes no count of timeouts, drops or resyncs.
    """

    def __init__(self, monkeypatch):
        self._monkeypatch, self.now_s = monkeypatch, None

    def engage(self) -> None:
        """Put ``time.monotonic``/``time.sleep`` on this clock (once per test; undone at its teardown)."""
        if self.now_s is None:
            self.now_s = time.monotonic()  # continue from the wall clock: no deadline moves backwards
            self._monkeypatch.setattr(time, "monotonic", self.monotonic)
            self._monkeypatch.setattr(time, "sleep", self.sleep)

    def monotonic(self) -> float:
        return self.now_s

    def sleep(self, seconds: float) -> None:
        self.now_s += max(float(seconds), 0.0)


_HOST_CLOCK: list[HostClock] = []  # the running test's clock (set by the autouse fixture below)


@pytest.fixture(autouse=True)
def host_clock(monkeypatch):
    """A :class:`HostClock` per test, engaged by the first :class:`LoopbackPort` it opens.

    The emulator-process tests (real pty and TCP) open none and keep the wall clock.
    """
    _HOST_CLOCK.append(HostClock(monkeypatch))
    yield _HOST_CLOCK[-1]
    _HOST_CLOCK.pop()


class LoopbackPort:
    """A pyserial-like port whose far end is an in-process ``NdiDeviceModel``, paced on virtual time.

    Each reply is queued at the host time it arrives (``HostClock`` now, plus the device's delays over its
    clock scale) with the device time it was sent at; a read delivers what is due, or waits in host time
    for the next reply up to its ``timeout``. Opening one engages the test's :class:`HostClock`.
    """

    def __init__(self, device):
        self.dev, self.baudrate, self.rtscts, self.timeout = device, 9600, False, 0.02
        self.q, self.buf, self.broken, self._n = [], bytearray(), False, itertools.count()
        self.is_open = True
        self.latency_s = None
        self.host = _HOST_CLOCK[-1]
        self.host.engage()

    def _schedule(self, outs):
        t, vt = self.host.now_s, self.dev.clock.now()
        if outs and self.latency_s is not None:  # transport latency, in device seconds
            lat = self.latency_s()
            t, vt = t + self.dev.clock.real_delay(lat), vt + lat
        for o in outs:
            t += self.dev.clock.real_delay(o.delay_s)
            vt += o.delay_s
            heapq.heappush(self.q, (t, next(self._n), o, vt))

    def _deliver(self):
        while self.q and self.q[0][0] <= self.host.now_s:
            _, _, o, vt = heapq.heappop(self.q)
            self.dev.clock.advance_to(vt)
            if o.close:
                self.broken = True
                return
            self.buf += o.data
            if o.baud_after:
                self.dev.baud = o.baud_after

    def _check(self):
        if self.broken or not self.is_open:
            raise serial.SerialException("device disconnected")

    def write(self, data):
        self._check()
        self._schedule(self.dev.feed(bytes(data), self.baudrate))
        return len(data)

    def flush(self):
        pass

    @property
    def in_waiting(self):
        self._deliver()
        self._check()
        return len(self.buf)

    def read(self, n=1):
        end = self.host.now_s + self.timeout
        while True:
            self._deliver()
            self._check()
            if self.buf or self.host.now_s >= end:
                out = bytes(self.buf[:n])
                del self.buf[:n]
                return out
            self.host.now_s = min(self.q[0][0], end) if self.q else end  # wait for the next reply

    def send_break(self, duration=0.25):
        self.q.clear()
        self.buf.clear()
        self._schedule(self.dev.break_())

    def close(self):
        self.is_open = False


SCOPE_T = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -300.0], [0, 0, 0, 1]])


def scene(device="aurora", faults=(), **kw):
    z = -round(PROFILES[device].tracker_spec.volume.mid_depth_mm)
    tools = [
        {
            "name": "scope",
            "port": 1,
            "part_number": "P-SCOPE",
            "trajectory": {"type": "static", "pose": {"t_mm": [0, 0, z], "q": [1, 0, 0, 0]}},
        },
        {
            "name": "ref",
            "port": 2,
            "part_number": "P-REF",
            "trajectory": {
                "type": "static",
                "pose": {"t_mm": [12.345, -6.789, z + 40], "q": [0.9238795, 0.0, 0.3826834, 0.0]},
            },
        },
    ]
    sc = {
        "device": device,
        "noise": False,
        "tools": tools,
        "faults": list(faults),
        "clock": {"mode": "virtual", "scale": 1000, "step_on_poll": True},
    }
    sc.update(kw)
    return build_device(sc)


def tracker(dev, *, connect=True, **kw):
    roms = tool_roms(dev.world)
    tools = [
        ToolSpec(t.name, rom=roms.get(t.name), priority="S" if t.name == "ref" else "D")
        for t in dev.world.tools
    ]
    ports = []

    def opener(url, **_):
        ports.append(LoopbackPort(dev))
        return ports[-1]

    trk = NdiTracker("loop://", tools=tools, timeouts=kw.pop("timeouts", FAST), opener=opener, **kw)
    trk.ports = ports
    if connect:
        trk.connect()
        trk.setup_tools()
        trk.start()
    return trk


def truth(dev, name):
    return dev.world.tool(name).trajectory.pose(0.0)[0]


def assert_true_poses(dev, frame, pos_mm, rot_deg):
    assert frame.state == ("OK", "OK"), frame.state
    for name in frame.tools:
        assert trans_err_mm(frame.pose(name), truth(dev, name)) <= pos_mm
        assert rot_err_deg(frame.pose(name), truth(dev, name)) <= rot_deg


# ---- bring-up and tracking --------------------------------------------------------------------------


@pytest.mark.parametrize("device", ["aurora", "spectra", "vicra", "vega"])
def test_bring_up_and_track_bx(device):
    dev = scene(device)
    trk = tracker(dev)
    assert dev.baud == (115200 if device != "vega" else 9600) or not dev.profile.serial
    assert trk.info.apirev == dev.profile.apirev and trk.info.freeze_tag == dev.profile.freeze_tag
    frames = [trk.poll() for _ in range(5)]
    assert all(f.reply == "BX" for f in frames)
    assert_true_poses(dev, frames[-1], BX_POS_MM, BX_ROT_DEG)
    step = dev.profile.frame_step
    assert np.all(np.diff([f.frame[0] for f in frames]) == step)
    assert all(f.t_rx_ns >= f.t_tx_ns for f in frames)
    assert trk.stats.crc_errors == trk.stats.dropped_frames == 0


def test_tx_poses_within_tx_quantisation():
    dev = scene("spectra")
    trk = tracker(dev, reply="TX")
    f = trk.poll()
    assert f.reply == "TX"
    assert_true_poses(dev, f, TX_POS_MM, TX_ROT_DEG)
    assert np.all(np.abs(f.q_wxyz[1] - [0.9238795, 0.0, 0.3826834, 0.0]) <= 0.5e-4 + 1e-12)


def test_command_sequence_of_bring_up():
    dev = scene("spectra")
    tracker(dev)
    c = dev.stats.commands
    assert c["INIT"] >= 1 and c["COMM"] == 1 and c["PHRQ"] == 2 and c["PVWR"] == 2 * 12
    assert c["PINIT"] == 2 and c["PENA"] == 2 and c["TSTART"] == 1


def test_duplicate_frames_are_flagged_when_polling_faster_than_the_device():
    dev = scene("aurora", clock={"mode": "virtual", "scale": 1000, "step_on_poll": False})
    trk = tracker(dev)
    a, b = trk.poll(), trk.poll()
    assert not a.dup.any() and b.dup.all() and np.array_equal(a.frame, b.frame)
    dev.clock.advance(1 / 40)
    c = trk.poll()
    assert not c.dup.any() and np.all(c.frame - b.frame == 8)


def test_bx_quirk_firmware_uses_tx():
    dev = scene("aurora")
    dev.profile = replace(dev.profile, ver0=dev.profile.ver0.replace("Rev 009.000", "Rev 008.000"))
    trk = tracker(dev)
    assert trk.poll().reply == "TX"
    assert any(e["type"] == "reply_mode" for e in trk.drain_events())


def test_bx_rejected_falls_back_to_tx():
    dev = scene(
        "aurora", faults=[{"fault": "error_reply", "when": {"cmd": "BX"}, "code": "C5", "count": None}]
    )
    trk = tracker(dev)
    f = trk.poll()
    assert f.reply == "TX"
    assert_true_poses(dev, f, TX_POS_MM, TX_ROT_DEG)


# ---- device errors and warnings --------------------------------------------------------------------------


def test_pinit_error_is_typed_with_code_meaning_and_advice():
    dev = scene("aurora", faults=[{"fault": "error_reply", "when": {"cmd": "PINIT"}, "code": "13"}])
    trk = tracker(dev, connect=False)
    trk.connect()
    with pytest.raises(DeviceError, match="ERROR13.*PVWR") as info:
        trk.setup_tools()
    assert info.value.code == "13" and "initialise" in info.value.meaning


def test_warning_is_success_and_logged():
    dev = scene("spectra", faults=[{"fault": "warning_reply", "when": {"cmd": "PENA"}, "code": "02"}])
    trk = tracker(dev)
    assert trk.stats.warnings == 1
    assert any(e["type"] == "warning" and e["detail"]["code"] == "02" for e in trk.drain_events())


def test_command_crc_reject_is_resent():
    dev = scene("aurora", faults=[{"fault": "cmd_crc_reject", "when": {"cmd": "PHSR"}}])
    trk = tracker(dev)
    assert trk.poll().state == ("OK", "OK")


def test_poll_before_start_says_what_to_do():
    trk = tracker(scene("aurora"), connect=False)
    trk.connect()
    with pytest.raises(DeviceError, match="start"):
        trk.poll()


# ---- link faults during tracking: survived, counted, never a corrupted pose --------------------------


@pytest.mark.parametrize(
    "fault,params,counter",
    [
        ("crc_corrupt", {}, "crc_errors"),
        ("crc_corrupt", {"part": "header"}, "crc_errors"),
        ("drop_bytes", {"n": 3}, "timeouts"),
        ("truncate", {"n": 20}, "timeouts"),
        ("garbage_prefix", {"n": 11}, "garbage_bytes"),
        ("fragment", {"n": 7}, None),
        ("no_reply", {}, "timeouts"),
        ("duplicate_reply", {}, "garbage_bytes"),
    ],
)
def test_link_faults_are_survived(fault, params, counter):
    dev = scene("spectra", faults=[{"fault": fault, "when": {"cmd": "BX", "nth": 3}, **params}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(6)]
    for f in frames:
        assert_true_poses(dev, f, BX_POS_MM, BX_ROT_DEG)
    if counter:
        assert getattr(trk.stats, counter) >= 1
    assert trk.stats.reconnects == 0


def test_tx_crc_fault_survived():
    dev = scene("aurora", faults=[{"fault": "crc_corrupt", "when": {"cmd": "TX", "nth": 2}}])
    trk = tracker(dev, reply="TX")
    for _ in range(4):
        assert_true_poses(dev, trk.poll(), TX_POS_MM, TX_ROT_DEG)
    assert trk.stats.crc_errors == 1


def test_slow_reply_within_deadline_in_virtual_time():
    # 5 s of device time at scale 1000 is 5 ms of real time: a timing fault tested in milliseconds
    dev = scene("aurora", faults=[{"fault": "slow_reply", "when": {"cmd": "BX", "nth": 2}, "delay_s": 5.0}])
    trk = tracker(dev)
    t0 = time.monotonic()
    trk.poll(), trk.poll()
    assert time.monotonic() - t0 < 1.0 and trk.stats.timeouts == 0
    assert dev.clock.now() >= 5.0


def test_persistent_silence_raises_typed_error():
    dev = scene("aurora")
    trk = tracker(dev)
    dev.faults.add({"fault": "no_reply", "count": None})
    with pytest.raises(DeviceError, match="reconnect"):
        trk.poll()


def test_device_reset_triggers_bring_up_again():
    dev = scene("aurora", faults=[{"fault": "device_reset", "when": {"cmd": "BX", "nth": 2}}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(3)]
    assert trk.stats.reconnects == 1
    assert all(f.state == ("OK", "OK") for f in frames)
    assert dev.baud == 115200


def test_disconnect_reconnects():
    dev = scene("spectra", faults=[{"fault": "disconnect", "when": {"cmd": "BX", "nth": 2}}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(3)]
    assert trk.stats.reconnects == 1 and len(trk.ports) == 2
    assert_true_poses(dev, frames[-1], BX_POS_MM, BX_ROT_DEG)
    assert any(e["type"] == "disconnect" for e in trk.drain_events())


def test_ignored_comm_is_renegotiated():
    dev = scene("aurora", faults=[{"fault": "ignore_comm", "when": {"cmd": "COMM"}}])
    trk = tracker(dev)
    assert dev.baud == 115200 and dev.stats.commands["COMM"] == 2
    assert trk.poll().state == ("OK", "OK")


def test_device_left_at_high_baud_is_found():
    dev = scene("aurora")
    tracker(dev)  # leaves the device at 115200
    trk = tracker(dev)  # a new session opens at 9600 first
    assert trk.poll().state == ("OK", "OK")


# ---- world faults ------------------------------------------------------------------------------------------


def test_missing_and_out_of_volume_are_nan_with_status():
    dev = scene(
        "spectra",
        faults=[
            {"fault": "occlude", "tool": "scope", "count": None},
            {"fault": "tool_out_of_volume", "tool": "ref", "count": None},
        ],
    )
    f = tracker(dev).poll()
    assert f.state == ("MISSING", "MISSING")
    assert np.isnan(f.T_tracker_tool).all() and np.isnan(f.q_wxyz).all()
    assert f.port_status.tolist() == [0x31, 0x71] and (f.frame > 0).all()
    g = tracker(dev, report_out_of_volume=True).poll()
    assert g.state == ("MISSING", "OOV") and np.isnan(g.pose("ref")).all() and np.isfinite(g.q_wxyz[1]).all()


def test_unplug_and_plug_reenumerate():
    dev = scene("aurora")
    trk = tracker(dev)
    trk.poll()
    dev.unplug("ref")
    f = trk.poll()
    assert f.state == ("OK", "DISABLED") and f.port_status[1] == -1 and np.isnan(f.pose("ref")).all()
    dev.plug("ref")
    trk.poll()  # system status bit 6: re-enumeration is scheduled
    g = trk.poll()
    assert g.state == ("OK", "OK")
    assert {e["type"] for e in trk.drain_events()} >= {"unplug", "plug", "enumerate"}


def test_frame_skip_is_counted_as_dropped():
    dev = scene("spectra", faults=[{"fault": "frame_skip", "n": 10, "when": {"after_s": 0.05}}])
    trk = tracker(dev)
    for _ in range(6):
        trk.poll()
    assert trk.stats.dropped_frames == 2 * 10  # two tools


def test_sign_flipped_quaternion_gives_the_same_pose():
    dev = scene("spectra", faults=[{"fault": "quat_sign_flip", "tool": "ref", "count": None}])
    f = tracker(dev).poll()
    assert f.q_wxyz[1, 0] < 0
    assert_true_poses(dev, f, BX_POS_MM, BX_ROT_DEG)


# ---- separate process: real pty and TCP transports ----------------------------------------------------


@pytest.mark.slow  # the emulator in a separate process
@pytest.mark.parametrize("device,transport", [("aurora", "pty"), ("vega", "tcp:0")])
def test_emulator_process_pty_and_tcp(device, transport):
    sc = {"noise": False, "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True}}
    with EmulatorProcess(device, transport, scenario=sc) as emu:
        tools = [ToolSpec(n, rom=emu.roms.get(n)) for n in emu.tools]
        with NdiTracker(emu.url, tools=tools, timeouts=Timeouts().scaled(0.2)) as trk:
            trk.connect()
            trk.setup_tools()
            trk.start()
            frames = [trk.poll() for _ in range(10)]
            assert all(f.state == ("OK", "OK") for f in frames)
            state = emu.control("get_state")
            assert state["mode"] == "TRACKING"
            if transport == "pty":
                assert state["baud"] == 115200  # the pty shows the host's baud rate to the device
            emu.control("disconnect")
            g = trk.poll()
            assert g.state == ("OK", "OK") and trk.stats.reconnects == 1


def test_frame_counter_wrap_is_not_a_gap():
    dev = scene("spectra", faults=[{"fault": "frame_wrap", "n": 2}])
    trk = tracker(dev)
    frames = [int(trk.poll().frame[0]) for _ in range(5)]
    assert 0 in frames and max(frames) > 1 << 31
    assert trk.stats.dropped_frames == 0


def test_late_duplicate_and_line_noise_never_corrupt_a_pose():
    dev = scene(
        "spectra",
        faults=[
            {"fault": "stale_reply", "when": {"cmd": "BX", "nth": 2}, "delay_s": 0.002},
            {"fault": "line_noise", "when": {"cmd": "BX", "nth": 4}, "n": 4},
        ],
    )
    trk = tracker(dev)
    for _ in range(8):
        f = trk.poll()
        assert_true_poses(dev, f, BX_POS_MM, BX_ROT_DEG)


def test_partial_out_of_volume_and_alerts():
    dev = scene(
        "spectra",
        faults=[
            {"fault": "partial_out_of_volume", "tool": "ref", "count": None},
            {"fault": "diagnostic_pending", "when": {"after_s": 0.05}, "duration_s": 0.01},
        ],
    )
    trk = tracker(dev)
    states = [trk.poll().state for _ in range(4)]
    assert states[-1] == ("OK", "MISSING")
    assert any(e["type"] == "alerts" for e in trk.drain_events())


def test_19200_is_never_offered():
    with pytest.raises(InputError, match="baud must be one of"):
        NdiTracker("loop://", baud=19200)


@pytest.mark.slow  # the emulator in a separate process
def test_cli_devices_probes_the_emulator():
    import subprocess
    import sys

    with EmulatorProcess("aurora", "pty") as emu:
        out = subprocess.run(
            [sys.executable, "-m", "endolab", "devices", "--no-probe", "--probe", emu.url],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
    assert f"probe {emu.url}: NDI D.001.008 AURORA Rev 009.000" in out


# ---- B.8 rows not covered above ------------------------------------------------------------------------


def test_monitor_conflict_is_a_typed_error_without_retry_or_reconnect():
    from endolab.io.ndi.protocol import MonitorConnectionError

    dev = scene("vega", faults=[{"fault": "monitor_conflict", "when": {"cmd": "INIT"}}])
    # the loopback looks like a serial line, so the driver sends COMM; the Vega's roles still apply
    trk = tracker(dev, connect=False)
    with pytest.raises(MonitorConnectionError, match="ERROR39.*Master connection.*close that") as info:
        trk.connect()  # a Monitor may INIT (nothing loaded: OKAY); its COMM is refused
    assert info.value.code == "39" and dev.stats.commands["INIT"] == 1
    assert dev.stats.commands["COMM"] == 1 and trk.stats.reconnects == 0 and len(trk.ports) == 1
    with pytest.raises(MonitorConnectionError):  # reconnecting cannot win the Master role either
        trk.reconnect()
    assert len(trk.ports) == 2  # one attempt, not a retry loop


@pytest.mark.slow  # the emulator in a separate process
def test_second_tcp_connection_is_a_monitor_and_the_master_keeps_tracking():
    import socket

    from endolab.io.ndi import check_ascii_reply, encode_command
    from endolab.io.ndi.protocol import MonitorConnectionError

    sc = {"noise": False, "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True}}
    with EmulatorProcess("vega", "tcp:0", scenario=sc) as emu:
        tools = [ToolSpec(n, rom=emu.roms.get(n)) for n in emu.tools]
        with NdiTracker(emu.url, tools=tools, timeouts=Timeouts().scaled(0.2)) as master:
            master.connect()
            master.setup_tools()
            master.start()
            assert master.poll().state == ("OK", "OK")
            with pytest.raises(InputError, match="already connected.*Monitor"):
                NdiTracker(emu.url.replace("socket://", "tcp://")).open()  # single master per process
            port = int(emu.url.rsplit(":", 1)[1])
            with socket.create_connection(("127.0.0.1", port), timeout=2) as other:  # another program

                def ask(name, params=""):
                    other.sendall(encode_command(name, params))
                    buf = b""
                    while not buf.endswith(b"\r"):
                        buf += other.recv(4096)
                    return check_ascii_reply(buf, name)

                assert ask("INIT").warning == "06"  # Monitor INIT while tracking [VEGA p.179]
                with pytest.raises(MonitorConnectionError, match="ERROR39"):
                    ask("PHRQ", "*********1****")
                assert ask("ECHO", "ABCD").text == "ABCD"
            other_trk = NdiTracker(f"socket://localhost:{port}", tools=tools, timeouts=Timeouts().scaled(0.2))
            with other_trk:
                other_trk.connect()
                with pytest.raises(MonitorConnectionError, match="Master"):
                    other_trk.setup_tools()
            assert master.poll().state == ("OK", "OK") and master.stats.reconnects == 0
            assert emu.control("get_state")["mode"] == "TRACKING"


@pytest.mark.parametrize(
    "device,transport",
    [("spectra", None), pytest.param("vega", "tcp:0", marks=pytest.mark.slow)],  # tcp: a separate process
)
def test_coalesced_replies_are_split_by_the_stream_parser(device, transport):
    fault = {"fault": "coalesce", "when": {"cmd": "BX", "nth": 3}}
    if transport is None:
        dev = scene(device, faults=[fault])
        trk = tracker(dev)
        frames = [trk.poll() for _ in range(6)]
        for f in frames:
            assert_true_poses(dev, f, BX_POS_MM, BX_ROT_DEG)
        stats = trk.stats
    else:
        sc = {
            "noise": False,
            "faults": [fault],
            "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True},
        }
        with EmulatorProcess(device, transport, scenario=sc) as emu:
            tools = [ToolSpec(n, rom=emu.roms.get(n)) for n in emu.tools]
            with NdiTracker(emu.url, tools=tools, timeouts=Timeouts().scaled(0.2)) as trk:
                trk.connect()
                trk.setup_tools()
                trk.start()
                assert all(trk.poll().state == ("OK", "OK") for _ in range(6))
                stats = trk.stats
    # the held BX reply arrived in one write with the ECHO reply: found, skipped, no reconnect
    assert stats.timeouts == 1 and stats.reconnects == 0
    assert any(e["type"] == "resync" and e["detail"]["skipped_bytes"] > 0 for e in trk.drain_events())


def test_frame_repeat_is_flagged_dup_not_dropped():
    dev = scene("spectra", faults=[{"fault": "frame_repeat", "when": {"after_s": 0.05}, "duration_s": 0.05}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(12)]
    assert sum(f.dup.all() for f in frames) >= 2 and trk.stats.duplicate_frames >= 4
    # when the counter moves again it jumps to the current frame: those numbers were never sent
    steps = np.diff([int(f.frame[0]) for f in frames if not f.dup.all()])
    assert trk.stats.dropped_frames == 2 * int(np.sum(steps - 1))


def test_ir_interference_is_missing_with_port_status_bit_9():
    from endolab.io.ndi.protocol import port_status_flags

    dev = scene("spectra", faults=[{"fault": "ir_interference", "tool": "scope", "count": None}])
    f = tracker(dev).poll()
    assert f.state == ("MISSING", "OK") and np.isnan(f.pose("scope")).all()
    assert "ir_interference" in port_status_flags(int(f.port_status[0]))


def test_fg_disconnect_is_surfaced_as_a_hardware_fault():
    dev = scene("aurora", faults=[{"fault": "fg_disconnect", "when": {"after_s": 0.05}, "count": None}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(4)]
    assert frames[-1].state == ("MISSING", "MISSING") and frames[-1].system_status & 0x20
    ev = [e for e in trk.drain_events() if e["type"] == "hardware_change"]
    assert ev and "field generator" in ev[0]["detail"]["meaning"]


@pytest.mark.parametrize(
    "cmd,code,match", [("PENA", "09", "ERROR09.*priority"), ("INIT", "2E", "ERROR2E.*firmware")]
)
def test_error_replies_map_to_typed_errors(cmd, code, match):
    dev = scene(
        "aurora", faults=[{"fault": "error_reply", "when": {"cmd": cmd}, "code": code, "count": None}]
    )
    trk = tracker(dev, connect=False)
    with pytest.raises(DeviceError, match=match) as info:
        trk.connect()
        trk.setup_tools()
    assert info.value.code == code and info.value.meaning


def test_unplug_and_plug_fault_rules_reenumerate():
    dev = scene(
        "aurora",
        faults=[
            {"fault": "tool_unplug", "tool": "ref", "when": {"after_s": 0.06}},
            {"fault": "tool_plug", "tool": "ref", "when": {"after_s": 0.12}},
        ],
    )
    trk = tracker(dev)
    states = [trk.poll().state for _ in range(10)]
    assert ("OK", "DISABLED") in states and states[-1] == ("OK", "OK")
    assert {"unplug", "plug", "enumerate"} <= {e["type"] for e in trk.drain_events()}


def test_wrong_baud_is_renegotiated_after_break():
    dev = scene("aurora", faults=[{"fault": "wrong_baud", "when": {"cmd": "BX", "nth": 2}, "baud": 57600}])
    trk = tracker(dev)
    frames = [trk.poll() for _ in range(4)]
    assert all(f.state == ("OK", "OK") for f in frames)
    assert trk.stats.reconnects == 1 and dev.baud == 115200 and trk.stats.timeouts >= 1


@pytest.mark.slow  # the emulator in a separate process
def test_usb_replug_reopens_the_new_device_node():
    """Opened by its stable link (like /dev/serial/by-id/...), the device is found behind the same name."""
    import os

    sc = {"noise": False, "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True}}
    with EmulatorProcess("aurora", "pty", scenario=sc) as emu:
        with NdiTracker(emu.url, tools=[], timeouts=Timeouts().scaled(0.2)) as trk:
            trk.connect()
            trk.setup_tools()
            trk.start()
            before = os.path.realpath(emu.url)
            emu.control("inject", fault="usb_replug", when={"cmd": "BX"})
            g = trk.poll()
            assert g.state == ("OK", "OK") and trk.stats.reconnects == 1
            assert os.path.realpath(emu.url) != before  # a new /dev/pts/N behind the same link


def test_baud_alias_19200_and_14400_are_never_offered():
    from endolab.io.ndi import COMM_BAUD_CODES

    assert not {14400, 19200} & set(COMM_BAUD_CODES) and not {"1", "2"} & set(COMM_BAUD_CODES.values())
    for baud in (14400, 19200):
        with pytest.raises(InputError, match="baud must be one of"):
            NdiTracker("loop://", baud=baud)


# ---- Info.Timeout.* ------------------------------------------------------------------------------------


@pytest.mark.parametrize("device", ["aurora", "vega"])
def test_timeouts_are_read_from_the_device(device):
    dev = scene(device)
    trk = tracker(dev)
    assert trk.info.timeouts_source == "device"
    assert trk.info.command_timeouts_s == {k: float(v) for k, v in dev.profile.timeouts_s.items()}
    assert trk.command_timeout_s("PINIT") == pytest.approx(5 * FAST.device_factor + FAST.margin_s)
    assert trk.command_timeout_s("PHSR") == FAST.command_s  # not listed: the documented default


@pytest.mark.parametrize(
    "device,faults",
    [("spectra", []), ("aurora", [{"fault": "error_reply", "when": {"cmd": "GET"}, "code": "01"}])],
    ids=["no-keys", "no-GET"],
)
def test_timeouts_fall_back_to_documented_defaults(device, faults):
    trk = tracker(scene(device, faults=faults))
    assert trk.info.timeouts_source == "default" and trk.info.command_timeouts_s == {}
    assert trk.command_timeout_s("PINIT") == FAST.long_s and trk.command_timeout_s("ECHO") == FAST.command_s
    assert any(e["type"] == "timeouts_default" for e in trk.drain_events())
    assert trk.poll().state == ("OK", "OK")


def test_device_timeout_decides_how_long_a_slow_command_is_waited_for():
    slow = {"fault": "slow_reply", "when": {"cmd": "PINIT"}, "delay_s": 200.0}  # 0.2 s real at scale 1000
    short = Timeouts().scaled(0.05)
    short = Timeouts(**{**short.__dict__, "device_factor": 1e-3})  # device seconds at the loopback's scale
    dev = scene("vega", faults=[slow])
    dev.profile = replace(dev.profile, timeouts_s={"PINIT": 1})  # the device says: PINIT within 1 s
    trk = tracker(dev, timeouts=short)
    assert trk.stats.timeouts >= 1 and any(e["type"] == "retry" for e in trk.drain_events())
    dev = scene("spectra", faults=[slow])  # no Info.Timeout keys: the 6 s default (scaled) waits it out
    trk = tracker(dev, timeouts=short)
    assert trk.stats.timeouts == 0


# ---- clock model (spec C.7) -------------------------------------------------------------------------


def test_clock_model_tracks_200_ppm_drift_and_beats_receive_times():
    rng = np.random.default_rng(11)
    ppm, f_hz = 200.0, 60.0
    dev = scene(
        "spectra", faults=[{"fault": "clock_drift", "ppm": ppm}], clock={"mode": "virtual", "scale": 1000}
    )

    def host_ns():  # the host's clock is the device's true (virtual) time; latency moves it on
        return round(dev.clock.now() * 1e9)

    trk = tracker(dev, clock_ns=host_ns)
    trk.ports[-1].latency_s = lambda: (
        4e-4 + rng.exponential(3e-4) + (rng.uniform(2e-3, 6e-3) if rng.random() < 0.05 else 0)
    )
    seen = {}
    for _ in range(3000):  # 20 s of device time, polled at ~2.5 x the frame rate
        dev.clock.advance(rng.uniform(0.2, 0.6) / f_hz)
        fr = trk.poll()
        if not fr.dup[0]:
            seen.setdefault(int(fr.frame[0]), fr.t_rx_ns)
    fit = trk.clock_fit()
    b_true_ns = 1e9 / (f_hz * (1 + ppm * 1e-6))
    assert abs(fit.b_ns_per_frame - b_true_ns) <= 3 * fit.b_se_ns
    assert abs(fit.drift_ppm - ppm) <= 3 * fit.drift_se_ppm and fit.drift_se_ppm < 20
    n = np.array(sorted(seen))
    t_true = (n + dev.k_origin) / (f_hz * (1 + ppm * 1e-6)) * 1e9
    err_model = trk.frame_time_ns(n) - t_true
    err_rx = np.array([seen[k] for k in n]) - t_true
    assert np.std(err_model) < 0.1 * np.std(err_rx)  # offsets (latency) are unobservable: spread only
    assert fit.resid_ns_rms == pytest.approx(np.std(err_rx), rel=0.5)


def test_clock_model_restarts_when_the_frame_counter_jumps():
    dev = scene("spectra", faults=[{"fault": "frame_skip", "n": 500, "when": {"after_s": 1.0}}])
    trk = tracker(dev, clock_ns=lambda: round(dev.clock.now() * 1e9))  # one frame per poll
    for _ in range(120):
        trk.poll()
    assert trk.clock.restarts == 1 and any(e["type"] == "clock_restart" for e in trk.drain_events())
    fit = trk.clock_fit()
    assert 8 <= fit.n <= 62 and fit.b_ns_per_frame == pytest.approx(1e9 / 60, abs=1.0)


def test_wire_transcript_logs_every_byte(tmp_path):
    import base64
    import json

    dev = scene("aurora")
    trk = tracker(dev, transcript=tmp_path / "wire.jsonl")
    trk.poll()
    trk.close()
    recs = [json.loads(line) for line in (tmp_path / "wire.jsonl").read_text().splitlines()]
    h2d = b"".join(base64.b64decode(r["b64"]) for r in recs if r["dir"] == "h2d")
    d2h = b"".join(base64.b64decode(r["b64"]) for r in recs if r["dir"] == "d2h")
    assert h2d.startswith(b"INIT:E3A5\r") and b"BX:0001" in h2d and b"OKAYA896\r" in d2h
    assert len(h2d) == trk.stats.bytes_out and len(d2h) == trk.stats.bytes_in


# ---- dropped-frame accounting (benchmarks: "no dropped frames" must mean frame numbers never seen) ----


class LaggyPort(LoopbackPort):
    """The device handles each command ``lag()`` device seconds after it arrived (a descheduled emulator)."""

    lag = staticmethod(lambda: 0.0)

    def write(self, data):
        self._check()
        self.dev.clock.advance(self.lag())
        self._schedule(self.dev.feed(bytes(data), self.baudrate))
        return len(data)


@pytest.mark.parametrize(
    "lag_frames,turnaround_frames,frames_lost",
    [(0.6, 0.3, False), (0.9, 0.3, True), (0.0, 2.5, True)],
    ids=["requests-within-every-frame", "late-emulator", "slow-poller"],
)
def test_dropped_frames_are_exactly_the_frame_numbers_never_seen(lag_frames, turnaround_frames, frames_lost):
    f_hz = 60.0
    dev = scene("spectra", clock={"mode": "virtual", "scale": 1000})  # time moves only as the test says
    roms = tool_roms(dev.world)
    ports = []

    def opener(url, **_):
        ports.append(LaggyPort(dev))
        return ports[-1]

    tools = [ToolSpec(n, rom=roms[n]) for n in ("scope", "ref")]
    trk = NdiTracker("loop://", tools=tools, timeouts=FAST, opener=opener)
    trk.connect()
    trk.setup_tools()
    trk.start()
    rng = np.random.default_rng(3)
    ports[-1].lag = lambda: lag_frames / f_hz if rng.random() < 0.2 else 0.0  # now and then late
    seen = []
    for _ in range(600):
        dev.clock.advance(turnaround_frames / f_hz)  # the host between a reply and its next request
        seen.append(int(trk.poll().frame[0]))
    missing = set(range(seen[0], seen[-1] + 1)) - set(seen)
    assert trk.stats.dropped_frames == 2 * len(missing)  # both tools, exactly the numbers never seen
    # a request every < 1 frame sees every frame; one more than a frame apart loses one, and says so
    assert bool(missing) == frames_lost
    assert trk.stats.duplicate_frames == 2 * (len(seen) - len(set(seen)))  # repeats are not drops


def test_frames_missed_during_a_reconnect_are_counted():
    dev = scene("spectra", faults=[{"fault": "disconnect", "when": {"cmd": "BX", "nth": 3}}])
    trk = tracker(dev)
    frames = [int(trk.poll().frame[0]) for _ in range(4)]
    assert trk.stats.reconnects == 1 and frames[2] - frames[1] == 2  # the third BX's frame never came
    assert trk.stats.recovery_gap_frames == 2 and trk.stats.dropped_frames == 2  # one per tool
    assert any(e["type"] == "recovery_gap" for e in trk.drain_events())


def test_a_frame_counter_restarted_by_a_reset_is_reported_not_counted():
    dev = scene("aurora", faults=[{"fault": "device_reset", "when": {"cmd": "BX", "nth": 2}}])
    trk = tracker(dev)
    dev.clock.advance(10.0)  # 400 frames on: the restarted counter cannot be mistaken for a short gap
    for _ in range(3):
        trk.poll()
    assert trk.stats.reconnects == 1 and trk.stats.uncounted_gaps == 2 and trk.stats.dropped_frames == 0
    assert any(e["type"] == "frame_counter_discontinuity" for e in trk.drain_events())


def test_link_reads_a_whole_reply_per_read_over_a_socket():
    import socket
    import threading

    reply = b"\xc4\xa5" + bytes(200)  # any 202 bytes sent at once
    srv = socket.create_server(("127.0.0.1", 0))

    def serve():
        conn, _ = srv.accept()
        with conn:
            conn.recv(64)
            conn.sendall(reply)
            conn.recv(64)

    threading.Thread(target=serve, daemon=True).start()
    port = serial.serial_for_url(f"socket://127.0.0.1:{srv.getsockname()[1]}")
    reads = []
    real_read = port.read
    port.read = lambda n=1: reads.append(n) or real_read(n)
    from endolab.io.ndi.link import Link

    link = Link(port)
    link.write(b"X\r")
    while len(link.buf) < len(reply):
        link._fill(time.monotonic() + 2.0)
    assert bytes(link.buf) == reply and len(reads) <= 3  # pyserial's in_waiting would give 1 byte a read
    link.write(b"Y\r")
    port.close()
    srv.close()


# ---- USB replug: re-found by serial number / VID:PID (spec B.8 usb_replug) ------------------------------


def usb_port(device, serial_number="A1", vid=0x0403, pid=0x6001, location=None):
    from serial.tools.list_ports_common import ListPortInfo

    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.serial_number, p.location = vid, pid, serial_number, location
    p.apply_usb_info()
    return p


def replug_tracker(before, after):
    """A Spectra on ``before[0].device``; once its link breaks (usb_replug), the bus lists ``after``."""
    dev = scene("spectra", faults=[{"fault": "usb_replug", "when": {"cmd": "BX", "nth": 2}}])
    roms = tool_roms(dev.world)
    ports, opened = [], []

    def listing():
        return after() if ports and ports[0].broken else before()

    def opener(url, **_):
        opened.append(url)
        if url not in [p.device for p in listing()]:
            raise serial.SerialException(f"could not open port {url}: [Errno 2] No such file or directory")
        ports.append(LoopbackPort(dev))
        return ports[-1]

    tools = [ToolSpec(n, rom=roms[n]) for n in ("scope", "ref")]
    trk = NdiTracker(before()[0].device, tools=tools, timeouts=FAST, opener=opener, port_finder=listing)
    trk.connect()
    trk.setup_tools()
    trk.start()
    return trk, opened


@pytest.mark.parametrize(
    "serial_number,after,expect",
    [
        ("A1", lambda: [usb_port("/dev/ttyUSB1")], "/dev/ttyUSB1"),
        # the old node now belongs to another adapter of the same model: the serial number decides
        ("A1", lambda: [usb_port("/dev/ttyUSB0", "B2"), usb_port("/dev/ttyUSB1")], "/dev/ttyUSB1"),
        # no serial number: a single adapter of that VID:PID is the device
        (
            None,
            lambda: [usb_port("/dev/ttyACM3", None), usb_port("/dev/ttyS0", None, 0x1A86, 0x7523)],
            "/dev/ttyACM3",
        ),
    ],
    ids=["new-node", "old-node-reused", "vid-pid-only"],
)
def test_usb_replug_reopens_the_node_that_carries_the_identity(serial_number, after, expect):
    trk, opened = replug_tracker(lambda: [usb_port("/dev/ttyUSB0", serial_number)], after)
    assert trk.port_identity.describe() == "USB 0403:6001" + (
        f" serial {serial_number}" if serial_number else ""
    )
    frames = [trk.poll() for _ in range(3)]
    assert all(f.state == ("OK", "OK") for f in frames)
    assert opened == ["/dev/ttyUSB0", expect] and trk.port_url == expect  # never the old node again
    assert trk.stats.replugs == 1 and trk.stats.reconnects == 1
    (ev,) = [e for e in trk.drain_events() if e["type"] == "replug"]
    assert ev["detail"]["old"] == "/dev/ttyUSB0" and ev["detail"]["new"] == expect


def test_usb_replug_among_identical_adapters_without_serial_numbers_is_refused():
    from endolab.io.ndi import AmbiguousPortError

    trk, opened = replug_tracker(
        lambda: [usb_port("/dev/ttyUSB0", None)],
        lambda: [usb_port("/dev/ttyUSB1", None), usb_port("/dev/ttyUSB2", None)],
    )
    trk.poll()
    t0 = time.monotonic()
    with pytest.raises(AmbiguousPortError, match="2 serial ports match USB 0403:6001.*ttyUSB1, /dev/ttyUSB2"):
        trk.poll()
    assert opened == ["/dev/ttyUSB0"] and time.monotonic() - t0 < FAST.reconnect_s  # no guess, no retry loop


@pytest.mark.slow  # the emulator in a separate process
def test_usb_replug_of_the_emulator_is_found_by_serial_number_beside_another_device(tmp_path):
    sc = {"noise": False, "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True}}
    bus = tmp_path / "usb"  # one bus, two devices of the same model
    with (
        EmulatorProcess(
            "aurora", "pty", scenario={**sc, "usb": {"serial_number": "OTHER"}}, port_registry=bus
        ) as other,
        EmulatorProcess(
            "aurora", "pty", scenario={**sc, "usb": {"serial_number": "OURS"}}, port_registry=bus
        ) as emu,
    ):
        assert sorted(p.serial_number for p in emu.comports()) == ["OTHER", "OURS"]
        with NdiTracker(emu.device_path, timeouts=Timeouts().scaled(0.2), port_finder=emu.comports) as trk:
            trk.connect()
            trk.setup_tools()
            trk.start()
            assert trk.port_identity.serial_number == "OURS" and trk.info.usb["serial_number"] == "OURS"
            old = emu.device_path
            emu.control("inject", fault="usb_replug", when={"cmd": "BX"}, absent_s=20.0)  # 0.2 s real
            assert trk.poll().state == ("OK", "OK")
            (new,) = [p.device for p in emu.comports() if p.serial_number == "OURS"]
            assert new != old and trk.port_url == new
            assert trk.stats.replugs == 1 and trk.stats.reconnects == 1
        assert other.control("get_state")["commands"] == {}  # the other device never heard from us


# ---- Vega Monitor connection (spec A.4 [VEGA p.7, p.146, p.179]) -------------------------------------------


@pytest.mark.slow  # the emulator in a separate process
def test_monitor_reads_beside_the_master_and_never_configures(tmp_path):
    from endolab.io.ndi import MONITOR_COMMANDS, read_transcript

    sc = {"noise": False, "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True}}
    t = Timeouts().scaled(0.2)
    with EmulatorProcess("vega", "tcp:0", scenario=sc) as emu:
        tools = [ToolSpec(n, rom=emu.roms.get(n)) for n in emu.tools]
        with NdiTracker(emu.url, tools=tools, timeouts=t) as master:
            master.connect()
            handles = master.setup_tools()
            wire = tmp_path / "monitor.wire.jsonl"
            with NdiTracker(
                emu.url, tools=tools, timeouts=t, role="monitor", dev="mon", transcript=wire
            ) as mon:
                mon.connect()
                assert mon.setup_tools() == handles  # names from the tools' part numbers (PHINF 0004)
                with pytest.raises(DeviceError, match="not tracking.*from the Master") as info:
                    mon.start()  # the Master has not started tracking yet
                assert info.value.code == "0C"
                master.start()
                mon.start()
                a, b = master.poll(), mon.poll()
                assert b.tools == a.tools and b.state == ("OK", "OK")
                np.testing.assert_allclose(b.t_mm, a.t_mm, atol=1e-3)  # the same static tools (BX float32)
                with pytest.raises(InputError, match="Monitor connection never sends PENA"):
                    mon.command("PENA", "01D")
            assert master.poll().state == ("OK", "OK")  # the Monitor left; tracking goes on
            assert master.stats.reconnects == 0 and emu.control("get_state")["mode"] == "TRACKING"
            with NdiTracker(emu.url, tools=tools, timeouts=t, role="monitor") as mon2:
                mon2.connect()
                mon2.setup_tools()
                mon2.start()
                mon2.poll()
                master.stop()
                with pytest.raises(DeviceError, match="not tracking") as info:
                    mon2.poll()  # the Master stopped: the Monitor says so and does not reconnect
                assert info.value.code == "0C" and mon2.stats.reconnects == 0
    sent = b"".join(r["data"] for r in read_transcript(wire) if r["dir"] == "h2d")
    names = {line.split(b":")[0].decode() for line in sent.split(b"\r") if line}
    assert {"BX", "PHSR", "PHINF", "APIREV"} <= names <= MONITOR_COMMANDS


def test_monitor_role_arguments():
    with pytest.raises(InputError, match="role must be 'master' or 'monitor'"):
        NdiTracker("socket://127.0.0.1:8765", role="observer")
    with pytest.raises(InputError, match="needs a TCP device.*always the Master"):
        NdiTracker("/dev/ttyUSB0", role="monitor")


# ---- recovery on error paths (issue 16: D1, D4, D7, D9) -------------------------------------------------


@pytest.mark.parametrize("reply", ["BX", "TX"])
def test_error04_during_tracking_resends_the_poll_once(reply):
    dev = scene("spectra", faults=[{"fault": "cmd_crc_reject", "when": {"cmd": reply, "nth": 3}}])
    trk = tracker(dev, reply=reply)
    resyncs = trk.stats.resyncs  # the bring-up's (after COMM)
    for _ in range(6):
        f = trk.poll()
        assert f.reply == reply and f.state == ("OK", "OK")
    assert dev.stats.faults["cmd_crc_reject"] == 1 and dev.stats.commands[reply] == 7
    assert trk.stats.reconnects == 0 and trk.stats.resyncs == resyncs  # resent, nothing else
    assert any(e["type"] == "retry" and e["detail"]["command"] == reply for e in trk.drain_events())


def test_a_second_error04_in_a_row_is_a_clear_device_error():
    dev = scene(
        "spectra", faults=[{"fault": "cmd_crc_reject", "when": {"cmd": "BX", "after_s": 0.05}, "count": 2}]
    )
    trk = tracker(dev)
    with pytest.raises(DeviceError, match="ERROR04 twice in a row.*check the cable") as info:
        for _ in range(10):
            trk.poll()
    assert info.value.code == "04" and trk.stats.reconnects == 0


class ZeroLengthBXPort(LoopbackPort):
    """A loopback port on which the device's ``nth`` BX reply arrives as a valid zero-length BX frame."""

    nth = 3

    def write(self, data):
        outs = self.dev.feed(bytes(data), self.baudrate)
        if bytes(data).startswith(b"BX:"):
            self.bx = getattr(self, "bx", 0) + 1
            if self.bx == self.nth:
                from endolab.io.ndi import crc16
                from endolab.sim.ndi_device import Output

                head = b"\xc4\xa5\x00\x00"
                outs = [Output(head + crc16(head).to_bytes(2, "little") + b"\x00\x00")]
        self._check()
        self._schedule(outs)
        return len(data)


def test_a_zero_length_bx_reply_is_a_damaged_reply_and_tracking_goes_on():
    dev = scene("spectra")
    roms = tool_roms(dev.world)
    trk = NdiTracker(
        "loop://",
        tools=[ToolSpec(n, rom=roms[n]) for n in ("scope", "ref")],
        timeouts=FAST,
        opener=lambda url, **_: ZeroLengthBXPort(dev),
    )
    trk.connect()
    trk.setup_tools()
    trk.start()
    resyncs = trk.stats.resyncs
    frames = [trk.poll() for _ in range(5)]
    for f in frames:
        assert_true_poses(dev, f, BX_POS_MM, BX_ROT_DEG)
    assert trk.stats.framing_errors == 1 and trk.stats.resyncs == resyncs + 1 and trk.stats.reconnects == 0
    assert dev.stats.commands["BX"] == 6  # the damaged reply's poll was sent again


def test_a_successful_reconnect_gives_the_poll_its_retries_again():
    # 5 missed BX replies in a row: 3 (max_retries 2, then a reconnect), then 2 more, which the
    # reconnected poll must be allowed to retry
    dev = scene("spectra")
    trk = tracker(dev)
    trk.poll()
    dev.faults.add({"fault": "no_reply", "when": {"cmd": "BX"}, "count": 5})
    f = trk.poll()
    assert f.state == ("OK", "OK") and trk.stats.reconnects == 1
    assert (
        dev.stats.faults["no_reply"] == 5
        and sum(e["type"] == "ReplyTimeout" for e in trk.drain_events()) == 5
    )


def test_a_reconnect_ends_within_its_budget_including_each_attempts_waits():
    budget = replace(FAST, reconnect_s=0.3)  # one attempt alone (BREAK, then INIT 3 x long_s) is ~1 s
    dev = scene("aurora")
    trk = tracker(dev, timeouts=budget)
    dev.faults.add({"fault": "no_reply", "count": None})
    t0 = time.monotonic()  # the virtual host clock
    with pytest.raises(DeviceError, match="reconnect to loop:// failed for 0.3 s"):
        trk.reconnect()
    assert time.monotonic() - t0 <= budget.reconnect_s + 0.05


class PtyLikePort(LoopbackPort):
    """A loopback port that, like a pty, cannot carry a BREAK."""

    def send_break(self, duration=0.25):
        pass


def test_wrong_baud_on_a_pty_gives_up_within_the_reconnect_budget():
    # the review's case: 41.4 s of waiting for a 20 s reconnect limit (the real timeouts, virtual time)
    t = Timeouts()
    dev = scene("aurora")
    trk = NdiTracker("loop://", timeouts=t, opener=lambda url, **_: PtyLikePort(dev))
    trk.connect()
    trk.setup_tools()
    trk.start()
    trk.poll()
    dev.faults.add({"fault": "wrong_baud", "when": {"cmd": "BX"}, "baud": 57600})
    trk.poll()  # answered; then the device changes its rate
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="reconnect to loop:// failed for 20 s") as info:
        trk.poll()
    retries_s = (trk.max_retries + 1) * t.poll_s + trk.max_retries * t.command_s  # before the reconnect
    assert time.monotonic() - t0 <= retries_s + t.reconnect_s + 0.1
    assert "no answer to INIT at 9600 baud, after a BREAK; check" in str(info.value)


def test_a_device_that_never_answers_says_what_to_check():
    dev = scene("aurora", faults=[{"fault": "no_reply", "count": None}])
    trk = tracker(dev, connect=False)
    with pytest.raises(
        DeviceError, match="no answer to INIT at 9600 baud, after a BREAK; check that it is switched on"
    ):
        trk.connect()


@pytest.mark.parametrize(
    "url", ["socket://127.0.0.1:99999", "socket://127.0.0.1", "tcp://host:abc", "socket://:8765"]
)
def test_a_network_url_needs_a_host_and_a_port_number(url):
    with pytest.raises(InputError, match="socket://HOST:PORT with a port number 1-65535"):
        NdiTracker(url)


def test_a_refused_connection_says_what_to_check():
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(DeviceError, match="Connection refused.*check the address and port"):
        NdiTracker(f"socket://127.0.0.1:{port}").connect()


@pytest.mark.parametrize("device", ["spectra", "vega"])
def test_a_passive_tool_tracker_without_rom_files_refuses_to_start(device):
    from endolab.acquire import LiveTrackerSource

    dev = scene(device)
    src = LiveTrackerSource("loop://", [], timeouts=FAST, opener=lambda url, **_: LoopbackPort(dev))
    with pytest.raises(InputError, match="^no tools enabled: pass --tool NAME=ROM for each tool"):
        src.start()
    assert src.tracker is None and dev.stats.commands["BX"] == 0  # closed, nothing polled


def test_a_tool_option_names_the_tool_and_its_rom_checked_before_anything_connects(tmp_path):
    from endolab.sim.ndi_device.codec import make_rom, parse_rom

    rom = make_rom([[0.0, 0.0, 0.0], [50.0, 0.0, 0.0], [0.0, 40.0, 0.0]], part_number="SCOPE-1")
    (tmp_path / "scope.rom").write_bytes(rom)
    spec = ToolSpec.parse(f"scope={tmp_path / 'scope.rom'}")
    assert spec.name == "scope" and parse_rom(spec.rom_bytes()).part_number.strip() == "SCOPE-1"
    assert ToolSpec.parse("probe") == ToolSpec("probe")  # a wired tool: no .rom
    (tmp_path / "text.rom").write_text("not a tool definition\n")
    with pytest.raises(InputError, match="is not an NDI tool definition file"):
        ToolSpec.parse(f"scope={tmp_path / 'text.rom'}")
    with pytest.raises(InputError, match="cannot read its tool definition file"):
        ToolSpec.parse(f"scope={tmp_path / 'none.rom'}")
    with pytest.raises(InputError, match="NAME=FILE.rom"):
        ToolSpec.parse("=scope.rom")


@pytest.mark.slow  # the emulator in a separate process
def test_a_recording_goes_on_through_error04_and_five_missed_replies(tmp_path):
    from endolab.acquire import EmulatedTrackerSource, record_session

    sc = {
        "noise": False,
        "faults": [
            {"fault": "cmd_crc_reject", "when": {"cmd": "BX", "nth": 30}},
            {"fault": "no_reply", "when": {"cmd": "BX", "after_s": 1.5}, "count": 5},
        ],
        "clock": {"mode": "virtual", "scale": 100, "step_on_poll": True},
    }
    src = EmulatedTrackerSource("vega", scenario=sc, timeouts=Timeouts().scaled(0.2))
    summary = record_session(tmp_path, src, n_polls=200)
    assert summary.n_polls == 200 and summary.stopped_by == "limit"


def test_a_paced_recording_never_asks_to_sleep_a_negative_time(tmp_path, monkeypatch, host_clock):
    # found by the fault soak: the pacing read the clock twice, and time moved on between the two
    from endolab.acquire import LiveTrackerSource, record_session

    dev = scene("spectra")
    roms = tool_roms(dev.world)
    src = LiveTrackerSource(
        "loop://",
        [ToolSpec(n, rom=roms[n]) for n in ("scope", "ref")],
        timeouts=FAST,
        opener=lambda url, **_: LoopbackPort(dev),
    )
    src.start()  # engages the virtual host clock
    rng = np.random.default_rng(0)

    def monotonic():  # time moves on between any two readings, as on a real machine
        host_clock.now_s += rng.uniform(0.0, 2e-4)  # about 5 readings a poll: ~0.5 ms, the pace
        return host_clock.now_s

    def sleep(seconds):
        if seconds < 0:
            raise ValueError("sleep length must be non-negative")  # as time.sleep does
        host_clock.now_s += seconds

    monkeypatch.setattr(time, "monotonic", monotonic)
    monkeypatch.setattr(time, "sleep", sleep)
    summary = record_session(tmp_path, src, n_polls=2000, poll_rate_hz=2000.0)
    assert summary.n_polls == 2000 and summary.stopped_by == "limit"
