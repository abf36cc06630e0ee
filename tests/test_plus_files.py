"""PLUS sequence files (.seq.mha / .igs.mha / .mhd, .seq.nrrd / .nhdr) as endolab sources, end to end.

The reader is checked against SimpleITK (an independent MetaIO/NRRD reader) on the files endolab
writes and on files written here by hand in the layouts PLUS and 3D Slicer write [IGSIO
``vtkIGSIOMetaImageSequenceIO::WriteInitialImageHeader`` / ``AppendImagesToHeader``,
``vtkIGSIONrrdSequenceIO`` (``:=`` frame fields, ``Status``, ``kinds: vector domain domain list``);
Slicer Sequences ``vtkMRMLVolumeSequenceStorageNode`` (``axis 0 index values``)], and against the
session it was exported from (the truth of the round trip).
"""

from __future__ import annotations

import gzip
import zlib

import numpy as np
import pytest

from endolab.acquire import record_session
from endolab.acquire.calibrate import load_tool_poses
from endolab.acquire.plus_files import (
    PlusFileTrackerSource,
    PlusFileVideoSource,
    export_session_plus,
    session_from_plus_file,
)
from endolab.acquire.video import test_pattern as pattern
from endolab.errors import DataError, InputError
from endolab.io.seqfile import read_plus_sequence, write_plus_sequence
from endolab.io.session import Recorder, Session
from endolab.se3 import random_T
from tests.test_session import make_frame

sitk = pytest.importorskip("SimpleITK")

NAMES = {"ScopeToTracker": "scope", "RefToTracker": "ref"}
STATES = [("OK", "OK"), ("OK", "MISSING"), ("OOV", "DISABLED"), ("MISSING", "UNOCCUPIED")]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """12 polls (every endolab state), 6 video frames between them, one at a poll's very time."""
    root = tmp_path_factory.mktemp("s")
    frames = [make_frame(i, states=STATES[i % 4]) for i in range(12)]
    with Recorder(root, session_id="s") as rec:
        rec.add_tracker("ndi0", source="test")
        rec.add_camera("cam0")
        for i, f in enumerate(frames):
            rec.write_frame(f)
            if i % 2:
                dt = 0 if i == 5 else 5_000_000
                rec.write_video_frame("cam0", pattern(i * 0.1, 40, 30), t_grab_ns=f.t_rx_ns + dt)
    return Session(root / "s")


def _sitk_frames(path, n):
    """SimpleITK's pixels as (N, H, W, C): it reads PLUS's grey NRRD list axis as components."""
    a = sitk.GetArrayFromImage(sitk.ReadImage(str(path)))
    if a.ndim == 3 and a.shape[-1] == n and str(path).endswith((".nrrd", ".nhdr")):
        a = np.moveaxis(a, -1, 0)
    return a if a.ndim == 4 else a[..., None]


@pytest.mark.parametrize("suffix", [".seq.mha", ".seq.nrrd"])
def test_session_to_plus_file_to_sources_is_exact(session, tmp_path, suffix):
    path = export_session_plus(session, tmp_path / f"x{suffix}", cam="cam0")
    polls = session.tracker_frames()
    with PlusFileTrackerSource(path, names=NAMES) as src:
        got = list(src)
    assert len(got) == len(polls) == 12
    for a, b in zip(got, polls, strict=True):
        assert (a.t_rx_ns, a.tools, a.state) == (b.t_rx_ns, b.tools, b.state)
        np.testing.assert_array_equal(a.T_tracker_tool, b.T_tracker_tool)  # bit for bit, NaN where not OK
        np.testing.assert_array_equal(a.frame, b.frame)
        np.testing.assert_array_equal(a.dup, b.dup)
        ok = [s in ("OK", "OOV") for s in b.state]
        np.testing.assert_array_equal(a.t_mm[ok], b.t_mm[ok])  # OOV poses are kept, as reported
    entries = session.video_index("cam0")
    with PlusFileVideoSource(path) as video:
        frames = list(video)
    assert [v.t_grab_ns for v in frames] == [e.t_grab_ns for e in entries]
    for v, e in zip(frames, entries, strict=True):
        np.testing.assert_array_equal(v.image, session.read_image("cam0", e))
    # SimpleITK reads the same pixels: the video frames are the file's image frames, RGB
    seq = read_plus_sequence(path)
    a = _sitk_frames(path, len(seq))
    np.testing.assert_array_equal(a, seq.images)
    np.testing.assert_array_equal(a[seq.image_ok][..., ::-1], np.stack([v.image for v in frames]))


def test_plus_file_to_session_keeps_poses_states_times(session, tmp_path):
    path = export_session_plus(session, tmp_path / "x.seq.nrrd", cam="cam0")
    back = Session(session_from_plus_file(path, tmp_path, names=NAMES, session_id="b", jpeg_quality=100))
    polls, again = session.tracker_frames(), back.tracker_frames()
    assert [(f.t_rx_ns, f.tools, f.state) for f in again] == [(f.t_rx_ns, f.tools, f.state) for f in polls]
    for a, b in zip(again, polls, strict=True):  # a session keeps q: R(q(R)) is R to 2 ulp
        np.testing.assert_allclose(a.T_tracker_tool, b.T_tracker_tool, rtol=0, atol=4 * np.finfo(float).eps)
        np.testing.assert_array_equal(a.T_tracker_tool[:, :3, 3], b.T_tracker_tool[:, :3, 3])
    e1, e2 = session.video_index("cam0"), back.video_index("cam0")
    assert [e.t_grab_ns for e in e2] == [e.t_grab_ns for e in e1]
    for k, (x, y) in enumerate(zip(e1, e2, strict=True)):  # a session stores JPEG: the one lossy step
        rendered = pattern((2 * k + 1) * 0.1, 40, 30)  # what the first session was given
        first = session.read_image("cam0", x)
        # recording the PLUS file's (exact) pixels again costs no more than the first recording did
        assert _psnr_db(first, back.read_image("cam0", y)) >= _psnr_db(rendered, first)


def _psnr_db(a, b) -> float:
    return float(10 * np.log10(255**2 / np.mean((a.astype(float) - b) ** 2)))


def test_record_session_records_a_plus_file(session, tmp_path):
    path = export_session_plus(session, tmp_path / "t.seq.mha")  # tracking only
    summary = record_session(
        tmp_path, PlusFileTrackerSource(path, names=NAMES), duration_s=30, session_id="r"
    )
    assert summary.stopped_by == "end_of_source" and summary.n_polls == 12
    rec = Session(summary.path)
    assert [f.state for f in rec.tracker_frames()] == [f.state for f in session.tracker_frames()]
    assert rec.manifest["devices"]["ndi0"]["source"] == "plus-file"


# ---- files as PLUS and 3D Slicer write them ----------------------------------------------------------


def _mha(tmp_path, name, header: list[str], data: bytes, *, detached: str | None = None) -> object:
    path = tmp_path / name
    if detached:
        (tmp_path / detached).write_bytes(data)
        data = b""
    path.write_bytes(("\n".join(header) + "\n").encode() + data)
    return path


def _frames_text(n, sep=" = ", status_key="ImageStatus") -> tuple[list[str], np.ndarray]:
    rng = np.random.default_rng(7)
    T = random_T(rng, n)
    lines = []
    for i in range(n):
        st = ["OK", "INVALID", "MISSING"][i % 3]
        vals = " ".join(repr(float(v)) for v in T[i].reshape(-1))
        lines += [
            f"Seq_Frame{i:04d}_ProbeToReferenceTransform{sep}{vals}",
            f"Seq_Frame{i:04d}_ProbeToReferenceTransformStatus{sep}{st}",
            f"Seq_Frame{i:04d}_Timestamp{sep}{10 + i * 0.05:.6f}",
            f"Seq_Frame{i:04d}_UnfilteredTimestamp{sep}{10 + i * 0.05 + 0.001:.6f}",
            f"Seq_Frame{i:04d}_{status_key}{sep}OK",
        ]
    return lines, T


def _check_frames(seq, T):
    n = len(seq)
    assert list(seq.status["ProbeToReference"]) == [["OK", "INVALID", "MISSING"][i % 3] for i in range(n)]
    np.testing.assert_array_equal(seq.transforms["ProbeToReference"], T)
    np.testing.assert_array_equal(seq.t_s, 10 + np.arange(n) * 0.05)
    np.testing.assert_array_equal(seq.timestamps_ns(), 10_000_000_000 + np.arange(n) * 50_000_000)


def test_metaio_grey_zlib_detached_mn_matches_simpleitk_flipped(tmp_path):
    n, h, w = 4, 6, 9
    pix = np.random.default_rng(1).integers(0, 256, (n, h, w), dtype=np.uint8)
    packed = zlib.compress(pix.tobytes())
    frames, T = _frames_text(n)
    header = [
        "ObjectType = Image",
        "NDims = 3",
        "BinaryData = True",
        "BinaryDataByteOrderMSB = False",
        "CompressedData = True",
        f"CompressedDataSize = {len(packed)}          ",  # PLUS pads it, to update it in place
        "TransformMatrix = 1 0 0 0 1 0 0 0 1",
        "ElementSpacing = 1 1 1",
        "UltrasoundImageOrientation = MN",
        f"DimSize = {w} {h} {n}              ",
        "Kinds = domain domain list",
        "ElementType = MET_UCHAR",
        *frames,
        "ElementDataFile = rec.zraw",
    ]
    path = _mha(tmp_path, "rec.igs.mhd", header, packed, detached="rec.zraw")
    seq = read_plus_sequence(path)
    _check_frames(seq, T)
    np.testing.assert_array_equal(seq.images[..., 0], _sitk_frames(path, n)[:, ::-1, :, 0])  # MN -> MF
    with PlusFileVideoSource(path) as v:
        np.testing.assert_array_equal(v.read().image, np.repeat(pix[0, ::-1, :, None], 3, axis=2))


def test_nrrd_rgb_gzip_detached_uf_matches_simpleitk_flipped(tmp_path):
    n, h, w = 3, 5, 7
    pix = np.random.default_rng(2).integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    frames, T = _frames_text(n, ":=", "Status")
    header = [
        "NRRD0004",
        "# Complete NRRD file format specification at:",
        "type: uint8",
        "dimension: 4",
        f"sizes: 3 {w} {h}                  {n}",  # IGSIO pads before the last size, to rewrite it
        "kinds: vector domain domain        list",
        "endian: little",
        "encoding: gz",
        "space dimension: 2",
        "space directions: none (1,0) (0,1) none",
        "data file: rec.raw.gz",
        "ultrasound image orientation:=UF",
        "ultrasound image type:=RGB_COLOR",
        *frames,
    ]
    path = _mha(tmp_path, "rec.seq.nhdr", header, gzip.compress(pix.tobytes()), detached="rec.raw.gz")
    seq = read_plus_sequence(path)
    _check_frames(seq, T)
    np.testing.assert_array_equal(seq.images, _sitk_frames(path, n)[:, :, ::-1])  # UF -> MF
    np.testing.assert_array_equal(seq.images, pix[:, :, ::-1])


def test_igsio_rgb_metaio_and_slicer_frame_first_nrrd(tmp_path):
    n, h, w = 3, 4, 5
    pix = np.random.default_rng(3).integers(0, 256, (n, h, w, 3), dtype=np.uint8)
    frames, T = _frames_text(n)
    # IGSIO's MetaIO writer puts RGB channels into DimSize and Kinds (UpdateDimensionsCustomStrings)
    header = [
        "ObjectType = Image",
        "NDims = 3",
        "CompressedData = False",
        f"DimSize = 3 {w} {h} {n}",
        "Kinds = vector domain domain list",
        "ElementNumberOfChannels = 3",
        "ElementType = MET_UCHAR",
        "UltrasoundImageOrientation = MF",
        "UltrasoundImageType = RGB_COLOR",
        *frames,
        "ElementDataFile = LOCAL",
    ]
    seq = read_plus_sequence(_mha(tmp_path, "a.igs.mha", header, pix.tobytes()))
    _check_frames(seq, T)
    np.testing.assert_array_equal(seq.images, pix)
    # 3D Slicer's older volume sequences: the frames are the fastest axis, times in "axis 0 index values"
    grey = pix[..., 0]
    header = [
        "NRRD0004",
        "type: unsigned char",
        "dimension: 4",
        f"sizes: {n} {w} {h} 1",
        "kinds: list domain domain domain",
        "encoding: raw",
        "axis 0 index values:=" + " ".join(f"{0.5 * i}" for i in range(n)),
        "",
    ]
    seq = read_plus_sequence(_mha(tmp_path, "b.seq.nrrd", header, np.moveaxis(grey, 0, -1).tobytes()))
    np.testing.assert_array_equal(seq.images[..., 0], grey)
    np.testing.assert_array_equal(seq.t_s, 0.5 * np.arange(n))


def test_writer_kinds_round_trip_and_statuses(tmp_path):
    n = 6
    T = random_T(np.random.default_rng(4), n)
    st = np.array(["OK", "OUT_OF_VOLUME", "OUT_OF_VIEW", "SWITCH1_IS_ON", "", "INVALID"])
    grey = np.random.default_rng(5).integers(0, 256, (n, 3, 4), dtype=np.uint8)
    for suffix in (".mhd", ".nhdr", ".igs.mha", ".igs.nrrd"):
        for compress in (False, True):
            p = write_plus_sequence(
                tmp_path / f"w{compress:d}{suffix}",
                t_ns=[1, 2, 3, 4, 5, 2**62],
                transforms={"StylusToTracker": T},
                status={"StylusToTracker": st},
                images=grey,
                image_ok=[True, True, False, True, True, True],
                compress=compress,
            )
            seq = read_plus_sequence(p)
            assert list(seq.timestamps_ns()) == [1, 2, 3, 4, 5, 2**62]
            assert list(seq.status["StylusToTracker"]) == list(st) and not seq.image_ok[2]
            np.testing.assert_array_equal(seq.transforms["StylusToTracker"][st != ""], T[st != ""])
            np.testing.assert_array_equal(seq.images[seq.image_ok, ..., 0], grey[seq.image_ok])
            np.testing.assert_array_equal(_sitk_frames(p, n)[seq.image_ok], seq.images[seq.image_ok])
    with PlusFileTrackerSource(p) as src:
        states = [f.state[0] for f in src]
    assert states == ["OK", "OOV", "MISSING", "MISSING", "MISSING"]  # the frame without a field is skipped


# ---- damaged files are refused by name ------------------------------------------------------------------


@pytest.fixture()
def good(tmp_path):
    n = 3
    T = random_T(np.random.default_rng(6), n)
    img = np.random.default_rng(6).integers(0, 256, (n, 4, 5, 3), dtype=np.uint8)
    kw = {"t_s": [0.0, 0.1, 0.2], "transforms": {"ProbeToReference": T}, "images": img}
    return {
        "raw": write_plus_sequence(tmp_path / "r.seq.mha", **kw, compress=False).read_bytes(),
        "zlib": write_plus_sequence(tmp_path / "z.seq.mha", **kw, compress=True).read_bytes(),
        "nrrd": write_plus_sequence(tmp_path / "n.seq.nrrd", **kw, compress=True).read_bytes(),
    }


@pytest.mark.parametrize(
    "kind, old, new, match",
    [
        ("raw", None, -7, r"173 bytes of pixels; the header's sizes \(3 x 5 x 4 x 3\) need 180"),
        ("zlib", None, -7, "CompressedDataSize"),
        ("nrrd", None, -7, "inflate"),
        (
            "raw",
            b"DimSize = 5 4 3",
            b"DimSize = 5 4 2",
            r"line \d+ \(Seq_Frame0002_.*frame 2, but the header's sizes have 2",
        ),
        ("raw", b"DimSize = 5 4 3", b"DimSize = 5 4 x", "DimSize"),
        ("nrrd", b"sizes: 3 5 4 3", b"sizes: 3 5 4", "dimension 4, 3 sizes"),
        ("raw", b"MATRIX", b"", r"line \d+ \(Seq_Frame0000_ProbeToReferenceTransform\) is not 16 numbers"),
        (
            "raw",
            b"Seq_Frame0001_ProbeToReferenceTransformStatus = OK",
            b"Seq_Frame0001_ProbeToReferenceTransformStatus = FINE",
            r"line \d+ \(Seq_Frame0001_ProbeToReferenceTransformStatus\) = 'FINE' is not a PLUS tool status",
        ),
        (
            "raw",
            b"Seq_Frame0001_Timestamp = 0.1",
            b"Seq_Frame0001_Timestamp = 0.1s",
            r"Seq_Frame0001_Timestamp\) = '0.1s' is not a number",
        ),
        (
            "raw",
            b"Seq_Frame0001_Timestamp = 0.1",
            b"Seq_Frame0001_Timestamp 0.1",
            r"line \d+: 'Seq_Frame0001_Timestamp 0.1' is not 'Name = Value'",
        ),
        ("raw", b"Seq_Frame0001_Timestamp = 0.1", b"Seq_Frame0000_Timestamp = 0.1", "given twice"),
        (
            "nrrd",
            b"Seq_Frame0001_Timestamp:=0.1",
            b"Seq_Frame0001_Timestamp=0.1",
            r"line \d+: .* is not 'field: value'",
        ),
        ("raw", b"ElementType = MET_UCHAR", b"ElementType = MET_SHORT", "only 8-bit"),
        ("raw", b"ElementDataFile = LOCAL", b"ElementDataFile = gone.raw", "gone.raw does not exist"),
    ],
)
def test_damaged_files_are_refused_by_name(tmp_path, good, kind, old, new, match):
    data = good[kind]
    if old is None:
        data = data[:new]
    elif old == b"MATRIX":  # the first matrix loses its first number
        i = data.index(b"ProbeToReferenceTransform = ") + len(b"ProbeToReferenceTransform = ")
        data = data[:i] + data[i:].split(b" ", 1)[1]
    else:
        assert old in data
        data = data.replace(old, new, 1)
    path = tmp_path / ("d.seq.nrrd" if kind == "nrrd" else "d.seq.mha")
    path.write_bytes(data)
    with pytest.raises(InputError, match=match):
        read_plus_sequence(path)


# ---- poses for calibration ----------------------------------------------------------------------------


def test_pivot_from_a_plus_nrrd_by_tool_name(tmp_path, capsys):
    from endolab.cli import main
    from endolab.io.calibration_files import read_calibration

    rng = np.random.default_rng(8)
    p_tip, p_pivot = np.array([3.0, -2.0, 150.0]), np.array([10.0, 20.0, -30.0])
    T = random_T(rng, 40)
    T[:, :3, 3] = p_pivot - np.einsum("nij,j->ni", T[:, :3, :3], p_tip)  # the tip stays at the pivot
    status = np.where(np.arange(40) % 7 == 3, "MISSING", "OK")
    path = write_plus_sequence(
        tmp_path / "rec.seq.nrrd",
        t_s=np.arange(40) * 0.02,
        transforms={"StylusToReference": T, "ReferenceToTracker": random_T(rng, 40), "ProbeToReference": T},
        status={"StylusToReference": status},
    )
    poses = load_tool_poses(poses=path, tool="stylus")
    assert (poses.tool, poses.frame, poses.source) == ("Stylus", "Reference", "seq-nrrd")
    assert np.isnan(poses.T_tracker_tool[3]).all() and np.isfinite(poses.T_tracker_tool[4]).all()
    with pytest.raises(InputError, match="has no transform 'Scope'"):
        load_tool_poses(poses=path, tool="Scope")
    out = tmp_path / "tip.json"
    argv = ["calibrate", "pivot", "--poses", str(path), "--tool", "Stylus", "--out", str(out)]
    assert main(argv) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "Stylus (seq-nrrd; 34 tracked poses of 40)" in text and "pivot in the Reference frame" in text
    rec = read_calibration(out)
    np.testing.assert_allclose(rec.transforms["T_tool_tip"][:3, 3], p_tip, atol=1e-6)
    np.testing.assert_allclose(rec.transforms["T_tracker_pivot"][:3, 3], p_pivot, atol=1e-6)


def test_a_file_cut_anywhere_is_refused(tmp_path, good):
    """Each format's header and pixels have fixed ends: no prefix of a file reads as good."""
    tracking = write_plus_sequence(
        tmp_path / "t.seq.nrrd", t_s=[0.0, 1.0], transforms={"AToB": np.eye(4)[None].repeat(2, 0)}
    )
    for kind, data in {**good, "tracking-nrrd": tracking.read_bytes()}.items():
        path = tmp_path / ("c.seq.nrrd" if "nrrd" in kind else "c.seq.mha")
        cuts = sorted({*range(0, len(data), 13), *range(max(len(data) - 40, 0), len(data))})
        for cut in cuts:
            path.write_bytes(data[:cut])
            with pytest.raises(DataError):
                read_plus_sequence(path)


def test_source_arguments_and_contents_are_checked(tmp_path):
    I4 = np.eye(4)[None].repeat(3, 0)
    # PLUS prints 6 digits: |R^T R - I| ~ 1e-6, still a tracker pose (IGSIO's SpinePhantomFreehand has such)
    printed = np.vectorize(lambda v: float(f"{v:.6g}"))(random_T(np.random.default_rng(9), 3))
    scaled = I4.copy()
    scaled[:, 0, 0] = 0.35  # PLUS's ImageToProbe scales px to mm: no tracker pose
    path = write_plus_sequence(
        tmp_path / "t.seq.mha",
        t_s=[0.0, 0.01, 0.02],
        transforms={"ProbeToReference": printed, "StylusToTracker": I4, "ImageToProbe": scaled},
    )
    with pytest.raises(InputError, match="mode must be"):
        PlusFileTrackerSource(path, mode="fast")
    with pytest.raises(InputError, match=r"are in 3 frames \(Probe, Reference, Tracker\)"):
        PlusFileTrackerSource(path).start()
    with pytest.raises(DataError, match="frame 0: .*must be rigid"):
        PlusFileTrackerSource(path, names={"ImageToProbe": "image"}).start()
    with pytest.raises(InputError, match="holds no images"):
        PlusFileVideoSource(path).start()
    with PlusFileTrackerSource(path, names={"Probe": "scope"}, mode="realtime", speed=4.0) as src:
        frames = list(src)
    assert [f.t_rx_ns for f in frames] == [0, 10_000_000, 20_000_000] and frames[0].tools == ("scope",)
    np.testing.assert_array_equal(np.stack([f.pose("scope") for f in frames]), printed)
