"""Provenance records and atomic file writes for every result endolab saves.

Every figure and table in ``figures/`` is written through this module, beside a JSON *sidecar* that
says how it was made: when (UTC), from which git commit (and whether the working tree had
uncommitted changes), on which Python and platform, with which package versions, in which mode
(``fast`` under ``ENDOLAB_FAST=1``, else ``full``), and with which parameters, swept grid and seed
(DESIGN.md section 8). Each output file has its own sidecar, named after the whole file name
(``fig3.png`` -> ``fig3.png.json``), so a figure and a table saved under one name keep their own.

Files are written atomically: the bytes go to a hidden temporary file in the destination directory,
which is then renamed over the destination with :func:`os.replace`, so a reader never sees a
half-written figure and an interrupted run leaves the previous version intact.

Public API
----------
figures_dir() -> Path
provenance(parameters=None, seed=None, grid=None) -> dict;  run_mode() -> "fast" | "full"
jsonable(value, name="value") -> JSON-safe value
git_state(root=None) -> dict;  package_versions() -> dict;  worker_name() -> str
sidecar_path(path) -> Path
write_sidecar(path, provenance_dict) -> Path
write_bytes(path, data) -> Path
write_text(path, text) -> Path
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import secrets
import socket
import subprocess
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path, PurePath

import numpy as np

from ..errors import InputError

__all__ = [
    "checkout_root",
    "figures_dir",
    "provenance",
    "run_mode",
    "git_state",
    "package_versions",
    "worker_name",
    "jsonable",
    "sidecar_path",
    "write_sidecar",
    "write_bytes",
    "write_text",
]

#: Version tag of the sidecar layout; bump it when keys change meaning. Version 2: one sidecar per
#: output file (``<file>.json``), with ``mode``, ``grid``, and the file's own ``file``, ``bytes`` and
#: ``sha256``; version 1 had one ``<name>.json`` per name, shared by every format saved under it.
SCHEMA = "endolab.provenance/2"

#: Seconds to wait for any one git command before giving up (a provenance record never blocks a run).
GIT_TIMEOUT_S = 5.0

# Distribution names whose versions a sidecar records; the first installed name of each entry wins.
_PACKAGES = {
    "numpy": ("numpy",),
    "scipy": ("scipy",),
    "opencv": (
        "opencv-python-headless",
        "opencv-python",
        "opencv-contrib-python-headless",
        "opencv-contrib-python",
    ),
    "matplotlib": ("matplotlib",),
    "pyvista": ("pyvista",),
    "endolab": ("endolab",),
}


# ---- where results go -----------------------------------------------------------------------------


def _package_root() -> Path:
    """Directory that contains the ``endolab`` package (the repository root in a checkout)."""
    return Path(__file__).resolve().parents[2]


def _in_checkout(root: Path) -> bool:
    """True when ``root`` is the top of a git working tree (``.git``: a directory, or a file in worktrees)."""
    return (root / ".git").exists()


def checkout_root() -> Path | None:
    """The git working tree endolab runs from (the parent of the ``endolab`` package), or None when
    endolab is installed (a wheel or ``pip install .``: no ``.git`` beside the package)."""
    root = _package_root()
    return root if _in_checkout(root) else None


def figures_dir() -> Path:
    """Directory that receives figures, tables and their sidecars; created if missing.

    Returns
    -------
    pathlib.Path
        ``$ENDOLAB_FIGURES_DIR`` if that variable is set and non-empty; otherwise ``<repo>/figures``
        when endolab runs from a git checkout (the repository root is the parent of the ``endolab``
        package); otherwise ``./figures`` in the current working directory.
    """
    env = os.environ.get("ENDOLAB_FIGURES_DIR", "").strip()
    if env:
        path = Path(env).expanduser()
    elif _in_checkout(_package_root()):
        path = _package_root() / "figures"
    else:
        path = Path.cwd() / "figures"
    path.mkdir(parents=True, exist_ok=True)
    return path


# ---- provenance -----------------------------------------------------------------------------------


def _git(root: Path, *args: str) -> tuple[str | None, str | None]:
    """Run ``git -C root args``; return ``(stdout, None)`` on success or ``(None, reason)``. Never raises."""
    try:
        done = subprocess.run(
            ["git", "-C", str(root), *args],
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=False,
            env={**os.environ, "GIT_TERMINAL_PROMPT": "0", "LC_ALL": "C"},
        )
    except FileNotFoundError:
        return None, "git is not installed (not on PATH)"
    except subprocess.TimeoutExpired:
        return None, f"git {' '.join(args)} did not answer within {GIT_TIMEOUT_S:g} s"
    except OSError as exc:
        return None, f"git could not be run: {exc}"
    if done.returncode != 0:
        first = (done.stderr.strip().splitlines() or ["(no message)"])[0]
        return None, f"git {' '.join(args)} failed: {first}"
    return done.stdout.strip(), None


def git_state(root: Path | None = None) -> dict:
    """Commit and dirtiness of the checkout endolab runs from.

    Parameters
    ----------
    root : pathlib.Path, optional
        Repository root to inspect; default: the parent of the ``endolab`` package.

    Returns
    -------
    dict
        ``{"commit": str | None, "dirty": bool | None, "reason": str | None}``. ``commit`` is the full
        SHA-1 of ``HEAD``; ``dirty`` is true when tracked files have uncommitted changes (untracked
        files, such as the figures being written, do not count). When either cannot be determined —
        not a git checkout, no commit yet, git missing or too slow — the value is ``None`` and
        ``reason`` says why. Never raises.
    """
    root = _package_root() if root is None else Path(root)
    if not _in_checkout(root):
        return {"commit": None, "dirty": None, "reason": f"{root} is not a git checkout (no .git there)"}
    _, reason = _git(root, "rev-parse", "--git-dir")
    if reason is not None:
        return {"commit": None, "dirty": None, "reason": reason}
    commit, _ = _git(root, "rev-parse", "--verify", "--quiet", "HEAD^{commit}")
    if commit is None:
        return {"commit": None, "dirty": None, "reason": "the git repository has no commit yet"}
    status, reason = _git(root, "status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status), "reason": reason}


def worker_name() -> str:
    """``host:pid`` of this process: which machine and process computed a result (study rows)."""
    return f"{socket.gethostname()}:{os.getpid()}"


def package_versions() -> dict[str, str]:
    """Installed versions of the packages that shape endolab's results (``"not installed"`` if absent)."""
    return {key: _version(names) for key, names in _PACKAGES.items()}


def _version(names: tuple[str, ...]) -> str:
    for name in names:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return "not installed"


def run_mode() -> str:
    """``"fast"`` when ``ENDOLAB_FAST=1`` (the notebooks' and tests' reduced mode), else ``"full"``."""
    return "fast" if os.environ.get("ENDOLAB_FAST", "").strip() == "1" else "full"


def provenance(parameters=None, seed=None, grid=None) -> dict:
    """Everything needed to say how a result was produced, as a JSON-safe dict.

    Parameters
    ----------
    parameters : dict or dataclass instance, optional
        The caller's parameters (e.g. an experiment's ``Params``). Values may be numbers, strings,
        bools, ``None``, lists/tuples, dicts with string keys, numpy arrays and scalars, dataclasses
        and paths; they are converted by :func:`jsonable`.
    seed : int, optional
        Seed of the ``numpy.random.Generator`` that produced the result, or ``None`` if nothing random
        was involved.
    grid : dict, optional
        The values swept, parameter -> list of values (when they are not already in ``parameters``).

    Returns
    -------
    dict
        Keys: ``schema``, ``created_utc`` (ISO 8601, seconds), ``git`` (see :func:`git_state`),
        ``python``, ``platform``, ``packages`` (see :func:`package_versions`), ``mode``
        (:func:`run_mode`), ``parameters``, ``grid`` (None if not given), ``seed``.

    Raises
    ------
    InputError
        If a parameter value cannot be represented in JSON (the message names its key), or ``seed`` is
        not an integer.
    """
    return {
        "schema": SCHEMA,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "git": git_state(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "packages": package_versions(),
        "mode": run_mode(),
        "parameters": _parameters_dict(parameters),
        "grid": None if grid is None else _grid(grid),
        "seed": _seed(seed),
    }


def _grid(grid) -> dict:
    if not isinstance(grid, Mapping):
        raise InputError(f"grid must be a dict of parameter -> values swept; got {type(grid).__name__}")
    return jsonable(grid, "grid")


def _parameters_dict(parameters) -> dict:
    if parameters is None:
        return {}
    if dataclasses.is_dataclass(parameters) and not isinstance(parameters, type):
        return jsonable(parameters, "parameters")
    if isinstance(parameters, Mapping):
        return jsonable(parameters, "parameters")
    raise InputError(
        f"parameters must be a dict or a dataclass instance (e.g. an experiment's Params); "
        f"got {type(parameters).__name__}"
    )


def _seed(seed):
    if seed is None:
        return None
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
        return int(seed)
    raise InputError(
        f"seed must be the integer given to numpy.random.default_rng, or None; got {type(seed).__name__} "
        f"{seed!r}"
    )


# ---- JSON-safe conversion -------------------------------------------------------------------------


def jsonable(value, name: str = "value"):
    """Convert ``value`` to plain JSON types, recursively.

    Parameters
    ----------
    value : object
        ``None``, bool, int, float, str; numpy scalars (-> Python scalars) and arrays (-> nested
        lists); dataclass instances (-> dicts of their fields); ``pathlib`` paths (-> str); dicts with
        string keys, lists and tuples of any of these. Non-finite floats become the strings ``"nan"``,
        ``"inf"`` and ``"-inf"`` (``float()`` reads them back), because JSON has no such numbers.
    name : str
        How to call ``value`` in error messages; nested keys are appended, e.g.
        ``parameters['board']['size_mm'][2]``.

    Returns
    -------
    object
        A value ``json.dumps`` accepts with ``allow_nan=False``.

    Raises
    ------
    InputError
        For any other type (complex numbers, sets, arbitrary objects), naming the offending key.
    """
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return _float(value)
    if isinstance(value, np.generic):
        return _numpy_scalar(value, name)
    if isinstance(value, np.ndarray):
        return _numpy_array(value, name)
    if isinstance(value, PurePath):
        return str(value)
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: jsonable(getattr(value, f.name), f"{name}[{f.name!r}]") for f in dataclasses.fields(value)
        }
    if isinstance(value, Mapping):
        return _mapping(value, name)
    if isinstance(value, (list, tuple)):
        return [jsonable(v, f"{name}[{i}]") for i, v in enumerate(value)]
    raise InputError(
        f"{name} is a {type(value).__name__} ({_short_repr(value)}), which cannot be written to JSON; pass a "
        "number, string, bool, None, list, dict, numpy array, dataclass or path instead (e.g. str(value))"
    )


def _float(x: float):
    if math.isfinite(x):
        return float(x)
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def _numpy_scalar(value: np.generic, name: str):
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return _float(float(value))
    if isinstance(value, np.str_):
        return str(value)
    raise InputError(
        f"{name} is a numpy {value.dtype} scalar, which cannot be written to JSON; "
        "convert it to a real number or a string first"
    )


def _numpy_array(value: np.ndarray, name: str):
    if value.dtype.kind not in "biufUO":
        raise InputError(
            f"{name} is a numpy array of dtype {value.dtype}, which cannot be written to JSON; "
            "convert it to a real-valued or string array first"
        )
    return jsonable(value.tolist(), name)


def _mapping(value: Mapping, name: str) -> dict:
    out = {}
    for key, item in value.items():
        if not isinstance(key, str):
            raise InputError(
                f"{name} has a key {key!r} of type {type(key).__name__}; JSON objects need string keys, "
                f"so use str keys (e.g. {str(key)!r})"
            )
        out[key] = jsonable(item, f"{name}[{key!r}]")
    return out


def _short_repr(value, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ---- atomic writes --------------------------------------------------------------------------------


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same directory, then ``os.replace``).

    Parameters
    ----------
    path : str or pathlib.Path
        Destination file. Its directory must exist.
    data : bytes
        File contents.

    Returns
    -------
    pathlib.Path
        ``path``, as a ``Path``.
    """
    path = Path(path)
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise InputError(f"data must be bytes; got {type(data).__name__} (use write_text for str)")
    if not path.parent.is_dir():
        raise InputError(f"path {str(path)!r}: directory {str(path.parent)!r} does not exist; create it")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line endings) to ``path`` atomically; see :func:`write_bytes`."""
    if not isinstance(text, str):
        raise InputError(f"text must be a str; got {type(text).__name__}")
    return write_bytes(path, text.encode("utf-8"))


def sidecar_path(path) -> Path:
    """Sidecar of an output: its whole file name plus ``.json`` (``fig3.png`` -> ``fig3.png.json``).

    Each output file has its own, so ``fig3.png`` and ``fig3.csv`` never share one. A bare stem
    (``fig3``) gets ``fig3.json``.
    """
    path = Path(path)
    if path.suffix == ".json":
        raise InputError(f"path {str(path)!r} is already a .json file; pass the output the sidecar describes")
    return path.with_name(path.name + ".json")


def write_sidecar(path, provenance_dict: Mapping) -> Path:
    """Write the JSON sidecar that describes the output at ``path``.

    Parameters
    ----------
    path : str or pathlib.Path
        The output file (``figures/fig3.png``); the sidecar is written beside it as
        :func:`sidecar_path` names it (``figures/fig3.png.json``).
    provenance_dict : mapping
        Typically :func:`provenance` plus extra keys such as ``files``; converted with
        :func:`jsonable`.

    Returns
    -------
    pathlib.Path
        Path of the sidecar.
    """
    if not isinstance(provenance_dict, Mapping):
        raise InputError(
            f"provenance_dict must be a dict (e.g. from endolab.io.provenance.provenance()); "
            f"got {type(provenance_dict).__name__}"
        )
    text = json.dumps(jsonable(provenance_dict, "provenance_dict"), indent=2, allow_nan=False) + "\n"
    return write_text(sidecar_path(path), text)
