"""Fuzz targets of what endolab reads back from disk: recorded sessions, PLUS ``.seq.mha`` files and the
study store's Parquet parts (issue 16, item 6).

Each target asserts two things: only documented endolab errors come out (``DataError`` for damage,
``InputError`` for a valid file of an unsupported kind; never KeyError, TypeError, JSONDecodeError,
zlib.error, ArrowInvalid ...), and no damaged input is accepted as good:

* a **closed session** holds the sha256 and size of every file, so any cut, flipped byte or deleted line
  of any file but the manifest must be refused. With ``damaged="readable"`` the damaged file must be
  named, and what is read after a cut or deleted lines, and every video frame (each has its CRC32),
  must be exactly what was recorded (a changed digit inside a JSON line passes every check but the
  file's hash, so the readable part of a file with a flipped byte is not asserted exact). A damaged
  manifest is refused, or (when the damage falls in a field that holds no data, such as a time
  stamp) the session reads exactly as recorded;
* an **unfinished session** has no hashes: a cut anywhere must give a prefix of what was recorded (the
  torn-line rule), and a middle line replaced by any JSON must be refused unless it is a well-formed
  record;
* a **.seq.mha** cut anywhere is refused (its last header line and its pixel block have fixed ends), and
  so is any flipped byte of a zlib-compressed pixel block (zlib's Adler-32);
* a **study part** is named by its sha256: a cut, flipped bytes, junk or an empty file is moved to
  quarantine, and the store then holds exactly the other parts' rows.

Hypothesis runs derandomized (the same cases every run, whatever the load), without deadlines, without
the too-slow health check and without a database. ``make test`` runs a few dozen cases per target;
``ENDOLAB_FUZZ_EXAMPLES=N`` (``make fuzz``) runs N per target.
"""

import json
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from endolab.errors import DataError, InputError
from endolab.io.seqfile import read_seq_mha, write_seq_mha
from endolab.io.session import Recorder, Session
from endolab.io.session_check import check_pose_record
from endolab.io.tracking import TrackerFrame
from endolab.studies import Study, StudyStore, run_study, study_status
from endolab.studies.examples import random_trial
from tests.helpers.fuzz import fuzz

pytestmark = pytest.mark.fuzz


# ---- a small session, recorded once -----------------------------------------------------------------------


def _frame(seq: int) -> TrackerFrame:
    rng = np.random.default_rng(seq)
    q = rng.normal(size=(2, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = rng.normal(scale=100, size=(2, 3))
    ok = np.array([True, seq % 3 != 0])
    q[~ok], t[~ok] = np.nan, np.nan
    return TrackerFrame(
        seq=seq,
        t_tx_ns=10**9 + seq * 25_000_000 - 1000,
        t_rx_ns=10**9 + seq * 25_000_000,
        dev="ndi0",
        tools=("scope", "ref"),
        handles=(10, 11),
        state=("OK", "OK" if ok[1] else "MISSING"),
        q_wxyz=q,
        t_mm=t,
        error=np.where(ok, 0.25, np.nan),
        port_status=np.array([0x31, 0x31]),
        frame=np.array([8 * seq, 8 * seq]),
        system_status=0,
        reply="BX",
        dup=np.zeros(2, bool),
    )


def _record(root: Path, *, close: bool) -> Path:
    rec = Recorder(root, session_id="s", segment_frames=3)
    rec.add_tracker("ndi0", profile="aurora")
    rec.add_camera("cam0", width=16, height=12)
    for i in range(10):
        rec.write_frame(_frame(i))
        if i % 2:
            rec.write_video_frame("cam0", np.full((12, 16, 3), 25 * i, np.uint8), t_grab_ns=10**9 + i)
    rec.write_events([{"t_ns": 5, "dev": "ndi0", "type": "crc_error", "detail": {}}])
    rec.write_clock("ndi0", None)
    rec.write_json("extra.json", {"a": 1})
    if close:
        rec.close()
    else:
        rec.flush()
    return root / "s"


def _contents(s: Session) -> tuple[list, dict]:
    """Everything a session gives a reader: its polls, and each camera's frame bytes by index."""
    video = {cam: {e.i: s.read_jpeg(cam, e) for e in s.video_index(cam)} for cam in s.cameras}
    return [_key(f) for f in s.tracker_frames()], video


def _key(f: TrackerFrame):
    return (f.seq, f.t_rx_ns, f.tools, f.state, f.q_wxyz.tobytes(), f.t_mm.tobytes(), f.frame.tobytes())


@pytest.fixture(scope="module")
def closed(tmp_path_factory):
    path = _record(tmp_path_factory.mktemp("closed"), close=True)
    s = Session(path, verify=True)
    files = sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file() and p.stat().st_size)
    return path, _contents(s), files


@pytest.fixture(scope="module")
def unfinished(tmp_path_factory):
    path = _record(tmp_path_factory.mktemp("unfinished"), close=False)
    return path, _contents(Session(path))


def _copy(src: Path, tmp: str) -> Path:
    return Path(shutil.copytree(src, Path(tmp) / "s"))


def _is_part_of(got: tuple, whole: tuple) -> bool:
    """Every poll and frame read is one that was recorded, in order (nothing wrong, perhaps less)."""
    polls, video = got
    recorded = set(whole[0])
    ok = all(p in recorded for p in polls) and polls == sorted(polls, key=whole[0].index)
    return ok and all(video[c].items() <= whole[1].get(c, {}).items() for c in video)


def _reads_readable_part_only(path: Path, whole: tuple) -> None:
    try:
        s = Session(path, damaged="readable")
    except DataError:
        return  # the manifest itself is unreadable: nothing is read
    s.verify()
    assert _is_part_of(_contents(s), whole)


# ---- closed sessions: sizes and hashes catch everything ---------------------------------------------------


@fuzz(60)
@given(data=st.data())
def test_fuzz_closed_session_cut_anywhere_is_refused(closed, data):
    path, whole, files = closed
    rel = data.draw(st.sampled_from(files), label="file")
    size = (path / rel).stat().st_size
    cut = data.draw(st.integers(0, size - 1), label="keep bytes")
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / rel).write_bytes((s / rel).read_bytes()[:cut])
        with pytest.raises(DataError):
            _contents(Session(s, verify=True))
        _reads_readable_part_only(s, whole)


@fuzz(60)
@given(data=st.data())
def test_fuzz_closed_session_flipped_bytes_are_refused(closed, data):
    path, whole, files = closed
    rel = data.draw(st.sampled_from(files), label="file")
    raw = bytearray((path / rel).read_bytes())
    spots = data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=4, unique=True))
    for i in spots:
        raw[i] ^= data.draw(st.integers(1, 255), label="xor")
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / rel).write_bytes(bytes(raw))
        if rel == "manifest.json":  # damage in a field without data may pass: then all reads as recorded
            try:
                got = _contents(Session(s, verify=True))
            except (DataError, InputError):
                return
            assert got == whole
            return
        with pytest.raises(DataError):
            _contents(Session(s, verify=True))
        readable = Session(s, damaged="readable")
        readable.verify()
        assert any(p.startswith(f"{rel}: ") for p in readable.problems)  # named, whatever else is read
        if rel.endswith(".mjpeg"):  # each frame has its CRC32: what is read is what was recorded
            assert _is_part_of(_contents(readable), whole)


@fuzz(60)
@given(data=st.data())
def test_fuzz_closed_session_deleted_lines_are_refused(closed, data):
    path, whole, files = closed
    rel = data.draw(st.sampled_from([f for f in files if f.endswith(".jsonl")]), label="file")
    lines = (path / rel).read_bytes().split(b"\n")[:-1]
    first = data.draw(st.integers(0, len(lines) - 1), label="first deleted line")
    n = data.draw(st.integers(1, len(lines) - first), label="lines deleted")
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        kept = lines[:first] + lines[first + n :]
        (s / rel).write_bytes(b"".join(ln + b"\n" for ln in kept))
        with pytest.raises(DataError, match=rel.replace(".", r"\.")):
            Session(s)
        _reads_readable_part_only(s, whole)


_json = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=12,
)


@fuzz(60)
@given(data=st.data())
def test_fuzz_damaged_manifests_give_only_data_errors(closed, data):
    """Any JSON for the manifest, or the real one with a key dropped or a value replaced."""
    path, whole, _ = closed
    man = json.loads((path / "manifest.json").read_text())
    if data.draw(st.booleans(), label="arbitrary JSON"):
        text = json.dumps(data.draw(_json, label="manifest"))
    else:
        key = data.draw(st.sampled_from(sorted(man)), label="key")
        if data.draw(st.booleans(), label="drop it"):
            del man[key]
        else:
            man[key] = data.draw(_json, label="value")
        text = json.dumps(man)
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / "manifest.json").write_text(text)
        try:
            got = _contents(Session(s, verify=True))
        except (DataError, InputError):
            return
        assert got == whole  # accepted: then nothing it describes was read wrong


# ---- unfinished sessions: no hashes, so each line's structure and the crash rule protect them ------------


@fuzz(60)
@given(data=st.data())
def test_fuzz_unfinished_session_cut_anywhere_reads_a_prefix(unfinished, data):
    path, whole = unfinished
    rel = data.draw(st.sampled_from(["tracker/ndi0.poses.jsonl", "video/cam0.000000.index.jsonl"]))
    size = (path / rel).stat().st_size
    cut = data.draw(st.integers(0, size), label="keep bytes")
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / rel).write_bytes((s / rel).read_bytes()[:cut])
        polls, video = _contents(Session(s))  # a torn tail is the writer's crash: no error
    recorded = sorted(whole[1]["cam0"])
    if rel.startswith("tracker"):
        assert polls == whole[0][: len(polls)] and video == whole[1]
    else:  # segment 0 holds frames 0-2: a prefix of them, then the other segments whole
        got = sorted(video["cam0"])
        assert polls == whole[0] and video["cam0"].items() <= whole[1]["cam0"].items()
        assert got == recorded[: len([i for i in got if i < 3])] + recorded[3:]


@fuzz(60)
@given(data=st.data())
def test_fuzz_unfinished_session_middle_line_replaced_by_any_json(unfinished, data):
    path, whole = unfinished
    lines = (path / "tracker" / "ndi0.poses.jsonl").read_bytes().split(b"\n")[:-1]
    k = data.draw(st.integers(0, len(lines) - 2), label="line")  # not the last: that one may be torn
    if data.draw(st.booleans(), label="a real record, one field changed"):
        rec = json.loads(lines[k])
        rec[data.draw(st.sampled_from(sorted(rec)), label="field")] = data.draw(_json, label="value")
        value = rec
    else:
        value = data.draw(_json, label="line")
    lines[k] = json.dumps(value).encode()
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / "tracker" / "ndi0.poses.jsonl").write_bytes(b"".join(ln + b"\n" for ln in lines))
        try:
            Session(s).tracker_frames()
        except DataError as exc:
            assert f"tracker/ndi0.poses.jsonl: line {k + 1} " in str(exc)
        else:
            assert check_pose_record(value) is None  # only a well-formed record may pass
            return
        _reads_readable_part_only(s, whole)


@fuzz(60)
@given(line=st.binary(max_size=60))
def test_fuzz_unfinished_session_middle_line_of_random_bytes(unfinished, line):
    path, whole = unfinished
    lines = (path / "tracker" / "ndi0.poses.jsonl").read_bytes().split(b"\n")[:-1]
    lines[3] = line.replace(b"\n", b" ")
    with tempfile.TemporaryDirectory() as tmp:
        s = _copy(path, tmp)
        (s / "tracker" / "ndi0.poses.jsonl").write_bytes(b"".join(ln + b"\n" for ln in lines))
        with pytest.raises(DataError, match="line 4 "):
            Session(s).tracker_frames()
        _reads_readable_part_only(s, whole)


# ---- PLUS .seq.mha --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mha_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("mha")
    rng = np.random.default_rng(4)
    T = np.repeat(np.eye(4)[None], 5, 0)
    T[:, :3, 3] = rng.normal(size=(5, 3))
    T[2] = np.nan
    images = rng.integers(0, 256, (5, 6, 8, 3), dtype=np.uint8)
    out = {}
    for kind, kwargs in (
        ("tracking", {}),
        ("raw", {"images": images}),
        ("zlib", {"images": images, "compress": True}),
    ):
        out[kind] = write_seq_mha(root / f"{kind}.seq.mha", np.arange(5) * 0.04, {"scope": T}, **kwargs)
    return out


def _read_mha(data: bytes):
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "x.seq.mha"
        p.write_bytes(data)
        return read_seq_mha(p)


@fuzz(80)
@given(data=st.data())
def test_fuzz_seq_mha_cut_anywhere_is_refused(mha_files, data):
    kind = data.draw(st.sampled_from(sorted(mha_files)), label="file")
    raw = mha_files[kind].read_bytes()
    with pytest.raises(DataError):
        _read_mha(raw[: data.draw(st.integers(0, len(raw) - 1), label="keep bytes")])


@fuzz(80)
@given(data=st.data())
def test_fuzz_seq_mha_flipped_bytes_give_only_documented_errors(mha_files, data):
    kind = data.draw(st.sampled_from(sorted(mha_files)), label="file")
    raw = bytearray(mha_files[kind].read_bytes())
    pixels_at = raw.index(b"ElementDataFile = LOCAL\n") + len(b"ElementDataFile = LOCAL\n")
    i = data.draw(st.integers(0, len(raw) - 1), label="byte")
    raw[i] ^= data.draw(st.integers(1, 255), label="xor")
    try:
        _read_mha(bytes(raw))
    except InputError:  # DataError or an unsupported kind
        return
    assert not (kind == "zlib" and i >= pixels_at), "a damaged zlib pixel block was read as good"


_HEADER_KEYS = [
    "DimSize",
    "ElementNumberOfChannels",
    "CompressedData",
    "CompressedDataSize",
    "ElementType",
    "ElementDataFile",
    "Seq_Frame0000_ScopeToTrackerTransform",
    "Seq_Frame0001_Timestamp",
    "Seq_Frame0000_FrameNumber",
    "Seq_Frame0002_ImageStatus",
]


@fuzz(80)
@given(
    fields=st.lists(
        st.tuples(st.sampled_from(_HEADER_KEYS), st.text(max_size=20).map(lambda t: t.replace("\n", " "))),
        max_size=8,
    ),
    body=st.binary(max_size=64),
)
def test_fuzz_seq_mha_arbitrary_headers_give_only_documented_errors(fields, body):
    text = "".join(f"{k} = {v}\n" for k, v in fields) + "ElementDataFile = LOCAL\n"
    try:
        m = _read_mha(text.encode("latin-1", "replace") + body)
    except InputError:
        return
    n = len(m.t_s)
    assert all(T.shape == (n, 4, 4) for T in m.transforms.values()) and len(m.frame_numbers) == n
    assert m.images is None or m.images.shape[0] == n and m.images.dtype == np.uint8


# ---- the study store ------------------------------------------------------------------------------------

STUDY = Study("fuzz", random_trial, {"x": [0, 1, 2, 3]}, trials=3, seed=9)
OTHER = Study("fuzz", random_trial, {"x": [0, 1, 2, 3]}, trials=4, seed=9)


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    run_study(STUDY, store=root / "a", client="inprocess", progress=False, chunk_size=3, flush_s=0)
    run_study(OTHER, store=root / "b", client="inprocess", progress=False, chunk_size=3, flush_s=0)
    a = StudyStore.for_study(STUDY, root / "a")
    assert len(a.part_files()) == 4  # one per chunk of 3 trials
    return a.path, a.load(), StudyStore.for_study(OTHER, root / "b").part_files()


@fuzz(40)
@given(data=st.data())
def test_fuzz_study_parts_damaged_or_foreign_are_quarantined(store, data):
    path, whole, foreign = store
    how = data.draw(st.sampled_from(["cut", "flip", "junk", "empty", "foreign"]), label="damage")
    victim = data.draw(
        st.sampled_from(sorted(p.name for p in (path / "parts").glob("*.parquet"))), label="part"
    )
    lost = pd.read_parquet(path / "parts" / victim)[["grid_index", "trial_index"]]
    with tempfile.TemporaryDirectory() as tmp:
        st_a = StudyStore(shutil.copytree(path, Path(tmp) / path.name))
        part = st_a.path / "parts" / victim
        raw = bytearray(part.read_bytes())
        if how == "cut":
            raw = raw[: data.draw(st.integers(0, len(raw) - 1), label="keep bytes")]
        elif how == "flip":
            for i in data.draw(st.lists(st.integers(0, len(raw) - 1), min_size=1, max_size=64, unique=True)):
                raw[i] ^= data.draw(st.integers(1, 255), label="xor")
        elif how == "junk":
            raw = bytearray(data.draw(st.binary(max_size=200), label="junk"))
        elif how == "empty":
            raw = bytearray()
        part.write_bytes(bytes(raw))
        if how == "foreign":  # another study's part in its place
            part.unlink()
            other = data.draw(st.sampled_from(foreign), label="foreign part")
            shutil.copy(other, part.parent)
            victim = other.name
        df = st_a.load()
        assert [q.split(":")[0] for q in st_a.quarantined] == [victim]
        keys = set(zip(lost.grid_index, lost.trial_index, strict=True))
        keep = [k not in keys for k in zip(whole.grid_index, whole.trial_index, strict=True)]
        pd.testing.assert_frame_equal(df, whole[keep].reset_index(drop=True), check_exact=True)
        status = study_status(STUDY, Path(tmp))
        assert status["n_done"] == len(df) == len(whole) - 3 and status["quarantined"][0][0] == victim
