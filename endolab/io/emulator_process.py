"""The NDI emulator as a separate process, driven through its control API (the client side).

:class:`EmulatorProcess` starts ``python -m endolab.cli.emulate`` (:mod:`endolab.io.emulator` serves)
and talks to it: JSON lines on the child's stdin/stdout, ``{"op": "advance", "args": {"dt_s": 1.0}}``
-> ``{"ok": true, "result": ...}``. A separate process is required for ``ndicapy``, which holds the GIL
(spec B.3), and it is what a real device is: another processor.
"""

from __future__ import annotations

import itertools
import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ..errors import DeviceError, InputError
from ..sim.ndi_device import PROFILES
from .emulator import emulated_comports

__all__ = ["EmulatorProcess"]


class EmulatorProcess:
    """Spawn the emulator as a separate process and drive its control API.

    Parameters
    ----------
    device : {"aurora", "spectra", "vicra", "vega"}
    transport : str
        ``"pty"`` or ``"tcp:PORT"`` (``"tcp:0"`` picks a free port).
    scenario : dict or path, optional
        Its key ``"usb"`` (``vid``, ``pid``, ``serial_number``, ...) sets the pty's USB identity.
    seed : int, optional
    transcript : path, optional
    start_timeout_s : float
    port_registry : path, optional
        Folder the pty's USB identity is published in (default: a private one). Several emulators
        may share one, like several devices on one USB bus.
    realtime : bool
        Run the protocol loop at real-time priority (:func:`raise_priority`).

    Attributes
    ----------
    url : str
        What to open: a pty symlink path (it follows the device, like a udev by-id link) or
        ``socket://127.0.0.1:PORT``.
    device_path : str or None
        The pty's device node at start (``/dev/pts/N``); it changes on a ``usb_replug``.
    usb : dict or None
        The pty's USB identity (``vid``, ``pid``, ``serial_number`` ...).
    registry : Path
        The port registry; :meth:`comports` lists it.
    roms : dict
        Tool name -> path of its generated ``.rom`` (passive tools).
    tools : list of str
    priority : str
        The scheduling the emulator's protocol loop got.
    """

    def __init__(
        self,
        device: str = "aurora",
        transport: str = "pty",
        *,
        scenario=None,
        seed: int | None = None,
        transcript=None,
        start_timeout_s: float = 30.0,
        port_registry=None,
        realtime: bool = False,
    ):
        if not isinstance(device, str) or device not in PROFILES:
            raise InputError(f"device must be one of {sorted(PROFILES)}; got {device!r}")
        self._tmp = tempfile.TemporaryDirectory(prefix="endolab-emu-")
        self.registry = Path(port_registry) if port_registry else Path(self._tmp.name) / "ports"
        cmd = [
            sys.executable,
            "-m",
            "endolab.cli.emulate",
            "--device",
            device,
            "--transport",
            transport,
            "--control",
            "--rom-dir",
            str(Path(self._tmp.name) / "roms"),
            "--link",
            str(Path(self._tmp.name) / "ndi0"),
            "--port-registry",
            str(self.registry),
        ]
        if realtime:
            cmd.append("--realtime")
        if scenario is not None:
            path = scenario
            if isinstance(scenario, dict):
                path = Path(self._tmp.name) / "scenario.json"
                path.write_text(json.dumps(scenario))
            cmd += ["--scenario", str(path)]
        if seed is not None:
            cmd += ["--seed", str(seed)]
        if transcript is not None:
            cmd += ["--transcript", str(transcript)]
        # the child's stderr goes to a file: a pipe nobody reads could fill up and stall it, and the
        # file's last line is the child's own reason when it fails (reported by _failure)
        self._stderr_path = Path(self._tmp.name) / "stderr.txt"
        with open(self._stderr_path, "wb") as err:
            self.proc = subprocess.Popen(
                cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err, bufsize=0
            )
        self._buf = b""
        self._id = itertools.count(1)
        try:
            ready = self._read_message(start_timeout_s)
            if ready.get("event") != "ready":
                raise DeviceError(f"the emulator did not start: its first message was {ready}")
        except BaseException:
            self.close()
            raise
        self.url, self.roms, self.tools = ready["url"], ready["roms"], ready["tools"]
        self.device, self.frame_rate_hz, self.pid = ready["device"], ready["frame_rate_hz"], ready["pid"]
        self.priority, self.usb, self.device_path = ready["priority"], ready["usb"], ready["device_path"]
        self.messages: list[dict] = []

    def comports(self) -> list:
        """The registry's ports, as ``serial.tools.list_ports.comports()`` lists ports (``port_finder``)."""
        return emulated_comports(self.registry)

    def __enter__(self) -> EmulatorProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _read_message(self, timeout_s: float) -> dict:
        end = time.monotonic() + timeout_s
        while b"\n" not in self._buf:
            remaining = end - time.monotonic()
            if remaining <= 0 or not select.select([self.proc.stdout], [], [], remaining)[0]:
                raise DeviceError(f"the emulator (pid {self.proc.pid}) did not answer within {timeout_s} s")
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                raise self._failure()
            self._buf += chunk
        line, self._buf = self._buf.split(b"\n", 1)
        try:
            msg = json.loads(line)
        except ValueError:
            msg = None
        if not isinstance(msg, dict):
            raise DeviceError(
                f"the emulator (pid {self.proc.pid}) wrote a line that is not a message: {line[:80]!r}"
            )
        return msg

    def _failure(self) -> DeviceError:
        """The error for a child that closed its output: reaped, with its status and last stderr line.

        A child that stopped on bad input (status 2: usage, 3: input, the statuses of
        :mod:`endolab.cli.failures`) gives an :class:`~endolab.errors.InputError`; any other end, a
        :class:`~endolab.errors.DeviceError`.
        """
        try:
            status = self.proc.wait(5)
        except subprocess.TimeoutExpired:  # closed its stdout but did not exit: end it
            self.proc.kill()
            status = self.proc.wait()
        try:
            lines = self._stderr_path.read_bytes().decode("utf-8", "replace").strip().splitlines()
        except OSError:
            lines = []
        reason = lines[-1].strip() if lines else "it wrote no error message"
        how = f"was killed by signal {-status}" if status < 0 else f"exited with status {status}"
        cls = InputError if status in (2, 3) else DeviceError
        return cls(f"the emulator (pid {self.proc.pid}) {how}: {reason}")

    def exit_error(self) -> Exception | None:
        """If the emulator has exited: the error saying how and why (its last stderr line), else None."""
        if self.proc.poll() is None:
            return None
        return self._failure()

    def control(self, op: str, timeout_s: float = 10.0, **args):
        """Run one control operation; returns its result (raises :class:`DeviceError` if it failed)."""
        ident = next(self._id)
        try:
            self.proc.stdin.write((json.dumps({"id": ident, "op": op, "args": args}) + "\n").encode())
        except OSError:  # the emulator has gone (broken pipe)
            raise self._failure() from None
        while True:
            msg = self._read_message(timeout_s)
            if msg.get("id") == ident:
                break
            self.messages.append(msg)
        if not msg.get("ok"):
            raise DeviceError(f"emulator control {op!r} failed: {msg.get('error')}")
        return msg.get("result")

    def close(self) -> None:
        """Ask the emulator to quit; kill it if it does not within 5 s."""
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write(b'{"op": "quit"}\n')
                self.proc.stdin.close()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                self.proc.kill()
                self.proc.wait()
        for pipe in (self.proc.stdin, self.proc.stdout):
            if pipe:
                try:
                    pipe.close()
                except OSError:  # the child had gone: its end of stdin is closed (broken pipe)
                    pass
        self._tmp.cleanup()
