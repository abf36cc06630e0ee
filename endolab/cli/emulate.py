"""``endolab emulate``: the NDI device emulator's command line (also the emulator process's entry point).

:class:`endolab.io.emulator_process.EmulatorProcess` starts ``python -m endolab.cli.emulate`` with these
options; :func:`endolab.io.emulator.run` serves.
"""

from __future__ import annotations

import argparse

__all__ = ["add_emulator_arguments", "options_from", "main"]


def add_emulator_arguments(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The options of ``endolab emulate`` on ``parser`` (a new parser if None)."""
    from ..sim.ndi_device import PROFILES

    p = parser or argparse.ArgumentParser(prog="endolab emulate", description="NDI tracker emulator")
    p.add_argument("--device", choices=sorted(PROFILES), default="aurora", help="device profile")
    p.add_argument("--transport", default="pty", help="'pty' or 'tcp:PORT' (0: any free port)")
    p.add_argument("--scenario", help="scenario file (JSON or YAML): tools, trajectories, faults, clock")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--link", help="path of the pty symlink (default: a temporary directory)")
    p.add_argument("--rom-dir", help="where to write the passive tools' .rom files")
    p.add_argument("--transcript", help="JSON-lines wire transcript to append to")
    p.add_argument("--control", action="store_true", help="read control operations from stdin (JSON lines)")
    p.add_argument(
        "--port-registry",
        help="folder to publish the pty's USB identity in (device path, VID:PID, serial number), "
        "as serial.tools.list_ports would list it; drivers re-probe it after a usb_replug",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run the protocol loop with real-time priority (SCHED_FIFO, else nice -10), like a "
        "tracker's dedicated processor; needs the permission to raise priority",
    )
    return p


def options_from(args: argparse.Namespace):
    """The parsed command line as :class:`endolab.io.emulator.EmulatorOptions`."""
    from ..io.emulator import EmulatorOptions

    return EmulatorOptions(
        device=args.device,
        transport=args.transport,
        scenario=args.scenario,
        seed=args.seed,
        link=args.link,
        rom_dir=args.rom_dir,
        transcript=args.transcript,
        control=args.control,
        port_registry=args.port_registry,
        realtime=args.realtime,
    )


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv`` and serve until interrupted (the emulator process).

    A failure is one line on stderr and an exit status per kind (:mod:`.failures`), which
    :class:`endolab.io.emulator_process.EmulatorProcess` reports as the emulator's reason.
    """
    from ..io.emulator import run
    from .failures import run_reporting

    args = add_emulator_arguments().parse_args(argv)
    return run_reporting("endolab emulate", lambda: run(options_from(args)))


if __name__ == "__main__":
    raise SystemExit(main())
