"""Paper 000 end to end: the calibration trial from a source, then the paper's tables and figures' data
(:func:`run`, :class:`Results`); the package docstring describes the experiment.
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from ...errors import InputError
from .calibration import Trial, run_trial
from .live import camera_source
from .params import EXP3_PLAN_FIELDS, EXP3_PROTOCOLS, EXP3_READING_FIELDS, Params
from .readings import error_budget_summary, experiment3
from .sources import (
    RECORDED_TRIAL,
    EmulatorSource,
    ListSource,
    RecordedCalibrationSource,
    SessionSource,
    default_session_path,
)
from .tables import comparison_table, experiment1, experiment2, experiment4, fig6_table, timings

SOURCES = ("recorded", "live", "simulate")
"""The sources :func:`run` takes."""

_STEPS = ("trial", "Table 1", "Table 2", "Fig. 7", "Fig. 8/9", "timings")


@dataclass(frozen=True, eq=False)
class Results:
    """Everything :func:`run` computes (tables are pandas DataFrames).

    Attributes
    ----------
    params : Params
        The parameters everything was computed with (``"recorded"``: the session's).
    source : str
        ``"recorded"``, ``"live"`` or ``"simulate"``.
    trial : Trial
        The calibration of ``source`` (steps 1-4) with Experiment 3's images.
    table1, trials1
        Experiment 1 / Table 1 and its five trials (:func:`~.tables.experiment1`; ``"recorded"``: trial
        :data:`~.sources.RECORDED_TRIAL` is the session's).
    table2, trials2
        Experiment 2 / Table 2 and its three trials (:func:`~.tables.experiment2`).
    fig6 : pandas.DataFrame
        Fig. 6's points: Experiment 1's principal points, ``O_IMG`` and the image centre
        (:func:`~.tables.fig6_table`).
    exp3 : pandas.DataFrame
        Experiment 3 / Fig. 7 of ``trial`` with the error budget, by the reading
        ``params.exp3_protocol`` (:func:`~.readings.experiment3`).
    readings : dict of str to pandas.DataFrame
        Experiment 3 by each reading (:data:`~.params.EXP3_PROTOCOLS`): ``"paper"`` and ``"em_chain"``.
    budget : pandas.DataFrame
        The dominant error source at each angle of ``exp3`` (:func:`~.readings.error_budget_summary`).
    overlays : list of dict
        Experiment 4 / Fig. 8-9 overlays of ``trial`` by the same reading (:func:`~.tables.experiment4`).
    timings : pandas.DataFrame
        Computation times measured here and the simulated timeline (:func:`~.tables.timings`).
    comparison : pandas.DataFrame
        Our numbers beside the paper's (:func:`~.tables.comparison_table`).
    """

    params: Params
    source: str
    trial: Trial
    table1: pd.DataFrame
    trials1: list
    table2: pd.DataFrame
    trials2: list
    fig6: pd.DataFrame
    exp3: pd.DataFrame
    readings: dict
    budget: pd.DataFrame
    overlays: list
    timings: pd.DataFrame
    comparison: pd.DataFrame


def run(
    params: Params | None = None,
    source: str = "recorded",
    *,
    session=None,
    progress: bool = False,
    camera=None,
    tracker_url: str | None = None,
    tools=None,
    tool_names=None,
    trigger=None,
    igtl: str | None = None,
    igtl_names: dict | None = None,
    igtl_image: str | None = None,
) -> Results:
    """The whole experiment from ``source``: the calibration, Tables 1-2, Fig. 7 and Fig. 8-9's data.

    Parameters
    ----------
    params : Params, optional
        Default :class:`Params`.
    source : {"recorded", "live", "simulate"}
        ``"recorded"``: the session ``session`` (default ``data/oblique_000``) is the calibration and
        trial :data:`~.sources.RECORDED_TRIAL` of Table 1; everything is computed with the session's
        parameters (its world and plan), with ``params.supersample`` for the directly simulated trials
        and images and ``params``' Experiment 3 fields (:data:`~.params.EXP3_PLAN_FIELDS`,
        :data:`~.params.EXP3_READING_FIELDS`). When these ask for another Experiment 3 plan than the
        session was recorded with (``data/oblique_000``: the ``"redraw"`` view; the default is
        ``"held"``), Experiment 3 is simulated in the session's world after its recorded calibration
        (:class:`~.sources.RecordedCalibrationSource`); otherwise the session's own images are used.
        ``"live"``: the recording plan played through the NDI emulator process and the real driver
        (:class:`~.sources.EmulatorSource`, any ``params``; its stills rendered with 2 sub-samples, as
        the recorded session's), or -- with ``camera`` -- the stills read from that camera and the
        tracker at ``tracker_url`` (default: the emulator), :func:`~.live.camera_source`.
        ``"simulate"``: the same plan simulated directly.
    session : str or Path or SessionSource, optional
        The recorded session (``"recorded"`` only).
    progress : bool
        A tqdm bar over the steps (on stderr).
    camera : endolab.acquire.VideoSource, optional
        ``"live"``: the scope's camera (e.g. :class:`~endolab.acquire.CaptureVideoSource` of a device
        index, file or URL with its width/height/fps/fourcc/backend), one frame per still.
    tracker_url : str, optional
        ``"live"`` with ``camera``: a real tracker (serial path or ``socket://host:8765``).
    tools : sequence of ToolSpec, optional
        The real tracker's tools.
    tool_names : dict, optional
        Sensor -> tool name as the tracker reports them (default :data:`~.sources.TOOLS`).
    trigger : callable, optional
        ``trigger(prompt)`` before each poll after the sweep of a real tracker (``input``, a pedal).
    igtl : str, optional
        ``"live"``, instead of ``tracker_url``: PlusServer's (or Slicer's) OpenIGTLink server
        ``"host:port"`` (:func:`endolab.acquire.igtl_live.igtl_live`); needs ``camera`` or ``igtl_image``.
    igtl_names : dict, optional
        ``igtl``: PLUS name to the sensors' tool names (``tool_names``, default :data:`~.sources.TOOLS`),
        e.g. ``{"ScopeToReference": "scope", "HeadToReference": "head", "PlateToReference": "gridmarker"}``.
    igtl_image : str, optional
        ``igtl``: the IMAGE device that is the scope's camera (PlusServer: ``"Image_Reference"``).

    Returns
    -------
    Results
    """
    live = {"camera": camera, "tracker_url": tracker_url, "tools": tools, "tool_names": tool_names}
    over = {"igtl": igtl, "igtl_names": igtl_names, "igtl_image": igtl_image}
    params, observed = _observed(params, source, session, dict(live, trigger=trigger, **over))
    steps = _Steps(progress)
    trial = run_trial(params, RECORDED_TRIAL, exp3=True, source=observed)
    steps.done()
    recorded = ListSource(trial.observations) if source == "recorded" else None
    table1, trials1 = experiment1(params, session=recorded)
    steps.done()
    table2, trials2 = experiment2(params, trials1)
    steps.done()
    readings = {
        protocol: experiment3(trial, protocol=protocol, reference_deg=params.exp3_reference_deg)
        for protocol in EXP3_PROTOCOLS
    }
    exp3 = readings[params.exp3_protocol]
    steps.done()
    overlays = experiment4(trial, protocol=params.exp3_protocol, reference_deg=params.exp3_reference_deg)
    steps.done()
    times = timings(trial, exp3)
    steps.done()
    return Results(
        params,
        source,
        trial,
        table1,
        trials1,
        table2,
        trials2,
        fig6_table(table1, trials1, params),
        exp3,
        readings,
        error_budget_summary(exp3),
        overlays,
        times,
        comparison_table(table1, table2, exp3),
    )


def _observed(params: Params | None, source: str, session, live: dict) -> tuple[Params, object]:
    """The parameters to compute with and the source of the calibration trial (None: simulate it)."""
    params = Params() if params is None else params
    if not isinstance(params, Params):
        raise InputError(f"params must be an oblique.Params; got {type(params).__name__}")
    if source == "recorded":
        recorded = (
            session
            if isinstance(session, SessionSource)
            else SessionSource(session or default_session_path())
        )
        own = recorded.params
        exp3 = {k: getattr(params, k) for k in (*EXP3_PLAN_FIELDS, *EXP3_READING_FIELDS)}
        p = own.replace(supersample=params.supersample, **exp3)
        if all(getattr(p, k) == getattr(own, k) for k in EXP3_PLAN_FIELDS):
            return p, recorded
        return p, RecordedCalibrationSource(recorded, p)
    igtl = {k: live.pop(k) for k in ("igtl", "igtl_names", "igtl_image")}
    if source != "live" and (live["camera"] is not None or live["tracker_url"] or igtl["igtl"]):
        raise InputError(f"camera=, tracker_url= and igtl= are for source='live'; got source={source!r}")
    over = _over_igtl(params, igtl, live) if source == "live" else None
    if over is not None:
        return params, over
    if source == "live" and live["camera"] is not None:
        return params, camera_source(params, live.pop("camera"), **live)
    if source == "live" and live["tracker_url"]:
        raise InputError(
            "a real tracker needs the scope's camera too: pass camera=CaptureVideoSource(...) "
            "(endolab.acquire), or use tracker_url=None (the emulator)"
        )
    if source == "live":
        return params, EmulatorSource(params.replace(supersample=2))  # rendered as the recorded session
    if source == "simulate":
        return params, None
    raise InputError(f"source must be one of {list(SOURCES)}; got {source!r}")


def _over_igtl(params: Params, igtl: dict, live: dict):
    """``"live"`` over OpenIGTLink: the camera source of ``igtl``'s tracker (``igtl``: the keywords
    ``igtl``, ``igtl_names``, ``igtl_image``), or None without an address."""
    from ...acquire.igtl_live import igtl_live

    other = "tracker_url" if live["tracker_url"] else None
    over = igtl_live(igtl["igtl"], igtl["igtl_names"], igtl["igtl_image"], camera=live["camera"], other=other)
    if over is None:
        return None
    if over[1] is None:
        raise InputError(
            "a tracker over OpenIGTLink needs the scope's camera too: pass camera=CaptureVideoSource(...) "
            "or igtl_image= (the server's IMAGE device)"
        )
    if live["tools"]:
        raise InputError("tools= are a tracker URL's; an OpenIGTLink server's tools are its igtl_names")
    kw = {"tool_names": live["tool_names"], "trigger": live["trigger"]}
    return camera_source(params, over[1], tracker=over[0], **kw)


class _Steps:
    """A tqdm bar over :func:`run`'s steps (on stderr), or nothing."""

    def __init__(self, progress: bool):
        self.bar = None
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=len(_STEPS), desc="paper 000", leave=False)

    def done(self) -> None:
        if self.bar is None:
            return
        self.bar.update()
        if self.bar.n >= self.bar.total:
            self.bar.close()
