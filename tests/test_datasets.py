"""The real datasets in data/ load with the transform directions their loaders document, and real
pixels go through endolab's detector to the same corners SciKit-Surgery saved."""

from pathlib import Path

import cv2
import numpy as np
import pytest

import endolab.experiments.progressive as prog
from endolab import se3
from endolab.errors import InputError
from endolab.io import datasets
from endolab.io.datasets import load_bard_webcam, load_niftk_handeye, load_pivot_mphy0026, load_viking_handeye
from endolab.patterns import Chessboard

REPO_DATA = Path(__file__).resolve().parents[1] / "data"


def test_pivot_data():
    t_s, T = load_pivot_mphy0026()
    assert T.shape == (1151, 4, 4) and t_s[0] == 0 and np.all(np.diff(t_s) > 0)
    assert 20 < t_s[-1] < 120  # a pivoting session of about a minute


def test_niftk_chain_closes_on_model2world():
    for session in (0, 1):
        d = load_niftk_handeye(session)
        T_tracker_grid = d.T_tracker_scope @ d.saved["T_scope_cam/tsai"] @ d.T_cam_grid
        spread_mm = se3.trans_err_mm(T_tracker_grid, T_tracker_grid[0])
        assert spread_mm.max() < 15  # four views chained through a hand-eye result from the same views
        if session == 0:  # NifTK's model2world is the mean chain of this session's Tsai result
            mean_t = T_tracker_grid[:, :3, 3].mean(0)
            np.testing.assert_allclose(mean_t, d.saved["T_tracker_grid"][:3, 3], atol=1e-6)


def test_viking_axbyc_closes_with_the_inverted_handeye():
    d = load_viking_handeye()
    lhs = d.T_tracker_scope @ d.saved["T_scope_cam"]
    rhs = d.T_tracker_gridmarker @ d.saved["T_gridmarker_grid"] @ se3.inv(d.T_cam_grid)
    assert np.median(se3.trans_err_mm(lhs, rhs)) < 3  # the literal reading of the file gives ~117 mm
    literal = d.T_tracker_scope @ se3.inv(d.saved["T_scope_cam"])
    assert np.median(se3.trans_err_mm(literal, rhs)) > 50


def test_real_webcam_pixels_detect_to_scikit_surgery_corners():
    bard = load_bard_webcam()
    board = Chessboard(14, 10, 6.0)
    n_compared = 0
    for i in (0, 3, 6, 9):
        img = cv2.imread(str(bard.image_paths[i]), cv2.IMREAD_GRAYSCALE)
        det = board.detect(img)
        saved = bard.image_points[i]
        # ids may differ by the board's symmetries: compare each detected corner with the nearest saved one
        d = np.linalg.norm(det.image_points[:, None, :] - saved[None, :, :], axis=2).min(axis=1)
        assert det.n_corners >= 0.9 * len(saved)
        assert np.median(d) < 0.15 and d.max() < 0.6  # px: two sub-pixel refinements of real corners
        n_compared += det.n_corners
    assert n_compared > 400


def test_shipped_sessions_match_the_checksums_data_readme_states():
    """Every simulated session in data/ is the one its data/README.md row describes: the sha256 there is
    recomputed from the files (``endolab.io.session.session_checksum``)."""
    import re
    from pathlib import Path

    from endolab.io.session import session_checksum

    data = Path(__file__).resolve().parents[1] / "data"
    rows = re.findall(r"^\| `([\w]+)/` \|.*?sha256 `([0-9a-f]{64})`", (data / "README.md").read_text(), re.M)
    assert {name for name, _ in rows} >= {"oblique_000", "board_motion_001", "progressive_002"}
    for name, digest in rows:
        assert session_checksum(data / name) == digest, f"data/{name} differs from its data/README.md row"


def test_session_checksum_refuses_a_missing_folder(tmp_path):
    import pytest

    from endolab.errors import InputError
    from endolab.io.session import session_checksum, session_size_bytes

    with pytest.raises(InputError, match="session folder"):
        session_checksum(tmp_path / "nope")
    with pytest.raises(InputError, match="session folder"):
        session_size_bytes(tmp_path / "nope")


def test_shipped_sessions_load_and_verify_as_they_are():
    """The sessions in data/ predate the manifest's ``ended``: they read as "unknown", and every file
    passes the size, sha256 and line-count checks of their manifests (issue 16)."""
    from pathlib import Path

    from endolab.io.session import Session

    data = Path(__file__).resolve().parents[1] / "data"
    for name in ("oblique_000", "board_motion_001", "progressive_002"):
        s = Session(data / name, verify=True)
        assert s.problems == [] and s.notes == [] and s.closed, name
        assert s.ending.startswith("closed; how it ended is unknown"), name
        assert s.summary().splitlines()[0] == f"session {data / name}: {s.ending}"


# ---- where the data is found (issue 18: an installed endolab has no data/ beside it) ----------------


def test_data_dir_is_the_checkouts_data_or_endolab_data(tmp_path, monkeypatch):
    monkeypatch.delenv("ENDOLAB_DATA", raising=False)
    assert datasets.data_dir() == REPO_DATA
    monkeypatch.setenv("ENDOLAB_DATA", str(tmp_path))
    assert datasets.data_dir() == tmp_path
    monkeypatch.setenv("ENDOLAB_DATA", str(tmp_path / "nowhere"))
    with pytest.raises(InputError, match="ENDOLAB_DATA=.*nowhere is not a folder"):
        datasets.data_dir()


def test_an_installed_endolab_without_data_says_what_to_do(tmp_path, monkeypatch):
    monkeypatch.delenv("ENDOLAB_DATA", raising=False)
    site = tmp_path / "site-packages"  # the package as a wheel lays it out: no pyproject.toml, no data/
    monkeypatch.setattr(datasets, "__file__", str(site / "endolab" / "io" / "datasets.py"))
    with pytest.raises(InputError, match="data folder was not found.*ENDOLAB_DATA=.*folder="):
        load_pivot_mphy0026()
    with pytest.raises(InputError, match="data folder was not found"):
        prog.default_session_path()
    assert load_pivot_mphy0026(folder=REPO_DATA / "mphy0026_pivot")[1].shape == (1151, 4, 4)
    monkeypatch.setenv("ENDOLAB_DATA", str(REPO_DATA))
    assert load_viking_handeye().T_cam_grid.shape == (10, 4, 4)
    assert prog.default_session_path() == REPO_DATA / "progressive_002"


def test_a_loaders_folder_must_be_a_folder(tmp_path, monkeypatch):
    with pytest.raises(InputError, match="is not a folder: name the mphy0026_pivot dataset's folder"):
        load_pivot_mphy0026(folder=tmp_path / "absent")
    monkeypatch.setenv("ENDOLAB_DATA", str(tmp_path))
    with pytest.raises(InputError, match="endolab's data folder has no mphy0026_pivot"):
        load_pivot_mphy0026()
