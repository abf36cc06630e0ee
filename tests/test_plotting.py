"""Matplotlib style, save functions with provenance sidecars, and off-screen pyvista scenes."""

import csv
import io
import json
import os
import re
import subprocess
import sys
import textwrap

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from endolab import se3
from endolab.errors import EndolabError, InputError
from endolab.plotting import (
    OKABE_ITO,
    save_figure,
    save_scene,
    save_table,
    style,
    table_to_markdown,
    use_style,
)
from endolab.plotting import scene as scene_mod
from endolab.plotting.scene import Scene

WHITE = np.array([255, 255, 255])
ORANGE = np.array([230, 159, 0])
BLUE = np.array([0, 114, 178])


@pytest.fixture
def figdir(tmp_path, monkeypatch):
    out = tmp_path / "figures"
    monkeypatch.setenv("ENDOLAB_FIGURES_DIR", str(out))
    return out


def _figure() -> Figure:
    fig = Figure()
    ax = fig.add_subplot()
    ax.plot([0, 1, 2], [0.1, 0.4, 0.2], label="rot_err_deg")
    return fig


# ---- style ------------------------------------------------------------------------------------------


def test_style_context_applies_and_restores():
    before = mpl.rcParams["figure.dpi"], mpl.rcParams["axes.prop_cycle"]
    with style():
        assert mpl.rcParams["figure.dpi"] == 150 and mpl.rcParams["savefig.dpi"] == 150
        assert mpl.rcParams["axes.grid"] and mpl.rcParams["figure.constrained_layout.use"]
        colours = [c["color"] for c in mpl.rcParams["axes.prop_cycle"]]
        assert set(colours) == set(OKABE_ITO.values()) and colours[-1] == OKABE_ITO["yellow"]
    assert (mpl.rcParams["figure.dpi"], mpl.rcParams["axes.prop_cycle"]) == before


def test_use_style_returns_what_it_replaced():
    with mpl.rc_context():
        mpl.rcParams["figure.dpi"] = 72
        previous = use_style()
        assert mpl.rcParams["figure.dpi"] == 150 and previous["figure.dpi"] == 72
        mpl.rcParams.update(previous)
        assert mpl.rcParams["figure.dpi"] == 72


# ---- save_figure ------------------------------------------------------------------------------------


def test_save_figure_writes_png_pdf_and_a_sidecar_for_each(figdir):
    params = {"n_views": np.int64(20), "noise_mm": 0.3, "T_tracker_grid": np.eye(4)}
    with style():
        paths = save_figure(_figure(), "fig3_rot_err", parameters=params, seed=11)
    assert [p.name for p in paths] == [
        "fig3_rot_err.png",
        "fig3_rot_err.pdf",
        "fig3_rot_err.png.json",
        "fig3_rot_err.pdf.json",
    ]
    assert sorted(p.name for p in figdir.iterdir()) == sorted(p.name for p in paths)
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert paths[1].read_bytes()[:5] == b"%PDF-"
    with Image.open(paths[0]) as im:  # 6.4 x 4.0 in at 150 dpi, give or take bbox_inches="tight"
        assert np.allclose(im.info["dpi"], 150, atol=0.5)
        assert abs(im.size[0] - 960) < 60 and abs(im.size[1] - 600) < 60
    side = json.loads(paths[2].read_text())
    assert side["files"] == ["fig3_rot_err.png", "fig3_rot_err.pdf"] and side["file"] == "fig3_rot_err.png"
    assert json.loads(paths[3].read_text())["file"] == "fig3_rot_err.pdf"
    assert side["parameters"] == {"n_views": 20, "noise_mm": 0.3, "T_tracker_grid": np.eye(4).tolist()}
    assert side["seed"] == 11 and "commit" in side["git"] and side["mode"] in ("fast", "full")
    assert side["packages"]["matplotlib"] == mpl.__version__


@pytest.mark.parametrize(
    ("name", "match"),
    [
        ("fig 3", r"contains spaces.*e\.g\. 'fig_3'"),
        ("out/fig3", r"contains path separators.*e\.g\. 'out_fig3'"),
        ("fig3.png", r"contains dots \(the extension comes from formats\).*e\.g\. 'fig3'"),
        ("..\\fig3", "path separators"),
        ("", "bare file stem"),
        ("_hidden", "bare file stem"),
        ("fig#3", r"characters other than letters, digits"),
    ],
)
def test_bad_names_are_rejected_with_a_suggestion(figdir, name, match):
    with pytest.raises(InputError, match=match):
        save_figure(_figure(), name)
    with pytest.raises(InputError, match=match):
        save_table([{"a": 1}], name)
    assert not figdir.exists() or not any(figdir.iterdir())


def test_save_figure_argument_contracts(figdir):
    with pytest.raises(InputError, match="fig must be a matplotlib Figure"):
        save_figure(np.zeros((2, 2)), "f")
    with pytest.raises(InputError, match=r"formats \['tiff2'\] are not supported"):
        save_figure(_figure(), "f", formats=("png", "tiff2"))
    with pytest.raises(InputError, match="sidecar"):
        save_figure(_figure(), "f", formats=("png", "json"))
    with pytest.raises(InputError, match=r"parameters\['fn'\] is a builtin_function_or_method"):
        save_figure(_figure(), "f", parameters={"fn": print})
    assert not figdir.exists() or not any(figdir.iterdir())  # nothing written on bad input


# ---- save_table -------------------------------------------------------------------------------------

ROWS = [
    {"method": "AX=XB", "n_views": 10, "rot_err_deg": 0.123456789, "trans_err_mm": 1.5},
    {"method": "AX=BYC", "n_views": 200, "rot_err_deg": 0.0421, "trans_err_mm": 12.25},
    {"method": "invariant|point", "n_views": 3, "rot_err_deg": 1.0 / 3.0, "trans_err_mm": np.float32(0.75)},
]


def _md_rows(text: str) -> list[list[str]]:
    """Cells of a Markdown table, split on unescaped pipes."""
    return [[c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]] for line in text.strip().splitlines()]


def test_save_table_csv_reads_back_exactly(figdir):
    paths = save_table(ROWS, "table2_errors", parameters={"noise_mm": 0.2}, seed=5)
    assert [p.name for p in paths] == [
        "table2_errors.csv",
        "table2_errors.md",
        "table2_errors.csv.json",
        "table2_errors.md.json",
    ]
    rows = list(csv.DictReader(io.StringIO(paths[0].read_text())))
    assert [r["method"] for r in rows] == ["AX=XB", "AX=BYC", "invariant|point"]
    assert [int(r["n_views"]) for r in rows] == [10, 200, 3]
    assert [float(r["rot_err_deg"]) for r in rows] == [0.123456789, 0.0421, 1.0 / 3.0]  # full precision
    assert [float(r["trans_err_mm"]) for r in rows] == [1.5, 12.25, 0.75]
    side = json.loads(paths[2].read_text())
    assert side["files"] == ["table2_errors.csv", "table2_errors.md"] and side["seed"] == 5


def test_save_table_markdown_is_aligned_and_formatted(figdir):
    md = save_table(ROWS, "t", formats=("md",), float_format=".3f")[0].read_text()
    lines = md.strip().splitlines()
    assert len({len(line) for line in lines}) == 1, "columns are padded to equal width"
    header, rule, *body = _md_rows(md)
    assert header == ["method", "n_views", "rot_err_deg", "trans_err_mm"]
    assert rule[0].startswith(":") and all(r.endswith(":") for r in rule[1:])  # numbers right-aligned
    assert [b[0] for b in body] == ["AX=XB", "AX=BYC", "invariant\\|point"]
    assert [int(b[1]) for b in body] == [10, 200, 3]
    assert [b[2] for b in body] == ["0.123", "0.042", "0.333"]
    np.testing.assert_allclose([float(b[3]) for b in body], [1.5, 12.25, 0.75], atol=5e-4)


def test_table_forms_dict_of_columns_and_missing_cells(figdir):
    cols = {"n": np.arange(3), "err_mm": np.array([0.5, 0.25, np.nan])}
    md = table_to_markdown(cols, float_format=lambda x: f"{x:.1e}")
    body = _md_rows(md)[2:]
    assert [b[1] for b in body] == ["5.0e-01", "2.5e-01", "nan"]
    csv_path = save_table([{"a": 1}, {"b": 2.5}], "sparse", formats="csv")[0]
    assert csv_path.read_text() == "a,b\n1,\n,2.5\n"


def test_save_table_contracts(figdir):
    with pytest.raises(InputError, match="same length"):
        save_table({"a": [1, 2], "b": [1]}, "t")
    with pytest.raises(InputError, match=r"table\[1\] must be a dict"):
        save_table([{"a": 1}, [2]], "t")
    with pytest.raises(InputError, match="list of dicts"):
        save_table("a,b", "t")
    with pytest.raises(InputError, match="no columns"):
        save_table([], "t")
    with pytest.raises(InputError, match=r"column 'a', row 0 is a dict"):
        save_table([{"a": {}}], "t")
    with pytest.raises(InputError, match="float_format '.3q' is not a valid format spec"):
        save_table(ROWS, "t", float_format=".3q")
    with pytest.raises(InputError, match=r"formats \['xlsx'\] are not supported"):
        save_table(ROWS, "t", formats=("xlsx",))
    assert not figdir.exists() or not any(figdir.iterdir())


def test_save_table_accepts_a_dataframe(figdir):
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame(ROWS).set_index("method")
    df["note"] = ["a", None, "c"]
    df["n_views"] = pd.array([10, None, 3], dtype="Int64")
    rows = list(csv.DictReader(io.StringIO(save_table(df, "df", formats="csv")[0].read_text())))
    assert [r["method"] for r in rows] == ["AX=XB", "AX=BYC", "invariant|point"]  # the index comes first
    assert [float(r["rot_err_deg"]) for r in rows] == [0.123456789, 0.0421, 1.0 / 3.0]
    assert [r["note"] for r in rows] == ["a", "", "c"] and [r["n_views"] for r in rows] == ["10", "", "3"]


# ---- 3-D scenes -------------------------------------------------------------------------------------


def _board_image() -> np.ndarray:
    """80 x 120 px: the top-left quadrant orange, the rest blue."""
    img = np.empty((80, 120, 3), np.uint8)
    img[:] = BLUE
    img[:40, :60] = ORANGE
    return img


def _near(pixels: np.ndarray, colour: np.ndarray, tol: float = 30) -> bool:
    return bool(np.abs(pixels.reshape(-1, 3).astype(float).mean(axis=0) - colour).max() < tol)


def test_scene_renders_off_screen_to_a_png_of_the_requested_size(tmp_path):
    T_world_grid = se3.from_R_t(np.eye(3), [-60.0, -40.0, 0.0])  # board centred on the world origin
    scene = (
        Scene(window_size=(320, 240))
        .add_frame(np.eye(4), "world", size_mm=30)
        .add_board(T_world_grid, image=_board_image(), px_per_mm=1.0, label="grid")
        .add_volume(
            se3.from_R_t(np.eye(3), [0, 0, -400.0]),
            near_mm=100,
            far_mm=300,
            half_angle_x_rad=0.4,
            half_angle_y_rad=0.3,
        )
    )
    path = scene.screenshot(tmp_path / "setup.png", window_size=(400, 300))
    with Image.open(path) as im:
        assert im.size == (400, 300)
        assert np.asarray(im.convert("RGB")).astype(float).var() > 0


def test_board_texture_lies_where_the_board_is_and_upright(tmp_path):
    # Camera on the grid's -z side looking along +z with -y up: the view of a camera facing the
    # board, so the image must appear upright (its orange top-left quadrant top-left on screen).
    scene = (
        Scene(window_size=(300, 200))
        .add_board(np.eye(4), image=_board_image(), px_per_mm=1.0, corner_grid_mm=(-60, -40))
        .look_at([0, 0, -300], [0, 0, 0], view_up=(0, -1, 0))
    )
    img = scene.render()
    assert img.shape == (200, 300, 3) and img.dtype == np.uint8
    h, w = img.shape[:2]
    assert _near(img[:5, :5], WHITE), "the corners of the view are background"
    assert _near(img[h // 2 - 15 : h // 2 - 5, w // 2 - 15 : w // 2 - 5], ORANGE)  # just up-left of centre
    assert _near(img[h // 2 + 5 : h // 2 + 15, w // 2 + 5 : w // 2 + 15], BLUE)
    assert _near(img[h // 2 - 15 : h // 2 - 5, w // 2 + 5 : w // 2 + 15], BLUE)


def test_plain_board_tool_endoscope_points_lines_render(figdir):
    T_world_tool = se3.from_R_t(se3.exp_so3([0.2, 0.1, 0.0]), [0, 0, 50])
    scene = (
        Scene(window_size=(200, 150))
        .add_board(np.eye(4), size_mm=(100, 80), color=OKABE_ITO["sky_blue"])
        .add_tool(T_world_tool, [[0, 0, 0], [40, 0, 0], [0, 30, 0], [25, 50, 0]], "tool")
        .add_endoscope(
            se3.from_R_t(np.eye(3), [50, 40, 100]),
            length_mm=120,
            diameter_mm=8,
            oblique_rad=np.radians(30),
            view_roll_rad=0.5,
            label="scope",
        )
        .add_points([[0, 0, 0], [100, 80, 0]], labels=["p0", "p1"])
        .add_lines([[0, 0, 0]], [[100, 80, 0]], label="diagonal")
    )
    paths = save_scene(scene, "setup_3d", parameters={"view": "iso"}, seed=2)
    assert [p.name for p in paths] == ["setup_3d.png", "setup_3d.png.json"]
    with Image.open(paths[0]) as im:
        assert im.size == (200, 150) and np.asarray(im).astype(float).var() > 0
    assert json.loads(paths[1].read_text())["files"] == ["setup_3d.png"]


def test_volume_from_vertices_and_rendering_twice_gives_the_same_image():
    v = np.array([[x, y, z] for z in (-950.0, -2400.0) for x in (-1, 1) for y in (-1, 1)])
    v[:, :2] *= np.where(v[:, 2:] < -2000, 700.0, 300.0)
    scene = Scene(window_size=(160, 120)).add_volume(np.eye(4), vertices_tracker_mm=v, label="Polaris-like")
    first, second = scene.render(), scene.render()
    assert first.var() > 0 and np.array_equal(first, second)


def test_scene_contracts(tmp_path):
    scene = Scene()
    with pytest.raises(InputError, match=r"T_world_frame\[\.\.\., :3, :3\] is not a rotation.*det = -1"):
        scene.add_frame(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match=r"T_world_grid must have shape \(4, 4\)"):
        scene.add_board(np.eye(4)[None], size_mm=(10, 10))
    sheared = np.eye(4)
    sheared[0, 1] = 0.2
    with pytest.raises(InputError, match="T_world_tool.*not a rotation"):
        scene.add_tool(sheared, [[0, 0, 0]])
    with pytest.raises(InputError, match="needs near_mm, far_mm"):
        scene.add_volume(np.eye(4), near_mm=10)
    with pytest.raises(InputError, match="far_mm must exceed near_mm"):
        scene.add_volume(np.eye(4), near_mm=10, far_mm=5, half_angle_x_rad=0.3, half_angle_y_rad=0.3)
    with pytest.raises(InputError, match="half_angle_x_rad must be below"):
        scene.add_volume(np.eye(4), near_mm=1, far_mm=5, half_angle_x_rad=2.0, half_angle_y_rad=0.3)
    with pytest.raises(InputError, match="not all in one plane"):
        scene.add_volume(np.eye(4), vertices_tracker_mm=[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    with pytest.raises(InputError, match="pass px_per_mm"):
        scene.add_board(np.eye(4), image=_board_image())
    with pytest.raises(InputError, match="size_mm=\\(width_mm, height_mm\\)"):
        scene.add_board(np.eye(4))
    with pytest.raises(InputError, match="oblique_rad must be below"):
        scene.add_endoscope(np.eye(4), oblique_rad=np.pi)
    with pytest.raises(InputError, match="ends_world_mm has 2"):
        scene.add_lines(np.zeros((1, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError, match="labels has 1 entries for 2 points"):
        scene.add_points(np.zeros((2, 3)), labels=["a"])
    with pytest.raises(InputError, match="window_size must be two positive integers"):
        Scene(window_size=(0, 10))
    with pytest.raises(InputError, match="scene is empty"):
        scene.render()
    with pytest.raises(InputError, match="path must end in .png"):
        scene.add_points(np.zeros((1, 3))).screenshot(tmp_path / "a.jpg")


def test_off_screen_decision(monkeypatch):
    pv = scene_mod._pyvista()
    monkeypatch.setattr(pv, "OFF_SCREEN", False)
    monkeypatch.setenv("PYVISTA_OFF_SCREEN", "true")
    monkeypatch.setenv("DISPLAY", ":0")
    assert scene_mod.off_screen()
    monkeypatch.setenv("PYVISTA_OFF_SCREEN", "false")
    assert not scene_mod.off_screen(), "a display and no request: on-screen"
    monkeypatch.setattr(pv, "OFF_SCREEN", True)
    assert scene_mod.off_screen(), "pyvista.OFF_SCREEN = True is honoured"
    monkeypatch.setattr(pv, "OFF_SCREEN", False)
    if sys.platform.startswith("linux"):
        monkeypatch.delenv("DISPLAY")
        monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
        assert scene_mod.off_screen(), "no display on Linux means off-screen"


def test_show_without_display_outside_a_notebook_says_what_to_do(monkeypatch):
    monkeypatch.setenv("PYVISTA_OFF_SCREEN", "true")
    with pytest.raises(EndolabError, match=r"use scene\.screenshot"):
        Scene().add_points(np.zeros((1, 3))).show()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the X fallback warning is Linux-only")
def test_headless_rendering_is_quiet(tmp_path):
    code = textwrap.dedent(
        """
        import numpy as np
        from endolab.plotting import Scene
        img = Scene(window_size=(64, 48)).add_frame(np.eye(4), "world").render()
        print(img.shape, img.var() > 0)
        """
    )
    unset = ("DISPLAY", "WAYLAND_DISPLAY", "VTK_DEFAULT_OPENGL_WINDOW")
    env = {k: v for k, v in os.environ.items() if k not in unset}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "(48, 64, 3) True"
    assert "bad X server" not in done.stderr and "WARN" not in done.stderr, done.stderr
