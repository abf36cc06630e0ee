"""What a session's reader checks: each line's structure, the files against the manifest, how it ended.

:class:`endolab.io.session.Session` reads through these functions, so that nothing damaged is read as
good (spec C.4-C.5):

* **each line** of a stream (``*.jsonl``) must be a JSON object of its stream's shape (a pose record,
  a video index entry, an event, a clock record); a line that is not is named by file and line. A torn
  last line (no newline) is the mark of a killed writer and is dropped -- in an unfinished session
  only; in a closed one it means the file was cut.
* **the files against the manifest** of a closed session: every file the manifest lists must exist
  with its recorded size (the fast check) and, when verifying, its sha256 and line counts; a file the
  manifest does not list was added afterwards.
* **how the recording ended**: the manifest's ``ended`` (``finished``, ``stopped by user``,
  ``error: <message>``); a session left ``recording`` was killed, at about the time of its last record.

Every function here returns what it found (problems as one-line strings that name the file) rather
than raising: the reader decides whether damage refuses the session or is reported beside the
readable part.
"""

from __future__ import annotations

import bisect
import datetime as _dt
import hashlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from .tracking import TOOL_STATES

__all__ = [
    "JsonlRead",
    "read_jsonl",
    "check_pose_record",
    "check_index_entry",
    "check_event",
    "check_clock_record",
    "parse_manifest",
    "integrity_problems",
    "count_problems",
    "hash_problem",
    "seq_irregularity",
    "poll_groups",
    "describe_ending",
    "ENDINGS",
]

#: How a recording can end, as the manifest's ``ended`` says (``error: <message>`` for a fatal error).
ENDINGS = ("finished", "stopped by user", "error")

_HEX64 = re.compile(r"[0-9a-f]{64}")
_HANDLE = re.compile(r"[0-9A-Fa-f]{1,4}")


# ---- one line of a stream ------------------------------------------------------------------------


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(v, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_is_num(x) for x in v)


_POSE_FIELDS = (
    ("seq", _is_int, "an integer"),
    ("t_tx_ns", _is_int, "an integer"),
    ("t_rx_ns", _is_int, "an integer"),
    ("dev", lambda v: isinstance(v, str), "a string"),
    ("tool", lambda v: isinstance(v, str), "a string"),
    ("ph", lambda v: isinstance(v, str) and _HANDLE.fullmatch(v) is not None, "a hex port handle"),
    ("frame", lambda v: v is None or _is_int(v), "an integer or null"),
    ("state", lambda v: v in TOOL_STATES, f"one of {', '.join(TOOL_STATES)}"),
    ("q", lambda v: v is None or _numbers(v, 4), "null or 4 numbers"),
    ("t_mm", lambda v: v is None or _numbers(v, 3), "null or 3 numbers"),
    ("err", lambda v: v is None or _is_num(v), "a number or null"),
    ("port_status", lambda v: v is None or _is_int(v), "an integer or null"),
    ("sys_status", _is_int, "an integer"),
    ("reply", lambda v: isinstance(v, str), "a string"),
    ("dup", lambda v: isinstance(v, bool), "true or false"),
)

_INDEX_FIELDS = (
    ("i", lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    ("seg", lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    ("off", lambda v: _is_int(v) and v >= 0, "an integer >= 0"),
    ("len", lambda v: _is_int(v) and v > 0, "an integer > 0"),
    ("crc32", lambda v: _is_int(v) and 0 <= v < 1 << 32, "a 32-bit CRC"),
    ("t_grab_ns", _is_int, "an integer"),
)


def _check_fields(rec, fields, what: str) -> str | None:
    if not isinstance(rec, dict):
        return f"is a JSON {type(rec).__name__}, not the object of {what}"
    for key, ok, kind in fields:
        if key not in rec:
            return f"has no {key!r} ({what} needs it)"
        if not ok(rec[key]):
            return f"has {key!r} = {_short(rec[key])}, not {kind}"
    return None


def check_pose_record(rec) -> str | None:
    """Why ``rec`` is not a pose record (``poses.jsonl``, see :mod:`endolab.io.session`), or None."""
    why = _check_fields(rec, _POSE_FIELDS, "a pose record")
    size = rec.get("poll_size", 1) if why is None else 1
    if not _is_int(size) or size < 1:
        why = f"has 'poll_size' = {_short(size)}, not an integer >= 1"
    return why


def check_index_entry(rec) -> str | None:
    """Why ``rec`` is not a video index entry (``<cam>.<seg>.index.jsonl``), or None."""
    why = _check_fields(rec, _INDEX_FIELDS, "a video index entry")
    if why is None and not all(rec.get(k) is None or _is_int(rec[k]) for k in ("t_retrieve_ns", "w", "h")):
        why = "has a t_retrieve_ns, w or h that is not an integer"
    return why


def check_event(rec) -> str | None:
    """Why ``rec`` is not an event (``events.jsonl``: an object with a string ``type``), or None."""
    if not isinstance(rec, dict):
        return f"is a JSON {type(rec).__name__}, not the object of an event"
    if not isinstance(rec.get("type"), str):
        return "has no string 'type' (an event needs it)"
    return None


def check_clock_record(rec) -> str | None:
    """Why ``rec`` is not a clock record (``sync/clock.jsonl``), or None."""
    if not isinstance(rec, dict):
        return f"is a JSON {type(rec).__name__}, not the object of a clock record"
    if not isinstance(rec.get("dev"), str) or not _is_int(rec.get("t_mono_ns")):
        return "has no string 'dev' or integer 't_mono_ns' (a clock record needs both)"
    if not (rec.get("frame_fit") is None or isinstance(rec["frame_fit"], dict)):
        return "has a 'frame_fit' that is neither an object nor null"
    return None


def _short(value, limit: int = 40) -> str:
    text = json.dumps(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass
class JsonlRead:
    """The good lines of a JSON-lines file, and what was wrong with the others.

    Attributes
    ----------
    records : list of dict
        The lines that passed, in file order.
    line_numbers : list of int
        The 1-based line number of each record.
    bad_lines : list of int
        Line numbers that were damaged (not counting a torn last line of an unfinished session).
    problems : list of str
        One line per damaged line, naming the file and the line.
    torn : bool
        The file ended in a line without a newline (dropped).
    """

    records: list = field(default_factory=list)
    line_numbers: list = field(default_factory=list)
    bad_lines: list = field(default_factory=list)
    problems: list = field(default_factory=list)
    torn: bool = False


def read_jsonl(data: bytes | None, name: str, check, *, torn_ok: bool, max_problems: int = 20) -> JsonlRead:
    """Read a stream file's bytes, checking every line with ``check`` (a ``check_*`` function here).

    Parameters
    ----------
    data : bytes or None
        The file's content; None (a missing file) has no lines.
    name : str
        How to name it in problems (its path relative to the session).
    check : callable
        ``check(record) -> reason or None``.
    torn_ok : bool
        The session is unfinished: a torn (or undecodable) last line is the writer's crash and is
        dropped without a word. Otherwise it is a problem.
    max_problems : int
        Problems listed one by one; further damaged lines are counted in one last problem.

    Returns
    -------
    JsonlRead
    """
    out = JsonlRead()
    if not data:
        return out
    lines = data.split(b"\n")
    if lines[-1] == b"":
        lines.pop()
    else:
        out.torn = True
    n_bad = 0
    for i, line in enumerate(lines):
        last = i == len(lines) - 1
        rec, why = _parse(line, check)
        if last and out.torn:
            why = "is torn (the file ends without a newline)"
        if why is None:
            out.records.append(rec)
            out.line_numbers.append(i + 1)
            continue
        if last and torn_ok:
            continue  # the writer died mid-line: the crash rule of an unfinished session
        n_bad += 1
        out.bad_lines.append(i + 1)
        if n_bad <= max_problems:
            out.problems.append(f"{name}: line {i + 1} {why}")
    if n_bad > max_problems:
        out.problems.append(f"{name}: {n_bad - max_problems} more damaged lines")
    return out


def _parse(line: bytes, check) -> tuple[object, str | None]:
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):  # JSONDecodeError, UnicodeDecodeError, too deeply nested
        return None, "is not valid JSON"
    return rec, check(rec)


# ---- polls: the lines of one tracker reply -------------------------------------------------------------


def poll_groups(read: JsonlRead, name: str, *, damaged: bool, crashed: bool) -> tuple[list, list[str]]:
    """Group a pose file's records into polls (record indices), leaving out every poll that is not whole.

    A poll is the consecutive lines of one ``seq``. Recordings since ``poll_size`` was added say in
    every line how many lines their poll has, so a poll that lost lines is known wherever it is. For
    older ones: the last poll of a crashed recording is dropped if it is shorter than the one before,
    and in a damaged file every poll next to a damaged line or whose tools differ from both its
    neighbours' (lines of it were cut or deleted).

    Parameters
    ----------
    read : JsonlRead
    name : str
        The file, to name in problems.
    damaged : bool
        The file failed a check (size, hash, a line).
    crashed : bool
        The recording did not close (``CLOSED`` is missing): its last poll may have been cut.

    Returns
    -------
    groups : list of list of int
    problems : list of str
        Polls that lost lines other than a crash's last one, one line each.
    """
    recs = read.records
    groups: list[list[int]] = []
    for k, r in enumerate(recs):
        if groups and recs[groups[-1][0]]["seq"] == r["seq"]:
            groups[-1].append(k)
        else:
            groups.append([k])
    problems, whole = [], []
    for gi, g in enumerate(groups):
        sizes = {recs[k].get("poll_size") for k in g}
        if sizes == {None} or sizes == {len(g)}:
            whole.append(g)
        elif not (crashed and gi == len(groups) - 1):  # a crash cuts only the last poll
            problems.append(_poll_problem(name, [read.line_numbers[k] for k in g], [recs[k] for k in g]))
    groups = whole
    sized = all(recs[g[0]].get("poll_size") is not None for g in groups)
    if damaged:
        hint = seq_irregularity(name, read)
        problems += [hint] if hint else []
        groups = _drop_groups_beside(groups, read.line_numbers, read.bad_lines)
        groups = groups if sized else _drop_odd_groups(groups, recs)
    if not sized and (crashed or damaged) and len(groups) > 1 and len(groups[-1]) < len(groups[-2]):
        groups.pop()
    return groups, problems


def _poll_problem(name: str, lines: list[int], recs: list[dict]) -> str:
    """The problem of a poll that is not whole (its ``lines`` and records): a line whose ``poll_size``
    disagrees with the poll's other lines and its length is named; otherwise lines were lost or added."""
    n, seq = len(recs), recs[0]["seq"]
    said = [r.get("poll_size") for r in recs]
    odd = [line for line, x in zip(lines, said, strict=True) if x != n]
    if len(odd) < n:  # some lines agree with the poll's length: the others were changed
        x = said[lines.index(odd[0])]
        return f"{name}: line {odd[0]} says its poll {seq} has {_short(x)} lines; the poll has {n}"
    m = max(x for x in said if isinstance(x, int))
    if n > m:
        return f"{name}: line {lines[0]} starts poll {seq}, which has {n} lines, not the {m} they say"
    return f"{name}: line {lines[0]} starts poll {seq}, which has {n} of its {m} lines"


def _drop_groups_beside(groups: list[list[int]], line_numbers: list[int], bad_lines: list[int]) -> list:
    """The polls without those next to a damaged line (it may have been theirs)."""
    if not bad_lines:
        return groups
    group_of = {k: gi for gi, g in enumerate(groups) for k in g}
    drop = set()
    for bad in bad_lines:
        k = bisect.bisect_left(line_numbers, bad)  # the first good record after the damaged line
        drop.update(group_of[j] for j in (k - 1, k) if 0 <= j < len(line_numbers) and j in group_of)
    return [g for gi, g in enumerate(groups) if gi not in drop]


def _drop_odd_groups(groups: list[list[int]], recs: list[dict]) -> list:
    """The polls whose tools agree with a neighbour's.

    A tool set changes for real only when a tool is plugged in or out, and then the next poll has the
    new set too; a poll that agrees with neither neighbour is one whose lines were deleted or cut.
    """
    tools = [tuple(recs[k]["tool"] for k in g) for g in groups]
    keep = [
        (i > 0 and tools[i] == tools[i - 1]) or (i + 1 < len(tools) and tools[i] == tools[i + 1])
        for i in range(len(tools))
    ]
    return [g for g, k in zip(groups, keep, strict=True) if k]


# ---- the manifest ----------------------------------------------------------------------------------


def parse_manifest(data: bytes, name: str, fmt: str, version: int) -> tuple[dict | None, str | None]:
    """The manifest as a dict, or ``(None, why)`` when it is not a readable manifest of ``fmt``."""
    try:
        man = json.loads(data)
    except (ValueError, RecursionError):
        cut = "" if data.rstrip().endswith(b"}") else " (it is cut short)"
        return None, f"{name} is not valid JSON{cut}"
    if not isinstance(man, dict):
        return None, f"{name} is a JSON {type(man).__name__}, not a manifest object"
    if man.get("format") != fmt:
        return None, f"{name} is not an {fmt} manifest (format={_short(man.get('format'))})"
    v = man.get("format_version")
    if not _is_int(v) or not 1 <= v <= version:
        return None, f"{name} has format_version {_short(v)}; this endolab reads 1 to {version}"
    if man.get("status") not in ("recording", "closed"):
        return None, f"{name} has status {_short(man.get('status'))}, not 'recording' or 'closed'"
    for key in ("devices", "counts"):
        if not isinstance(man.get(key, {}), dict):
            return None, f"{name}: {key!r} is not an object"
    bad = [k for k, v in man.get("devices", {}).items() if not isinstance(v, dict)]
    if bad:
        return None, f"{name}: the description of device {bad[0]!r} is not an object"
    return man, None


def _listed_files(manifest: dict) -> tuple[dict | None, list[str]]:
    """The manifest's ``integrity.files`` (None if it records none) and what is wrong with it."""
    integ = manifest.get("integrity")
    if integ is None:
        return None, []
    files = integ.get("files") if isinstance(integ, dict) else None
    if not isinstance(files, dict):
        return {}, ["manifest.json: 'integrity' has no 'files' object"]
    problems = []
    for rel, entry in files.items():
        ok = (
            isinstance(entry, dict)
            and _is_int(entry.get("bytes"))
            and isinstance(entry.get("sha256"), str)
            and _HEX64.fullmatch(entry["sha256"])
        )
        if not ok or rel.startswith("/") or ".." in Path(rel).parts:
            problems.append(f"manifest.json: the integrity entry of {rel!r} is damaged")
    return files, problems


def integrity_problems(root: Path, manifest: dict, *, hashes: bool) -> tuple[list[str], list[str]]:
    """Check a closed session's files against its manifest.

    Parameters
    ----------
    root : pathlib.Path
        The session folder.
    manifest : dict
    hashes : bool
        Also compare every file's sha256 (reads every byte); else sizes only.

    Returns
    -------
    problems : list of str
        One per damaged, missing or unlisted file.
    notes : list of str
        What could not be checked (a manifest that records no sizes or hashes).
    """
    files, problems = _listed_files(manifest)
    if files is None:
        return [], ["the manifest records no file sizes or hashes (recorded by an older endolab): "
                    "the files could not be checked against it"]  # fmt: skip
    for rel, entry in files.items():
        if not isinstance(entry, dict) or not _is_int(entry.get("bytes")):
            continue
        path = root / rel
        if not path.is_file():
            problems.append(f"{rel}: missing (the manifest lists it, {entry['bytes']} bytes)")
            continue
        size = path.stat().st_size
        if size != entry["bytes"]:
            how = "cut short" if size < entry["bytes"] else "grown"
            problems.append(
                f"{rel}: {size} bytes, the manifest records {entry['bytes']} ({how} since recording)"
            )
        elif hashes and hashlib.sha256(path.read_bytes()).hexdigest() != entry.get("sha256"):
            problems.append(
                f"{rel}: its sha256 differs from the manifest's (the content changed since recording)"
            )
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = str(path.relative_to(root))
        if rel not in files and rel not in ("manifest.json", "CLOSED"):
            problems.append(f"{rel}: not in the manifest (added after the recording closed)")
    return problems, []


def hash_problem(manifest: dict, rel: str, data: bytes) -> str | None:
    """Why the bytes ``data`` read from ``rel`` are not what a closed session's manifest recorded, or None.

    Called on every file a reader reads whole, so whatever is read is read as recorded.
    """
    entry = (
        (manifest.get("integrity") or {}).get("files", {}).get(rel)
        if manifest.get("status") == "closed"
        else None
    )
    if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str):
        return None
    if len(data) != entry.get("bytes") or hashlib.sha256(data).hexdigest() != entry["sha256"]:
        return f"{rel}: its sha256 differs from the manifest's (the content changed since recording)"
    return None


def _count_files(root: Path, key: str) -> list[Path] | None:
    dev, _, kind = key.rpartition(".")
    if key == "clock":
        return [root / "sync" / "clock.jsonl"]
    if kind in ("poses", "events") and dev:
        return [root / "tracker" / f"{dev}.{kind}.jsonl"]
    if kind == "frames" and dev:
        return sorted((root / "video").glob(f"{dev}.*.index.jsonl"))
    return None


def count_problems(root: Path, manifest: dict) -> list[str]:
    """Compare the manifest's ``counts`` (lines per stream, frames per camera) with the files."""
    problems = []
    for key, n in manifest.get("counts", {}).items():
        paths = _count_files(root, key)
        if paths is None or not _is_int(n):
            continue
        found = sum(p.read_bytes().count(b"\n") for p in paths if p.is_file())
        if found != n:
            where = paths[0].relative_to(root) if len(paths) == 1 else f"video/{key.rpartition('.')[0]}.*"
            problems.append(f"{where}: {found} lines, the manifest counts {n} for {key!r}")
    return problems


def seq_irregularity(name: str, read: JsonlRead) -> str | None:
    """Where the poll numbers (``seq``) of a pose file first jump or go back: a hint at deleted lines.

    Recorded polls are numbered 0, 1, 2 ... without a gap, but a replayed source may skip numbers, so
    this only locates damage already found (a wrong size or hash).
    """
    prev = None
    for line, rec in zip(read.line_numbers, read.records, strict=True):
        s = rec["seq"]
        if prev is not None and s != prev and s != prev + 1:
            return f"{name}: line {line}: poll {s} follows poll {prev} (lines before it are missing or moved)"
        prev = s
    return None


# ---- how the recording ended -----------------------------------------------------------------------


def _edge_records(path: Path) -> tuple[dict | None, dict | None]:
    """The first and the last complete JSON object of a stream file (None where there is none)."""
    if not path.is_file():
        return None, None
    lines = [ln for ln in path.read_bytes().split(b"\n")[:-1] if ln.strip()]
    first = last = None
    for ln in lines:
        first = _object(ln)
        if first is not None:
            break
    for ln in reversed(lines):
        last = _object(ln)
        if last is not None:
            break
    return first, last


def _object(line: bytes) -> dict | None:
    try:
        rec = json.loads(line)
    except (ValueError, RecursionError):
        return None
    return rec if isinstance(rec, dict) else None


def _times(root: Path) -> tuple[int | None, int | None, tuple | None]:
    """First and last host time (ns) of any record, and a ``(mono_ns, real_ns)`` clock pair."""
    first = last = pair = None
    streams = [(p, "t_tx_ns", "t_rx_ns") for p in (root / "tracker").glob("*.poses.jsonl")]
    streams += [(p, "t_grab_ns", "t_grab_ns") for p in (root / "video").glob("*.index.jsonl")]
    streams += [(root / "sync" / "clock.jsonl", "t_mono_ns", "t_mono_ns")]
    for path, k0, k1 in streams:
        a, b = _edge_records(path)
        if a is not None and _is_int(a.get(k0)):
            first = a[k0] if first is None else min(first, a[k0])
        if b is not None and _is_int(b.get(k1)):
            last = b[k1] if last is None else max(last, b[k1])
        if path.name == "clock.jsonl" and b is not None and _is_int(b.get("t_real_ns")):
            pair = (b.get("t_mono_ns"), b["t_real_ns"])
    return first, last, pair


def describe_ending(root: Path, manifest: dict, closed: bool, *, live: bool = False) -> str:
    """How the recording ended, in words (the first thing a replay says).

    ``finished``, ``stopped by user`` or ``error: <message>`` from the manifest; for a session left
    ``recording``: ``still recording: ...`` while a live recorder holds its writer lock (``live``),
    otherwise ``unfinished: the recorder was killed at about t=<s> s ...``, from its last record.
    """
    if manifest.get("status") == "closed":
        ended = manifest.get("ended")
        if isinstance(ended, str) and ended:
            return ended
        return "closed; how it ended is unknown (its manifest predates the record of how a recording ended)"
    first, last, pair = _times(root)
    if live:
        got = f"t={(last - first) * 1e-9:.1f} s" if last is not None and first is not None else "no record"
        return (
            f"still recording: a live recorder is writing this session (read so far: up to {got}); "
            "what is read now is a part of it"
        )
    if last is None:
        return "unfinished: the recorder was killed before its first record (nothing was recorded)"
    t = (last - first) * 1e-9 if first is not None else 0.0
    when = ""
    if pair is not None and _is_int(pair[0]):
        utc = _dt.datetime.fromtimestamp((pair[1] + last - pair[0]) * 1e-9, _dt.timezone.utc)
        when = f" ({utc.strftime('%Y-%m-%dT%H:%M:%SZ')})"
    tail = "" if not closed else "; yet CLOSED exists: the manifest was not finalised"
    return (
        f"unfinished: the recorder was killed at about t={t:.1f} s{when}, after its last record; "
        f"what it wrote until then is readable{tail}"
    )
