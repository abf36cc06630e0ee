"""Fuzz targets of the NDI wire: the driver's BX/TX and ASCII reply parsers, the emulator's command
parser (``NdiDeviceModel.feed``) and its control channel (issue 16, item 6).

Each target asserts two things: only documented endolab errors come out (for the driver's parsers the
link errors :class:`~endolab.io.ndi.protocol.NdiLinkError` and the device's ``ERRORxx`` as
:class:`~endolab.errors.DeviceError`; the emulator answers every line and never raises), and no damaged
input is accepted as good. "Damaged" is damage the CRC-16 is certain to catch (any burst of up to 16
bits, any odd number of flipped bits: the polynomial 0x8005 has the factor x + 1) or that changes a
reply's length (which the BX header and the TX grammar fix), so a pass is a proof for the cases drawn,
not a bet on a 1-in-65 536 CRC collision. Multi-point noise is left to the CRC's odds and not asserted.

Hypothesis runs derandomized (the same cases every run, whatever the load), without deadlines and
without the too-slow health check. ``make test`` runs a few hundred cases per target;
``ENDOLAB_FUZZ_EXAMPLES=N`` (``make fuzz``) runs N per target.
"""

import json
import math
import os
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from endolab.errors import DeviceError
from endolab.io.ndi.crc import crc16
from endolab.io.ndi.protocol import (
    OPT_STRAYS,
    FramingError,
    NdiLinkError,
    ReplyCRCError,
    bx_length,
    check_ascii_reply,
    decode_bx_body,
    decode_tx,
    parse_bx,
)
from endolab.sim.ndi_device import build_device
from endolab.sim.ndi_device.codec import EmuRecord, ascii_reply, crc16_ref, render_bx, render_tx
from tests.helpers.fuzz import fuzz

pytestmark = pytest.mark.fuzz


# ---- strategies ----------------------------------------------------------------------------------------

u32 = st.integers(0, 2**32 - 1)
handle = st.integers(1, 255)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
valid = st.builds(
    lambda h, q, t, e, ps, fr: EmuRecord(h, "valid", q, t, e, ps, fr),
    handle,
    st.tuples(f32, f32, f32, f32),
    st.tuples(f32, f32, f32),
    f32,
    u32,
    u32,
)
missing = st.builds(lambda h, ps, fr: EmuRecord(h, "missing", port_status=ps, frame=fr), handle, u32, u32)
disabled = st.builds(lambda h: EmuRecord(h, "disabled"), handle)
records = st.lists(st.one_of(valid, missing, disabled), max_size=6)
options = st.sampled_from([0x0001, 0x0801, 0x1001, 0x1801])


@st.composite
def damage(draw, raw: bytes, lo: int = 0, hi: int | None = None, *, length: bool = True):
    """``raw`` with damage the check is certain to catch, in ``raw[lo:hi]`` (module docstring)."""
    hi = len(raw) if hi is None else hi
    kinds = ["burst", "odd_flips"] + (["truncate", "delete", "insert"] if length else [])
    kind = draw(st.sampled_from(kinds))
    b = bytearray(raw)
    if kind == "burst":  # 1 or 2 adjacent bytes, any non-zero change: a burst of <= 16 bits
        i = draw(st.integers(lo, hi - 1))
        n = min(draw(st.integers(1, 2)), hi - i)
        masks = draw(st.lists(st.integers(0, 255), min_size=n, max_size=n).filter(any))
        for k, m in enumerate(masks):
            b[i + k] ^= m
    elif kind == "odd_flips":
        n_bits = 8 * (hi - lo)
        k = draw(st.sampled_from([1, 3, 5]).filter(lambda k: k <= n_bits))
        for bit in draw(st.lists(st.integers(0, n_bits - 1), min_size=k, max_size=k, unique=True)):
            b[lo + bit // 8] ^= 1 << (bit % 8)
    elif kind == "truncate":
        del b[draw(st.integers(0, len(b) - 1)) :]
    elif kind == "delete":
        i = draw(st.integers(0, len(b) - 1))
        del b[i : i + draw(st.integers(1, 3))]
    else:
        i = draw(st.integers(0, len(b)))
        b[i:i] = draw(st.binary(min_size=1, max_size=3))
    return bytes(b)


def expected_bx(rec: EmuRecord):
    """What the driver must decode from the emulator's BX record (float32 values, widened exactly)."""
    if rec.kind == "disabled":
        return (rec.handle, "DISABLED", None, None, None, None)
    if rec.kind == "missing":
        return (rec.handle, "MISSING", None, None, rec.port_status, rec.frame)
    state = "OOV" if rec.port_status & 0xC0 else "OK"
    return (rec.handle, state, tuple(rec.q_wxyz), tuple(rec.t_mm), rec.port_status, rec.frame)


def as_tuple(h):
    return (h.handle, h.state, h.q_wxyz, h.t_mm, h.port_status, h.frame)


def _quantised(value: float, scale: float, digits: int) -> float:
    n = max(-(10**digits - 1), min(10**digits - 1, int(round(value * scale))))
    return n / scale


def expected_tx(rec: EmuRecord):
    """What the driver must decode from the emulator's TX record (fixed point, clipped to its digits)."""
    if rec.kind != "valid":
        return expected_bx(rec)
    q = tuple(_quantised(v, 1e4, 5) for v in rec.q_wxyz)
    t = tuple(_quantised(v, 1e2, 6) for v in rec.t_mm)
    state = "OOV" if rec.port_status & 0xC0 else "OK"
    return (rec.handle, state, q, t, rec.port_status, rec.frame)


tx_value = st.floats(-2e4, 2e4, allow_nan=False)  # beyond the fields' digits too: clipped
tx_valid = st.builds(
    lambda h, q, t, e, ps, fr: EmuRecord(h, "valid", q, t, abs(e), ps, fr),
    handle,
    st.tuples(tx_value, tx_value, tx_value, tx_value),
    st.tuples(tx_value, tx_value, tx_value),
    st.floats(0, 9.9999),
    u32,
    u32,
)
tx_records = st.lists(st.one_of(tx_valid, missing, disabled), max_size=6)


# ---- BX ------------------------------------------------------------------------------------------------


@fuzz(400)
@given(st.binary(max_size=300), options)
def test_bx_parser_on_arbitrary_bytes_raises_only_link_errors(raw, opts):
    try:
        parse_bx(raw, opts)
    except NdiLinkError:
        pass


@fuzz(400)
@given(st.binary(max_size=200), options)
def test_bx_body_with_valid_crcs_decodes_or_is_a_framing_error(body, opts):
    head = b"\xc4\xa5" + struct.pack("<H", len(body))
    frame = head + struct.pack("<H", crc16(head)) + body + struct.pack("<H", crc16(body))
    try:
        reply = parse_bx(frame, opts)
    except FramingError:
        return
    assert reply == decode_bx_body(body, opts)  # one decoder, whole body consumed (else FramingError)


@fuzz(400)
@given(records, u32.map(lambda v: v & 0xFFFF), options)
def test_bx_replies_of_the_emulator_decode_exactly(recs, sys_status, opts):
    reply = parse_bx(render_bx(recs, sys_status, with_strays=bool(opts & OPT_STRAYS)), opts)
    assert [as_tuple(h) for h in reply.handles] == [expected_bx(r) for r in recs]
    assert reply.system_status == sys_status and reply.n_strays == 0


@fuzz(600)
@given(st.data(), records, options)
def test_damaged_bx_replies_are_never_accepted(data, recs, opts):
    raw = render_bx(recs, 0, with_strays=bool(opts & OPT_STRAYS))
    bad = data.draw(damage(raw))
    if bad == raw:
        return
    with pytest.raises(NdiLinkError):
        parse_bx(bad, opts)


# ---- TX and ASCII replies ----------------------------------------------------------------------------


@fuzz(400)
@given(st.text(max_size=200), options)
def test_tx_decoder_on_arbitrary_text_raises_only_framing_errors(text, opts):
    try:
        decode_tx(text, opts)
    except FramingError:
        pass


@fuzz(400)
@given(st.text(alphabet="0123456789ABCDEFabcdef+- _\n\u00b2\u0661DISABLEDMISNGUOC", max_size=160), options)
def test_tx_decoder_on_near_grammatical_text_raises_only_framing_errors(text, opts):
    try:
        decode_tx(text, opts)
    except FramingError:
        pass


@fuzz(400)
@given(tx_records, u32.map(lambda v: v & 0xFFFF), options)
def test_tx_replies_of_the_emulator_decode_to_their_fixed_point_values(recs, sys_status, opts):
    raw = ascii_reply(render_tx(recs, sys_status, with_strays=bool(opts & OPT_STRAYS)))
    reply = decode_tx(check_ascii_reply(raw, "TX").text, opts)
    assert [as_tuple(h) for h in reply.handles] == [expected_tx(r) for r in recs]
    assert reply.system_status == sys_status


def tx_with_kinds(recs, sys_status: int, strays: bool) -> tuple[str, str]:
    """A TX reply's text, written here from the grammar (spec A.8), and what each character is:
    ``h`` a hex digit, ``s`` a sign, ``d`` a decimal digit, ``k`` a keyword letter, ``n`` a <LF>."""
    text, kinds = [], []

    def put(chars: str, kind: str):
        text.append(chars)
        kinds.append(kind * len(chars))

    def signed(value, scale, digits):
        n = int(round(value * scale))
        n = max(-(10**digits - 1), min(10**digits - 1, n))
        put("-" if n < 0 else "+", "s")
        put(f"{abs(n):0{digits}d}", "d")

    put(f"{len(recs):02X}", "h")
    for r in recs:
        put(f"{r.handle:02X}", "h")
        if r.kind == "disabled":
            put("DISABLED", "k")
        elif r.kind == "missing":
            put("MISSING", "k")
            put(f"{r.port_status:08X}{r.frame:08X}", "h")
        else:
            for v in r.q_wxyz:
                signed(v, 1e4, 5)
            for v in r.t_mm:
                signed(v, 1e2, 6)
            signed(r.error, 1e4, 5)
            put(f"{r.port_status:08X}{r.frame:08X}", "h")
        put("\n", "n")
    if strays:
        put("00", "h")
    put(f"{sys_status:04X}", "h")
    return "".join(text), "".join(kinds)


#: Characters that are wrong where each kind of character belongs (and int() took some of them).
WRONG = {
    "h": "+- _\u00b2\u0661gG\n",
    "d": "+- _\u00b2\u0661aF\n",
    "s": "0 _\u00b2\n",
    "n": " \r0",
    "k": "0+ _",
}


@fuzz(600)
@given(st.data(), tx_records, u32.map(lambda v: v & 0xFFFF), options)
def test_tx_text_with_a_wrong_character_in_any_field_is_a_framing_error(data, recs, sys_status, opts):
    text, kinds = tx_with_kinds(recs, sys_status, bool(opts & OPT_STRAYS))
    assert text == render_tx(recs, sys_status, with_strays=bool(opts & OPT_STRAYS))
    i = data.draw(st.integers(0, len(text) - 1))
    bad = text[:i] + data.draw(st.sampled_from(WRONG[kinds[i]])) + text[i + 1 :]
    with pytest.raises(FramingError):
        decode_tx(bad, opts)


def _crc_aliases(crc: int) -> list[bytes]:
    """Four characters other than the CRC's hex digits that ``int(field, 16)`` reads as ``crc``."""
    h = b"%X" % crc  # without leading zeros
    pad = 4 - len(h)
    out = [b" " * pad + h, h + b" " * pad, b"+" + b"0" * (pad - 1) + h] if pad else []
    if pad == 1:
        out.append(h[:1] + b"_" + h[1:])
    return [a for a in out if int(a, 16) == crc]


def _check_and_decode_tx(raw: bytes, opts: int):
    return decode_tx(check_ascii_reply(raw, "TX").text, opts)


@fuzz(600)
@given(st.data(), tx_records, options)
def test_damaged_tx_replies_are_never_accepted(data, recs, opts):
    raw = ascii_reply(render_tx(recs, 0, with_strays=bool(opts & OPT_STRAYS)))
    where = data.draw(st.sampled_from(["text", "crc", "crc_alias", "any_length"]))
    aliases = _crc_aliases(crc16(raw[:-5]))
    if where == "text":  # the CRC field intact: the CRC of the text must differ
        bad = data.draw(damage(raw, 0, len(raw) - 5, length=False))
    elif where == "crc_alias" and aliases:  # what int(field, 16) reads as the right CRC
        bad = raw[:-5] + data.draw(st.sampled_from(aliases)) + b"\r"
    elif where in ("crc", "crc_alias"):  # the four CRC characters, any change but of letter case
        crc = data.draw(st.binary(min_size=4, max_size=4).filter(lambda c: c.upper() != raw[-5:-1].upper()))
        bad = raw[:-5] + crc + b"\r"
    else:  # truncated, shortened or lengthened anywhere: <CR>, CRC or the grammar catches it
        bad = data.draw(damage(raw))
    if bad == raw:
        return
    with pytest.raises(NdiLinkError):
        _check_and_decode_tx(bad, opts)


@fuzz(400)
@given(st.binary(max_size=120))
def test_ascii_reply_check_on_arbitrary_bytes_raises_only_documented_errors(raw):
    try:
        reply = check_ascii_reply(raw, "TX")
    except DeviceError as exc:  # NdiLinkError, or the device's ERRORxx / RESET
        assert isinstance(exc, NdiLinkError) or exc.code is not None
        return
    assert raw.endswith(b"\r") and int(raw[-5:-1], 16) == crc16(raw[:-5])  # only a reply whose CRC holds
    assert reply.text == raw[:-5].decode("ascii", errors="replace")


@fuzz(400)
@given(st.data(), st.binary(min_size=1, max_size=80).filter(lambda t: b"\r" not in t))
def test_damaged_ascii_replies_are_never_accepted(data, text):
    raw = text + b"%04X\r" % crc16(text)
    bad = data.draw(damage(raw, 0, len(text), length=False))  # text damaged, CRC field intact
    if bad == raw:
        return
    with pytest.raises(ReplyCRCError):
        check_ascii_reply(bad, "RESET")


@fuzz(300)
@given(st.lists(st.binary(max_size=60), max_size=12), st.lists(st.sampled_from(["h2d", "d2h", 5, None])))
def test_transcript_summary_never_raises_on_damaged_or_non_ascii_records(chunks, dirs):
    import base64
    import tempfile

    from endolab.io.ndi import summarize_transcript

    lines = []
    for i, data in enumerate(chunks):
        d = dirs[i % len(dirs)] if dirs else "d2h"
        rec = {"t_ns": i, "dir": d, "b64": base64.b64encode(data).decode()}
        lines.append(json.dumps(rec).encode() if i % 5 else data)  # every 5th line: raw bytes
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "w.jsonl")
        content = b"\n".join(lines)
        with open(path, "wb") as fh:
            fh.write(content)
        w = summarize_transcript(path)
    assert w["records"] + w["damaged_records"] <= content.count(b"\n") + 1
    assert w["records"] >= sum(1 for i in range(len(chunks)) if i % 5)  # every intact record is read


# ---- the emulator's command parser --------------------------------------------------------------------

NAMES = (
    "INIT COMM RESET APIREV VER ECHO BEEP GET GETINFO SET PHSR PHRQ PVWR PINIT PENA PDIS PHF PHINF "
    "TTCFG LED IRATE VSEL TSTART TSTOP TX BX GX SFLIST"
).split()
_PARAM_CHARS = "0123456789ABCDEFabcdef*+- _.:=\x00\xff\u00b2Z"
param = st.builds(
    str.__add__, st.sampled_from(["", "0A", "0B", "01"]), st.text(alphabet=_PARAM_CHARS, max_size=20)
) | st.sampled_from(
    [
        "",
        "00",
        "01",
        "02",
        "03",
        "04",
        "0A",
        "0B",
        "01D",
        "0AD",
        "0BS",
        "0001",
        "0801",
        "1801",
        "50000",
        "*********1****",
        "Info.Timeout.*",
        "Param.Tracking.Frame Frequency",
        "0A0001",
        "0A0004",
    ]
)


def framed(name: str, params: str) -> bytes:
    body = f"{name}:{params}".encode("latin-1")
    return body + b"%04X" % crc16_ref(body)


def _check_output(outs) -> list[bytes]:
    """Every output of the device is a whole reply: ASCII with a valid CRC, or a valid BX frame."""
    replies = []
    for o in outs:
        if o.close or not o.data:
            continue
        if o.data[:2] == b"\xc4\xa5":  # a whole frame whose CRCs hold (its layout: the BX targets above)
            assert (
                len(o.data) == bx_length(o.data) + 8
                and crc16(o.data[6:-2]) == struct.unpack("<H", o.data[-2:])[0]
            )
        else:
            assert o.data.endswith(b"\r") and int(o.data[-5:-1], 16) == crc16_ref(o.data[:-5]), o.data
        replies.append(o.data)
    return replies


def _device(name: str):
    return build_device({"device": name, "noise": False, "clock": {"mode": "virtual", "step_on_poll": True}})


@fuzz(250)
@given(
    st.sampled_from(["aurora", "spectra", "vega"]),
    st.lists(
        st.tuples(st.sampled_from(NAMES), param, st.sampled_from(["crc", "format2", "raw"])), max_size=25
    ),
)
def test_emulator_answers_every_command_line_with_a_whole_reply(device, commands):
    dev = _device(device)
    for c in ("INIT", "PHSR:00", "PHRQ:*********1****", "PINIT:0A", "PENA:0AD", "PINIT:01", "TSTART"):
        name, _, params = c.partition(":")
        dev.feed(framed(name, params) + b"\r")
    for name, params, form in commands:
        if form == "crc":
            line = framed(name, params)
        elif form == "format2":
            line = f"{name} {params}".encode("latin-1")
        else:
            line = f"{name}:{params}".encode("latin-1")  # format 1 without (or with a garbage) CRC
        line = line.replace(b"\r", b"")
        replies = _check_output(dev.feed(line + b"\r"))
        assert len(replies) == 1, (line, replies)


#: Commands whose parameters are hex or decimal fields, each valid on the Aurora after INIT and PHSR.
NUMERIC = [
    "PHINF:0A0001",
    "PHINF:0A0004",
    "PINIT:0A",
    "PENA:0AD",
    "PDIS:0A",
    "PHF:0B",
    "TTCFG:0A",
    "LED:0A1B",
    "PHSR:02",
    "COMM:50000",
    "VER:0",
    "BEEP:2",
    "RESET:1",
    "TSTART:80",
    "PVWR:0A0000" + "00" * 64,
]


@fuzz(400)
@given(st.data(), st.sampled_from(NUMERIC), st.sampled_from(["+", "-", " ", "_", "\u00b2", "Z", "\xff", "*"]))
def test_emulator_answers_a_wrong_character_in_a_numeric_parameter_with_an_error(data, command, char):
    dev = _device("aurora")
    for c in ("INIT:", "PHSR:00"):
        dev.feed(framed(*c.split(":")) + b"\r")
    name, _, params = command.partition(":")
    i = data.draw(st.integers(0, len(params) - 1))
    line = framed(name, params[:i] + char + params[i + 1 :])
    (reply,) = _check_output(dev.feed(line + b"\r"))
    assert reply.startswith(b"ERROR"), (line, reply)


@fuzz(300)
@given(st.binary(max_size=200))
def test_emulator_answers_arbitrary_bytes_line_by_line(raw):
    dev = _device("spectra")
    replies = _check_output(dev.feed(raw))
    assert len(replies) == raw.count(b"\r")


@fuzz(400)
@given(st.data(), st.sampled_from(NAMES), param)
def test_emulator_never_runs_a_damaged_command(data, name, params):
    dev = _device("aurora")
    dev.feed(framed("INIT", "") + b"\r")
    line = framed(name, params)
    sep = len(name)  # the ':' after the name
    bad = data.draw(damage(line, sep + 1, length=False))  # parameters and CRC, the name intact
    crc = bad[-4:]
    if bad == line or b"\r" in bad or (crc.upper() == line[-4:].upper() and bad[:-4] == line[:-4]):
        return
    (reply,) = _check_output(dev.feed(bad + b"\r"))
    assert reply[:-5] == b"ERROR04", (bad, reply)


@fuzz(300)
@given(st.data(), st.sampled_from(NAMES), param)
def test_emulator_answers_a_damaged_name_or_separator_with_an_error(data, name, params):
    dev = _device("aurora")
    dev.feed(framed("INIT", "") + b"\r")
    line = framed(name, params)
    bad = data.draw(damage(line, 0, len(name) + 1, length=False))
    if bad == line or b"\r" in bad or bad[len(name) : len(name) + 1] == b" ":
        return  # ' ' after the name is format 2, which has no CRC by the protocol's design
    if bad[: len(name)].upper() == line[: len(name)].upper() and bad[len(name) :] == line[len(name) :]:
        return  # only the case of the name changed: the same command (and a CRC that fails below)
    (reply,) = _check_output(dev.feed(bad + b"\r"))
    assert reply.startswith(b"ERROR"), (bad, reply)


# ---- the emulator's control channel -----------------------------------------------------------------

json_value = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**40), 2**40) | st.floats() | st.text(max_size=12),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)
OPS = [
    "break",
    "reset",
    "advance",
    "plug",
    "unplug",
    "set_pose",
    "inject",
    "clear_faults",
    "disconnect",
    "get_state",
    "warp",
]  # not serve_log (it writes a file: its errors are a regression test) or quit
FAULT_KEYS = [
    "when",
    "count",
    "code",
    "delay_s",
    "n",
    "part",
    "tool",
    "ppm",
    "baud",
    "absent_s",
    "duration_s",
]
control_args = st.fixed_dictionaries(
    {},
    optional={
        "dt_s": st.floats() | st.integers(-5, 10**6) | st.text(max_size=4),
        "tool": st.sampled_from(["scope", "ref", "nope", ""]) | json_value,
        "T": json_value | st.just(np.eye(4).tolist()),
        "fault": st.sampled_from(
            [
                "no_reply",
                "slow_reply",
                "error_reply",
                "crc_corrupt",
                "truncate",
                "tool_unplug",
                "frame_skip",
                "clock_drift",
                "gremlins",
            ]
        )
        | json_value,
        **{
            k: json_value | st.floats(-10, 10) | st.sampled_from(["13", "zz", "header", "scope"])
            for k in FAULT_KEYS
        },
    },
)
control_line = (
    st.builds(
        lambda i, op, a: json.dumps({"id": i, "op": op, "args": a}).encode(),
        json_value,
        st.sampled_from(OPS),
        control_args,
    )
    | json_value.map(lambda v: json.dumps(v).encode())
    | st.binary(max_size=60)
)


@fuzz(250)
@given(st.lists(control_line, min_size=1, max_size=8))
def test_control_channel_answers_every_line_and_the_device_goes_on(lines):
    from endolab.io.emulator import EmulatorServer

    server = EmulatorServer(_device("aurora"), "tcp:0")
    try:
        d = server.device
        for c in ("INIT:", "PHSR:00", "PINIT:0A", "PINIT:0B", "PENA:0AD", "PENA:0BS", "TSTART:"):
            d.feed(framed(*c.split(":")) + b"\r")
        for line in lines:
            answer = server.answer_control(line)
            assert isinstance(answer, dict) and isinstance(answer.get("ok"), bool), answer
            if not answer["ok"]:
                assert isinstance(answer["error"], str) and "internal error" not in answer["error"], answer
            json.dumps(answer)  # an answer the channel can send
            server._flush_due()
            for cmd in ("BX:0801", "TX:0801", "PHSR:00", "ECHO:1234"):  # whatever was injected fires here
                _check_output(d.feed(framed(*cmd.split(":")) + b"\r"))
            assert math.isfinite(d.clock.now())
    finally:
        server.close()
