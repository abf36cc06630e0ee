"""Tool set-up of an NDI device, the part of :class:`~endolab.io.ndi.driver.NdiTracker` that
:meth:`~endolab.io.ndi.driver.NdiTracker.setup_tools` runs: free the handles (``PHSR``/``PHF``), load
``.rom`` files (``PHRQ``/``PVWR``), initialise and enable the tools (``PINIT``/``PENA``); a Monitor
only reads the Master's handles (``PHSR:04``, ``PHINF``) and names them by their tools' part numbers
(module docstring of :mod:`endolab.io.ndi.driver`, "Monitor").

:class:`ToolSetupMixin` is one of :class:`~endolab.io.ndi.driver.NdiTracker`'s bases; it works on the
tracker's state (``tools``, ``handles``, ``command``, ``_event``, the frame bookkeeping of
:class:`~endolab.io.ndi.polling.PollingMixin`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ...errors import DeviceError, InputError
from .protocol import FramingError, LinkLost, UnexpectedReset, parse_hex

__all__ = ["ROM_BYTES", "ToolSetupMixin", "ToolSpec", "rom_part_number"]

#: The size of an NDI tool definition (``.rom``) file (spec A.7).
ROM_BYTES = 752


@dataclass(frozen=True)
class ToolSpec:
    """A tool to track.

    Parameters
    ----------
    name : str
        Name used in frames and recordings.
    rom : bytes or str or Path, optional
        Tool definition (``.rom``) contents or path. Given: a handle is requested (``PHRQ``) and the
        file written with ``PVWR`` (passive/wireless Polaris tools). None: a wired tool found by
        ``PHSR`` (Aurora sensors, wired Polaris tools), named in handle order.
    priority : {"D", "S", "B"}
        ``PENA`` priority: dynamic, static (reference), button box.
    """

    name: str
    rom: bytes | str | Path | None = None
    priority: str = "D"

    @classmethod
    def parse(cls, text: str) -> ToolSpec:
        """A tool from ``"NAME=FILE.rom"`` (a passive or wireless tool) or ``"NAME"`` (a wired one).

        The form of the command line's ``--tool`` option; the ``.rom`` file is read and checked here,
        before anything connects.

        Raises
        ------
        InputError
            ``text`` has no name, or its ``.rom`` file cannot be read or is not a tool definition.
        """
        name, _, rom = str(text).partition("=")
        if not name.strip():
            raise InputError(f"a tool is 'NAME=FILE.rom' or 'NAME' (e.g. 'scope=scope.rom'); got {text!r}")
        spec = cls(name.strip(), rom=rom.strip() or None)
        spec.rom_bytes()
        return spec

    def rom_bytes(self) -> bytes | None:
        """The tool definition's bytes (None for a wired tool).

        Raises
        ------
        InputError
            ``rom`` names a file that cannot be read, or one that is not an NDI tool definition file
            (752 bytes beginning ``NDI``, spec A.7).
        """
        if self.rom is None or isinstance(self.rom, bytes):
            return self.rom
        path = Path(self.rom)
        try:
            rom = path.read_bytes()
        except OSError as exc:
            raise InputError(
                f"tool {self.name!r}: cannot read its tool definition file {str(path)!r} ({exc.strerror}); "
                "give the path of the tool's .rom file"
            ) from None
        if len(rom) != ROM_BYTES or rom[:3] != b"NDI":
            raise InputError(
                f"tool {self.name!r}: {str(path)!r} is not an NDI tool definition file ({len(rom)} bytes "
                f"beginning {rom[:3]!r}; a .rom file is {ROM_BYTES} bytes beginning b'NDI'); give the "
                "tool's .rom file from its vendor"
            )
        return rom


def rom_part_number(rom: bytes | None) -> str | None:
    """The part number of a tool definition file (bytes 592-611, NUL/space padded, spec A.7), or None."""
    if not rom or len(rom) < 612 or rom[:3] != b"NDI":
        return None
    text = rom[592:612].split(b"\0", 1)[0].decode("ascii", "replace").strip()
    return text or None


class ToolSetupMixin:
    """Tool set-up of :class:`~endolab.io.ndi.driver.NdiTracker` (module docstring)."""

    def _phsr(self, option: str) -> list[int]:
        text = self.command("PHSR", option).text
        what = f"PHSR:{option} reply {text[:40]!r}"
        n = parse_hex(text[:2], what)
        if len(text) != 2 + 5 * n:
            raise FramingError(f"{what} does not list {n} handles of 5 characters")
        return [parse_hex(text[2 + 5 * i : 4 + 5 * i], what) for i in range(n)]

    def setup_tools(self) -> dict[str, int]:
        """Free all handles, load ``.rom`` files, initialise and enable every tool.

        Returns
        -------
        dict
            Tool name -> port handle.
        """
        self._hold_frames()
        if self.monitor:
            return self._monitor_handles()
        for ph in self._phsr("00"):  # free every handle: stale ones and those of an earlier session
            self.command("PHF", f"{ph:02X}")
        self.handles = {}
        for spec in (t for t in self.tools if t.rom is not None):
            text = self.command("PHRQ", "*********1****").text
            if len(text) < 2:
                raise FramingError(f"PHRQ reply {text!r} is not a 2-digit port handle")
            ph = parse_hex(text[:2], "PHRQ reply")
            self._pvwr(ph, spec.rom_bytes())
            self.command("PINIT", f"{ph:02X}")
            self.handles[ph] = spec.name
        for _ in range(8):  # wired tools; split 5DOF channels appear only after PINIT (spec A.7)
            pending = self._phsr("02")
            if not pending:
                break
            for ph in pending:
                self.command("PINIT", f"{ph:02X}")
        wired = iter(t for t in self.tools if t.rom is None)
        priorities = {t.name: t.priority for t in self.tools}
        for ph in sorted(self._phsr("03")):
            if ph not in self.handles:
                spec = next(wired, None)
                self.handles[ph] = spec.name if spec else f"port{ph:02X}"
            self.command("PENA", f"{ph:02X}{priorities.get(self.handles[ph], 'D')}")
        self._event("enumerate", handles={f"{ph:02X}": n for ph, n in sorted(self.handles.items())})
        return {name: ph for ph, name in self.handles.items()}

    def _monitor_handles(self) -> dict[str, int]:
        """A Monitor's tools: the enabled handles, named by their tools' part numbers
        (:mod:`endolab.io.ndi.driver`, "Monitor")."""
        by_part = {rom_part_number(t.rom_bytes()): t.name for t in self.tools if t.rom is not None}
        by_part.pop(None, None)
        self.handles = {}
        for ph in sorted(self._phsr("04")):
            name = None
            try:
                part = self.command("PHINF", f"{ph:02X}0004").text.strip()
                name = by_part.get(part)
            except DeviceError as exc:
                if isinstance(exc, (LinkLost, UnexpectedReset)):
                    raise
                self._event("phinf_failed", handle=f"{ph:02X}", error=str(exc))
            self.handles[ph] = name or f"port{ph:02X}"
        self._event(
            "enumerate", role="monitor", handles={f"{ph:02X}": n for ph, n in sorted(self.handles.items())}
        )
        return {name: ph for ph, name in self.handles.items()}

    def _hold_frames(self) -> None:
        """Keep each tool's last frame number over a break in the stream, to count the gap after it."""
        now = self._last_rx_ns if self._last_rx_ns is not None else self._clock_ns()
        for ph, fr in self._last_frame.items():
            name = self.handles.get(ph)
            if name is not None:
                self._held_frames[name] = (fr, now)
        self._last_frame.clear()

    def _pvwr(self, ph: int, rom: bytes) -> None:
        if len(rom) < 8 or rom[:3] != b"NDI":
            raise InputError(
                f"tool definition for handle {ph:02X} is not an NDI .rom file (it must start with 'NDI')"
            )
        padded = rom + b"\0" * (-len(rom) % 64)
        for addr in range(0, len(padded), 64):
            self.command("PVWR", f"{ph:02X}{addr:04X}{padded[addr : addr + 64].hex().upper()}")

    def handle_of(self, name: str) -> int:
        """Current port handle of a tool (handles change after re-enumeration)."""
        for ph, n in self.handles.items():
            if n == name:
                return ph
        raise InputError(f"no tool named {name!r}; tools: {sorted(self.handles.values())}")
