"""An experiment's live run over OpenIGTLink: ``igtl="host:port"`` with its name map and image device.

The experiments' live settings (``oblique.run(..., igtl=...)``, ``board_motion.run(..., live={"igtl": ...})``,
``progressive.acquire(..., igtl=...)``) take an OpenIGTLink address as an alternative to an NDI tracker URL;
:func:`igtl_live` turns the three settings into the sources (:func:`~endolab.acquire.igtl.igtl_sources`,
one connection). This module imports nothing of the optional pyigtl until an address is given.
"""

from __future__ import annotations

from ..errors import InputError

__all__ = ["igtl_live"]


def igtl_live(igtl, names=None, image=None, *, camera=None, other=None):
    """The tracker and camera of ``igtl``, or None when no address is given.

    Parameters
    ----------
    igtl : str or None
        ``"host:port"`` of PlusServer's (or Slicer's) OpenIGTLink server; None: not over OpenIGTLink.
    names : dict of str to str, optional
        PLUS device name to the tool name the experiment reads (``{"ProbeToReference": "scope"}``, the
        default of :func:`~endolab.acquire.igtl.igtl_sources`).
    image : str, optional
        The IMAGE device whose frames are the camera (PlusServer: ``"Image_Reference"``); None: the
        camera is ``camera``.
    camera : endolab.acquire.VideoSource, optional
        A camera of this computer, when the images do not come over OpenIGTLink.
    other : str, optional
        The experiment's other tracker setting, if given (e.g. ``"tracker_url"``): refused beside
        ``igtl``.

    Returns
    -------
    (IgtlTrackerSource, VideoSource or None) or None

    Raises
    ------
    InputError
        ``names`` or ``image`` without ``igtl``, ``image`` beside ``camera``, ``other`` beside ``igtl``.
    """
    if igtl is None:
        if names is not None or image is not None:
            raise InputError(
                "igtl_names and igtl_image are for a live run over OpenIGTLink: give igtl='host:port'"
            )
        return None
    if other:
        raise InputError(f"igtl= is the tracker: drop {other}= (or igtl=)")
    if image is not None and camera is not None:
        raise InputError(
            "igtl_image= is the camera (the server's IMAGE stream): drop camera= (or igtl_image=)"
        )
    from .igtl import igtl_sources

    tracker, video = igtl_sources(igtl, names, image=image)
    return tracker, (video if image is not None else camera)
