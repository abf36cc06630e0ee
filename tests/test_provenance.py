"""Provenance records, JSON-safe conversion, sidecars and atomic writes (endolab.io.provenance)."""

import dataclasses
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from endolab.errors import InputError
from endolab.io import provenance as prov

ROOT = Path(__file__).resolve().parents[1]
HAS_GIT = shutil.which("git") is not None
KEYS = {
    "schema",
    "created_utc",
    "git",
    "python",
    "platform",
    "packages",
    "mode",
    "parameters",
    "grid",
    "seed",
}
SHA = re.compile(r"[0-9a-f]{40}")


def _git(cwd: Path, *args: str) -> str:
    env = {
        **os.environ,
        "GIT_AUTHOR_NAME": "t",
        "GIT_AUTHOR_EMAIL": "t@example.org",
        "GIT_COMMITTER_NAME": "t",
        "GIT_COMMITTER_EMAIL": "t@example.org",
    }
    return subprocess.run(
        ["git", "-C", str(cwd), *args], check=True, capture_output=True, text=True, env=env
    ).stdout.strip()


@dataclasses.dataclass(frozen=True)
class Board:
    size_mm: tuple
    square_mm: float


@dataclasses.dataclass(frozen=True)
class Params:
    board: Board
    T_tracker_grid: np.ndarray
    out: Path
    n_views: int = 10


# ---- provenance record ----------------------------------------------------------------------------


def test_provenance_has_every_key_and_is_plain_json():
    rec = prov.provenance({"n_views": np.int64(12), "noise_mm": np.float32(0.25)}, seed=7)
    assert set(rec) == KEYS
    assert rec["schema"] == prov.SCHEMA
    assert rec["created_utc"].endswith("+00:00")
    assert set(rec["packages"]) == {"numpy", "scipy", "opencv", "matplotlib", "pyvista", "endolab"}
    assert rec["packages"]["numpy"] == np.__version__
    assert rec["parameters"] == {"n_views": 12, "noise_mm": 0.25}
    assert type(rec["parameters"]["n_views"]) is int
    assert rec["seed"] == 7
    json.dumps(rec, allow_nan=False)


def test_provenance_records_this_checkouts_commit_or_says_why_not():
    git = prov.provenance()["git"]
    assert set(git) == {"commit", "dirty", "reason"}
    if git["commit"] is None:  # e.g. a fresh repository with no commit yet, or git missing
        assert git["reason"] and git["dirty"] is None
        if HAS_GIT and (ROOT / ".git").exists():
            has_head = (
                subprocess.run(
                    ["git", "-C", str(ROOT), "rev-parse", "--verify", "-q", "HEAD"], capture_output=True
                ).returncode
                == 0
            )
            assert not has_head, f"a commit exists but provenance says: {git['reason']}"
    else:
        assert SHA.fullmatch(git["commit"]) and isinstance(git["dirty"], bool) and git["reason"] is None
        if HAS_GIT:
            assert git["commit"] == _git(ROOT, "rev-parse", "HEAD")


@pytest.mark.skipif(not HAS_GIT, reason="git is not installed")
def test_git_state_follows_a_repository_from_empty_to_dirty(tmp_path):
    _git(tmp_path, "init", "-q")
    empty = prov.git_state(tmp_path)
    assert empty["commit"] is None and "no commit yet" in empty["reason"]
    (tmp_path / "a.txt").write_text("1\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    clean = prov.git_state(tmp_path)
    assert clean == {"commit": _git(tmp_path, "rev-parse", "HEAD"), "dirty": False, "reason": None}
    (tmp_path / "untracked.png").write_bytes(b"x")  # outputs being written do not make the tree dirty
    assert prov.git_state(tmp_path)["dirty"] is False
    (tmp_path / "a.txt").write_text("2\n")
    assert prov.git_state(tmp_path)["dirty"] is True


def test_git_state_never_raises(tmp_path, monkeypatch):
    assert "not a git checkout" in prov.git_state(tmp_path)["reason"]
    (tmp_path / ".git").mkdir()
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert "git is not installed" in prov.git_state(tmp_path)["reason"]

    def slow(*args, **kwargs):
        raise subprocess.TimeoutExpired(args[0], kwargs["timeout"])

    monkeypatch.setattr(prov.subprocess, "run", slow)
    state = prov.git_state(tmp_path)
    assert state["commit"] is None and "did not answer within" in state["reason"]


def test_missing_package_is_reported_not_raised(monkeypatch):
    monkeypatch.setitem(prov._PACKAGES, "opencv", ("no-such-distribution-xyz",))
    assert prov.package_versions()["opencv"] == "not installed"


def test_dataclass_parameters_and_seed_contract():
    p = Params(Board((9, 7), 20.0), np.eye(4), Path("data") / "s1", n_views=np.int32(4))
    rec = prov.provenance(p, seed=np.int64(3))
    assert rec["parameters"] == {
        "board": {"size_mm": [9, 7], "square_mm": 20.0},
        "T_tracker_grid": np.eye(4).tolist(),
        "out": str(Path("data") / "s1"),
        "n_views": 4,
    }
    assert rec["seed"] == 3 and type(rec["seed"]) is int
    with pytest.raises(InputError, match="parameters must be a dict or a dataclass"):
        prov.provenance([1, 2])
    for bad in (1.5, True, "42", np.random.default_rng(1)):
        with pytest.raises(InputError, match="seed must be the integer"):
            prov.provenance(seed=bad)


# ---- JSON-safe conversion -------------------------------------------------------------------------


def test_jsonable_converts_numpy_paths_and_non_finite_numbers():
    value = {
        "a": np.arange(3, dtype=np.uint8),
        "b": np.array([[1.5, np.nan], [np.inf, -np.inf]]),
        "c": np.bool_(True),
        "d": np.str_("x"),
        "e": (1, Path("/tmp/x")),
        "f": float("nan"),
    }
    out = prov.jsonable(value)
    assert out == {
        "a": [0, 1, 2],
        "b": [[1.5, "nan"], ["inf", "-inf"]],
        "c": True,
        "d": "x",
        "e": [1, "/tmp/x"],
        "f": "nan",
    }
    assert type(out["a"][0]) is int and type(out["c"]) is bool
    assert float(out["b"][1][0]) == np.inf  # non-finite values read back with float()
    json.dumps(out, allow_nan=False)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ({"board": {"square": object()}}, r"parameters\['board'\]\['square'\] is a object"),
        ({"grid": [1, {2, 3}]}, r"parameters\['grid'\]\[1\] is a set"),
        ({"z": 1 + 2j}, r"parameters\['z'\] is a complex"),
        ({"z": np.complex128(1j)}, r"parameters\['z'\] is a numpy complex128 scalar"),
        ({"z": np.zeros(2, complex)}, r"parameters\['z'\] is a numpy array of dtype complex128"),
        ({"lut": {3: "a"}}, r"parameters\['lut'\] has a key 3 of type int"),
    ],
)
def test_jsonable_rejects_what_json_cannot_hold_naming_the_key(value, match):
    with pytest.raises(InputError, match=match):
        prov.provenance(value)


# ---- sidecars and atomic writes -------------------------------------------------------------------


def test_sidecar_path_keeps_the_extension_so_no_two_outputs_share_one():
    assert prov.sidecar_path("figs/fig3.png") == Path("figs/fig3.png.json")
    assert prov.sidecar_path("figs/fig3.csv") == Path("figs/fig3.csv.json")  # was fig3.json for both
    assert prov.sidecar_path("figs/fig3") == Path("figs/fig3.json")
    with pytest.raises(InputError, match="already a .json file"):
        prov.sidecar_path("figs/fig3.json")


def test_write_sidecar_writes_readable_json_and_leaves_no_temporary(tmp_path):
    out = tmp_path / "fig3.png"
    rec = prov.provenance({"x": np.float64(2.0)}, seed=1)
    path = prov.write_sidecar(out, {**rec, "files": ["fig3.png"]})
    assert path == tmp_path / "fig3.png.json"
    back = json.loads(path.read_text())
    assert back["parameters"] == {"x": 2.0} and back["files"] == ["fig3.png"] and back["seed"] == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fig3.png.json"]
    with pytest.raises(InputError, match="provenance_dict must be a dict"):
        prov.write_sidecar(out, [1])


def test_writes_are_atomic_an_interrupted_write_keeps_the_old_file(tmp_path, monkeypatch):
    target = prov.write_text(tmp_path / "t.md", "old\n")
    prov.write_text(target, "new\n")
    assert target.read_text() == "new\n"

    def crash(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(prov.os, "replace", crash)
    with pytest.raises(OSError, match="disk full"):
        prov.write_bytes(target, b"partial")
    assert target.read_text() == "new\n"
    assert [p.name for p in tmp_path.iterdir()] == ["t.md"]  # the temporary file was removed


def test_write_rejects_missing_directory_and_wrong_types(tmp_path):
    with pytest.raises(InputError, match="does not exist; create it"):
        prov.write_bytes(tmp_path / "nope" / "a.png", b"x")
    with pytest.raises(InputError, match="data must be bytes"):
        prov.write_bytes(tmp_path / "a.png", "text")
    with pytest.raises(InputError, match="text must be a str"):
        prov.write_text(tmp_path / "a.md", b"x")


def test_sidecar_is_not_written_when_a_value_is_not_json_safe(tmp_path):
    with pytest.raises(InputError, match=r"provenance_dict\['parameters'\]"):
        prov.write_sidecar(tmp_path / "a.png", {"parameters": object()})
    assert list(tmp_path.iterdir()) == []


def test_the_record_says_fast_or_full_mode_and_the_grid(monkeypatch):
    monkeypatch.setenv("ENDOLAB_FAST", "1")
    rec = prov.provenance({"n": 3}, seed=2, grid={"noise_mm": np.array([0.1, 0.5])})
    assert rec["mode"] == "fast" and rec["grid"] == {"noise_mm": [0.1, 0.5]}
    monkeypatch.setenv("ENDOLAB_FAST", "0")
    assert prov.provenance()["mode"] == "full" and prov.provenance()["grid"] is None
    monkeypatch.delenv("ENDOLAB_FAST")
    assert prov.run_mode() == "full"
    with pytest.raises(InputError, match="grid must be a dict"):
        prov.provenance(grid=[1, 2])


def test_a_figure_and_a_table_under_one_name_keep_their_own_sidecars(tmp_path, monkeypatch):
    """About 15 notebook names hold a figure and a table: their one <name>.json was overwritten."""
    import hashlib

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from endolab.plotting import save_figure, save_table

    monkeypatch.setenv("ENDOLAB_FIGURES_DIR", str(tmp_path))
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    figure = save_figure(fig, "sweep", parameters={"drawn": "figure"}, seed=1, formats=("png",))
    plt.close(fig)
    table = save_table([{"x": 1}], "sweep", parameters={"drawn": "table"}, seed=2, grid={"x": [1]})
    assert [p.name for p in figure] == ["sweep.png", "sweep.png.json"]
    assert [p.name for p in table] == ["sweep.csv", "sweep.md", "sweep.csv.json", "sweep.md.json"]
    for out, side, drawn, seed in ((figure[0], figure[1], "figure", 1), (table[0], table[2], "table", 2)):
        back = json.loads(side.read_text())
        assert back["file"] == out.name and back["parameters"] == {"drawn": drawn} and back["seed"] == seed
        assert back["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
        assert back["bytes"] == out.stat().st_size and back["schema"] == "endolab.provenance/2"
    assert json.loads(table[3].read_text())["files"] == ["sweep.csv", "sweep.md"]
    assert json.loads(table[2].read_text())["grid"] == {"x": [1]}
    assert json.loads(figure[1].read_text())["grid"] is None
    assert not (tmp_path / "sweep.json").exists()


# ---- figures directory ----------------------------------------------------------------------------


def test_figures_dir_env_checkout_and_fallback(tmp_path, monkeypatch):
    monkeypatch.setenv("ENDOLAB_FIGURES_DIR", str(tmp_path / "env" / "figs"))
    assert prov.figures_dir() == tmp_path / "env" / "figs" and (tmp_path / "env" / "figs").is_dir()

    monkeypatch.delenv("ENDOLAB_FIGURES_DIR")
    checkout = tmp_path / "checkout"
    (checkout / ".git").mkdir(parents=True)
    monkeypatch.setattr(prov, "_package_root", lambda: checkout)
    assert prov.figures_dir() == checkout / "figures" and (checkout / "figures").is_dir()

    installed = tmp_path / "site-packages"
    installed.mkdir()
    monkeypatch.setattr(prov, "_package_root", lambda: installed)
    monkeypatch.chdir(tmp_path)
    assert prov.figures_dir() == tmp_path / "figures"


def test_package_root_is_the_parent_of_the_endolab_package():
    assert (prov._package_root() / "endolab" / "io" / "provenance.py").is_file()
    assert prov.checkout_root() in (None, prov._package_root())  # a git checkout, or an export of one
