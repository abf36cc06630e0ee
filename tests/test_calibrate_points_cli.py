"""``endolab calibrate invariant-point`` end to end on the shipped session ``data/progressive_002``:
paper 002's own loaders and dot measurement make the inputs, io writes them to files, the command
calibrates, and its file must hold what paper 002's batch solve gives on the same frames (and be near
the session's ground truth); then the bad inputs, each one line with its exit status and nothing left."""

from __future__ import annotations

import json

import numpy as np
import pytest

from endolab.cli import main
from endolab.cli.failures import EXIT
from endolab.io.calibration_files import read_calibration
from endolab.io.calibration_inputs import read_points, write_points
from endolab.io.seqfile import write_seq_mha
from tests.helpers.cli import one_error_line as _one_error_line


@pytest.fixture(scope="module")
def session():
    """Paper 002's calibration frames of the shipped session: poses, dot positions, the truth."""
    from endolab.experiments.progressive.calibration import measure_dots, split_frames
    from endolab.experiments.progressive.sources import dataset_params, default_session_path, load_acquisition

    acq = load_acquisition(default_session_path())
    params = dataset_params()
    dots = measure_dots(acq, params)
    _, cal = split_frames(params)
    return acq.T_tracker_scope[cal], dots.p_left_mm[cal], acq.truth


def _inputs(tmp_path, T, p, points_name="dot.csv"):
    poses = write_seq_mha(tmp_path / "scope.seq.mha", np.arange(len(T)) * 0.1, {"scope": T})
    return poses, write_points(tmp_path / points_name, p)


def test_points_files_round_trip(tmp_path):
    P = np.random.default_rng(1).normal(size=(6, 3)) * 100
    P[3] = np.nan
    for suffix in ("csv", "txt", "npy"):
        np.testing.assert_array_equal(read_points(write_points(tmp_path / f"p.{suffix}", P)), P)


def test_invariant_point_on_the_shipped_session_matches_paper_002(tmp_path, capsys, session):
    from endolab.solvers.invariant_point import solve_invariant_point

    T, p, truth = session
    poses, points = _inputs(tmp_path, T, p)
    out, report = tmp_path / "he.json", tmp_path / "he.html"
    argv = ["calibrate", "invariant-point", "--scope-poses", str(poses), "--points", str(points)]
    assert main([*argv, "--out", str(out), "--report", str(report)]) == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "frames: 60 of 60" in text and "Cramer-Rao bound" in text
    # paper 002's batch table calls the solver exactly so (tables.batch_table, loss "linear")
    ref = solve_invariant_point(T, p, loss="linear")
    rec = read_calibration(out)
    np.testing.assert_allclose(rec.transforms["T_scope_cam"], ref.T_scope_cam, atol=1e-6)
    np.testing.assert_allclose(rec.transforms["T_tracker_point"][:3, 3], ref.p_tracker_point, atol=1e-6)
    # and near the session's truth (measured: 0.28 mm on the dot, 0.33 mm on t_scope_cam)
    assert np.linalg.norm(ref.p_tracker_point - truth["p_tracker_dot"]) < 1.0
    np.testing.assert_allclose(ref.T_scope_cam[:3, 3], truth["T_scope_left"][:3, 3], atol=1.0)
    prov = rec.provenance
    assert prov["procedure"] == "invariant-point" and prov["n_frames_read"] == 60
    assert 0 < prov["bound"]["rmse_p_tracker_point_mm"] < 1.0 and prov["data_sha256"]
    page = report.read_text()
    assert '<img src="he.png"' in page and "Cramer-Rao" in page
    assert (tmp_path / "he.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_invariant_point_robust_loss_flags_a_glitch_and_missing_dots_are_dropped(tmp_path, capsys, session):
    T, p, _ = session
    T = T.copy()
    T[7, :3, 3] += 5.0  # a 5 mm tracker glitch
    p = p.copy()
    p[3] = np.nan  # the dot not found in one frame
    poses, points = _inputs(tmp_path, T, p, "dot.npy")
    out = tmp_path / "he.json"
    argv = ["calibrate", "invariant-point", "--scope-poses", str(poses), "--points", str(points)]
    assert main([*argv, "--loss", "cauchy", "--out", str(out), "--quiet"]) == 0, capsys.readouterr().err
    assert "frames: 59 of 60" in capsys.readouterr().out
    rec = read_calibration(out)
    assert rec.provenance["n_frames_incomplete"] == 1 and rec.provenance["n_outliers"] >= 1
    assert json.dumps(rec.provenance["solvers"][0]["loss"]) == '"cauchy"'
    tfm = tmp_path / "he.tfm"  # an ITK file holds one transform: a one-line input error, nothing written
    assert main([*argv, "--out", str(tfm), "--quiet"]) == EXIT["input"]
    _one_error_line(capsys, "holds 2 transforms", "--transform")
    assert not tfm.exists()


def test_invariant_point_bad_inputs_are_one_line_and_leave_nothing(tmp_path, capsys, session):
    T, p, _ = session
    poses, points = _inputs(tmp_path, T, p[:-1])
    out = tmp_path / "he.json"
    base = ["calibrate", "invariant-point", "--scope-poses", str(poses), "--out", str(out), "--quiet"]
    assert main([*base, "--points", str(points)]) == EXIT["input"]
    _one_error_line(capsys, "endolab calibrate invariant-point: error:", "60 scope poses but 59 points")
    assert main([*base, "--points", str(tmp_path / "none.csv")]) == EXIT["input"]
    _one_error_line(capsys, "does not exist", "--points")
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n4 5\n")
    assert main([*base, "--points", str(bad)]) == EXIT["data"]
    _one_error_line(capsys, "line 2 has 2 values")
    _, few = _inputs(tmp_path, T, np.where(np.arange(60)[:, None] < 4, p, np.nan), "few.csv")
    assert main([*base, "--points", str(few)]) == EXIT["input"]
    _one_error_line(capsys, "4 frames with both", "at least 5")
    assert not out.exists() and not list(tmp_path.glob(".*tmp*"))
