"""``endolab calibrate oblique``: paper 000's steps 1-4 from any source to a calibration file and report.

:func:`calibrate_oblique` feeds a source's observations (a recorded session, :class:`~.sources.SessionSource`;
the NDI emulator with the experiment's rendered camera, :class:`~.sources.EmulatorSource`; a real
tracker and camera, :class:`~.sources.LiveSource` with :class:`LivePrompts`) to
:class:`~.calibration.ObliqueScopeCalibration`, passes each step's :class:`~.calibration.Feedback` on as
it comes, and returns an :class:`endolab.acquire.calibrate.CalibrationRun`: the record of
:func:`~.oblique_file.oblique_record`, the :class:`~.calibration.ObliqueCalibration`, the report of
:func:`~.calibration_report.oblique_report` and its bound. A calibration that does not complete raises
the reason of the step that failed, with the sensor that was not tracked when that was the cause.
Nothing here writes a file.

The computation lives with the experiment (not in :mod:`endolab.acquire` beside the other procedures)
because it is the experiment's own driver and equations; the layers import downward only.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from functools import partial

import numpy as np

from ... import se3
from ...errors import DetectionError, InputError
from .calibration import ObliqueScopeCalibration
from .calibration_report import oblique_bound, oblique_report
from .oblique_file import oblique_record
from .simulation import T_plate_grid_default
from .sources import SENSORS, TOOLS, EmulatorSource, SessionSource

__all__ = ["SENSOR_WORDS", "LivePrompts", "calibrate_oblique", "source_settings"]

SENSOR_WORDS = {
    "ems1": "the scope sensor (EMS1)",
    "ems2": "the head sensor (EMS2)",
    "plate": "the plate sensor",
}
"""Each sensor in words, for messages."""


_PROCEDURE = {"n_loops", "min_points", "min_arc_deg", "target_deg", "tolerance_deg"}


class LivePrompts:
    """Triggers for :class:`~.sources.LiveSource`: Pose 1 until it is accepted, then Pose 2 until the
    calibration completes; feed it every :class:`~.calibration.Feedback` (:meth:`feedback`).

    Parameters
    ----------
    ask : callable
        ``ask(prompt)`` returns when the user is ready (e.g. after Enter, or a foot pedal).
    """

    def __init__(self, ask):
        self.ask = ask
        self._step1: bool | None = None
        self._pose1 = self._done = False

    def feedback(self, fb) -> None:
        """Take note of a step's outcome (decides what is asked next)."""
        if fb.step == "rotation_centre":
            self._step1 = fb.ok
        self._pose1 |= fb.step == "pose1" and fb.ok
        self._done |= fb.step == "complete"

    def __iter__(self):
        first = True
        while not self._done and self._step1 is not False:
            if not self._pose1:
                head = "stop turning the head (step 1 recorded). " if first else ""
                text = "aim the scope at the plate, all of it in view and tilted, then go on: Pose 1"
                yield "pose1", partial(self.ask, head + text)
            else:
                text = "turn the camera head about 180 deg from Pose 1, aim at the plate, then go on: Pose 2"
                yield "pose2", partial(self.ask, text)
            first = False


class _Watched:
    """A source's observations, passed on while noting what the report and the errors need."""

    def __init__(self, source, cal: ObliqueScopeCalibration, image_size):
        self.source, self.cal, self.image_size = source, cal, image_size
        self.sha = hashlib.sha256()
        self.n_sweep, self.n_obs = 0, 0
        self.missing_sweep: Counter = Counter()
        self.missing_at: dict = {}

    def observations(self):
        self._gen = self.source.observations()
        for ob in self._gen:
            self._note(ob)
            yield ob

    def close(self) -> None:
        """Stop the source now (a live tracker and camera, the emulator), not when it is collected."""
        gen = getattr(self, "_gen", None)
        if gen is not None and hasattr(gen, "close"):
            gen.close()

    def _note(self, ob) -> None:
        self.n_obs += 1
        missing = []
        for s in SENSORS:
            T = np.ascontiguousarray(getattr(ob, f"T_tracker_{s}"), np.float64)
            self.sha.update(T.tobytes())
            if not np.isfinite(T).all():
                missing.append(s)
        if ob.kind == "sweep":
            self.n_sweep += 1
            self.missing_sweep.update(missing)
            return
        self.missing_at[ob.label] = missing
        if ob.image is None:
            return
        img = np.ascontiguousarray(ob.image)
        self.sha.update(img.tobytes())
        size = (int(img.shape[1]), int(img.shape[0]))
        if self.image_size is None:
            self.image_size = self.cal.image_size = size
        elif size != tuple(self.image_size):
            raise InputError(
                f"the {ob.label} image is {size[0]}x{size[1]} px but the calibration's images are "
                f"{self.image_size[0]}x{self.image_size[1]}: one camera at one resolution per calibration"
            )


def _sensor_note(sensors, tools: dict, where: str) -> str:
    return "; ".join(f"{SENSOR_WORDS[s]} (tool {tools[s]!r}) was not tracked {where}" for s in sensors)


def _failure(cal: ObliqueScopeCalibration, w: _Watched, tools: dict) -> Exception:
    """Why the calibration did not complete, as the exception to raise."""
    if w.n_sweep == 0:
        return InputError(
            f"the source gave no step-1 samples ({w.n_obs} observations): record the head turning first"
        )
    if cal.circle is None:
        never = [s for s in ("ems1", "ems2") if w.missing_sweep[s] == w.n_sweep]
        step1 = [fb.message for fb in cal.log if fb.step == "rotation_centre"] or ["step 1 not reached"]
        note = _sensor_note(never, tools, f"in any of the {w.n_sweep} step-1 polls (check it and --tool)")
        return InputError("; ".join(filter(None, [note, step1[0]])))
    refused = [fb for fb in cal.log if not fb.ok and fb.step in ("pose1", "pose2")]
    if not refused:
        pose = "Pose 2" if cal.calibrations else "Pose 1"
        return InputError(f"the source ended before {pose} was taken; record the whole procedure (steps 1-4)")
    last = refused[-1]
    note = _sensor_note(w.missing_at.get(last.step, []), tools, f"at {last.step}")
    cls = DetectionError if last.values.get("error") == "DetectionError" else InputError
    return cls("; ".join(filter(None, [last.message, note])))


def calibrate_oblique(
    source,
    *,
    pattern,
    T_plate_grid,
    rng,
    image_size=None,
    models=("div1", "div2", "kb", "poly2"),
    tool_names=None,
    on_feedback=None,
    data_sha256: str | None = None,
    source_name: str = "",
    extra=None,
    **procedure,
):
    """Paper 000's calibration (steps 1-4) from ``source``, as a record, the result and a report.

    Parameters
    ----------
    source : object with ``observations()``
        :class:`~.sources.SessionSource`, :class:`~.sources.EmulatorSource`, :class:`~.sources.LiveSource`
        (with :class:`LivePrompts` fed through ``on_feedback``) or any source of
        :class:`~.sources.Observation`.
    pattern : CharucoBoard or Chessboard
        The plate's pattern.
    T_plate_grid : array_like, shape (4, 4)
        The plate sensor to the pattern (mm).
    rng : numpy.random.Generator
        For Wu's RANSAC.
    image_size : (int, int), optional
        ``(width, height)`` px; default: the first image's.
    models : iterable of str
        The SIC radial models (:data:`endolab.acquire.calibrate_sic.SIC_MODELS`; div1 always).
    tool_names : dict, optional
        Sensor -> the tracker's tool name (for messages and the provenance; default
        :data:`~.sources.TOOLS`).
    on_feedback : callable, optional
        Called with each step's :class:`~.calibration.Feedback` as it comes.
    data_sha256 : str, optional
        The data's checksum (e.g. a session's); default: sha256 of the observations used (the three
        poses as float64 and each image's pixels, in order).
    source_name : str
        Where the data came from, in words (report and provenance).
    extra : mapping, optional
        More provenance.
    **procedure
        ``n_loops``, ``min_points``, ``min_arc_deg``, ``target_deg``, ``tolerance_deg`` of
        :class:`~.calibration.ObliqueScopeCalibration` (paper: 2000 RANSAC loops, 180 +/- 5 deg).

    Returns
    -------
    endolab.acquire.calibrate.CalibrationRun

    Raises
    ------
    InputError
        Step 1 not accepted (too few samples, an arc too short: the message says what to record), a
        sensor not tracked, Pose 2 outside ``target +/- tolerance``, a SIC its gates reject, images of
        another size, a source that ends early.
    DetectionError
        The pattern was not found in a calibration image.
    """
    from ...acquire.calibrate import CalibrationRun, describe_pattern
    from ...acquire.calibrate_sic import sic_models

    tools = dict(TOOLS if tool_names is None else tool_names)
    bad = sorted(set(procedure) - _PROCEDURE)
    if bad:
        raise InputError(
            f"calibrate_oblique takes no {', '.join(bad)}; its procedure keywords are {sorted(_PROCEDURE)}"
        )
    sic = {"models": sic_models(models)}
    cal = ObliqueScopeCalibration(
        pattern, T_plate_grid, image_size or (0, 0), rng=rng, sic_options=sic, **procedure
    )
    watched = _Watched(source, cal, None if image_size is None else tuple(image_size))
    try:
        feedback = cal.run(watched, on_feedback=on_feedback)
    finally:
        watched.close()
    if cal.result is None:
        raise _failure(cal, watched, tools)
    result = cal.result
    bound = oblique_bound(result)
    prov = {
        "source": source_name,
        "data_sha256_of": "given" if data_sha256 else "the observations used (poses float64, image pixels)",
        "pattern": describe_pattern(pattern),
        "T_plate_grid": se3.check_T(T_plate_grid, "T_plate_grid"),
        "tools": tools,
        "n_sweep_polls": watched.n_sweep,
        "ransac_loops": cal.n_loops,
        "min_sweep_samples": cal.min_points,
        "min_arc_deg": cal.min_arc_deg,
        "target_deg": [cal.target_deg, cal.tolerance_deg],
        "models_tried": ["div1", *sic_models(models)],
        "feedback": [fb.message for fb in feedback],
        **dict(extra or {}),
    }
    record = oblique_record(
        result, data_sha256=data_sha256 or watched.sha.hexdigest(), bound=bound, extra=prov
    )
    return CalibrationRun(record, result, oblique_report(result, bound, source_name), bound)


def source_settings(source) -> dict:
    """The plate and procedure of a recorded session's or the emulator's parameters, as keywords of
    :func:`calibrate_oblique`: ``pattern``, ``T_plate_grid`` (the session's manifest, else the
    simulator's), ``image_size``, ``n_loops``, ``target_deg``, ``tolerance_deg``, ``source_name``.

    Raises
    ------
    InputError
        ``source`` is neither a :class:`~.sources.SessionSource` nor an :class:`~.sources.EmulatorSource`
        (a live source's plate is the user's to give).
    """
    if isinstance(source, SessionSource):
        T = source.session.manifest.get("oblique", {}).get("T_plate_grid")
        params, name = source.params, f"recorded session {source.path}"
    elif isinstance(source, EmulatorSource):
        T, params = None, source.params
        name = f"NDI emulator (Aurora) and the rendered camera, seed {params.seed}"
    else:
        raise InputError(
            f"source_settings reads a SessionSource or an EmulatorSource; got {type(source).__name__}"
        )
    return {
        "pattern": params.pattern,
        "T_plate_grid": T_plate_grid_default(params) if T is None else np.asarray(T, float),
        "image_size": tuple(params.image_size),
        "n_loops": params.ransac_loops,
        "target_deg": params.target_deg,
        "tolerance_deg": params.tolerance_deg,
        "source_name": name,
    }
