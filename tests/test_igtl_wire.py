"""OpenIGTLink framing and CRC-64 (endolab.io.igtl.wire, .crc64, .clock) against pyigtl, crcmod and the spec.

The CRC is checked against crcmod (the function pyigtl packs with), a bitwise MSB-first loop written here
from the ECMA-182 definition, and the catalogue check value of "123456789"; the framing against pyigtl's
own ``pack()`` byte for byte, and by decoding what endolab packs.
"""

import numpy as np
import pytest
from pyigtl import ImageMessage, TransformMessage
from pyigtl.messages import CRC64 as PYIGTL_CRC64

from endolab import se3
from endolab.errors import DataError, InputError
from endolab.io.igtl import ClockOffsetEstimator, crc64, crc64_path, decode, pack, parse_header
from endolab.io.igtl.crc64 import numpy_min_bytes
from endolab.io.igtl.wire import (
    HEADER_SIZE,
    SpecPositionMessage,
    StatusMessage,
    plus_status,
    transform_state,
)

POLY = 0x42F0E1EBA9EA3693


def _crc_bitwise(data: bytes) -> int:
    """ECMA-182 CRC-64, one bit at a time: init 0, MSB first, no reflection, no final XOR."""
    crc = 0
    for byte in data:
        crc ^= byte << 56
        for _ in range(8):
            crc = ((crc << 1) ^ POLY) & (2**64 - 1) if crc >> 63 else crc << 1
    return crc


@pytest.mark.parametrize("n", [0, 1, 7, 8, 127, 128, 129, 255, 256, 4095, 4097, 16383, 16384, 16385, 100_003])
def test_crc64_matches_crcmod_on_random_bytes_on_every_path(rng, n):
    data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    want = PYIGTL_CRC64(data)
    assert crc64(data) == want
    assert crc64(data, path="numpy") == want
    assert crc64(bytearray(data), path="numpy") == want and crc64(memoryview(data)) == want
    if n <= 16385:
        assert crc64(data, path="python") == want
    if n <= 300:
        assert _crc_bitwise(data) == want


def test_crc64_of_a_640x480_frame_and_the_check_value(rng):
    frame = rng.integers(0, 256, 640 * 480, dtype=np.uint8)
    assert crc64(frame.tobytes()) == PYIGTL_CRC64(frame.tobytes())
    assert crc64_path(frame.size) == "numpy"
    assert crc64(b"123456789", path="numpy") == crc64(b"123456789") == 0x6C40DF5F0B497347  # CRC-64/ECMA-182
    assert crc64_path(numpy_min_bytes() - 1) in ("crcmod", "python")
    with pytest.raises(InputError, match="path must be"):
        crc64(b"x", path="zlib")


def test_pack_is_byte_identical_to_pyigtls_pack(rng):
    T = se3.random_T(rng, max_trans_mm=300)
    for version, mid, meta in (
        (1, 0, {}),
        (2, 7, {}),
        (2, 123456, {"TransformStatus": "OK", "TransformValid": "1"}),
    ):
        msg = TransformMessage(T, timestamp=1_700_000_000.5, device_name="ProbeToReference")
        msg.header_version, msg.message_id, msg.metadata = version, mid, dict(meta)
        assert pack(msg, header_version=version, message_id=mid, metadata=meta) == msg.pack()
    for image in (
        rng.integers(0, 256, (1, 23, 37), dtype=np.uint8),
        rng.integers(0, 256, (1, 5, 9, 3), np.uint8),
    ):
        msg = ImageMessage(image, timestamp=1_700_000_000.25, device_name="Image_Reference")
        msg.header_version = 2
        assert pack(msg, header_version=2) == msg.pack()


def test_decode_reads_back_what_pack_wrote(rng):
    T = se3.random_T(rng, max_trans_mm=300)
    meta = {"TransformStatus": "MISSING", "TransformValid": "0"}
    data = pack(
        TransformMessage(T, device_name="StylusToReference"),
        header_version=2,
        message_id=42,
        metadata=meta,
        timestamp_s=1_700_000_123.000_25,
    )
    h = parse_header(data)
    assert (h.version, h.type, h.device, h.body_size) == (
        2,
        "TRANSFORM",
        "StylusToReference",
        len(data) - HEADER_SIZE,
    )
    assert abs(h.t_sender_ns - 1_700_000_123_000_250_000) <= 250  # float64 seconds: 238 ns apart here
    msg = decode(h, data[HEADER_SIZE:])
    assert msg.message_id == 42 and msg.metadata == meta
    assert np.allclose(msg.matrix, T, atol=1e-4)
    # POSITION as specified (x y z, ox oy oz w), also the 24-byte form without w
    q = se3.quat_from_R(T[:3, :3])
    pos = SpecPositionMessage(T[:3, 3], [q[1], q[2], q[3], q[0]], device_name="ProbeToReference")
    data = pack(pos, header_version=1)
    assert parse_header(data).body_size == 28
    back = decode(parse_header(data), data[HEADER_SIZE:])
    assert np.allclose(back.position_mm, T[:3, 3], atol=1e-4) and np.allclose(
        back.quaternion_xyzw[3], q[0], atol=1e-6
    )
    short = SpecPositionMessage()
    short._unpack_content(data[HEADER_SIZE : HEADER_SIZE + 24])
    assert np.allclose(short.quaternion_xyzw, back.quaternion_xyzw, atol=1e-6)
    status = pack(StatusMessage(19, -3, "Exiting", "bye", device_name="X"), header_version=2)
    s = decode(parse_header(status), status[HEADER_SIZE:])
    assert (s.code, s.subcode, s.error_name, s.status_string) == (19, -3, "Exiting", "bye")


def test_a_header_out_of_step_and_a_damaged_body_are_data_errors():
    with pytest.raises(DataError, match="out of step"):
        parse_header(b"\x00\x07" + bytes(56))
    data = pack(TransformMessage(np.eye(4), device_name="P"), header_version=1)
    with pytest.raises(DataError, match="damaged"):
        decode(parse_header(data), data[HEADER_SIZE:-4])
    with pytest.raises(InputError, match="at most 20 bytes"):
        pack(TransformMessage(np.eye(4), device_name="T_tracker_cam_with_a_long_name"))


def test_plus_statuses_map_to_endolab_states():
    assert plus_status({"TransformStatus": "OK", "TransformValid": "1"}) == "OK"
    assert plus_status({"TransformStatus": "TOOL_MISSING"}) == "MISSING"  # older PLUS
    assert plus_status({"TransformValid": "0"}) == "INVALID" and plus_status({}) is None
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    assert [transform_state(s, T) for s in ("OK", "MISSING", "OUT_OF_VIEW", "OUT_OF_VOLUME", "INVALID")] == [
        "OK",
        "MISSING",
        "MISSING",
        "OOV",
        "MISSING",
    ]
    assert transform_state(None, T) == "OK" and transform_state(None, np.eye(4)) == "MISSING"


def test_clock_offset_is_the_minimum_delay_over_the_window(rng):
    est = ClockOffsetEstimator(window_s=1.0)
    assert est.estimate() is None and est.offset_ns is None
    offset = -123_456_789_000
    t_rx = np.arange(3000) * 1_000_000  # one message per ms for 3 s
    delay = rng.exponential(200_000, len(t_rx)).astype(np.int64) + 50_000
    delay[500] = 1_000  # an early fast message: outside the last second's window at the end
    for t, d in zip(t_rx, delay, strict=True):
        est.add(int(t), int(t - offset - d))
    fit = est.estimate()
    last = delay[t_rx >= t_rx[-1] - 1_000_000_000]
    assert fit.offset_ns == offset + last.min() and fit.n == len(last)
    assert fit.spread_median_ns == int(np.median(last - last.min()))
    assert fit.to_json()["kind"] == "igtl_offset"
