"""The NDI emulator process: transports (pty, TCP) around the device model of ``endolab.sim.ndi_device``.

Run it with ``endolab emulate --device aurora|spectra|vicra|vega --transport pty|tcp:PORT
[--scenario FILE] [--port-registry DIR] [--realtime]`` (:mod:`endolab.cli.emulate` parses the command
line into :class:`EmulatorOptions`; :class:`~endolab.io.emulator_process.EmulatorProcess` starts
``python -m endolab.cli.emulate``); it
prints one JSON line ``{"event": "ready", "url": ..., "roms": {...}}`` and serves until
interrupted. Clients connect exactly as to hardware: ``serial.Serial(url)`` for a pty (``url`` is a
stable symlink to the current ``/dev/pts/N``, re-pointed after a ``disconnect`` fault, like a udev
``by-id`` link), or ``socket://127.0.0.1:PORT`` for TCP (the Vega's transport).

USB identity: a pty is published in a port registry (``--port-registry``) with a USB VID:PID and
serial number (scenario key ``"usb"``), which :func:`emulated_comports` lists the way
``serial.tools.list_ports.comports()`` lists real ports. The ``usb_replug`` fault removes the node's
names (link and registry entry) for ``absent_s`` and publishes a new ``/dev/pts/M`` with the same
identity, so a driver must find the device again by its identity (spec B.8).

Timing: TCP connections get the kernel's receive timestamp of each request (``SO_TIMESTAMPNS``),
kept in the serve log beside the time the request was processed, so benchmarks can tell the
emulator's delays from the client's. ``--realtime`` runs the protocol loop at real-time priority
(:func:`raise_priority`): the emulator stands in for the tracker's own processor.

A pty shows the baud rate the client set (so wrong-baud faults are real) but cannot carry a BREAK;
the control operation ``break`` stands in for it (spec B.3).

:class:`~endolab.io.emulator_process.EmulatorProcess` spawns the emulator as a separate process
(required for ``ndicapy``, which holds the GIL, spec B.3) and talks to its control API: JSON lines on
the child's stdin/stdout,
``{"op": "advance", "args": {"dt_s": 1.0}}`` -> ``{"ok": true, "result": ...}``. Operations:
``break``, ``reset``, ``advance``, ``plug``, ``unplug``, ``set_pose``, ``inject``, ``clear_faults``,
``disconnect``, ``get_state``, ``serve_log``, ``quit``. A line that is not such an object, an unknown
operation or bad arguments are answered ``{"ok": false, "error": ...}`` and the emulator carries on
(:meth:`EmulatorServer.answer_control`); the control channel must be a pipe, socket or terminal (a
regular file or ``/dev/null`` is refused at start).

Scenario key ``"scene_args"`` (read here, beside the device's ``"scene"``): keyword arguments of the
scene factory, which is then called ``f(seed, **scene_args)`` (see :func:`_scene_with_args`).

TCP serves several connections at once (the Vega's Master/Monitor roles, spec A.4); a ``disconnect``
closes the newest. ``serve_log`` (scenario key ``"log_polls": true``) saves, for every TX/BX the
device answered, when the request arrived, when it was served and the frame it sampled -- with the
clock's ``t0_monotonic_s`` this tells the emulator's own scheduling delays from the client's.
"""

from __future__ import annotations

import base64
import gc
import heapq
import itertools
import json
import os
import selectors
import signal
import socket
import struct
import sys
import tempfile
import termios
import threading
import time
import tty
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..plugins import resolve
from ..sim.ndi_device import build_device, load_scenario
from ..sim.ndi_device.engine import Output
from ..sim.ndi_device.scenario import tool_roms
from ..sim.ndi_device.world import CHUNK

__all__ = [
    "EmulatorOptions",
    "EmulatorServer",
    "emulated_comports",
    "raise_priority",
    "read_scenario",
    "run",
]

_SPEEDS = {
    getattr(termios, f"B{n}"): n
    for n in (9600, 19200, 38400, 57600, 115200, 230400, 921600)
    if hasattr(termios, f"B{n}")
}


#: USB identity of an emulated serial device when the scenario gives none (key ``"usb"``). A
#: placeholder, not NDI's (the spec gives no USB IDs): the driver re-probes by whatever identity the
#: port had when it was opened, so only stability across a replug matters.
DEFAULT_USB = {"vid": 0x1209, "pid": 0x0001, "manufacturer": "endolab", "product": "NDI emulator"}

#: Linux ``SO_TIMESTAMPNS`` (asm-generic/socket.h; Python's socket module does not export it): the
#: kernel stamps each received segment with CLOCK_REALTIME, delivered as ``SCM_TIMESTAMPNS`` = same value.
_SO_TIMESTAMPNS = 35


class _Pty:
    """A pty pair published like a USB serial device: a stable symlink and a port-registry entry.

    The symlink plays a udev ``/dev/serial/by-id`` link (it follows the device); the registry entry
    (``<registry>/<link name>.json``: device path, VID, PID, serial number) plays the USB bus that
    ``serial.tools.list_ports`` enumerates -- :func:`emulated_comports` reads it back as
    ``ListPortInfo`` objects.
    """

    def __init__(self, link: Path, registry: Path | None = None, usb: dict | None = None):
        self.link = link
        self.registry = Path(registry) if registry is not None else None
        self.usb = {**DEFAULT_USB, **(usb or {})}
        self.master = self.slave = -1
        self.open()
        self.publish()

    @property
    def device(self) -> str:
        """The current device node (``/dev/pts/N``)."""
        return os.ttyname(self.slave)

    def _entry(self) -> Path | None:  # one file per emulator process: several may share a registry
        return None if self.registry is None else self.registry / f"{os.getpid()}-{self.link.name}.json"

    def open(self) -> None:
        """A new pty pair (not yet published); the previous pair is closed."""
        old = (self.master, self.slave)
        self.master, self.slave = os.openpty()  # before the old pair closes: a different number
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        for fd in old:
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass

    def publish(self) -> None:
        """The device node appears: symlink and registry entry point at it."""
        tmp = self.link.with_name(self.link.name + ".tmp")
        tmp.unlink(missing_ok=True)
        os.symlink(self.device, tmp)
        os.replace(tmp, self.link)
        entry = self._entry()
        if entry is not None:
            entry.parent.mkdir(parents=True, exist_ok=True)
            tmp = entry.with_name(entry.name + ".tmp")
            tmp.write_text(json.dumps({"device": self.device, "link": str(self.link), **self.usb}))
            os.replace(tmp, entry)

    def unpublish(self) -> None:
        """The device node disappears (USB unplug): symlink and registry entry removed."""
        self.link.unlink(missing_ok=True)
        entry = self._entry()
        if entry is not None:
            entry.unlink(missing_ok=True)

    def reopen(self) -> None:
        """Disconnect: a new /dev/pts/N at once, published under the same names."""
        self.open()
        self.publish()

    def close(self) -> None:
        self.unpublish()
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def host_baud(self) -> int | None:
        try:
            return _SPEEDS.get(termios.tcgetattr(self.master)[4])
        except termios.error:
            return None


def emulated_comports(registry) -> list:
    """The emulated serial devices of a port registry, as ``serial.tools.list_ports`` reports ports.

    Parameters
    ----------
    registry : str or Path
        Folder an emulator publishes its pty in (``--port-registry``;
        :attr:`~endolab.io.emulator_process.EmulatorProcess.registry`).

    Returns
    -------
    list of serial.tools.list_ports_common.ListPortInfo
        ``device``, ``vid``, ``pid``, ``serial_number``, ``manufacturer``, ``product``, ``hwid``:
        a drop-in for ``serial.tools.list_ports.comports()`` (the driver's ``port_finder``).
    """
    from serial.tools.list_ports_common import ListPortInfo

    out = []
    for entry in sorted(Path(registry).glob("*.json")):
        try:
            d = json.loads(entry.read_text())
        except (OSError, ValueError):
            continue  # being replaced, or removed while we looked
        if not os.path.exists(d.get("device", "")):
            continue
        info = ListPortInfo(d["device"], skip_link_detection=True)
        for key in ("vid", "pid", "serial_number", "manufacturer", "product"):
            setattr(info, key, d.get(key))
        info.apply_usb_info()
        out.append(info)
    return out


def raise_priority() -> str:
    """Give the calling thread real-time scheduling (SCHED_FIFO 10), else nice -10; say which it got.

    An emulator stands in for a tracker's dedicated processor, which a desktop's other work never
    delays; this takes the emulator's protocol loop out of the ordinary time-sharing queue
    (``--realtime``). It only ever sleeps in ``select`` between requests, so it cannot starve the
    machine; Linux also caps real-time threads at 95 % of each second (``sched_rt_runtime_us``).
    """
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "SCHED_FIFO 10"
    except (AttributeError, OSError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except OSError:
        return "normal (no permission to raise it)"


def _listen(transport: str) -> socket.socket:
    """The listening socket of ``tcp:PORT`` on 127.0.0.1; a bad or busy port is an :class:`InputError`."""
    port = transport[4:]
    if not (port.isascii() and port.isdigit() and int(port) < 65536):
        raise InputError(
            f"transport tcp:PORT needs a port number 0-65535 (0: any free port); got {transport!r}"
        )
    try:
        return socket.create_server(("127.0.0.1", int(port)))
    except OSError as exc:
        raise InputError(
            f"cannot listen on 127.0.0.1:{port} ({exc.strerror or exc}): another emulator or program may "
            "hold it; choose another port, or tcp:0 for any free one"
        ) from None


class EmulatorServer:
    """The emulator's event loop: one device model, a pty or TCP listener, a control channel.

    Parameters
    ----------
    device : NdiDeviceModel
    transport : str
        ``"pty"`` or ``"tcp:PORT"`` (PORT 0: any free port).
    link : str or Path, optional
        Path of the pty symlink (default: in a temporary directory).
    transcript : str or Path, optional
        JSON-lines file of every byte in each direction (spec B.10).
    control : bool
        Read control operations from stdin.
    """

    def __init__(
        self,
        device,
        transport: str = "pty",
        *,
        link=None,
        transcript=None,
        control: bool = False,
        registry=None,
        usb: dict | None = None,
    ):
        self.device = device
        self.sel = selectors.DefaultSelector()
        self.pending: list = []
        self._seq = itertools.count()
        self._last_due: dict = {}
        self._replug_due: float | None = None
        self.running = True
        self.conns: dict = {}
        self.control = control
        # kernel receive timestamps tell when a request arrived, apart from when this process ran
        # (serve_log diagnostics; real clock only: a virtual clock has no relation to the kernel's)
        self.arrival_clock = "process"
        if transport == "pty":
            self._tmp = tempfile.mkdtemp(prefix="endolab-ndi-")
            self.pty = _Pty(Path(link) if link else Path(self._tmp) / "ndi0", registry, usb)
            self.sel.register(self.pty.master, selectors.EVENT_READ, ("pty", None))
            self.url = str(self.pty.link)
            self.listener = None
        elif transport.startswith("tcp:"):
            self.pty = None
            self.listener = _listen(transport)
            self.listener.setblocking(False)
            self.sel.register(self.listener, selectors.EVENT_READ, ("listen", None))
            self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        else:
            raise InputError(f"transport must be 'pty' or 'tcp:PORT'; got {transport!r}")
        self.transcript = open(transcript, "a", buffering=1) if transcript else None  # (after the transport)
        self._ctl_buf = b""
        if control:
            try:
                self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, ("control", None))
            except (OSError, ValueError) as exc:  # epoll cannot wait on a regular file or /dev/null
                self.close()
                raise InputError(
                    "--control reads control operations from stdin, which must be a pipe, socket or "
                    f"terminal the emulator can wait on ({exc}); stdin here is a regular file or "
                    "/dev/null: pipe the operations in instead (e.g. 'cat ops.jsonl | endolab emulate "
                    "--control'; the emulator stops at the end of its input), or drop --control"
                ) from None
            os.set_blocking(sys.stdin.fileno(), False)

    # ---- I/O --------------------------------------------------------------------------------------

    def _log(self, direction: str, data: bytes) -> None:
        if self.transcript and data:
            self.transcript.write(
                json.dumps(
                    {
                        "t_ns": time.monotonic_ns(),
                        "vt": self.device.clock.now(),
                        "dir": direction,
                        "b64": base64.b64encode(data).decode(),
                    }
                )
                + "\n"
            )

    def _write(self, key, data: bytes) -> None:
        self._log("d2h", data)
        try:
            if key is None:
                if self.pty is not None:  # (TCP: None is "the newest connection", and there is none)
                    os.write(self.pty.master, data)
            elif key in self.conns:
                self.conns[key].sendall(data)
        except OSError:
            pass

    def _schedule(self, key, outs: list[Output]) -> None:
        now = time.monotonic()
        for out in outs:
            due = max(now, self._last_due.get(key, now)) + self.device.clock.real_delay(out.delay_s)
            self._last_due[key] = due
            heapq.heappush(
                self.pending, (due, next(self._seq), key, out, self.device.clock.now() + out.delay_s)
            )

    def _flush_due(self) -> None:
        now = time.monotonic()
        if self._replug_due is not None and now >= self._replug_due:
            self._replug_due = None
            self.pty.publish()
            self._announce({"event": "replug", "url": self.url, "device": self.pty.device})
        while self.pending and self.pending[0][0] <= now:
            _, _, key, out, vt = heapq.heappop(self.pending)
            self.device.clock.advance_to(vt)
            if out.close:
                self._disconnect(key, replug_absent_s=out.replug_absent_s)
                continue
            self._write(key, out.data)
            if out.baud_after is not None:
                self.device.baud = out.baud_after

    def _disconnect(self, key, replug_absent_s: float | None = None) -> None:
        """Close a link. pty: ``disconnect`` puts a new node behind the same names at once; a USB
        replug (``replug_absent_s``) removes the node's names, and publishes the new node (same USB
        identity, different path) after that many device seconds."""
        self.pending = [p for p in self.pending if p[2] != key]
        heapq.heapify(self.pending)
        if key is None and self.pty is not None:
            self.sel.unregister(self.pty.master)
            if replug_absent_s is None:
                self.pty.reopen()
                self._announce({"event": "replug", "url": self.url, "device": self.pty.device})
            else:
                self.pty.unpublish()
                self.pty.open()  # enumerating: exists, but not published until the delay is over
                self._replug_due = time.monotonic() + self.device.clock.real_delay(replug_absent_s)
                self._announce({"event": "unplug", "url": self.url})
            self.sel.register(self.pty.master, selectors.EVENT_READ, ("pty", None))
        elif key in self.conns:
            sock = self.conns.pop(key)
            self.sel.unregister(sock)
            sock.close()
        self.device.connection_closed(key)

    def _announce(self, msg: dict) -> None:
        sys.stdout.write(json.dumps(msg) + "\n")
        sys.stdout.flush()

    # ---- events -------------------------------------------------------------------------------------

    def _on_pty(self) -> None:
        try:
            data = os.read(self.pty.master, 65536)
        except (BlockingIOError, OSError):
            return
        self._log("h2d", data)
        self._schedule(None, self.device.feed(data, self.pty.host_baud(), conn=None))

    def _on_accept(self) -> None:
        sock, _ = self.listener.accept()
        sock.setblocking(True)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        if not self.device.clock.virtual and sys.platform.startswith("linux"):
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.arrival_clock = "kernel"
            except OSError:
                pass
        key = sock.fileno()
        self.conns[key] = sock
        self.sel.register(sock, selectors.EVENT_READ, ("conn", key))

    def _on_conn(self, key) -> None:
        t_arrival = None
        try:
            if self.arrival_clock == "kernel":
                data, anc, _, _ = self.conns[key].recvmsg(65536, socket.CMSG_SPACE(16))
                t_arrival = self._arrival(anc)
            else:
                data = self.conns[key].recv(65536)
        except OSError:
            data = b""
        if not data:
            self._disconnect(key)
            return
        self._log("h2d", data)
        self._schedule(key, self.device.feed(data, conn=key, t_arrival_s=t_arrival))

    def _arrival(self, ancillary) -> float | None:
        """Device time at which the kernel received the segment (``SCM_TIMESTAMPNS``), or None."""
        for level, kind, raw in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
                sec, nsec = struct.unpack_from("qq", raw)
                age_s = (time.time_ns() - (sec * 1_000_000_000 + nsec)) * 1e-9
                if 0.0 <= age_s < 10.0:  # else the wall clock was stepped: no usable timestamp
                    return self.device.clock.now() - age_s
        return None

    def _current_key(self):
        return None if self.pty is not None else next(reversed(self.conns), None)

    def _on_control(self) -> None:
        try:
            chunk = os.read(sys.stdin.fileno(), 65536)
        except BlockingIOError:
            return
        if not chunk:
            self.running = False
            return
        self._ctl_buf += chunk
        while b"\n" in self._ctl_buf:
            line, self._ctl_buf = self._ctl_buf.split(b"\n", 1)
            if line.strip():
                self._announce(self.answer_control(line))

    def answer_control(self, line: bytes) -> dict:
        """Run one control line (a JSON object ``{"id": .., "op": .., "args": {..}}``); its answer.

        Never raises: a line that is not such an object, an unknown operation or bad arguments give
        ``{"id": .., "ok": false, "error": "..."}``, and the emulator carries on.
        """
        try:
            msg = json.loads(line)
        except ValueError as exc:  # also bytes that are not UTF-8
            return {"id": None, "ok": False, "error": f"not a JSON line ({exc}): {bytes(line[:80])!r}"}
        if not isinstance(msg, dict) or not isinstance(msg.get("args", {}) or {}, dict):
            return {
                "id": msg.get("id") if isinstance(msg, dict) else None,
                "ok": False,
                "error": 'a control line is a JSON object {"id": ..., "op": "...", "args": {...}}; '
                f"got {bytes(line[:80])!r}",
            }
        try:
            return self._control(msg)
        except Exception as exc:  # noqa: BLE001 -- one bad operation must not take the device away
            return {"id": msg.get("id"), "ok": False, "error": f"internal error {type(exc).__name__}: {exc}"}

    def _control(self, msg: dict) -> dict:
        op, args, d = msg.get("op"), msg.get("args", {}) or {}, self.device
        try:
            result = None
            if op == "break":
                self._schedule(self._current_key(), d.break_())
            elif op == "reset":
                d.reset_state()
                self._schedule(self._current_key(), [Output(b"RESETBE6F\r")])
            elif op == "advance":
                d.clock.advance(float(args["dt_s"]))
            elif op in ("plug", "unplug"):
                getattr(d, op)(args["tool"])
            elif op == "set_pose":
                d.set_pose(args["tool"], np.asarray(args["T"], float))
            elif op == "inject":
                d.faults.add(args)
            elif op == "clear_faults":
                d.faults.clear()
            elif op == "disconnect":
                self._disconnect(self._current_key())
            elif op == "get_state":
                result = {**d.get_state(), "transport": self.transport_state()}
            elif op == "serve_log":
                result = self._save_serve_log(args["path"])
            elif op == "quit":
                self.running = False
            else:
                raise ValueError(f"unknown control op {op!r}")
            return {"id": msg.get("id"), "ok": True, "result": result}
        except (KeyError, ValueError, TypeError, RuntimeError, OSError) as exc:
            return {"id": msg.get("id"), "ok": False, "error": f"{type(exc).__name__}: {exc}"}

    def transport_state(self) -> dict:
        """Where the device is reachable now and how arrivals are dated."""
        device = None
        if self.pty is not None and self._replug_due is None:
            device = self.pty.device
        return {"url": self.url, "device": device, "arrival_clock": self.arrival_clock}

    def _save_serve_log(self, path: str) -> dict:
        """Save the serve log to ``path`` (.npy): ``(n, 3)`` float64, one row per TX/BX answered,
        ``[arrival device time s, processing device time s, frame index k]`` (arrival = processing
        when the transport cannot timestamp arrivals: ``arrival_clock`` says which)."""
        d = self.device
        if d.serve_log is None:
            raise ValueError("the serve log is off; start the emulator with scenario key 'log_polls': true")
        np.save(path, np.asarray(d.serve_log, float).reshape(-1, 3))
        return {
            "n": len(d.serve_log),
            "t0_monotonic_s": getattr(d.clock, "t0_monotonic_s", None),
            "frame_rate_hz": d.profile.frame_rate_hz,
            "drift_ppm": d.drift_ppm,
            "arrival_clock": self.arrival_clock,
        }

    def serve(self, announce: dict | None = None) -> None:
        """Run until ``quit``, EOF on the control channel, SIGINT or SIGTERM."""
        if announce is not None:
            self._announce(announce)
        handlers = {
            "pty": lambda k: self._on_pty(),
            "listen": lambda k: self._on_accept(),
            "conn": self._on_conn,
            "control": lambda k: self._on_control(),
        }
        try:
            while self.running:
                timeout = max(0.0, self.pending[0][0] - time.monotonic()) if self.pending else 0.2
                if self._replug_due is not None:
                    timeout = min(timeout, max(0.0, self._replug_due - time.monotonic()))
                for skey, _ in self.sel.select(timeout):
                    kind, key = skey.data
                    handlers[kind](key)
                self._flush_due()
        finally:
            self.close()

    def close(self) -> None:
        if self.pty is not None:
            self.pty.close()
        if self.listener is not None:
            self.listener.close()
        for sock in self.conns.values():
            sock.close()
        if self.transcript:
            self.transcript.close()


# --------------------------------------------------------------------------------------------------
# process entry point


def read_scenario(source) -> dict:
    """A scenario mapping from a JSON or YAML file (YAML needs PyYAML), a mapping, or None (defaults).

    Parameters
    ----------
    source : str, pathlib.Path, mapping or None

    Returns
    -------
    dict

    Raises
    ------
    InputError
        The file does not exist, is not valid JSON/YAML, is not a mapping, or is YAML without PyYAML.
    """
    if source is None or isinstance(source, dict):
        return load_scenario(source)
    path = Path(source)
    if not path.is_file():
        raise InputError(f"scenario file {str(path)!r} does not exist; give a JSON or YAML scenario file")
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise InputError(
                f"{path} is YAML but PyYAML is not installed; pip install pyyaml or use JSON"
            ) from None
        data = yaml.safe_load(text) or {}
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"scenario file {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(f"scenario file {path} must hold a mapping; got {type(data).__name__}")
    return load_scenario(data)


def _scene_with_args(scenario: dict, seed):
    """The scene of scenario keys ``"scene": "module:function"`` and ``"scene_args": {...}``, or None.

    ``scene_args`` (a JSON mapping) are keyword arguments of the scene factory, called
    ``f(seed, **scene_args)``, so that a scene can be built from parameters other than the seed (e.g.
    ``endolab.experiments.oblique.sources.recording_scene(seed, params=...)``). Without ``scene_args`` the
    device builds the scene itself as ``f(seed)``.
    """
    extra = scenario.get("scene_args")
    if extra is None:
        return None
    spec = scenario.get("scene")
    if not spec:
        raise ValueError("scenario key 'scene_args' needs 'scene': 'package.module:function' beside it")
    if not isinstance(extra, dict):
        raise ValueError(f"scenario key 'scene_args' must be a mapping of keyword arguments; got {extra!r}")
    factory = resolve(str(spec), "scene")
    seed = int(scenario.get("seed", 0) if seed is None else seed)
    return factory(seed, **extra)


@dataclass(frozen=True)
class EmulatorOptions:
    """What an emulator process serves (the options of ``endolab emulate``).

    Attributes
    ----------
    device : {"aurora", "spectra", "vicra", "vega"}
        Device profile.
    transport : str
        ``"pty"`` or ``"tcp:PORT"`` (``tcp:0``: any free port).
    scenario : str or pathlib.Path or dict, optional
        Scenario (JSON/YAML file or mapping): tools, trajectories, faults, clock.
    seed : int, optional
        Overrides the scenario's seed.
    link : str, optional
        Path of the pty symlink (default: a temporary directory).
    rom_dir : str, optional
        Where to write the passive tools' ``.rom`` files.
    transcript : str, optional
        JSON-lines wire transcript to append to.
    control : bool
        Read control operations from stdin (JSON lines).
    port_registry : str, optional
        Folder to publish the pty's USB identity in.
    realtime : bool
        Run the protocol loop at real-time priority (:func:`raise_priority`).
    """

    device: str = "aurora"
    transport: str = "pty"
    scenario: object = None
    seed: int | None = None
    link: str | None = None
    rom_dir: str | None = None
    transcript: str | None = None
    control: bool = False
    port_registry: str | None = None
    realtime: bool = False

    def __post_init__(self):
        check_transport(self.transport)


def check_transport(transport: str) -> str:
    """``transport`` if it is ``"pty"`` or ``"tcp:PORT"`` with PORT 0-65535 (0: any free port).

    Raises
    ------
    InputError
        Anything else, saying what to write.
    """
    if transport == "pty":
        return transport
    kind, _, port = str(transport).partition(":")
    if kind == "tcp" and port.isascii() and port.isdigit() and 0 <= int(port) <= 65535:
        return transport
    raise InputError(
        f"transport must be 'pty' or 'tcp:PORT' with PORT 0-65535 (0: any free port); got {transport!r}"
    )


def run(args: EmulatorOptions) -> int:
    """Build the device from ``args`` and serve; prints the ready line first."""
    scenario = read_scenario(args.scenario)
    device = build_device(
        scenario, device=args.device, seed=args.seed, scene=_scene_with_args(scenario, args.seed)
    )
    usb = dict(scenario.get("usb") or {})
    usb.setdefault("serial_number", f"EMU-{device.profile.name.upper()}-{os.getpid()}")
    server = EmulatorServer(
        device,
        args.transport,
        link=args.link,
        transcript=args.transcript,
        control=args.control,
        registry=args.port_registry,
        usb=usb,
    )
    rom_dir = Path(args.rom_dir or tempfile.mkdtemp(prefix="endolab-roms-"))
    rom_dir.mkdir(parents=True, exist_ok=True)
    roms = {}
    for name, rom in tool_roms(device.world).items():
        path = rom_dir / f"{name}.rom"
        path.write_bytes(rom)
        roms[name] = str(path)
    if scenario.get("log_polls"):
        device.serve_log = []
    signal.signal(signal.SIGTERM, lambda *_: setattr(server, "running", False))
    precompute_s = float(scenario.get("precompute_s", 0.0))
    if precompute_s > 0:  # measure the whole run before serving: no simulation work while answering
        device.world.prefetch(0, ahead=int(precompute_s * device.profile.frame_rate_hz) // CHUNK + 1)
        if not device.clock.virtual:
            device.clock.restart()  # the device's clock starts now
        device.reset_state()
    gc.freeze()  # the precomputed world is permanent: keep the collector from rescanning it
    if not device.clock.virtual and precompute_s <= 0:
        # (with the run precomputed there is nothing to fetch, and no second thread may hold the GIL
        # the protocol loop needs: descheduled at normal priority, it would stall a real-time loop)
        _start_prefetch(device, server)
    # after the prefetch thread started: only the protocol loop runs at the raised priority
    priority = raise_priority() if args.realtime else "normal"
    try:
        server.serve(
            {
                "event": "ready",
                "url": server.url,
                "device": device.profile.name,
                "pid": os.getpid(),
                "roms": roms,
                "tools": [t.name for t in device.world.tools],
                "frame_rate_hz": device.profile.frame_rate_hz,
                "priority": priority,
                "usb": usb if server.pty is not None else None,
                "device_path": server.pty.device if server.pty is not None else None,
            }
        )
    except KeyboardInterrupt:
        pass
    return 0


def _start_prefetch(device, server) -> None:
    """Measure the world ahead of the real-time clock on a helper thread (no stall at chunk edges)."""
    sys.setswitchinterval(0.0005)  # the protocol loop gets the GIL back within half a millisecond

    def loop():
        while server.running:
            device.world.prefetch(device._k(), ahead=2)
            time.sleep(0.02)

    threading.Thread(target=loop, daemon=True, name="world-prefetch").start()
