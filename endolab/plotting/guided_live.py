"""A live display of a guided hand-eye session: the frame with its corners, the state, the poses so far.

:class:`LiveGuidanceView` is the ``on_status`` callback of
:func:`endolab.acquire.guided_hand_eye.calibrate_hand_eye_guided` (or of
:func:`endolab.experiments.guided_live.live_session`). On every frame it keeps the session's latest
state: the frame with its detected corners, the frame's state in words, the views taken (their tracked
poses and the loop's status after each). Shown in a Jupyter kernel (ipywidgets), it updates in place:

* the frame, its detected corners drawn (green when the whole pattern was found, orange when not) and a
  border in the state's colour, as a JPEG ``Image`` widget refreshed at most ``frame_hz`` times a second
  of wall time (and on every accepted view and at the stop), so that a 30 Hz camera costs little;
* a status line: the frame's state (moving, hold still, accepted, no pattern, scope not seen, too close to
  a view), the views taken, the predicted tip error against the tolerance, and the next instruction;
* the poses taken so far in 3-D (:func:`~endolab.plotting.guidance.plot_poses_3d`, through the latest
  estimate) beside the predicted error's history (:func:`~endolab.plotting.guidance.plot_error_history`,
  with the achieved error when a truth is given), one PNG redrawn after each accepted view only.

Without a kernel (a script, a test, ``show=False``) nothing is displayed and the state is kept all the
same; :meth:`~LiveGuidanceView.frame_figure`, :meth:`~LiveGuidanceView.poses_figure` and
:meth:`~LiveGuidanceView.error_figure` draw it at the end for :func:`~endolab.plotting.save_figure`.

It draws what the loop gives it: the estimate, the predicted error and the instruction are the loop's
:class:`~endolab.acquire.guided_status.ViewStatus`; the achieved error, known only in a simulation, comes
from the caller's ``achieved_tip_mm`` (e.g. :func:`endolab.experiments.guided_live.achieved_tip_mm`).
"""

from __future__ import annotations

import html
import importlib.util
import io
import math
import time
from collections.abc import Callable

import cv2
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from .. import se3
from .._validate import as_float_array, check_positive
from ..acquire.guided_status import FrameStatus, ViewStatus
from ..acquire.view_gate import ACCEPTED, HOLDING, MOVING, NO_PATTERN, SCOPE_NOT_SEEN, TOO_CLOSE
from ..errors import InputError
from .display import in_notebook
from .guidance import plot_error_history, plot_poses_3d
from .images import plot_image
from .style import OKABE_ITO

__all__ = ["FRAME_HZ", "WIDTH_PX", "STATE_COLOURS", "LiveGuidanceView", "progress_lines", "draw_frame"]

FRAME_HZ = 5.0
"""Most frame refreshes of the display per second of wall time."""
WIDTH_PX = 480
"""Width of the frame shown live (px; the frame is scaled down to it, never up)."""
STATE_COLOURS = {
    ACCEPTED: OKABE_ITO["bluish_green"],
    HOLDING: OKABE_ITO["yellow"],
    MOVING: OKABE_ITO["orange"],
    TOO_CLOSE: OKABE_ITO["sky_blue"],
    NO_PATTERN: OKABE_ITO["vermillion"],
    SCOPE_NOT_SEEN: OKABE_ITO["vermillion"],
}
"""The colour of each frame state (Okabe-Ito), for the frame's border and the status line."""


def _bgr(hex_colour: str) -> tuple[int, int, int]:
    r, g, b = (int(hex_colour[i : i + 2], 16) for i in (1, 3, 5))
    return b, g, r


def draw_frame(
    image, image_points=None, state: str | None = None, *, width_px: int | None = None
) -> np.ndarray:
    """A frame with its detected corners circled and a border in the state's colour (OpenCV drawing).

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
        Grey or BGR.
    image_points : array_like, shape (N, 2), optional
        Detected corners (px, in ``image``).
    state : str, optional
        The frame's state (:data:`endolab.acquire.view_gate.STATES`): the border's colour; the corners are
        green in ``hold still`` / ``accepted`` (the whole pattern found), orange otherwise.
    width_px : int, optional
        Scale the frame down to this width (px) first; never up.

    Returns
    -------
    numpy.ndarray, shape (H', W', 3), uint8
        A new BGR image.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise InputError(f"image must be a uint8 (H, W) or (H, W, 3) frame; got {img.dtype} {img.shape}")
    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img.copy()
    scale = 1.0 if width_px is None else min(1.0, float(width_px) / img.shape[1])
    if scale < 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    if image_points is not None:
        uv = as_float_array(image_points, "image_points", (None, 2)) * scale
        colour = _bgr(OKABE_ITO["bluish_green" if state in (HOLDING, ACCEPTED) else "orange"])
        r = max(2.0, 5.0 * scale)
        for u, v in np.round(uv * 16).astype(int):  # 4 fractional bits: sub-pixel centres
            cv2.circle(img, (int(u), int(v)), int(r * 16), colour, 2, cv2.LINE_AA, shift=4)
    if state in STATE_COLOURS:
        t = max(2, img.shape[1] // 120)
        cv2.rectangle(img, (0, 0), (img.shape[1] - 1, img.shape[0] - 1), _bgr(STATE_COLOURS[state]), 2 * t)
    return img


def progress_lines(status: FrameStatus) -> tuple[str, str]:
    """The status in two lines: the frame's state, then where the calibration stands and what to do next.

    Returns
    -------
    (str, str)
        E.g. ``("hold still: hold still 0.2/0.5 s", "7 views | predicted tip error 0.214 mm, tolerance
        0.125 mm | next: tilt about ...")``.
    """
    state = status.state if status.detail in ("", status.state) else f"{status.state}: {status.detail}"
    v, n = status.view, status.n_views
    parts = [f"{n} view{'' if n == 1 else 's'}"]
    if v is None:
        parts.append("hold the scope still with the whole pattern in view")
    else:
        if math.isfinite(v.predicted_tip_mm):
            parts.append(f"predicted tip error {v.predicted_tip_mm:.3f} mm, tolerance {v.tolerance_mm:g} mm")
        parts.append(v.instruction if v.stop else f"next: {v.instruction}")
    return state, " | ".join(parts)


def _widgets_wanted(show: bool | None) -> bool:
    """``show``, or by default: in a Jupyter kernel with ipywidgets installed."""
    have = importlib.util.find_spec("ipywidgets") is not None
    if show is None:
        return have and in_notebook()
    if show and not have:
        raise InputError("show=True needs ipywidgets: pip install -e '.[notebooks]' (or pass show=False)")
    return bool(show)


class LiveGuidanceView:
    """The live display of a guided hand-eye session, called with each frame's :class:`FrameStatus`.

    Parameters
    ----------
    pattern : Chessboard or CharucoBoard
        The session's pattern (its ``points_grid``, mm, drawn in 3-D through the estimate).
    achieved_tip_mm : callable(ViewStatus) -> float, optional
        The achieved tip error of a view's estimate (mm), when a truth is known (a simulation); called
        once per accepted view. Without it only the predicted error is drawn.
    frame_hz : float
        Most frame refreshes per second of wall time (the status line refreshes with the frame).
    width_px : int
        Width of the frame shown (px).
    show : bool, optional
        Display ipywidgets. Default: in a Jupyter kernel. ``True`` outside one builds and updates the
        widgets (``widget``) without displaying them.
    clock : callable() -> float
        Wall time (s) of the refresh throttle (default ``time.monotonic``).

    Attributes
    ----------
    status : FrameStatus or None
        The latest frame's status.
    image, image_points : numpy.ndarray or None
        The latest frame with an image, and its detected corners (px; None when none were found).
    poses : list of numpy.ndarray, shape (4, 4)
        ``T_tracker_scope`` of each view taken (mm).
    history : list of ViewStatus
        The loop's status after each view.
    achieved_mm : list of float
        The achieved tip error after each view (NaN without ``achieved_tip_mm``).
    n_frames, n_refreshes, n_redraws : int
        Frames seen, frame refreshes and plot redraws (shown, or due when not shown).
    widget : ipywidgets.Box or None
    """

    def __init__(
        self,
        pattern,
        *,
        achieved_tip_mm: Callable[[ViewStatus], float] | None = None,
        frame_hz: float = FRAME_HZ,
        width_px: int = WIDTH_PX,
        show: bool | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.points_grid = as_float_array(
            getattr(pattern, "points_grid", None), "pattern.points_grid", (None, 3)
        )
        if achieved_tip_mm is not None and not callable(achieved_tip_mm):
            raise InputError(
                f"achieved_tip_mm must be a callable taking a ViewStatus, or None; got {achieved_tip_mm!r}"
            )
        self.achieved_tip_mm, self.clock = achieved_tip_mm, clock
        self.frame_hz = check_positive(frame_hz, "frame_hz")
        self.width_px = int(check_positive(width_px, "width_px"))
        self.status: FrameStatus | None = None
        self.image = self.image_points = None
        self.poses: list[np.ndarray] = []
        self.history: list[ViewStatus] = []
        self.achieved_mm: list[float] = []
        self.n_frames = self.n_refreshes = self.n_redraws = 0
        self._t_refresh = -math.inf
        self.widget = self._build() if _widgets_wanted(show) else None
        self._displayed = False

    # ---- the callback ----------------------------------------------------------------------------

    def __call__(self, status: FrameStatus) -> None:
        """Take one frame's status: keep it, and refresh what is shown (throttled; plots on views only)."""
        if not isinstance(status, FrameStatus):
            raise InputError(
                f"LiveGuidanceView takes the loop's FrameStatus records; got {type(status).__name__}"
            )
        self.n_frames += 1
        self.status = status
        if status.image is not None:
            self.image, self.image_points = status.image, status.image_points
        if status.accepted:
            self.poses.append(np.asarray(status.T_tracker_scope, float))
            self.history.append(status.view)
            self.achieved_mm.append(
                math.nan if self.achieved_tip_mm is None else self.achieved_tip_mm(status.view)
            )
        now = self.clock()
        if status.accepted or status.stop or now - self._t_refresh >= 1.0 / self.frame_hz:
            self._t_refresh = now
            self.n_refreshes += 1
            self._refresh()
        if status.accepted:
            self.n_redraws += 1
            self._redraw()

    @property
    def text(self) -> str:
        """The latest status in words (two lines); empty before the first frame."""
        return "" if self.status is None else "\n".join(progress_lines(self.status))

    # ---- the widgets -----------------------------------------------------------------------------

    def _build(self):
        import ipywidgets as w

        self._frame = w.Image(format="jpeg", layout=w.Layout(width=f"{self.width_px}px"))
        self._plots = w.Image(format="png", layout=w.Layout(width=f"{int(1.5 * self.width_px)}px"))
        self._line = w.HTML("waiting for the first frame")
        images = w.Box(
            [self._frame, self._plots], layout=w.Layout(flex_flow="row wrap", align_items="center")
        )
        return w.VBox([self._line, images])

    def _show(self) -> None:
        if not self._displayed and in_notebook():
            from IPython.display import display

            display(self.widget)
        self._displayed = True

    def _refresh(self) -> None:
        if self.widget is None:
            return
        self._show()
        s = self.status
        state, progress = (html.escape(t) for t in progress_lines(s))
        colour = STATE_COLOURS.get(s.state, OKABE_ITO["black"])
        self._line.value = f'<b style="color:{colour}">{state}</b><br>{progress}'
        if self.image is not None:
            drawn = draw_frame(self.image, self.image_points, s.state, width_px=self.width_px)
            self._frame.value = cv2.imencode(".jpg", drawn, [cv2.IMWRITE_JPEG_QUALITY, 80])[1].tobytes()

    def _redraw(self) -> None:
        if self.widget is None:
            return
        fig = Figure(figsize=(9.0, 3.8), dpi=80, layout="none")  # fixed margins: a layout engine costs twice
        fig.subplots_adjust(left=0.02, right=0.98, bottom=0.14, top=0.9, wspace=0.25)
        self._draw_poses(fig.add_subplot(1, 2, 1, projection="3d"), placeholder=True)
        self._draw_errors(fig.add_subplot(1, 2, 2), placeholder=True)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", bbox_inches=None)
        self._plots.value = buf.getvalue()

    # ---- the figures -----------------------------------------------------------------------------

    def _estimate(self) -> ViewStatus | None:
        return next((h for h in reversed(self.history) if h.T_scope_cam is not None), None)

    def _draw_poses(self, ax, placeholder: bool = False):
        h = self._estimate()
        if h is None:
            if not placeholder:
                raise InputError(
                    f"{len(self.history)} views and no estimate yet: the poses are drawn from the first "
                    "estimate (3 views) on"
                )
            ax.text2D(
                0.5, 0.5, "the poses: from the first estimate (3 views)", ha="center", transform=ax.transAxes
            )
            return ax
        T_tracker_cam = np.array([A @ h.T_scope_cam for A in self.poses])
        pattern = se3.transform_points(h.T_tracker_grid, self.points_grid)
        title = f"{len(self.poses)} views, through the estimate after view {h.n_views}"
        return plot_poses_3d(T_tracker_cam, pattern, ax=ax, title=title)

    def _draw_errors(self, ax, placeholder: bool = False):
        pred = np.array([h.predicted_tip_mm for h in self.history], float)
        if not np.isfinite(pred).any():
            if not placeholder:
                raise InputError(f"{len(self.history)} views and no predicted error yet (from 3 views on)")
            ax.text(0.5, 0.5, "the predicted error: from 3 views on", ha="center", transform=ax.transAxes)
            ax.set_axis_off()
            return ax
        steps = {
            "n_poses": [h.n_views for h in self.history],
            "predicted_tip_mm": pred,
            "achieved_tip_mm": self.achieved_mm,
        }
        title = "tip error after each view"
        return plot_error_history(steps, tolerance_mm=self.history[-1].tolerance_mm, ax=ax, title=title)

    def frame_figure(self, *, ax=None, title: str | None = None):
        """The latest frame with its detected corners and state border (:func:`draw_frame`), full size.

        Returns
        -------
        matplotlib.axes.Axes
        """
        if self.image is None:
            raise InputError("no frame yet: pass the view as the loop's on_status and run the session first")
        s = self.status
        title = title or f"frame {s.frame_index}: {s.detail}"
        return plot_image(draw_frame(self.image, self.image_points, s.state), ax=ax, title=title)

    def poses_figure(self, *, ax=None):
        """The poses taken, through the latest estimate, and the pattern, in the tracker frame (mm).

        Returns
        -------
        mpl_toolkits.mplot3d.axes3d.Axes3D
        """
        if ax is None:
            ax = plt.figure(figsize=(6.0, 5.0)).add_subplot(projection="3d")
        return self._draw_poses(ax)

    def error_figure(self, *, ax=None):
        """The predicted tip error after each view (and the achieved one, when given), with the tolerance.

        Returns
        -------
        matplotlib.axes.Axes
        """
        if ax is None:
            _, ax = plt.subplots(figsize=(6.0, 4.0))
        return self._draw_errors(ax)
