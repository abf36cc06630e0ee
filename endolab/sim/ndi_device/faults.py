"""The fault catalogue of spec section B.8 and the rules that trigger faults.

A rule is ``{"fault": NAME, "when": {"cmd": "BX", "nth": 5, "after_s": 3.0, "p": 0.01}, "count": 1,
...params}``: it matches commands named ``cmd`` (any command if absent) once the device clock has
passed ``after_s``, fires on the ``nth`` match (every match if absent) or with probability ``p``,
and at most ``count`` times (default 1; ``null`` for unlimited).

Stages: *command* faults replace the device's handling of a command, *reply* faults damage the
bytes of a rendered reply, *world* faults change what the device measures from ``after_s`` on
(for ``duration_s`` if given) and are applied by the engine on every tracking reply.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

from ...errors import InputError

__all__ = ["FAULTS", "FaultRule", "FaultInjector", "COMMAND_FAULTS", "REPLY_FAULTS", "WORLD_FAULTS"]

COMMAND_FAULTS = {
    "cmd_crc_reject": "reply ERROR04 (the device saw a bad command CRC)",
    "error_reply": "reply ERROR<code> (param code, e.g. '13' for PINIT)",
    "warning_reply": "reply WARNING<code> instead of OKAY (param code)",
    "no_reply": "no answer at all",
    "slow_reply": "answer after delay_s (virtual seconds)",
    "device_reset": "power glitch: unsolicited RESET at 9600 baud, state lost",
    "ignore_comm": "OKAY to COMM but keep the old baud rate",
    "disconnect": "close the link (pty master closed / TCP connection closed)",
    "usb_replug": "the device node disappears for absent_s (param, default 0.5 s) and reappears as a new "
    "/dev/pts/N with the same USB identity (serial number, VID:PID) in the port registry",
    "baud_alias_19200": "COMM to 19 200 baud on NDI USB switches the device to 1.2 Mbaud (unreachable)",
    "wrong_baud": "the device silently changes to another rate (param baud, default 57600) after replying",
    "monitor_conflict": "Vega: another host holds the Master connection; configuring commands answer ERROR39",
}
REPLY_FAULTS = {
    "crc_corrupt": "flip the CRC (ASCII) or a body byte (binary); param part='header': the BX header CRC",
    "drop_bytes": "delete n bytes (param n, default 1) at random positions",
    "truncate": "send only the first n bytes (param n, default half)",
    "garbage_prefix": "send n random bytes (param n, default 8) before the reply",
    "duplicate_reply": "send the reply twice",
    "fragment": "send the reply in chunks of n bytes (param n, default 3) with small gaps",
    "line_noise": "overwrite n bytes (param n, default 2) of the reply with random bytes",
    "stale_reply": "send the reply again delay_s later (param, default 0.05 s): a late duplicate",
    "coalesce": "hold the reply back and send it in one write together with the next reply (TCP)",
}
WORLD_FAULTS = {
    "tool_out_of_volume": "tool (param tool) reported MISSING with port status bit 6",
    "partial_out_of_volume": "tool (param tool) partly out of volume: MISSING with port status bit 7",
    "frame_wrap": "the 32-bit frame counter wraps to 0 after n more frames (param n, default 3)",
    "clock_drift": "the device's frame clock runs ppm (param) fast",
    "occlude": "tool (param tool) MISSING (line of sight)",
    "ir_interference": "tool MISSING with port status bit 9",
    "tool_unplug": "wired tool (param tool) unplugged: DISABLED, system status bit 7",
    "tool_plug": "wired tool (param tool) plugged back: system status bit 6, new handle on PHSR",
    "fg_disconnect": "Aurora field generator disconnected: system status bit 5, every tool MISSING",
    "frame_skip": "frame numbers jump by n frames (param n)",
    "frame_repeat": "the frame number does not advance",
    "quat_sign_flip": "tool's quaternion reported as -q",
    "diagnostic_pending": "system status bit 8",
}
FAULTS = {**COMMAND_FAULTS, **REPLY_FAULTS, **WORLD_FAULTS}


@dataclass
class FaultRule:
    """One fault rule (see the module docstring)."""

    fault: str
    cmd: str | None = None
    nth: int | None = None
    after_s: float = 0.0
    p: float | None = None
    count: int | None = 1
    params: dict = field(default_factory=dict)
    seen: int = 0
    fired: int = 0
    started_s: float | None = None

    @classmethod
    def from_dict(cls, d: dict) -> FaultRule:
        """A rule from its mapping (module docstring), every key and parameter checked.

        Raises
        ------
        InputError
            Not a mapping, an unknown fault or ``when`` key, or a value of the wrong type or range
            (so a rule the device accepts can never fail later, when it fires).
        """
        if not isinstance(d, Mapping):
            raise InputError(f"a fault rule must be a mapping with key 'fault'; got {d!r}")
        d = dict(d)
        name = d.pop("fault", None)
        if not isinstance(name, str) or name not in FAULTS:
            raise InputError(f"unknown fault {name!r}; the catalogue has {sorted(FAULTS)}")
        when = d.pop("when", {}) or {}
        if not isinstance(when, Mapping):
            raise InputError(
                f"fault {name!r}: 'when' must be a mapping of cmd, nth, after_s, p; got {when!r}"
            )
        unknown = set(when) - {"cmd", "nth", "after_s", "p"}
        if unknown:
            raise InputError(
                f"fault {name!r}: unknown 'when' keys {sorted(unknown)}; use cmd, nth, after_s, p"
            )
        cmd = when.get("cmd") or None
        if cmd is not None and not (isinstance(cmd, str) and cmd.isascii() and cmd.isalnum()):
            raise InputError(f"fault {name!r}: 'when.cmd' must be a command name; got {cmd!r}")
        nth = _number(name, "when.nth", when.get("nth"), integer=True, low=1, none=True)
        after_s = _number(name, "when.after_s", when.get("after_s", 0.0))
        p = _number(name, "when.p", when.get("p"), low=0.0, high=1.0, none=True)
        count = _number(name, "count", d.pop("count", 1), integer=True, none=True)
        _check_params(name, d)
        return cls(name, cmd and cmd.upper(), nth, float(after_s), p, count, d)

    @property
    def exhausted(self) -> bool:
        return self.count is not None and self.fired >= self.count


_MAX_BYTES = 1 << 16  # a reply fault's byte count (n) beyond this is a typo, not a fault
_MAX_SPAN_S = 1e9  # a delay or duration beyond this (s, 30 years) is a typo


def _number(fault: str, key: str, value, *, integer=False, low=0.0, high=math.inf, none=False):
    """``value`` checked: a number (an integer if ``integer``) in ``[low, high]``, or None if ``none``."""
    if value is None and none:
        return None
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind) or not low <= value <= high:
        what = "an integer" if integer else "a number"
        raise InputError(f"fault {fault!r}: {key} must be {what} in [{low}, {high}]; got {value!r}")
    return value


def _check_params(fault: str, params: dict) -> None:
    """The parameters the engine reads from a rule, checked as it will read them (module docstring)."""
    for key in ("delay_s", "absent_s", "duration_s"):
        if key in params:
            _number(fault, key, params[key], high=_MAX_SPAN_S)
    if "n" in params:
        _number(
            fault, "n", params["n"], integer=True, high=_MAX_BYTES if fault in REPLY_FAULTS else 2**32 - 1
        )
    if "ppm" in params:
        _number(fault, "ppm", params["ppm"], low=-1e5, high=1e5)
    if "baud" in params:
        _number(fault, "baud", params["baud"], integer=True, low=300, high=10_000_000)
    code = params.get("code")
    if code is not None and not (
        isinstance(code, str) and len(code) == 2 and not code.strip("0123456789abcdefABCDEF")
    ):
        raise InputError(f"fault {fault!r}: code must be two hex digits (e.g. '13'); got {code!r}")
    if params.get("part", "body") not in ("header", "body"):
        raise InputError(f"fault {fault!r}: part must be 'header' or 'body'; got {params['part']!r}")
    if "tool" in params and not isinstance(params["tool"], str):
        raise InputError(f"fault {fault!r}: tool must be a tool's name; got {params['tool']!r}")


class FaultInjector:
    """Ordered fault rules with their own random generator (seeded: faults are reproducible).

    Parameters
    ----------
    rules : sequence of FaultRule or mapping
    seed : int
    tools : sequence of str, optional
        The world's tool names: a rule's ``tool`` must be one of them (unchecked if None).
    """

    def __init__(self, rules=(), *, seed: int = 0, tools=None):
        self.tools = None if tools is None else frozenset(tools)
        self.rules = []
        for r in rules:
            self.add(r)
        self.rng = np.random.default_rng([int(seed), 0xFA17])

    def add(self, rule) -> FaultRule:
        """Add a rule (a :class:`FaultRule` or its mapping, checked); returns it."""
        r = rule if isinstance(rule, FaultRule) else FaultRule.from_dict(rule)
        tool = r.params.get("tool")
        if self.tools is not None and tool is not None and tool not in self.tools:
            raise InputError(
                f"fault {r.fault!r}: no tool {tool!r} in the emulated world; tools: {sorted(self.tools)}"
            )
        self.rules.append(r)
        return r

    def clear(self) -> None:
        self.rules.clear()

    def on_command(self, names: dict, cmd: str, now_s: float) -> list[FaultRule]:
        """Rules among the fault names ``names`` that fire for command ``cmd`` at device time ``now_s``."""
        fired = []
        for r in self.rules:
            if r.fault not in names or r.exhausted or now_s < r.after_s or (r.cmd and r.cmd != cmd):
                continue
            r.seen += 1
            if r.nth is not None and r.seen != r.nth:
                continue
            if r.p is not None and self.rng.random() >= r.p:
                continue
            r.fired += 1
            fired.append(r)
        return fired

    def active_world(self, now_s: float) -> list[FaultRule]:
        """World rules in force at ``now_s`` (started at ``after_s``, for ``duration_s`` if given)."""
        out = []
        for r in self.rules:
            if r.fault not in WORLD_FAULTS or now_s < r.after_s:
                continue
            dur = r.params.get("duration_s")
            if dur is not None and now_s >= r.after_s + float(dur):
                continue
            out.append(r)
        return out

    def damage(self, reply: bytes, rule: FaultRule, binary: bool) -> list[tuple[bytes, float]]:
        """Apply a reply fault: the chunks ``(bytes, gap_before_s)`` to send instead of ``reply``."""
        f, rng, b = rule.fault, self.rng, bytearray(reply)
        if f == "crc_corrupt":
            if binary:
                i = 4 if rule.params.get("part") == "header" else int(rng.integers(6, len(b) - 2))
                b[i] ^= 0x5A
            else:
                i = len(b) - 2
                b[i] = ord("0") if b[i] != ord("0") else ord("1")
            return [(bytes(b), 0.0)]
        if f == "drop_bytes":
            n = min(int(rule.params.get("n", 1)), len(b) - 1)
            keep = np.sort(rng.choice(len(b), len(b) - n, replace=False))
            return [(bytes(b[i] for i in keep), 0.0)]
        if f == "truncate":
            return [(bytes(b[: int(rule.params.get("n", len(b) // 2))]), 0.0)]
        if f == "garbage_prefix":
            junk = bytes(rng.integers(0x20, 0x7F, int(rule.params.get("n", 8)), dtype=np.uint8))
            return [(junk.replace(b"\r", b"#") + bytes(b), 0.0)]
        if f == "duplicate_reply":
            return [(bytes(b), 0.0), (bytes(b), 0.0)]
        if f == "line_noise":
            for i in rng.choice(len(b), min(int(rule.params.get("n", 2)), len(b)), replace=False):
                b[i] = (b[i] + 1 + int(rng.integers(0, 254))) % 256
            return [(bytes(b), 0.0)]
        if f == "stale_reply":
            return [(bytes(b), 0.0), (bytes(b), float(rule.params.get("delay_s", 0.05)))]
        if f == "fragment":
            n = max(1, int(rule.params.get("n", 3)))
            return [(bytes(b[i : i + n]), 0.001 if i else 0.0) for i in range(0, len(b), n)]
        raise ValueError(f"{f!r} is not a reply fault")
