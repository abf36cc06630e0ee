"""The driver's codec on recorded byte strings: the spec's CRC vectors and TX/BX examples (A.3, A.8, A.9).

Every expected value here is a literal copied from the spec (which quotes NDI's guides), not
computed by the code under test.
"""

import math
import struct

import numpy as np
import pytest

from endolab.errors import DeviceError, InputError
from endolab.io.ndi.crc import crc16, crc16_hex
from endolab.io.ndi.protocol import (
    FramingError,
    ReplyCRCError,
    UnexpectedReset,
    check_ascii_reply,
    decode_tx,
    encode_command,
    parse_bx,
)

# (bytes covered, printed CRC) -- spec A.3 "Verified vectors" (the Aurora TX typo BC7B is excluded)
VECTORS = [
    (b"INIT:", 0xE3A5),
    (b"OKAY", 0xA896),
    (b"RESET", 0xBE6F),
    (b"VER:0", 0x65EE),
    (b"GETINFO:Features.Firmware.Version", 0x0492),
    (b"Testing!", 0xA81C),
    (b"1", 0xD4C1),
    (b"00", 0x1414),
    (b"010A001", 0xC1B5),
    (b"040A01F0B01F0C01F0D01F", 0x2DDB),
    (b"04", 0xD715),
    (b"D.001.008", 0x55D4),
    (b"006", 0x1994),
    (b"Info.Timeout.PINIT=5", 0xA6C2),
    (b"Info.Timeout.PINIT=5\n", 0x96A7),
    (b"Param.User.String=;3;7;0;64;;User defined string (up to 63 chars)", 0x8BFC),
    (b"0102MISSING0000007100002211\n0000", 0xD2A5),
    (b"0102+08126+02988-02040+04568-031514+043184-117696+02981000000710000227A\n0000", 0x3F84),
    (b"0101DISABLED\n0000", 0x01C5),
    (b"\xc4\xa5\x57\x00", 0x2313),
    (b"123456789", 0xBB3D),
]


@pytest.mark.parametrize("data,crc", VECTORS, ids=[v[0][:16].decode("latin1") for v in VECTORS])
def test_crc16_matches_published_vectors(data, crc):
    assert crc16(data) == crc


def test_crc_of_data_and_its_crc_is_zero():
    data = b"0101DISABLED\n0000"
    assert crc16(data + struct.pack("<H", crc16(data))) == 0


@pytest.mark.parametrize(
    "name,params,wire",
    [
        ("INIT", "", b"INIT:E3A5\r"),
        ("TX", "0801", b"TX:0801C19B\r"),
        ("BX", "0801", b"BX:080100EC\r"),
        ("PHSR", "01", b"PHSR:01E03E\r"),
        ("COMM", "50000", b"COMM:500000048\r"),
        ("VER", "0", b"VER:065EE\r"),
    ],
)
def test_encode_command_format1(name, params, wire):
    assert encode_command(name, params) == wire
    assert encode_command(name.lower(), params) == wire


def test_encode_rejects_bad_name():
    with pytest.raises(InputError, match="command name"):
        encode_command("IN IT")


def test_check_ascii_reply_okay_and_lowercase_crc():
    assert check_ascii_reply(b"OKAYA896\r").text == "OKAY"
    assert check_ascii_reply(b"OKAYa896\r").text == "OKAY"


def test_check_ascii_reply_crc_error():
    with pytest.raises(ReplyCRCError, match="CRC16"):
        check_ascii_reply(b"OKAYA897\r", "INIT:")


def test_error_reply_carries_code_and_meaning():
    raw = b"ERROR0C" + crc16_hex(b"ERROR0C") + b"\r"
    with pytest.raises(DeviceError, match="ERROR0C.*current operating mode") as info:
        check_ascii_reply(raw, "TX:0801")
    assert info.value.code == "0C"
    assert "operating mode" in info.value.meaning


def test_warning_reply_is_success_with_code():
    raw = b"WARNING02" + crc16_hex(b"WARNING02") + b"\r"
    assert check_ascii_reply(raw, "PENA:01D").warning == "02"


def test_unrequested_reset_is_reported():
    with pytest.raises(UnexpectedReset):
        check_ascii_reply(b"RESETBE6F\r", "BX:0801")
    assert check_ascii_reply(b"RESETBE6F\r", "RESET:1").text == "RESET"


def test_tx_vega_example_decodes():
    # VEGA p.160, TX 0801: one handle 02, out of volume (status 0x71)
    r = decode_tx("0102+08126+02988-02040+04568-031514+043184-117696+02981000000710000227A\n0000", 0x0801)
    (h,) = r.handles
    assert h.handle == 2 and h.state == "OOV"
    assert h.q_wxyz == pytest.approx((0.8126, 0.2988, -0.2040, 0.4568), abs=1e-12)
    assert h.t_mm == pytest.approx((-315.14, 431.84, -1176.96), abs=1e-9)
    assert h.error == pytest.approx(0.2981)
    assert h.port_status == 0x71 and h.frame == 0x227A and r.system_status == 0


def test_tx_missing_and_disabled_records():
    m = decode_tx("0102MISSING0000007100002211\n0000").handles[0]
    assert (m.state, m.port_status, m.frame, m.q_wxyz) == ("MISSING", 0x71, 0x2211, None)
    d = decode_tx("0101DISABLED\n0000").handles[0]
    assert (d.state, d.port_status, d.frame) == ("DISABLED", None, None)
    assert math.isnan(d.error)


@pytest.mark.parametrize(
    "text",
    [
        "0102MISSING0000007100002211\n00000",  # leftover character
        "0102MISSING0000007100002211 0000",  # no LF
        "0101DISABLED\n000",  # short system status
        "0202MISSING0000007100002211\n0000",  # announces two handles
        "0102+08126+02988-02040+04568-031514+043184-1176960298100000071\n0000",  # a field short
    ],
)
def test_tx_framing_errors(text):
    with pytest.raises(FramingError):
        decode_tx(text)


def test_tx_options_must_include_transforms():
    with pytest.raises(InputError, match="0001"):
        decode_tx("0101DISABLED\n0000", 0x0002)


# A BX reply of two tools laid out as in AUR p.28 / VEGA p.63, written out byte by byte here:
# tool 01 has the guide's decoded values, tool 02 is MISSING; header C4 A5 <len> <hcrc>.
_T1 = (
    bytes.fromhex("01 01")
    + struct.pack("<8f", 0.7303, -0.2143, -0.6095, 0.2220, -317.02, 179.16, -2053.07, 0.0809)
    + struct.pack("<II", 0x31, 0x2CC)
)
_T2 = bytes.fromhex("02 02") + struct.pack("<II", 0x71, 0x2CD)
_BODY = b"\x02" + _T1 + _T2 + b"\x00\x00"


def _bx(body: bytes) -> bytes:
    head = b"\xc4\xa5" + struct.pack("<H", len(body))
    return head + struct.pack("<H", crc16(head)) + body + struct.pack("<H", crc16(body))


def test_bx_header_example_length_and_crc():
    # the guide's two-tool example announces L = 0x57 = 87 with header CRC 2313 (bytes 13 23)
    head = b"\xc4\xa5\x57\x00"
    assert struct.pack("<H", crc16(head)) == b"\x13\x23"


def test_bx_decodes_per_tool_frames_and_missing():
    r = parse_bx(_bx(_BODY), 0x0801)
    a, b = r.handles
    assert a.state == "OK" and a.frame == 0x2CC and a.port_status == 0x31
    assert a.q_wxyz == pytest.approx((0.7303, -0.2143, -0.6095, 0.2220), abs=1e-6)
    assert a.t_mm == pytest.approx((-317.02, 179.16, -2053.07), abs=1e-3)
    assert b.state == "MISSING" and b.frame == 0x2CD and b.q_wxyz is None


def test_bx_frame_numbers_are_unsigned():
    body = b"\x01" + bytes.fromhex("01 02") + struct.pack("<II", 0x31, 0xFFFFFFF0) + b"\x00\x00"
    assert parse_bx(_bx(body)).handles[0].frame == 0xFFFFFFF0


def test_bx_body_crc_error():
    frame = bytearray(_bx(_BODY))
    frame[20] ^= 0x01
    with pytest.raises(ReplyCRCError, match="body"):
        parse_bx(bytes(frame))


def test_bx_header_crc_checked_before_length():
    frame = bytearray(_bx(_BODY))
    frame[2] ^= 0x10  # corrupt the length
    with pytest.raises(ReplyCRCError, match="header"):
        parse_bx(bytes(frame))


def test_bx_leftover_bytes_are_a_framing_error():
    with pytest.raises(FramingError, match="extra byte"):
        parse_bx(_bx(_BODY[:-2] + b"\x00\x00\x00"))


def test_bx_unknown_status_byte():
    body = b"\x01" + bytes.fromhex("01 08") + b"\x00\x00"
    with pytest.raises(FramingError, match="status byte"):
        parse_bx(_bx(body))


# ---- stream parsing: several replies in one read (TCP coalescing) --------------------------------------


class _ChunkPort:
    """A port that returns pre-set chunks, one per read (what ``recv`` happened to deliver)."""

    def __init__(self, chunks):
        self.chunks, self.timeout, self.reads = list(chunks), 0.01, 0

    @property
    def in_waiting(self):
        return len(self.chunks[0]) if self.chunks else 0

    def read(self, n=1):
        self.reads += 1
        return self.chunks.pop(0) if self.chunks else b""


def test_link_splits_coalesced_replies_and_finds_an_echo_after_binary():
    import time

    from endolab.io.ndi.link import Link

    okay, echo = b"OKAYA896\r", b"1234" + b"%04X\r" % crc16(b"1234")
    link = Link(_ChunkPort([okay + okay[:3], okay[3:] + echo]))
    deadline = time.monotonic() + 1
    assert link.read_ascii(deadline, "INIT").text == "OKAY" and link.port.reads == 1
    assert link.read_ascii(deadline, "INIT").text == "OKAY"
    assert link.read_ascii(deadline, "ECHO").text == "1234"
    junk = _bx(_BODY) + b"garbage\rwithout crc"  # a late BX, then noise, glued to the echo
    link = Link(_ChunkPort([junk + echo[:2], echo[2:]]))
    assert link.read_echo("1234", deadline) == len(junk) and not link.buf


def test_link_reads_two_binary_replies_from_one_chunk():
    import time

    from endolab.io.ndi.link import Link

    link = Link(_ChunkPort([_bx(_BODY) * 2]))
    deadline = time.monotonic() + 1
    a, _ = link.read_binary(deadline)
    b, _ = link.read_binary(deadline)
    assert a == b == _bx(_BODY) and link.port.reads == 1 and not link.buf


# ---- the frame clock model (spec C.7) ------------------------------------------------------------------


def _clock_data(rng, n=2000, period_ns=1e9 / 60 / (1 + 200e-6), outliers=0.05):
    frames = np.sort(rng.choice(np.arange(100, 100 + 3 * n), n, replace=False))
    t = 5e12 + frames * period_ns + rng.uniform(0, 6e6, n)  # first seen within a poll interval
    late = rng.random(n) < outliers
    t[late] += rng.uniform(20e6, 60e6, late.sum())  # scheduling stalls
    return frames, t, late


def test_fit_frame_clock_recovers_drift_within_its_standard_error():
    from endolab.io.ndi.timesync import fit_frame_clock

    rng = np.random.default_rng(2)
    hits = 0
    for _ in range(20):
        frames, t, late = _clock_data(rng)
        fit = fit_frame_clock(frames, t, nominal_ns_per_frame=1e9 / 60)
        hits += abs(fit.b_ns_per_frame - 1e9 / 60 / (1 + 200e-6)) <= 2 * fit.b_se_ns
        assert fit.n_rejected >= late.sum() * 0.9 and abs(fit.drift_ppm - 200) < 5 * fit.drift_se_ppm
    assert hits >= 16  # ~95 % of 2-sigma intervals cover the truth: the standard error is honest


def test_fit_frame_clock_argument_errors():
    from endolab.errors import DegenerateInputError
    from endolab.io.ndi.timesync import FrameClock, fit_frame_clock

    with pytest.raises(InputError, match=">= 3"):
        fit_frame_clock([1, 2], [0.0, 1.0])
    with pytest.raises(DegenerateInputError, match="same frame number"):
        fit_frame_clock([5, 5, 5], [0.0, 1.0, 2.0])
    with pytest.raises(InputError, match="non-finite"):
        fit_frame_clock([1, 2, 3], [0.0, np.nan, 2.0])
    with pytest.raises(InputError, match="window"):
        FrameClock(window=4, min_points=8)


def test_frame_clock_unwraps_32_bit_counters_and_ignores_repeats():
    from endolab.io.ndi.timesync import FrameClock, FrameClockFit

    clock = FrameClock(1e9 / 60, min_points=3, refit_every=1)
    period = 1e9 / 60
    raw = [(1 << 32) - 2, (1 << 32) - 2, (1 << 32) - 1, 0, 1, 2]
    new = [clock.observe([f], int(1e12 + i * period)) for i, f in enumerate([raw[0], *raw[2:]])]
    assert clock.observe([raw[1]], int(2e12)) is None  # a repeat carries no news
    assert new == [(1 << 32) - 2 + i for i in range(5)]
    fit = clock.fit()
    assert fit.b_ns_per_frame == pytest.approx(period) and fit.drift_ppm == pytest.approx(0, abs=0.01)
    assert FrameClockFit.from_json(fit.to_json()) == fit


def test_fast_pose_construction_matches_se3():
    from endolab.io.tracking import poses_from_quaternions
    from endolab.se3 import from_quat_wxyz

    rng = np.random.default_rng(4)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[:5] *= 1 + 5e-4  # TX rounding leaves |q| != 1: accepted within 1e-3 and normalised
    t = rng.normal(scale=300, size=(50, 3))
    ok = np.ones(50, bool)
    ok[7] = False
    q[9] *= 1.01  # not a unit quaternion: never turned into a pose
    T = poses_from_quaternions(q, t, ok)
    good = ok.copy()
    good[9] = False
    np.testing.assert_allclose(T[good], from_quat_wxyz(q[good], t[good]), atol=1e-12)
    assert np.isnan(T[~good]).all()


# ---- damaged replies: a FramingError, never IndexError/struct.error/ValueError (issue 16: D7, D13) ---------


def test_zero_length_bx_body_is_a_framing_error():
    head = b"\xc4\xa5\x00\x00"  # L = 0, header and (empty) body CRCs valid
    with pytest.raises(FramingError, match="shorter than its records need"):
        parse_bx(head + struct.pack("<H", crc16(head)) + b"\x00\x00")
    with pytest.raises(FramingError):
        from endolab.io.ndi.protocol import decode_bx_body

        decode_bx_body(b"")


@pytest.mark.parametrize("n", range(6))
def test_bx_replies_shorter_than_the_header_are_framing_errors(n):
    with pytest.raises(FramingError, match="shorter than its 6-byte header"):
        parse_bx(_bx(_BODY)[:n])


_TX_OK = "0101+10000+00000+00000+00000+000000+000000+000000+00000000000310000000A\n0000"


@pytest.mark.parametrize(
    "text",
    [
        "-10000",  # a sign: int("-1", 16) is -1, so this decoded as 0 handles
        "+1" + _TX_OK[2:],
        " 1" + _TX_OK[2:],  # a space
        _TX_OK[:2] + "0 " + _TX_OK[4:],  # a space in the handle
        "0101DISABLED\n0_00",  # an underscore: int("0_00", 16) == 0
        "0101DISABLED\n 000",
        _TX_OK.replace("+10000", "+1\u00b2000"),  # a non-ASCII digit ('²'.isdigit() is True)
        _TX_OK.replace("+10000", "+1\u0661000"),  # ARABIC-INDIC DIGIT ONE
        _TX_OK.replace("00000031", "0000003\u0661"),
        _TX_OK.replace("00000031", "+0000031"),
    ],
)
def test_tx_fields_refuse_signs_spaces_underscores_and_non_ascii_digits(text):
    with pytest.raises(FramingError):
        decode_tx(text)


def test_tx_stray_fields_are_checked():
    base = "0101DISABLED\n"
    assert decode_tx(base + "010+000000+000000+000000" + "0000", 0x1001).n_strays == 1
    for strays in ("010+0000 0+000000+000000", "01Z+000000+000000+000000", "010+000000-00000_+000000"):
        with pytest.raises(FramingError):
            decode_tx(base + strays + "0000", 0x1001)


def test_ascii_reply_crc_field_must_be_four_hex_digits():
    text = next(t for t in (f"ECHO{i}" for i in range(1000)) if crc16(t.encode()) < 0x1000).encode()
    crc = crc16(text)
    assert check_ascii_reply(text + b"%04X\r" % crc).text == text.decode()
    assert check_ascii_reply(text + b"%04x\r" % crc).text == text.decode()  # case: accepted by design
    for field in (b" %03X" % crc, b"+%03X" % crc, b"%01X_%02X" % (crc >> 8, crc & 0xFF)):
        assert int(field, 16) == crc  # what int() would have taken
        with pytest.raises(ReplyCRCError):
            check_ascii_reply(text + field + b"\r")


def test_parse_hex_refuses_what_int_accepts():
    from endolab.io.ndi.protocol import parse_hex

    assert parse_hex("0aF", "x") == 0xAF
    for field in ("", "-1", "+1", " 1", "1 ", "1_0", "\u0661", "0x1"):
        with pytest.raises(FramingError, match="expected hex digits"):
            parse_hex(field, "x")


def test_summarize_transcript_reports_non_ascii_and_damaged_lines(tmp_path):
    import base64
    import json

    from endolab.io.ndi import encode_command, summarize_transcript

    def rec(d, data, t=1):
        return json.dumps({"t_ns": t, "vt": None, "dir": d, "b64": base64.b64encode(data).decode()}) + "\n"

    path = tmp_path / "w.jsonl"
    with open(path, "wb") as fh:
        fh.write(rec("h2d", encode_command("INIT")).encode())
        fh.write(rec("h2d", b"\xe9CHO:1234\r").encode())  # a Latin-1 letter: isalnum(), not UTF-8
        fh.write(rec("h2d", b"INIT:E3A6\r").encode())  # a command whose CRC fails
        fh.write(rec("d2h", b"OKAYA896\r").encode())
        fh.write(b"\xff\xfe not UTF-8 at all\n")  # a damaged line of the file
        fh.write(b'{"t_ns": "x", "dir": "d2h", "b64": "AA=="}\n')  # a record with a bad field
        fh.write(b"[1, 2]\n")
        fh.write(rec("d2h", b"OKAYA896\r\xff\xfe", t=9).encode())  # bytes that do not frame
    w = summarize_transcript(path)
    assert w["commands"] == {"INIT": 2} and w["bad_commands"] == 2
    assert w["replies"] == {"OKAY": 2} and w["unframed_bytes"] == 2
    assert w["damaged_records"] == 3 and w["records"] == 5 and (w["t_first_ns"], w["t_last_ns"]) == (1, 9)
