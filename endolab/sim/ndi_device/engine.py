"""The protocol engine: command bytes in, reply bytes out, as an NDI device answers (spec B.5, B.7).

:class:`NdiDeviceModel` has no threads and does no I/O: :meth:`NdiDeviceModel.feed` takes the bytes
a host wrote (and the baud rate the host's port is set to, when the transport can see it) and
returns :class:`Output` items -- bytes to send, a delay before them in device seconds, and effects
(switch the device's baud rate after sending, close the link). The transports in
:mod:`endolab.io.emulator` carry them out.

Network devices (the Vega) serve several connections, each identified by the ``conn`` key the
transport passes to :meth:`NdiDeviceModel.feed`, with the roles of spec A.4 [VEGA p.7]: a connection
is a *Monitor* until its first configuring command promotes it to *Master* (if no other connection
is Master); a Monitor's configuring commands answer ``ERROR39``, its ``INIT`` answers ``WARNING06``
while tools are loaded or tracking runs [VEGA p.179] (and changes nothing), and its ``TSTART`` during
tracking answers ``OKAY`` [VEGA p.146]. The Master role is released when its connection closes
(:meth:`NdiDeviceModel.connection_closed`). Serial profiles have one line and no roles.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

from .clock import RealClock
from .codec import EmuRecord, ascii_reply, parse_command, parse_rom, render_bx, render_tx
from .faults import COMMAND_FAULTS, REPLY_FAULTS, FaultInjector
from .profiles import BAUD_CODES

__all__ = ["NdiDeviceModel", "Output", "Handle", "EmuError"]

LEGACY = ("GX", "PSTAT", "PVCLR", "PVTIP", "3D", "IRCHK")
#: Commands that change the device's state: a Vega Monitor connection may not send them [VEGA p.7].
CONFIGURING = frozenset(
    "INIT COMM RESET PHRQ PVWR PINIT PENA PDIS PHF TTCFG TSTART TSTOP SET IRATE VSEL BEEP LED".split()
)
#: ``master`` value while another (simulated) host holds the Master role (fault ``monitor_conflict``).
OTHER_HOST = "other-host"


def _is_hex(field: str) -> bool:
    """Whether ``field`` is hex digits only (``int(x, 16)`` would also take signs, spaces, ``_``)."""
    return bool(field) and not field.strip("0123456789abcdefABCDEF")


def _hex_param(field: str, code: str) -> int:
    """A hex parameter's value; a field that is not hex digits answers ``ERROR<code>``."""
    if not _is_hex(field):
        raise EmuError(code)
    return int(field, 16)


class EmuError(Exception):
    """A command failed on the device: the reply is ``ERROR<code>``."""

    def __init__(self, code: str):
        super().__init__(code)
        self.code = code


@dataclass
class Output:
    """Bytes for the host, ``delay_s`` (device seconds) after the previous output, and effects.

    ``close``: end the link. ``replug_absent_s`` (with ``close``): a USB replug -- the device node
    disappears for that many device seconds and comes back under a new name (fault ``usb_replug``).
    """

    data: bytes
    delay_s: float = 0.0
    baud_after: int | None = None
    close: bool = False
    replug_absent_s: float | None = None


@dataclass
class Handle:
    """A port handle's state."""

    ph: int
    tool: object = None
    wired: bool = False
    rom: bytearray | None = None
    occupied: bool = False
    initialized: bool = False
    enabled: bool = False
    priority: str = "D"
    stale: bool = False

    def status_bits(self) -> int:
        return (
            (0x01 if self.occupied else 0) | (0x10 if self.initialized else 0) | (0x20 if self.enabled else 0)
        )


@dataclass
class _Flags:
    missing: bool = False
    oov: bool = False
    partial: bool = False
    ir: bool = False
    flip: bool = False


@dataclass
class DeviceStats:
    commands: Counter = field(default_factory=Counter)
    faults: Counter = field(default_factory=Counter)
    garbled_lines: int = 0


class NdiDeviceModel:
    """An emulated NDI device.

    Parameters
    ----------
    profile : DeviceProfile
    world : World
    clock : RealClock or VirtualClock
    faults : FaultInjector, optional
    reset_delay_s : float
        Device seconds between a BREAK/RESET and the ``RESET`` reply (spec: 0.3 s default, up to 12 s).
    settle_s : float
        Device seconds after a COMM reply before the new baud rate is in force.
    """

    def __init__(
        self, profile, world, *, clock=None, faults=None, reset_delay_s: float = 0.3, settle_s: float = 0.05
    ):
        self.profile, self.world = profile, world
        self.clock = clock if clock is not None else RealClock()
        self.faults = faults if faults is not None else FaultInjector()
        self.reset_delay_s, self.settle_s = float(reset_delay_s), float(settle_s)
        self.stats = DeviceStats()
        self._rx: dict = {}
        self._held: dict = {}
        self._conn = 0
        self.master = None
        self.serve_log: list | None = None
        self._t_arrival: float | None = None
        self._t_arrived = 0.0
        self._ignore_comm = self._alias_19200 = False
        self.drift_ppm = 0.0
        self.reset_state()

    # ---- state --------------------------------------------------------------------------------------

    def reset_state(self) -> None:
        """Power-up state: setup mode, not initialised, 9600 baud, no handles, frame counter from now."""
        self.mode, self.initialized, self.baud = "SETUP", False, 9600
        self.handles: dict[int, Handle] = {}
        self.latched = 0
        self.k_origin = self._k()
        self.frame_offset = 0

    def _k(self, t_s: float | None = None) -> int:
        """Device frame index at device time ``t_s`` (default: now): the device's own frame clock."""
        drift = 1.0 + getattr(self, "drift_ppm", 0.0) * 1e-6
        t = self.clock.now() if t_s is None else t_s
        return int(math.floor(t * self.profile.frame_rate_hz * drift + 1e-9))

    def get_state(self) -> dict:
        """A JSON-able snapshot: mode, baud, handles, current frame and device time."""
        return {
            "profile": self.profile.name,
            "mode": self.mode,
            "initialized": self.initialized,
            "baud": self.baud,
            "t_s": self.clock.now(),
            "frame": self._frame_number(self._k()),
            "handles": {
                f"{h.ph:02X}": {
                    "tool": getattr(h.tool, "name", None),
                    "occupied": h.occupied,
                    "initialized": h.initialized,
                    "enabled": h.enabled,
                }
                for h in self.handles.values()
            },
            "master": None if self.master is None else str(self.master),
            "commands": dict(self.stats.commands),
            "faults": dict(self.stats.faults),
            "garbled_lines": self.stats.garbled_lines,
        }

    # ---- input --------------------------------------------------------------------------------------

    def break_(self) -> list[Output]:
        """Serial BREAK: hard reset; ``RESET`` after ``reset_delay_s`` at 9600 baud."""
        self.reset_state()
        self._rx.clear()
        self._held.clear()
        return [Output(ascii_reply("RESET"), self.reset_delay_s)]

    def connection_closed(self, conn=0) -> None:
        """A host connection closed: drop its input and held replies; release its Master role."""
        self._rx.pop(conn, None)
        self._held.pop(conn, None)
        if self.master == conn:
            self.master = None

    def feed(
        self, data: bytes, host_baud: int | None = None, conn=0, t_arrival_s: float | None = None
    ) -> list[Output]:
        """Process bytes written by the host; return what the device sends back.

        Parameters
        ----------
        data : bytes
        host_baud : int, optional
            The host port's baud rate if the transport can see it (pty); a mismatch with the
            device's rate garbles the line (spec B.5 step 3).
        conn : hashable
            Which host connection wrote the bytes (network devices serve several; module docstring).
        t_arrival_s : float, optional
            Device time at which the bytes reached the device, when the transport measured it
            independently of this process's scheduling (the kernel's receive timestamp of a TCP
            segment). Only logged (:attr:`serve_log`), to tell how long requests waited for the
            emulator: a reply carries the frame current when the command is processed. (Dating
            replies by arrival instead would not save a frame: with one request in flight, a late
            answer delays the next request by as much, so the gap between sampled times is the
            same, only moved by one poll.)
        """
        rx = self._rx.setdefault(conn, bytearray())
        rx += data
        self._conn = conn
        self._t_arrival = t_arrival_s
        outs: list[Output] = []
        while True:
            i = rx.find(b"\r")
            if i < 0:
                break
            line = bytes(rx[:i])
            del rx[: i + 1]
            if self.profile.serial and host_baud is not None and host_baud != self.baud:
                self.stats.garbled_lines += 1
                outs.append(Output(bytes((b * 7 + 3) & 0x7F | 0x80 for b in line[: max(1, len(line) // 2)])))
                continue
            outs += self._release_held(self._line(line))
        return outs

    def _release_held(self, outs: list[Output]) -> list[Output]:
        """Prepend a reply held back by ``coalesce`` to the next reply: both leave in one write."""
        held = self._held.get(self._conn)
        if not held or not outs or not outs[0].data:
            return outs
        del self._held[self._conn]
        first = outs[0]
        return [Output(held + first.data, first.delay_s, first.baud_after, first.close), *outs[1:]]

    def _line(self, line: bytes) -> list[Output]:
        cmd = parse_command(line)
        self.stats.commands[cmd.name] += 1
        if cmd.name in ("TX", "BX") and self.clock.step_on_poll:
            self.clock.advance(1.0 / self.profile.frame_rate_hz)
        now = self.clock.now()
        self._t_arrived = now if self._t_arrival is None else min(now, self._t_arrival)  # for the log
        delay, warning, wrong_baud = 0.0, None, None
        for rule in self.faults.on_command(COMMAND_FAULTS, cmd.name, now):
            self.stats.faults[rule.fault] += 1
            f = rule.fault
            if f == "no_reply":
                return []
            if f == "disconnect":
                return [Output(b"", close=True)]
            if f == "usb_replug":
                return [Output(b"", close=True, replug_absent_s=float(rule.params.get("absent_s", 0.5)))]
            if f == "device_reset":
                self.reset_state()
                return [Output(ascii_reply("RESET"))]
            if f in ("cmd_crc_reject", "error_reply"):
                return [Output(ascii_reply("ERROR" + str(rule.params.get("code", "04")).upper()))]
            if f == "slow_reply":
                delay = float(rule.params.get("delay_s", 1.0))
            elif f == "warning_reply":
                warning = "WARNING" + str(rule.params.get("code", "01")).upper()
            elif f == "ignore_comm":
                self._ignore_comm = True
            elif f == "baud_alias_19200":
                self._alias_19200 = True
            elif f == "monitor_conflict" and not self.profile.serial:
                self.master = OTHER_HOST  # serial always wins Master [VEGA p.7]: no effect there
            elif f == "wrong_baud":
                wrong_baud = int(rule.params.get("baud", 57600))
        out = self._execute(cmd, warning)
        out.delay_s += delay
        if wrong_baud is not None and self.profile.serial:
            out.baud_after = wrong_baud
        return self._damage(cmd.name, out, now)

    def _execute(self, cmd, warning: str | None) -> Output:
        if cmd.fmt == 0:
            return Output(ascii_reply("ERROR01"))
        if cmd.fmt == 1 and not cmd.crc_ok:
            return Output(ascii_reply("ERROR04"))
        baud_after = None
        try:
            reply = self._dispatch(cmd.name, cmd.params)
        except EmuError as exc:
            return Output(ascii_reply("ERROR" + exc.code))
        if isinstance(reply, tuple):  # COMM: (text, new baud)
            reply, baud_after = reply
        if isinstance(reply, bytes):
            return Output(reply)
        if warning and reply == "OKAY":
            reply = warning
        return Output(ascii_reply(reply), baud_after=baud_after)

    def _damage(self, name: str, out: Output, now: float) -> list[Output]:
        rules = self.faults.on_command(REPLY_FAULTS, name, now)
        if not rules or not out.data:
            return [out]
        chunks = [(out.data, 0.0)]
        hold = False
        for rule in rules:
            self.stats.faults[rule.fault] += 1
            if rule.fault == "coalesce":
                hold = True
                continue
            binary = out.data[:2] == b"\xc4\xa5"
            chunks = [c for data, _ in chunks for c in self.faults.damage(data, rule, binary)]
        if hold:
            self._held[self._conn] = self._held.get(self._conn, b"") + b"".join(d for d, _ in chunks)
            return []
        outs = [Output(data, gap) for data, gap in chunks]
        outs[0].delay_s += out.delay_s
        outs[-1].baud_after = out.baud_after
        return outs

    # ---- dispatch -----------------------------------------------------------------------------------

    _NEEDS_INIT = {
        "PHSR",
        "PHRQ",
        "PVWR",
        "PINIT",
        "PENA",
        "PDIS",
        "PHF",
        "PHINF",
        "TSTART",
        "TSTOP",
        "TX",
        "BX",
        "TTCFG",
        "LED",
    }
    _SETUP_ONLY = {"PHRQ", "PVWR", "PINIT", "PENA", "PDIS", "PHF", "TSTART", "TTCFG", "IRATE", "VSEL"}

    def _dispatch(self, name: str, p: str):
        if name in LEGACY:
            raise EmuError("01")
        fn = getattr(self, f"_cmd_{name.lower()}", None)
        if fn is None or not name.isalnum():
            raise EmuError("01")
        monitor_reply = self._role(name)
        if monitor_reply is not None:
            return monitor_reply
        if name in self._NEEDS_INIT and not self.initialized:
            raise EmuError("10")
        setup_only = name in self._SETUP_ONLY or (self.profile.family == "aurora" and name in ("PHSR", "VER"))
        if setup_only and self.mode != "SETUP":
            if not (name == "TSTART" and self.profile.name == "vega"):
                raise EmuError("0C")
        if name in ("TX", "BX") and self.mode != "TRACKING":
            raise EmuError("0C")
        return fn(p)

    def _role(self, name: str) -> str | None:
        """Master/Monitor rules (module docstring): a Monitor's reply, or None to run the command."""
        if self.profile.serial or (self.master is not None and self.master == self._conn):
            return None
        if self.master is None:
            if name in CONFIGURING:
                self.master = self._conn
            return None
        if name == "INIT":
            return "WARNING06" if (self.mode == "TRACKING" or self.handles) else "OKAY"
        if name == "TSTART" and self.mode == "TRACKING":
            return "OKAY"
        if name in CONFIGURING:
            raise EmuError("39")
        return None

    def _handle(self, ph: str) -> Handle:
        try:
            h = self.handles[_hex_param(ph, "08")]
        except KeyError:
            raise EmuError("08") from None
        return h

    def _cmd_init(self, p):
        self.initialized, self.mode = True, "SETUP"
        self.latched &= ~0x400
        return "OKAY"

    def _cmd_comm(self, p):
        if len(p) != 5:
            raise EmuError("07")
        if (
            p[0].upper() not in self.profile.bauds
            or p[1] not in "01"
            or p[2] not in "012"
            or p[3] not in "01"
            or p[4] not in "01"
        ):
            raise EmuError("06")
        if not self.profile.serial:
            return "OKAY"
        if self._ignore_comm:
            self._ignore_comm = False
            return "OKAY"
        new = BAUD_CODES[p[0].upper()]
        if new == 19200 and self._alias_19200:
            new = 1228739  # the USB converter's alias (spec A.5): no host at 19 200 baud can follow
        self._pending_baud = new
        return "OKAY", new

    def _cmd_reset(self, p):
        opt = p or self.profile.reset_default
        if opt not in "01" or len(opt) != 1:
            raise EmuError("23")
        self.reset_state()
        return "OKAY" if (opt == "0" and self.profile.family == "aurora") else "RESET"

    def _cmd_apirev(self, p):
        return self.profile.apirev

    def _cmd_ver(self, p):
        table = {"0": self.profile.ver0, "4": self.profile.ver4, "5": self.profile.ver5}
        if self.profile.family == "aurora":
            table["7"] = "Field Generator: Tabletop\n"
        if p not in table:
            raise EmuError("23" if p.isdigit() else "07")
        return table[p]

    def _cmd_echo(self, p):
        if not p:
            raise EmuError("03")
        return p

    def _cmd_beep(self, p):
        if len(p) != 1 or p not in "123456789":
            raise EmuError("23")
        return "1"

    def _params(self) -> dict:
        d = {f"Info.Timeout.{k}": f"{v:g}" for k, v in (self.profile.timeouts_s or {}).items()}
        d.update(
            {
                "Features.Firmware.Version": self.profile.ver4,
                "Features.Firmware.API Revision": self.profile.apirev,
                "Config.Combined Firmware Revision": self.profile.ver5,
                "Info.Status.New Alerts": "0",
                "Param.Tracking.Frame Frequency": f"{self.profile.frame_rate_hz:g}",
            }
        )
        return d

    def _cmd_get(self, p):
        params = self._params()
        keys = [k for k in params if (k.startswith(p[:-1]) if p.endswith("*") else k == p)]
        if not keys:
            raise EmuError("34")
        if "Info.Status.New Alerts" in keys:
            self.latched &= ~0x100
        return "".join(f"{k}={params[k]}\n" for k in keys)

    def _cmd_getinfo(self, p):
        params = self._params()
        if p not in params:
            raise EmuError("34")
        return f"{p}={params[p]};3;1;0;0;;{p}"

    def _cmd_set(self, p):
        if "=" not in p or not p.startswith("Param."):
            raise EmuError("34")
        return "OKAY"

    # ---- port handles ------------------------------------------------------------------------------

    def _assign_wired(self) -> None:
        have = {id(h.tool) for h in self.handles.values() if h.tool is not None}
        for tool in sorted(self.world.tools, key=lambda t: t.port):
            if tool.kind == "wired" and tool.plugged and id(tool) not in have:
                ph = self._new_handle()
                self.handles[ph] = Handle(ph, tool, wired=True, occupied=True)

    def _new_handle(self) -> int:
        ph = self.profile.first_handle
        while ph in self.handles:
            ph += 1
        if ph > 0xFF:
            raise EmuError("2D")
        return ph

    def _cmd_phsr(self, p):
        opt = p or "00"
        if opt not in ("00", "01", "02", "03", "04"):
            raise EmuError("23")
        self._assign_wired()
        self.latched &= ~0x400
        sel = {
            "00": lambda h: True,
            "01": lambda h: h.stale,
            "02": lambda h: h.occupied and not h.initialized and not h.stale,
            "03": lambda h: h.initialized and not h.enabled and not h.stale,
            "04": lambda h: h.enabled and not h.stale,
        }[opt]
        hs = [h for ph, h in sorted(self.handles.items()) if sel(h)]
        return "%02X" % len(hs) + "".join("%02X%03X" % (h.ph, h.status_bits()) for h in hs)

    def _cmd_phrq(self, p):
        if len(p) != 14:
            raise EmuError("07")
        if self.profile.family == "aurora":
            raise EmuError("01")
        ph = self._new_handle()
        self.handles[ph] = Handle(ph)
        return "%02X" % ph

    def _cmd_pvwr(self, p):
        if len(p) != 2 + 4 + 128:
            raise EmuError("07")
        h = self._handle(p[:2])
        addr, data = _hex_param(p[2:6], "23"), bytes.fromhex(p[6:]) if _is_hex(p[6:]) else None
        if data is None:
            raise EmuError("23")
        limit = 0x03C0 if self.profile.family == "aurora" else 0x3FC0
        if addr % 64 or addr > limit:
            raise EmuError("23")
        rom = h.rom if h.rom is not None else bytearray()
        if len(rom) < addr + 64:
            rom.extend(b"\0" * (addr + 64 - len(rom)))
        rom[addr : addr + 64] = data
        h.rom, h.occupied = rom, True
        return "OKAY"

    def _cmd_pinit(self, p):
        h = self._handle(p)
        if not h.occupied:
            raise EmuError("0D")
        if not h.wired:
            self._bind_rom(h)
        h.initialized = True
        return "OKAY"

    def _bind_rom(self, h: Handle) -> None:
        info = parse_rom(h.rom or b"")
        if not info.checksum_ok:
            raise EmuError("40" if self.profile.name == "vega" else "13")
        taken = {id(x.tool) for x in self.handles.values() if x.tool is not None and x is not h}
        free = [t for t in self.world.tools if t.kind == "passive" and id(t) not in taken]
        match = [t for t in free if t.part_number and t.part_number == info.part_number]
        if not (match or free):
            raise EmuError("0D")
        h.tool = (match or free)[0]

    def _cmd_pena(self, p):
        if len(p) != 3:
            raise EmuError("07")
        h = self._handle(p[:2])
        if p[2] not in "SDB":
            raise EmuError("09")
        if not h.initialized:
            if not self.profile.pena_implies_pinit:
                raise EmuError("0E")
            self._cmd_pinit(p[:2])
        h.enabled, h.priority = True, p[2]
        return "OKAY"

    def _cmd_pdis(self, p):
        self._handle(p).enabled = False
        return "OKAY"

    def _cmd_phf(self, p):
        h = self._handle(p)
        del self.handles[h.ph]
        return "OKAY"

    def _cmd_phinf(self, p):
        if len(p) != 6:
            raise EmuError("07")
        h = self._handle(p[:2])
        if not h.occupied:
            return "UNOCCUPIED"
        opt = _hex_param(p[2:], "23")
        if opt & ~0x0005:
            raise EmuError("23")
        name = getattr(h.tool, "name", "")
        part = (getattr(h.tool, "part_number", "") or name)[:20].encode("ascii", "replace").decode()
        out = ""
        if opt & 0x1:
            kind = "0A000000" if h.wired else "01000000"
            out += (
                kind
                + "ENDOLAB".ljust(12)
                + "000"
                + "%08X" % (abs(hash(name)) & 0xFFFFFFFF)
                + "%02X" % h.status_bits()
            )
        if opt & 0x4:
            out += part.ljust(20)
        return out

    def _cmd_ttcfg(self, p):
        self._handle(p)
        return "OKAY"

    def _cmd_led(self, p):
        if len(p) != 4:
            raise EmuError("07")
        self._handle(p[:2])
        if p[2] not in "123":
            raise EmuError("0A")  # LED number 1-3
        if p[3] not in "BFS":
            raise EmuError("0B")  # blank, flash, solid
        return "OKAY"

    def _cmd_irate(self, p):
        if p not in ("0", "1", "2"):
            raise EmuError("23")
        return "OKAY"

    def _cmd_vsel(self, p):
        return "OKAY"

    # ---- tracking ------------------------------------------------------------------------------------

    def _cmd_tstart(self, p):
        if p not in ("", "00", "40", "80", "C0"):
            raise EmuError("23")
        restarted = self.clock.tracking_started()  # a scene clocked from TSTART begins now
        if restarted or (p in ("80", "C0") and self.profile.name != "vega"):
            self.k_origin, self.frame_offset = self._k(), 0
        self.mode = "TRACKING"
        return "OKAY"

    def _cmd_tstop(self, p):
        if self.mode != "TRACKING" and self.profile.name != "vega":
            raise EmuError("0C")
        self.mode = "SETUP"
        return "OKAY"

    def _options(self, p: str) -> int:
        if p == "":
            return 0x0001
        opts = _hex_param(p, "23")
        if len(p) != 4 or not opts & 0x0001 or opts & ~0x1801:
            raise EmuError("23")  # 0002/0004/0008 are not emulated (documented limitation)
        return opts

    def _cmd_tx(self, p):
        opts = self._options(p)
        recs, sys_status = self._records(opts)
        return render_tx(recs, sys_status, with_strays=bool(opts & 0x1000))

    def _cmd_bx(self, p):
        opts = self._options(p)
        recs, sys_status = self._records(opts)
        return render_bx(recs, sys_status, with_strays=bool(opts & 0x1000))

    def _frame_number(self, k: int) -> int:
        return (self.profile.frame_step * (k - self.k_origin) + self.frame_offset) % (1 << 32)

    def _records(self, opts: int):
        now = self.clock.now()
        k = self._k(now)
        flags, sys_extra, k = self._apply_world_faults(now, k)
        if self.serve_log is not None:  # when each request arrived and was served (benchmarks)
            self.serve_log.append((self._t_arrived, now, k))
        sys_status = self.latched | sys_extra
        self.latched = 0
        recs = []
        for ph, h in sorted(self.handles.items()):
            if not h.enabled and not h.stale:
                continue
            if h.stale or h.tool is None or not h.tool.plugged:
                recs.append(EmuRecord(ph, "disabled"))
                continue
            recs.append(self._record(h, k, flags.get(h.tool.name, _Flags()), opts, sys_extra))
        return recs, sys_status

    def _record(self, h: Handle, k: int, fl: _Flags, opts: int, sys_extra: int) -> EmuRecord:
        s = self.world.sample(h.tool.name, k)
        frame = self._frame_number(k)
        pstat = (
            0x31
            | (0x40 if (fl.oov or s.status == "OUT_OF_VOLUME") else 0)
            | (0x80 if fl.partial else 0)
            | (0x200 if fl.ir else 0)
        )
        usable = s.status == "OK" and not (fl.missing or fl.ir or sys_extra & 0x20)
        if (fl.oov or fl.partial) and usable and not opts & 0x0800:
            usable = False
        if not usable:
            return EmuRecord(h.ph, "missing", port_status=pstat, frame=frame)
        q = tuple(-v for v in s.q_wxyz) if fl.flip else s.q_wxyz
        if self.profile.q0_nonneg and q[0] < 0:
            q = tuple(-v for v in q)
        return EmuRecord(h.ph, "valid", q, s.t_mm, s.error, pstat, frame)

    def _apply_world_faults(self, now: float, k: int):
        flags: dict[str, _Flags] = {}
        sys_extra = 0
        for rule in self.faults.active_world(now):
            f, tool = rule.fault, rule.params.get("tool")
            first = rule.started_s is None  # (on the rule: an id() may be reused once a rule is cleared)
            if first:
                rule.started_s = now
            if first:
                self.stats.faults[f] += 1
            fl = flags.setdefault(tool, _Flags()) if tool else _Flags()
            if f in ("occlude",):
                fl.missing = True
            elif f == "tool_out_of_volume":
                fl.oov = True
            elif f == "partial_out_of_volume":
                fl.partial = True
            elif f == "frame_wrap" and first:
                n = int(rule.params.get("n", 3))
                self.frame_offset = (
                    self.frame_offset - self._frame_number(k) - n * self.profile.frame_step
                ) % (1 << 32)
            elif f == "clock_drift" and first:
                self.drift_ppm = float(rule.params.get("ppm", 100.0))
            elif f == "ir_interference":
                fl.ir = True
            elif f == "quat_sign_flip":
                fl.flip = True
            elif f == "fg_disconnect":
                sys_extra |= 0x20
            elif f == "diagnostic_pending":
                sys_extra |= 0x100
            elif f == "frame_skip" and first:
                self.frame_offset += self.profile.frame_step * int(rule.params.get("n", 10))
            elif f == "frame_repeat":
                k = int(math.floor(rule.after_s * self.profile.frame_rate_hz))
            elif f in ("tool_unplug", "tool_plug") and first:
                self._plug(tool, f == "tool_plug")
        return flags, sys_extra, k

    def _plug(self, name: str, plugged: bool) -> None:
        tool = self.world.tool(name)
        tool.plugged = plugged
        if plugged:
            self.latched |= 0x40
            return
        self.latched |= 0x80
        for h in self.handles.values():
            if h.tool is tool:
                h.stale, h.occupied, h.initialized, h.enabled = True, False, False, False

    # ---- control API helpers -------------------------------------------------------------------------

    def plug(self, name: str) -> None:
        """Plug a wired tool in (system status bit 6; a new handle on the next PHSR)."""
        self._plug(name, True)

    def unplug(self, name: str) -> None:
        """Unplug a tool (DISABLED in tracking replies, system status bit 7)."""
        self._plug(name, False)

    def set_pose(self, name: str, T_tracker_tool) -> None:
        """Hold a tool at a fixed true pose (4, 4) (mm) from now on."""
        from ...se3 import check_T
        from .world import Trajectory

        tool = self.world.tool(name)
        tool.trajectory = Trajectory.static(check_T(T_tracker_tool, "T_tracker_tool"))
        self.world._cache.clear()
