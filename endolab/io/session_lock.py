"""The writer lock of a session folder: a recorder holds an exclusive ``flock`` on the folder while it
records, and the kernel releases it when the process ends, however it ends. A reader that can take the
lock knows that a session left ``recording`` has no writer any more (killed); one that cannot, that it
is still being recorded. No file is added to the session. Without ``flock`` (Windows) there is no lock:
a live recording then reads as unfinished.
"""

from __future__ import annotations

import os
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["hold_writer_lock", "release_writer_lock", "recording_now"]


def hold_writer_lock(folder: Path):
    """Hold an exclusive ``flock`` on the session folder while it is recorded (None without flock).

    The kernel releases it when the recorder's process ends, however it ends: a reader that can take
    the lock knows that a session left ``recording`` has no writer any more (:func:`recording_now`).
    """
    if fcntl is None:  # pragma: no cover - Windows
        return None
    fd = os.open(folder, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a new folder: nobody else holds it
    return fd


def release_writer_lock(fd) -> None:
    """Release a lock of :func:`hold_writer_lock` (closing its descriptor); None: nothing to do."""
    if fd is not None:
        os.close(fd)  # closing the descriptor releases its flock


def recording_now(folder: Path) -> bool:
    """True when a live recorder holds the session folder's writer lock (False without flock)."""
    if fcntl is None:  # pragma: no cover - Windows
        return False
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False
