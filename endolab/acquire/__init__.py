"""Acquisition: live / emulated / replayed sources behind one interface, recording, alignment.

Public API
----------
TrackerSource, LiveTrackerSource(url, tools), EmulatedTrackerSource(device, scenario=...),
ReplayTrackerSource(session, mode="asfast"|"realtime", speed=1.0),
recorded_frames(session, dev) -> {seq: frame}
VideoSource, VideoFrame, CaptureVideoSource(index|file|url), SimulatedVideoSource(render, fps),
ReplayVideoSource(session, cam); VideoSource.read_latest() for a capture on demand
StillDetector(tools, window_s=..., max_mm=...), poll_until_still(tracker, detector): hands-free capture
PlusFileTrackerSource(path, names={"ProbeToReference": "scope"}), PlusFileVideoSource(path): a PLUS
sequence file (.seq.mha, .seq.nrrd ...) replayed; export_session_plus(session, path, cam=...) and
session_from_plus_file(path, root) convert losslessly (images: the session's JPEG)
SplitVideoSource(inner, "side-by-side"|"top-bottom"), StereoVideoSource(left, right): stereo video
record_session(root, tracker, video=None, duration_s=..., progress=...) -> RecordingSummary
  (tracker=None: a camera alone; on_poll / on_video: taps on what is written)
session_views.select_views(session, detect, cams=...) -> SessionViews: a session's usable calibration
  views (view_rules: detected, still, distinct, spread); calibrate_session: the calibrations from them;
  live_views.LiveViewCounter: the same rules on a live recording
measure_alignment(session) -> AlignmentReport (per-stream rate/jitter, nearest-frame offsets)
align_poses_to_frames(t_pose_s, T_pose, t_frame_s, max_gap_s=...) -> AlignedPoses
export_session_seq_mha(session, path, cam=None)
IgtlTrackerSource(host_port, names), IgtlVideoSource(host_port, device), igtl_sources(host_port, names=...):
    OpenIGTLink (PlusServer, Slicer); the extra ``endolab[igtl]``, imported when first used
igtl_live.igtl_live(igtl, names, image, camera=...): an experiment's live settings over OpenIGTLink
"""

from .align import (
    AlignedPoses,
    AlignmentReport,
    StreamTiming,
    align_poses_to_frames,
    export_session_seq_mha,
    measure_alignment,
    nearest_offsets,
)
from .plus_files import (
    PlusFileTrackerSource,
    PlusFileVideoSource,
    export_session_plus,
    session_from_plus_file,
)
from .record import RecordingSummary, record_session
from .sources import (
    EmulatedTrackerSource,
    LiveTrackerSource,
    ReplayTrackerSource,
    TrackerSource,
    recorded_frames,
)
from .stereo import SplitVideoSource, StereoVideoSource, split_frame
from .still import StillDetector, poll_until_still
from .video import CaptureVideoSource, ReplayVideoSource, SimulatedVideoSource, VideoFrame, VideoSource

_IGTL = ("IgtlTrackerSource", "IgtlVideoSource", "igtl_sources")


def __getattr__(name: str):
    """The OpenIGTLink sources, imported on first use (they need the optional pyigtl)."""
    if name in _IGTL:
        from . import igtl

        return getattr(igtl, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "TrackerSource",
    "LiveTrackerSource",
    "EmulatedTrackerSource",
    "ReplayTrackerSource",
    "recorded_frames",
    "VideoSource",
    "VideoFrame",
    "CaptureVideoSource",
    "SimulatedVideoSource",
    "ReplayVideoSource",
    "PlusFileTrackerSource",
    "PlusFileVideoSource",
    "export_session_plus",
    "session_from_plus_file",
    "SplitVideoSource",
    "StereoVideoSource",
    "split_frame",
    "StillDetector",
    "poll_until_still",
    "measure_alignment",
    "AlignmentReport",
    "StreamTiming",
    "nearest_offsets",
    "record_session",
    "RecordingSummary",
    "align_poses_to_frames",
    "AlignedPoses",
    "export_session_seq_mha",
    *_IGTL,
]
