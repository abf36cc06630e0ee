"""endolab installed from a built wheel works outside the checkout (issue 18, item 5).

The wheel is built from a copy of the sources (so the checkout gets no ``build/`` or ``*.egg-info``),
installed with ``pip install --target`` into a temporary folder and run from a temporary working
directory with only that folder on ``PYTHONPATH``: the package is imported from there, not from the
checkout or an editable install. Nothing is fetched from the network: the build runs without isolation
when this interpreter has setuptools >= 77 (what ``pyproject.toml`` asks for), otherwise isolated with
every proxy pointed at a closed port (a local index or wheelhouse still serves), and is skipped, saying
why, when no setuptools >= 77 can be had offline.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
DEAD_PROXY = "http://127.0.0.1:9"  # the discard port: any attempt to reach an index fails at once


def _setuptools_major() -> int:
    try:
        return int(importlib.metadata.version("setuptools").split(".")[0])
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return 0


def _build_wheel(tmp: Path) -> Path:
    src, out = tmp / "src", tmp / "wheels"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc")
    shutil.copytree(REPO / "endolab", src / "endolab", ignore=ignore)
    shutil.copytree(REPO / "tests", src / "tests", ignore=ignore)  # present, and must stay out of the wheel
    (src / "data").mkdir()
    shutil.copy2(REPO / "data" / "README.md", src / "data" / "README.md")
    shutil.copytree(REPO / "data" / "mphy0026_pivot", src / "data" / "mphy0026_pivot")
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-w", str(out), "-q"]
    env = {k: v for k, v in os.environ.items() if k.lower() not in ("no_proxy", "http_proxy", "https_proxy")}
    env.update(PIP_PROXY=DEAD_PROXY, PIP_RETRIES="0", PIP_TIMEOUT="2", PIP_NO_INPUT="1")
    if _setuptools_major() >= 77:
        cmd.append("--no-build-isolation")
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120, check=False)
    if run.returncode != 0 and "setuptools" in run.stderr and "matching distribution" in run.stderr:
        pytest.skip("building needs setuptools>=77: not in this interpreter, and no index reachable offline")
    assert run.returncode == 0, run.stderr
    (wheel,) = out.glob("endolab-*.whl")
    return wheel


def _run(args: list[str], cwd: Path, site: Path, **extra_env: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ENDOLAB_")}
    env.update(PYTHONPATH=str(site), ENDOLAB_FIGURES_DIR=str(cwd / "figures"), **extra_env)
    return subprocess.run(args, cwd=cwd, capture_output=True, text=True, env=env, timeout=120, check=False)


CHECK = r"""
import json, sys
import endolab, endolab.experiments.oblique, endolab.experiments.board_motion
import endolab.experiments.progressive as prog
from endolab.errors import InputError
from endolab.io.datasets import data_dir, load_pivot_mphy0026
out = {"file": endolab.__file__, "errors": []}
for f in (data_dir, load_pivot_mphy0026, prog.default_session_path):
    try:
        out["loaded"] = str(f())
    except InputError as exc:
        out["errors"].append(str(exc))
out["pivot_shape"] = load_pivot_mphy0026(folder=sys.argv[1])[1].shape
json.dump(out, sys.stdout)
"""


def test_a_built_wheel_installs_and_runs_outside_the_checkout(tmp_path):
    wheel = _build_wheel(tmp_path)
    version = wheel.name.split("-")[1]
    names = zipfile.ZipFile(wheel).namelist()
    # exactly the package's modules, every subpackage with them, and its metadata: no tests/, no data/
    assert all(n.startswith(("endolab/", f"endolab-{version}.dist-info/")) for n in names), names
    source = {p.relative_to(REPO).as_posix() for p in (REPO / "endolab").rglob("*.py")}
    assert {n for n in names if n.startswith("endolab/")} == source
    assert {"endolab/io/ndi/__init__.py", "endolab/sim/ndi_device/__init__.py"} <= source
    assert f"endolab-{version}.dist-info/entry_points.txt" in names

    site, cwd = tmp_path / "site", tmp_path / "elsewhere"
    cwd.mkdir()
    install = [sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target", str(site)]
    run = subprocess.run([*install, str(wheel)], capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 0, run.stderr

    pivot = str(REPO / "data" / "mphy0026_pivot")
    run = _run([sys.executable, "-c", CHECK, pivot], cwd, site)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert Path(out["file"]).resolve() == (site / "endolab" / "__init__.py").resolve()
    assert "loaded" not in out and len(out["errors"]) == 3  # no data beside an installed package
    assert all("data folder was not found" in e and "ENDOLAB_DATA=" in e for e in out["errors"])
    assert out["pivot_shape"] == [1151, 4, 4]  # an explicit folder= still loads

    run = _run([sys.executable, "-c", CHECK, pivot], cwd, site, ENDOLAB_DATA=str(REPO / "data"))
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["errors"] == [] and out["loaded"] == str(REPO / "data" / "progressive_002")

    for cmd in ([str(site / "bin" / "endolab")], [sys.executable, "-m", "endolab"]):
        run = _run([*cmd, "--version"], cwd, site)
        assert (run.returncode, run.stdout, run.stderr) == (0, f"endolab {version}\n", "")
    assert list(cwd.iterdir()) == []  # nothing written where it ran
