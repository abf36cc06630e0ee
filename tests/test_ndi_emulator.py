"""Conformance of the emulated NDI device to the spec's command table and byte vectors (A.3-A.11, B.5-B.8).

This file shares no code with the driver: commands are literal bytes or framed with the emulator's
own bit-serial CRC, and replies are checked against literals from the spec.
"""

import os
import re
import struct
import time

import numpy as np
import pytest

from endolab.sim.ndi_device import VirtualClock, build_device
from endolab.sim.ndi_device.codec import (
    EmuRecord,
    ascii_reply,
    crc16_ref,
    make_rom,
    parse_command,
    parse_rom,
    render_bx,
    render_tx,
)
from endolab.sim.ndi_device.scenario import tool_roms
from tests.helpers.tolerances import TOL


def cmd(text: str) -> bytes:
    raw = text.encode()
    return raw + b"%04X\r" % crc16_ref(raw)


def reply(dev, text: str, host_baud=None) -> bytes:
    return b"".join(o.data for o in dev.feed(cmd(text), host_baud))


def text_of(raw: bytes) -> str:
    assert raw.endswith(b"\r"), raw
    assert int(raw[-5:-1], 16) == crc16_ref(raw[:-5]), f"bad reply CRC: {raw!r}"
    return raw[:-5].decode()


STATIC = {"trajectory": {"type": "static", "pose": {"t_mm": [0, 0, -300], "q": [1, 0, 0, 0]}}}


FAR = {"trajectory": {"type": "static", "pose": {"t_mm": [0, 0, -1500], "q": [1, 0, 0, 0]}}}


def aurora(**kw):
    sc = {
        "device": "aurora",
        "noise": False,
        "clock": {"mode": "virtual", "step_on_poll": True},
        "tools": [
            {"name": "scope", "port": 1, **STATIC},
            {
                "name": "ref",
                "port": 2,
                "trajectory": {
                    "type": "static",
                    "pose": {"t_mm": [12.34, -5.67, -250.0], "q": [0.7071068, 0.7071068, 0, 0]},
                },
            },
        ],
    }
    sc.update(kw)
    return build_device(sc)


def tracking_aurora(**kw):
    dev = aurora(**kw)
    for c in ("INIT:", "PHSR:02", "PINIT:0A", "PINIT:0B", "PENA:0AD", "PENA:0BS", "TSTART:"):
        assert text_of(reply(dev, c)) == "OKAY" or c.startswith("PHSR")
    return dev


def polaris(device="spectra", **kw):
    sc = {
        "device": device,
        "noise": False,
        "clock": {"mode": "virtual", "step_on_poll": True},
        "tools": [{"name": "scope", "kind": "passive", "part_number": "P-SCOPE", **FAR}],
    }
    sc.update(kw)
    return build_device(sc)


def load_rom(dev, rom: bytes) -> str:
    ph = text_of(reply(dev, "PHRQ:*********1****"))
    rom = rom + bytes(-len(rom) % 64)
    for a in range(0, len(rom), 64):
        assert text_of(reply(dev, f"PVWR:{ph}{a:04X}{rom[a : a + 64].hex().upper()}")) == "OKAY"
    return ph


# ---- codec: spec vectors ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "data,crc",
    [
        (b"INIT:", 0xE3A5),
        (b"OKAY", 0xA896),
        (b"RESET", 0xBE6F),
        (b"123456789", 0xBB3D),
        (b"0101DISABLED\n0000", 0x01C5),
        (b"\xc4\xa5\x57\x00", 0x2313),
    ],
)
def test_emulator_crc_vectors(data, crc):
    assert crc16_ref(data) == crc


def test_render_tx_reproduces_vega_example_bytes():
    rec = EmuRecord(
        2, "valid", (0.8126, 0.2988, -0.2040, 0.4568), (-315.14, 431.84, -1176.96), 0.2981, 0x71, 0x227A
    )
    assert ascii_reply(render_tx([rec], 0)) == (
        b"0102+08126+02988-02040+04568-031514+043184-117696+02981000000710000227A\n00003F84\r"
    )


def test_render_tx_missing_and_disabled_bytes():
    assert ascii_reply(render_tx([EmuRecord(2, "missing", port_status=0x71, frame=0x2211)], 0)) == (
        b"0102MISSING0000007100002211\n0000D2A5\r"
    )
    assert ascii_reply(render_tx([EmuRecord(1, "disabled")], 0)) == b"0101DISABLED\n000001C5\r"


def test_render_bx_two_tools_header_matches_guide():
    recs = [
        EmuRecord(
            1, "valid", (0.7303, -0.2143, -0.6095, 0.2220), (-317.02, 179.16, -2053.07), 0.0809, 0x31, 0x2CC
        ),
        EmuRecord(2, "valid", (1, 0, 0, 0), (0, 0, 0), 0.0, 0x31, 0x2CD),
    ]
    raw = render_bx(recs, 0)
    assert raw[:6] == bytes.fromhex("c4 a5 57 00 13 23")  # L = 87, header CRC 2313 (AUR p.28)
    assert len(raw) == 87 + 8
    assert struct.unpack_from("<4f", raw, 9) == pytest.approx((0.7303, -0.2143, -0.6095, 0.2220), abs=1e-6)
    assert struct.unpack_from("<II", raw, 9 + 32) == (0x31, 0x2CC)
    assert struct.unpack_from("<H", raw, len(raw) - 2)[0] == crc16_ref(raw[6:-2])


def test_parse_command_formats():
    c = parse_command(b"INIT:E3A5")
    assert (c.name, c.params, c.fmt, c.crc_ok) == ("INIT", "", 1, True)
    assert parse_command(b"INIT:E3A6").crc_ok is False
    c = parse_command(b"phsr 02")
    assert (c.name, c.params, c.fmt) == ("PHSR", "02", 2)


def test_rom_round_trip_and_checksum():
    P = np.array([[0, 0, 0], [0, 28.59, 41.02], [0, 0, 88], [0, -44.32, 40.45]])
    rom = make_rom(P, part_number="8700339")
    assert len(rom) == 752 and rom[:3] == b"NDI"
    info = parse_rom(rom + bytes(272))
    assert info.checksum_ok and info.part_number == "8700339"
    np.testing.assert_allclose(info.p_tool_markers, P, atol=1e-5)
    bad = bytearray(rom)
    bad[100] ^= 1
    assert not parse_rom(bytes(bad)).checksum_ok


# ---- command table ----------------------------------------------------------------------------------


def test_init_literal_bytes():
    assert aurora().feed(b"INIT:E3A5\r")[0].data == b"OKAYA896\r"


@pytest.mark.parametrize(
    "line,code",
    [
        ("FOO:", "01"),
        ("GX:0000", "01"),
        ("PSTAT:", "01"),
        ("PVCLR:01", "01"),  # unknown / legacy
        ("TX:0801", "10"),
        ("PHSR:02", "10"),
        ("TSTART:", "10"),  # not initialised
    ],
)
def test_errors_before_init(line, code):
    assert text_of(reply(aurora(), line)) == f"ERROR{code}"


def test_bad_command_crc_is_error04():
    assert text_of(aurora().feed(b"INIT:0000\r")[0].data) == "ERROR04"


@pytest.mark.parametrize(
    "line,code",
    [
        ("TX:0801", "0C"),
        ("BX:0801", "0C"),
        ("TSTOP:", "0C"),  # wrong mode (setup)
        ("PENA:0AX", "09"),
        ("PHSR:07", "23"),
        ("VER:3", "23"),
        ("BEEP:0", "23"),
        ("PINIT:55", "08"),
        ("PHRQ:*********1****", "01"),  # Aurora has no PHRQ
        ("COMM:9", "07"),
        ("COMM:70000", "06"),  # 1 228 739 is not an Aurora rate
        ("PENA:0AD", "0E"),  # not initialised
        ("ECHO:", "03"),
    ],
)
def test_device_errors_in_setup(line, code):
    dev = aurora()
    reply(dev, "INIT:")
    reply(dev, "PHSR:02")
    assert text_of(reply(dev, line)) == f"ERROR{code}"


def test_setup_commands_invalid_while_tracking():
    dev = tracking_aurora()
    for line in ("PINIT:0A", "PENA:0AD", "PHSR:00", "TSTART:"):
        assert text_of(reply(dev, line)) == "ERROR0C"


def test_identity_and_echo():
    dev = aurora()
    assert text_of(reply(dev, "APIREV:")) == "D.001.008"
    assert "Freeze Tag: AURORA Rev 009.000" in text_of(reply(dev, "VER:0"))
    assert text_of(reply(dev, "VER:5")) == "013"
    assert text_of(reply(dev, "ECHO:Testing!")) == "Testing!"
    assert reply(dev, "BEEP:1") == b"1D4C1\r"  # AUR p.23
    assert text_of(reply(dev, "GETINFO:Features.Firmware.Version")).startswith("Features")
    assert text_of(reply(dev, "GET:Info.Timeout.PINIT")) == "Info.Timeout.PINIT=5\n"


def test_phsr_assigns_wired_handles_from_0A_and_reports_status():
    dev = aurora()
    reply(dev, "INIT:")
    assert text_of(reply(dev, "PHSR:02")) == "020A0010B001"
    reply(dev, "PINIT:0A")
    assert text_of(reply(dev, "PHSR:02")) == "010B001"
    assert text_of(reply(dev, "PHSR:03")) == "010A011"


def test_tx_reply_layout_exact_for_a_static_tool():
    dev = tracking_aurora()
    t = text_of(reply(dev, "TX:0801"))
    assert t == (
        "020A+10000+00000+00000+00000+000000+000000-030000+000000000003100000008\n"
        "0B+07071+07071+00000+00000+001234-000567-025000+000000000003100000008\n0000"
    )


def test_frame_numbers_step_8_on_aurora_and_1_on_polaris():
    dev = tracking_aurora()
    frames = [int(text_of(reply(dev, "TX:0001"))[63:71], 16) for _ in range(3)]
    assert np.diff(frames).tolist() == [8, 8]
    dev = polaris(noise=False)
    reply(dev, "INIT:")
    ph = load_rom(dev, tool_roms(dev.world)["scope"])
    for c in (f"PINIT:{ph}", f"PENA:{ph}D", "TSTART:"):
        assert text_of(reply(dev, c)) == "OKAY"
    raws = [reply(dev, "BX:0001") for _ in range(3)]
    frames = [struct.unpack_from("<I", r, 6 + 1 + 2 + 36)[0] for r in raws]
    assert np.diff(frames).tolist() == [1, 1]


def test_polaris_rom_bring_up_and_bad_rom():
    dev = polaris()
    reply(dev, "INIT:")
    ph = text_of(reply(dev, "PHRQ:*********1****"))
    assert ph == "01"
    assert text_of(reply(dev, f"PINIT:{ph}")) == "ERROR0D"  # nothing written yet
    bad = bytearray(tool_roms(dev.world)["scope"])
    bad[200] ^= 0xFF
    load_rom_to = ph
    bad = bytes(bad) + bytes(-len(bad) % 64)
    for a in range(0, len(bad), 64):
        reply(dev, f"PVWR:{load_rom_to}{a:04X}{bad[a : a + 64].hex().upper()}")
    assert text_of(reply(dev, f"PINIT:{ph}")) == "ERROR13"
    assert text_of(reply(dev, f"PVWR:{ph}0001" + "00" * 64)) == "ERROR23"  # misaligned address


def test_vega_rom_error_is_40_and_pena_implies_pinit():
    dev = polaris("vega")
    reply(dev, "INIT:")
    ph = load_rom(dev, b"NDX" + bytes(749))
    assert text_of(reply(dev, f"PINIT:{ph}")) == "ERROR40"
    dev = polaris("vega")
    reply(dev, "INIT:")
    ph = load_rom(dev, tool_roms(dev.world)["scope"])
    assert text_of(reply(dev, f"PENA:{ph}D")) == "OKAY"
    assert text_of(reply(dev, "TSTOP:")) == "OKAY"  # Vega: OKAY in setup too


def test_bx_of_vega_tool():
    dev = polaris("vega")
    reply(dev, "INIT:")
    ph = load_rom(dev, tool_roms(dev.world)["scope"])
    reply(dev, f"PENA:{ph}D")
    reply(dev, "TSTART:")
    raw = reply(dev, "BX:0801")
    assert raw[:2] == b"\xc4\xa5"
    n_body = struct.unpack_from("<H", raw, 2)[0]
    assert len(raw) == n_body + 8 and raw[6] == 1 and raw[7] == 1 and raw[8] == 1
    q = struct.unpack_from("<4f", raw, 9)
    t = struct.unpack_from("<3f", raw, 25)
    assert q == pytest.approx((1, 0, 0, 0), abs=1e-6) and t == pytest.approx((0, 0, -1500), abs=1e-4)


def test_unsupported_reply_options_error23():
    dev = tracking_aurora()
    assert text_of(reply(dev, "TX:0002")) == "ERROR23"


# ---- BREAK, COMM, clock --------------------------------------------------------------------------------


def test_break_resets_to_9600_and_loses_state_after_reset_delay():
    dev = tracking_aurora(comm={"reset_delay_s": 12.0})
    (out,) = dev.break_()
    assert out.data == b"RESETBE6F\r" and out.delay_s == 12.0
    assert dev.baud == 9600
    assert text_of(reply(dev, "TX:0801")) == "ERROR10"


def test_virtual_clock_delays_scale_to_real_time():
    c = VirtualClock(scale=100)
    assert c.real_delay(12.0) == pytest.approx(0.12)
    c.advance(1.5)
    assert c.now() == 1.5
    with pytest.raises(ValueError, match="backwards"):
        c.advance(-1)


def test_a_real_clock_started_at_tstart_begins_the_scene_when_tracking_starts():
    keys = {
        "type": "keyframes",
        "t_s": [0.0, 0.05],
        "poses": [{"t_mm": [0, 0, -300]}, {"t_mm": [50, 0, -300]}],
    }
    dev = aurora(
        clock={"mode": "real", "start": "tstart"}, tools=[{"name": "scope", "port": 1, "trajectory": keys}]
    )
    time.sleep(0.1)  # a slow bring-up: the scene must not have moved on meanwhile
    for c in ("INIT:", "PHSR:02", "PINIT:0A", "PENA:0AD", "TSTART:"):
        reply(dev, c)
    assert dev.clock.now() < 0.05  # device time restarted at TSTART
    rec = text_of(reply(dev, "TX:0001"))
    x_mm = float(rec[28:35]) / 100  # TX: handles 2, handle 2, q 4 x 6, then x as 7 characters (0.01 mm)
    assert x_mm < 50.0  # not yet at the end of the move (which is 0.05 s after TSTART)
    reply(dev, "TSTOP:")
    t = dev.clock.now()
    reply(dev, "TSTART:")
    assert dev.clock.now() >= t  # only the first TSTART restarts it
    with pytest.raises(ValueError, match="clock start must be one of"):
        aurora(clock={"mode": "real", "start": "later"})


def test_comm_switches_baud_after_reply_and_mismatch_garbles():
    dev = aurora()
    reply(dev, "INIT:")
    (out,) = dev.feed(cmd("COMM:50000"), 9600)
    assert text_of(out.data) == "OKAY" and out.baud_after == 115200
    dev.baud = out.baud_after
    garbled = reply(dev, "INIT:", host_baud=9600)
    assert b"\r" not in garbled and garbled
    assert text_of(reply(dev, "INIT:", host_baud=115200)) == "OKAY"


def test_reset_command_replies_reset():
    dev = aurora()
    assert text_of(reply(dev, "RESET:1")) == "RESET"
    assert text_of(reply(dev, "RESET:0")) == "OKAY"


# ---- fault catalogue -------------------------------------------------------------------------------------


def test_fault_crc_corrupt_ascii_and_binary():
    dev = tracking_aurora(faults=[{"fault": "crc_corrupt", "when": {"cmd": "TX"}, "count": 1}])
    raw = reply(dev, "TX:0801")
    assert int(raw[-5:-1], 16) != crc16_ref(raw[:-5])
    text_of(reply(dev, "TX:0801"))  # next reply is clean
    dev = tracking_aurora(faults=[{"fault": "crc_corrupt", "when": {"cmd": "BX", "nth": 2}}])
    good, bad = reply(dev, "BX:0801"), reply(dev, "BX:0801")
    assert struct.unpack_from("<H", good, len(good) - 2)[0] == crc16_ref(good[6:-2])
    assert struct.unpack_from("<H", bad, len(bad) - 2)[0] != crc16_ref(bad[6:-2])


@pytest.mark.parametrize(
    "fault,params,check",
    [
        ("no_reply", {}, lambda outs: outs == []),
        ("slow_reply", {"delay_s": 5.0}, lambda outs: outs[0].delay_s == 5.0),
        ("error_reply", {"code": "C5"}, lambda outs: text_of(outs[0].data) == "ERRORC5"),
        ("truncate", {"n": 10}, lambda outs: len(outs[0].data) == 10),
        ("drop_bytes", {"n": 3}, lambda outs: len(outs[0].data) == 95 - 3),
        ("garbage_prefix", {"n": 8}, lambda outs: outs[0].data[8:10] == b"\xc4\xa5"),
        ("duplicate_reply", {}, lambda outs: len(outs) == 2 and outs[0].data == outs[1].data),
        ("fragment", {"n": 10}, lambda outs: len(outs) == 10 and len(b"".join(o.data for o in outs)) == 95),
        ("disconnect", {}, lambda outs: outs[0].close),
        ("device_reset", {}, lambda outs: outs[0].data == b"RESETBE6F\r"),
    ],
)
def test_command_and_byte_faults(fault, params, check):
    dev = tracking_aurora(faults=[{"fault": fault, "when": {"cmd": "BX"}, **params}])
    assert check(dev.feed(cmd("BX:0801")))
    assert dev.feed(cmd("BX:0801"))[0].data[:2] in (b"\xc4\xa5", b"ER")  # count 1: the next reply is normal


def test_warning_reply_replaces_okay():
    dev = aurora(faults=[{"fault": "warning_reply", "when": {"cmd": "INIT"}, "code": "06"}])
    assert text_of(reply(dev, "INIT:")) == "WARNING06"


def test_ignore_comm_keeps_old_baud():
    dev = aurora(faults=[{"fault": "ignore_comm", "when": {"cmd": "COMM"}}])
    reply(dev, "INIT:")
    (out,) = dev.feed(cmd("COMM:50000"))
    assert text_of(out.data) == "OKAY" and out.baud_after is None


def test_world_faults_missing_oov_and_flip():
    dev = tracking_aurora(
        faults=[
            {"fault": "occlude", "tool": "scope", "count": None},
            {"fault": "tool_out_of_volume", "tool": "ref", "count": None},
        ]
    )
    lines = text_of(reply(dev, "TX:0001")).split("\n")
    assert lines[0].startswith("020AMISSING00000031") and lines[1].startswith("0BMISSING00000071")
    assert text_of(reply(dev, "TX:0801")).split("\n")[1][2:3] in "+-"  # 0800 reports the OOV pose
    dev = tracking_aurora(faults=[{"fault": "quat_sign_flip", "tool": "scope"}])
    assert text_of(reply(dev, "TX:0001"))[4:10] == "-10000"


def test_unplug_plug_system_status_and_new_handle():
    dev = tracking_aurora()
    dev.unplug("ref")
    t = text_of(reply(dev, "TX:0001"))
    assert "0BDISABLED\n" in t and t.endswith("0080")
    assert text_of(reply(dev, "TX:0001")).endswith("0000")  # bits latch until reported once
    dev.plug("ref")
    assert text_of(reply(dev, "TX:0001")).endswith("0040")
    reply(dev, "TSTOP:")
    assert text_of(reply(dev, "PHSR:01")) == "010B000"  # the stale handle, to be freed
    reply(dev, "PHF:0B")
    assert text_of(reply(dev, "PHSR:02")) == "010B001"  # re-plugged tool: a handle again


def test_fg_disconnect_and_frame_skip():
    dev = tracking_aurora(faults=[{"fault": "fg_disconnect", "count": None}])
    t = text_of(reply(dev, "TX:0001"))
    assert t.count("MISSING") == 2 and t.endswith("0020")
    dev = tracking_aurora(faults=[{"fault": "frame_skip", "n": 10, "when": {"after_s": 0.05}}])
    frames = [int(text_of(reply(dev, "TX:0001"))[63:71], 16) for _ in range(4)]
    assert max(np.diff(frames)) == 8 * 11


def test_unknown_fault_is_rejected():
    with pytest.raises(ValueError, match="unknown fault"):
        aurora(faults=[{"fault": "gremlins"}])


# ---- world ------------------------------------------------------------------------------------------------


def test_samples_are_pure_functions_of_seed_tool_and_frame():
    a = build_device({"device": "spectra", "seed": 3})
    b = build_device({"device": "spectra", "seed": 3})
    s1 = [a.world.sample("ref", k).T_meas for k in (5, 300, 7)]
    s2 = [b.world.sample("ref", k).T_meas for k in (300, 7, 5)]
    np.testing.assert_array_equal(s1[0], s2[2])
    np.testing.assert_array_equal(s1[1], s2[0])
    c = build_device({"device": "spectra", "seed": 4})
    assert not np.array_equal(c.world.sample("ref", 5).T_meas, s1[0])


def test_noise_follows_the_tracker_error_model():
    dev = build_device({"device": "spectra", "seed": 1, "n_tools": 1})
    s = [dev.world.sample("scope", k) for k in range(256)]
    err = np.array([np.linalg.norm(x.T_meas[:3, 3] - x.T_true[:3, 3]) for x in s])
    assert 0.01 < err.mean() < 2.0 and all(x.status == "OK" for x in s)
    assert all(0 < x.error < 1.0 for x in s)  # Polaris: marker-fit RMS in mm


def test_device_driven_by_a_simulator_scene_reports_the_streams_samples():
    from endolab.sim.scene import SimScene
    from endolab.sim.streams import TrackerStream
    from endolab.sim.trackers import POLARIS_SPECTRA

    scene = SimScene(POLARIS_SPECTRA, T_world_tracker=np.eye(4), rng=np.random.default_rng(5))
    T = np.eye(4)
    T[:3, 3] = [20.0, -10.0, -1500.0]
    scene.add_pointer(T, p_pointer_tip=[0.0, 0.0, -150.0])
    dev = build_device({"device": "spectra", "clock": {"mode": "virtual", "step_on_poll": True}}, scene=scene)
    assert dev.profile.frame_rate_hz == POLARIS_SPECTRA.update_rate_hz
    name = dev.world.tools[0].name
    reply(dev, "INIT:")
    ph = load_rom(dev, tool_roms(dev.world)[name])
    for c in (f"PINIT:{ph}", f"PENA:{ph}D", "TSTART:"):
        assert text_of(reply(dev, c)) == "OKAY"
    raw = reply(dev, "BX:0801")
    frame = struct.unpack_from("<I", raw, 6 + 1 + 2 + 36)[0]
    truth = TrackerStream(scene).frame(frame).tools[name]
    assert truth.ok
    t = struct.unpack_from("<3f", raw, 6 + 1 + 2 + 16)
    np.testing.assert_allclose(t, truth.T_tracker_tool[:3, 3], atol=TOL.bx_trans_mm)


def test_more_catalogue_faults_on_the_wire():
    dev = tracking_aurora(faults=[{"fault": "line_noise", "when": {"cmd": "TX"}, "n": 3}])
    raw = reply(dev, "TX:0001")
    assert int(raw[-5:-1], 16) != crc16_ref(raw[:-5]) or raw[-1:] != b"\r" or b"\r" in raw[:-1]
    dev = tracking_aurora(faults=[{"fault": "stale_reply", "when": {"cmd": "BX"}, "delay_s": 0.2}])
    outs = dev.feed(cmd("BX:0801"))
    assert len(outs) == 2 and outs[0].data == outs[1].data and outs[1].delay_s == 0.2
    dev = tracking_aurora(faults=[{"fault": "partial_out_of_volume", "tool": "scope", "count": None}])
    assert text_of(reply(dev, "TX:0001")).startswith("020AMISSING000000B1")
    dev = tracking_aurora(faults=[{"fault": "frame_wrap", "n": 2}])
    frames = [int(text_of(reply(dev, "TX:0001"))[63:71], 16) for _ in range(4)]
    assert frames[0] == (1 << 32) - 16 and frames[2] == 0 and frames[3] == 8


def test_baud_alias_19200_makes_the_device_unreachable():
    dev = polaris(faults=[{"fault": "baud_alias_19200", "when": {"cmd": "COMM"}}])
    reply(dev, "INIT:")
    (out,) = dev.feed(cmd("COMM:20000"))
    assert out.baud_after == 1228739


def test_clock_drift_speeds_up_the_frame_counter():
    dev = tracking_aurora(faults=[{"fault": "clock_drift", "ppm": 1e5}], clock={"mode": "virtual"})
    reply(dev, "TX:0001")
    dev.clock.advance(10.0)
    assert int(text_of(reply(dev, "TX:0001"))[63:71], 16) == 8 * 440  # 10 s x 40 Hz x 1.1


# ---- Master/Monitor roles, coalesce, wrong baud, Info.Timeout -------------------------------------------


def vega(**kw):
    return polaris("vega", **kw)


def conn_reply(dev, text, conn):
    return b"".join(o.data for o in dev.feed(cmd(text), conn=conn))


def test_vega_first_configuring_connection_is_master_others_get_error39():
    dev = vega()
    assert text_of(conn_reply(dev, "INIT:", "A")) == "OKAY" and dev.master == "A"
    assert text_of(conn_reply(dev, "APIREV:", "B")) == dev.profile.apirev  # Monitors may ask
    assert text_of(conn_reply(dev, "PHRQ:*********1****", "B")) == "ERROR39"
    ph = text_of(conn_reply(dev, "PHRQ:*********1****", "A"))
    assert text_of(conn_reply(dev, "INIT:", "B")) == "WARNING06"  # a tool is loaded [VEGA p.179]
    assert dev.handles and int(ph, 16) in dev.handles  # the Monitor's INIT changed nothing
    dev.connection_closed("A")
    assert dev.master is None
    assert text_of(conn_reply(dev, "PHF:" + ph, "B")) == "OKAY" and dev.master == "B"


def test_monitor_conflict_fault_gives_the_master_role_to_another_host():
    dev = vega(faults=[{"fault": "monitor_conflict", "when": {"cmd": "INIT"}}])
    assert text_of(reply(dev, "INIT:")) == "OKAY"  # nothing loaded yet: a Monitor's INIT is harmless
    assert text_of(reply(dev, "PHRQ:*********1****")) == "ERROR39"
    assert text_of(reply(dev, "TSTART:")) == "ERROR39" and text_of(reply(dev, "ECHO:1234")) == "1234"
    dev = polaris("spectra", faults=[{"fault": "monitor_conflict", "when": {"cmd": "INIT"}}])
    reply(dev, "INIT:")
    assert text_of(reply(dev, "PHRQ:*********1****")) == "01"  # serial always wins Master


def test_coalesce_sends_the_held_reply_with_the_next_one_in_one_write():
    dev = tracking_aurora(faults=[{"fault": "coalesce", "when": {"cmd": "BX"}}])
    assert dev.feed(cmd("BX:0801")) == []
    (out,) = dev.feed(cmd("ECHO:ABCD"))
    assert out.data[:2] == b"\xc4\xa5" and out.data.endswith(b"ABCD" + b"%04X\r" % crc16_ref(b"ABCD"))
    n = struct.unpack_from("<H", out.data, 2)[0] + 8
    assert struct.unpack_from("<H", out.data, n - 2)[0] == crc16_ref(out.data[6 : n - 2])  # intact BX


def test_wrong_baud_switches_the_device_silently():
    dev = aurora(faults=[{"fault": "wrong_baud", "when": {"cmd": "APIREV"}, "baud": 57600}])
    reply(dev, "INIT:")
    (out,) = dev.feed(cmd("APIREV:"))
    assert text_of(out.data) == "D.001.008" and out.baud_after == 57600


@pytest.mark.parametrize("device", ["aurora", "vega"])
def test_info_timeout_keys_per_profile(device):
    dev = aurora() if device == "aurora" else vega()
    reply(dev, "INIT:")
    lines = text_of(reply(dev, "GET:Info.Timeout.*")).split("\n")
    assert lines[-1] == "" and "Info.Timeout.PINIT=5" in lines and "Info.Timeout.RESET=12" in lines
    assert text_of(reply(dev, "GET:Info.Timeout.PINIT")) == "Info.Timeout.PINIT=5\n"


def test_legacy_polaris_has_no_info_timeout_keys():
    dev = polaris("spectra")
    reply(dev, "INIT:")
    assert text_of(reply(dev, "GET:Info.Timeout.*")) == "ERROR34"


# ---- device clock and the serve log (benchmarks, spec B.6 "Timing") ------------------------------------


def test_reply_carries_the_frame_current_when_processed_and_the_log_keeps_the_arrival():
    dev = tracking_aurora(clock={"mode": "virtual"})  # no step on poll: the test moves time
    dev.serve_log = []
    dev.clock.advance(1.0)  # the device is at frame 40 (40 Hz) when it gets round to a request ...
    late = b"".join(o.data for o in dev.feed(cmd("TX:0001"), t_arrival_s=0.5))  # ... that came at 0.5 s
    assert int(text_of(late)[63:71], 16) == 8 * 40  # the device's frame now (Aurora: +8 per frame)
    dev.clock.advance(0.1)
    assert int(text_of(reply(dev, "TX:0001"))[63:71], 16) == 8 * 44
    dev.feed(cmd("TX:0001"), t_arrival_s=7.0)  # an arrival "later" than now is clipped to now
    assert dev.serve_log == [(0.5, 1.0, 40), (1.1, 1.1, 44), (1.1, 1.1, 44)]  # (arrival, processed, k)


# ---- USB identity of the pty, and usb_replug (spec B.8) ---------------------------------------------------


def test_pty_is_published_with_a_usb_identity_and_a_replug_moves_it(tmp_path):
    import os
    import time

    from endolab.io.emulator import EmulatorServer, emulated_comports

    dev = aurora()
    usb = {"vid": 0x1234, "pid": 0x5678, "serial_number": "SN-1"}
    server = EmulatorServer(dev, "pty", link=tmp_path / "ndi0", registry=tmp_path / "bus", usb=usb)
    try:
        (port,) = emulated_comports(tmp_path / "bus")
        first = port.device
        assert (port.vid, port.pid, port.serial_number) == (0x1234, 0x5678, "SN-1")
        assert port.hwid == "USB VID:PID=1234:5678 SER=SN-1" and os.path.realpath(tmp_path / "ndi0") == first
        server._announce = lambda msg: None  # (the ready/replug lines go to the parent process)
        server._disconnect(None, replug_absent_s=0.05)  # what the usb_replug fault does
        assert emulated_comports(tmp_path / "bus") == [] and not os.path.lexists(tmp_path / "ndi0")
        time.sleep(0.06)
        server._flush_due()
        (port,) = emulated_comports(tmp_path / "bus")
        assert port.device != first and port.serial_number == "SN-1"  # a new node, the same device
        assert os.path.realpath(tmp_path / "ndi0") == port.device
        server._disconnect(None)  # a plain disconnect: the new node is published at once
        (again,) = emulated_comports(tmp_path / "bus")
        assert again.device != port.device  # (the kernel may hand out the long-closed first number)
    finally:
        server.close()
    assert emulated_comports(tmp_path / "bus") == []


# ---- malformed input gets the device's error reply, never an exception (issue 16: D8) --------------------


@pytest.mark.parametrize(
    "line,code",
    [
        ("PHINF:0AZZZZ", "23"),  # the review's case: a ValueError out of feed() stopped the emulator
        ("PHINF:0A+001", "23"),  # int("+001", 16) == 1: taken as option 0001
        ("PHINF:0A 001", "23"),
        ("PHINF:+A0001", "08"),
        ("PINIT: A", "08"),
        ("PENA:+AD", "08"),
        ("LED:_A1S", "08"),
        ("LED:0A4S", "0A"),  # LED number 1-3
        ("LED:0A1+", "0B"),  # state B, F or S (found by the fuzz target: any state was OKAY)
        ("LED:0A1", "07"),
    ],
)
def test_malformed_parameters_answer_the_devices_error(line, code):
    dev = aurora()
    reply(dev, "INIT:")
    reply(dev, "PHSR:00")  # assigns handles 0A, 0B
    assert text_of(reply(dev, line)) == f"ERROR{code}"


@pytest.mark.parametrize("opts", [" 801", "+801", "0_01", "080\u0661"])
def test_malformed_reply_options_answer_error23(opts):
    dev = tracking_aurora()
    for name in ("TX", "BX"):
        assert text_of(reply(dev, f"{name}:{opts}")) == "ERROR23"


def test_pvwr_data_must_be_hex_digits():
    dev = polaris()
    reply(dev, "INIT:")
    ph = text_of(reply(dev, "PHRQ:*********1****"))
    data = ("00" * 63) + " 1"  # bytes.fromhex skips spaces: a 63-byte chunk would shrink the file
    assert text_of(reply(dev, f"PVWR:{ph}0000{data}")) == "ERROR23"
    assert text_of(reply(dev, f"PVWR:{ph}+000" + "00" * 64)) == "ERROR23"


@pytest.mark.parametrize("line", [b"INIT;E3A5", b"INIT\x1aE3A5", b"IN\x00T:E3A5"])
def test_a_name_followed_by_neither_colon_nor_space_is_an_invalid_command(line):
    # one damaged byte after the name used to make it a format-2 command and run it: INIT answered OKAY
    (out,) = aurora().feed(line + b"\r")
    assert text_of(out.data) == "ERROR01"


def test_echo_of_bytes_that_are_not_ascii_sends_them_back():
    raw = b"ECHO:\xe9\xff12"
    (out,) = aurora().feed(raw + b"%04X\r" % crc16_ref(raw))
    assert out.data[:-5] == b"\xe9\xff12" and int(out.data[-5:-1], 16) == crc16_ref(b"\xe9\xff12")


@pytest.mark.parametrize(
    "rule,match",
    [
        ({"fault": "slow_reply", "delay_s": "x"}, "delay_s must be a number"),
        ({"fault": "slow_reply", "delay_s": float("nan")}, "delay_s must be a number"),
        ({"fault": "error_reply", "code": "\u00e9"}, "code must be two hex digits"),
        ({"fault": "error_reply", "code": 13}, "code must be two hex digits"),
        ({"fault": "truncate", "n": -1}, "n must be an integer"),
        ({"fault": "garbage_prefix", "n": 10**12}, "n must be an integer"),
        ({"fault": "crc_corrupt", "part": "footer"}, "part must be 'header' or 'body'"),
        ({"fault": "no_reply", "when": {"nth": "3"}}, "when.nth must be an integer"),
        ({"fault": "no_reply", "when": {"p": 2}}, r"when.p must be a number in \[0.0, 1.0\]"),
        ({"fault": "no_reply", "when": 5}, "'when' must be a mapping"),
        ({"fault": "no_reply", "count": 1.5}, "count must be an integer"),
        ({"fault": ["no_reply"]}, "unknown fault"),
        ({"fault": "tool_unplug", "tool": "nope"}, "no tool 'nope' in the emulated world"),
        ("no_reply", "must be a mapping"),
    ],
)
def test_fault_rules_are_checked_when_added_not_when_they_fire(rule, match):
    from endolab.errors import InputError

    dev = tracking_aurora()
    with pytest.raises(InputError, match=match):
        dev.faults.add(rule)
    with pytest.raises(InputError, match=match):
        aurora(faults=[rule])
    assert text_of(reply(dev, "TX:0001"))  # the device goes on


def test_virtual_clock_refuses_non_finite_and_negative_steps():
    from endolab.errors import InputError

    dev = aurora()
    for dt in (float("nan"), float("inf"), -1.0, 2e12):
        with pytest.raises(InputError, match="a number of seconds >= 0"):
            dev.clock.advance(dt)
    assert dev.clock.now() == 0.0 and text_of(reply(dev, "INIT:")) == "OKAY"


@pytest.mark.parametrize(
    "scenario,match",
    [
        ({"device": "nope"}, "device must be one of"),
        ({"tools": [{"port": 1}]}, "scenario tool 0: key 'name' is missing"),
        ({"tools": [{"name": "a", "trajectory": {"type": "spiral"}}]}, "trajectory type must be"),
        ({"tools": "scope"}, "'tools' must be a list"),
        ({"faults": {"fault": "no_reply"}}, "'faults' must be a list"),
        ({"clock": {"mode": "virtual", "scale": 0}}, "'scale' must be a number"),
        ({"n_tools": "two"}, "'n_tools' must be a number"),
        ({"frame_rate_hz": float("inf")}, "'frame_rate_hz' must be a number"),
        ({"comm": {"reset_delay_s": -1}}, "'reset_delay_s' must be a number"),
    ],
)
def test_a_bad_scenario_is_an_input_error_naming_the_key(scenario, match):
    from endolab.errors import InputError

    with pytest.raises(InputError, match=match):
        build_device(scenario)


def _server(**scenario):
    from endolab.io.emulator import EmulatorServer

    return EmulatorServer(aurora(**scenario), "tcp:0")


@pytest.mark.parametrize(
    "line,match",
    [
        (b"not json", "not a JSON line"),
        (b"\xff\xfe{", "not a JSON line"),
        (b"[1, 2]", "a control line is a JSON object"),
        (b'{"op": "advance", "args": [1]}', "a control line is a JSON object"),
        (b'{"op": "warp"}', "unknown control op 'warp'"),
        (b'{"id": 7, "op": "advance", "args": {"dt_s": NaN}}', "a number of seconds >= 0"),
        (b'{"op": "advance", "args": {"dt_s": "soon"}}', "could not convert"),
        (b'{"op": "inject", "args": {"fault": "slow_reply", "delay_s": "x"}}', "delay_s must be a number"),
        (b'{"op": "inject", "args": {"fault": "tool_unplug", "tool": "nope"}}', "no tool 'nope'"),
        (b'{"op": "set_pose", "args": {"tool": "scope", "T": [[1, 0], [0, 1]]}}', "T_tracker_tool"),
        (
            b'{"op": "set_pose", "args": {"tool": "scope", "T": [[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}}',
            "T_tracker_tool",
        ),
        (b'{"op": "unplug", "args": {"tool": "nope"}}', "no tool 'nope'"),
        (b'{"op": "serve_log", "args": {"path": "/nonexistent/dir/x.npy"}}', "No such file"),
    ],
)
def test_control_lines_that_are_wrong_get_an_error_answer_and_the_emulator_goes_on(line, match):
    server = _server(log_polls=True)
    try:
        server.device.serve_log = []
        answer = server.answer_control(line)
        assert answer["ok"] is False and re.search(match, answer["error"]), answer
        assert "internal error" not in answer["error"]
        assert server.answer_control(b'{"id": 2, "op": "get_state"}')["ok"]
        assert text_of(reply(server.device, "INIT:")) == "OKAY"
    finally:
        server.close()


def test_control_break_and_reset_over_tcp_without_a_connection_are_harmless():
    server = _server()
    try:
        for op in (b'{"op": "break"}', b'{"op": "reset"}', b'{"op": "disconnect"}'):
            assert server.answer_control(op)["ok"]
        time.sleep(0.01)
        server._flush_due()  # the replies have nowhere to go (they used to write to a missing pty)
    finally:
        server.close()


@pytest.mark.slow  # a separate process
@pytest.mark.parametrize("stdin", ["file", "devnull"])
def test_control_from_a_regular_file_or_dev_null_is_refused_at_start(tmp_path, stdin):
    import subprocess
    import sys

    ops = tmp_path / "ops.jsonl"
    ops.write_text('{"op": "get_state"}\n{"op": "quit"}\n')
    with open(ops if stdin == "file" else os.devnull) as fh:
        done = subprocess.run(
            [sys.executable, "-m", "endolab.cli.emulate", "--transport", "tcp:0", "--control"],
            stdin=fh,
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert done.returncode == 3, done.stderr
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith("endolab emulate: error: --control reads control operations from stdin")
    assert "pipe the operations in instead" in line and not done.stdout


# ---- the emulator process says why it ended (issue 16: D11) -----------------------------------------------


def test_an_unknown_device_is_refused_before_a_process_is_started():
    from endolab.acquire import EmulatedTrackerSource
    from endolab.errors import InputError
    from endolab.io.emulator_process import EmulatorProcess

    for make in (EmulatorProcess, EmulatedTrackerSource):
        with pytest.raises(
            InputError, match=r"device must be one of \['aurora', 'spectra', 'vega', 'vicra'\]; got 'foo'"
        ):
            make("foo")


@pytest.mark.slow  # a separate process
def test_the_emulator_process_reports_the_childs_own_reason_and_exit_status(tmp_path):
    from endolab.errors import DeviceError, InputError
    from endolab.io.emulator_process import EmulatorProcess

    with pytest.raises(
        InputError, match="exited with status 3: endolab emulate: error: unknown fault 'gremlins'"
    ):
        EmulatorProcess("aurora", scenario={"faults": [{"fault": "gremlins"}]})
    with pytest.raises(InputError, match="exited with status 3: .*scenario file .*nope.json' does not exist"):
        EmulatorProcess("aurora", scenario=tmp_path / "nope.json")
    emu = EmulatorProcess("aurora", "tcp:0")
    try:
        os.kill(emu.pid, 9)
        with pytest.raises(DeviceError, match=r"the emulator \(pid \d+\) was killed by signal 9"):
            for _ in range(50):  # the first write may still reach the pipe's buffer
                emu.control("get_state")
                time.sleep(0.05)
    finally:
        emu.close()


def test_a_world_fault_added_after_others_were_cleared_takes_effect():
    # the engine knew a rule had started by its id(); a new rule may reuse a cleared rule's id
    dev = tracking_aurora()
    step = dev.profile.frame_step

    def frame():
        return int(text_of(reply(dev, "TX:0001"))[63:71], 16)

    for i in range(20):
        before = frame()
        dev.faults.add({"fault": "frame_skip", "n": 10, "when": {"after_s": dev.clock.now()}})
        assert frame() - before == 11 * step, i  # the poll's own frame and the 10 skipped
        dev.faults.clear()
    assert dev.stats.faults["frame_skip"] == 20


@pytest.mark.parametrize("transport", ["tcp:abc", "tcp:99999", "tcp:-1", "tcp:"])
def test_a_bad_tcp_port_is_an_input_error(transport):
    from endolab.errors import InputError
    from endolab.io.emulator import EmulatorServer

    with pytest.raises(InputError, match="port number 0-65535"):
        EmulatorServer(aurora(), transport)


def test_a_tcp_port_in_use_is_an_input_error_saying_what_to_do():
    import socket

    from endolab.errors import InputError
    from endolab.io.emulator import EmulatorServer

    with socket.create_server(("127.0.0.1", 0)) as busy:
        port = busy.getsockname()[1]
        with pytest.raises(InputError, match=f"cannot listen on 127.0.0.1:{port}.*tcp:0 for any free one"):
            EmulatorServer(aurora(), f"tcp:{port}")
