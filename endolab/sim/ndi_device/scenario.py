"""Scenarios of the emulator (spec B.9): device, seed, clock, tools and trajectories, faults.

A scenario is a mapping (in a file: JSON, or YAML if PyYAML is installed, read by
:func:`endolab.io.emulator.read_scenario`); every key is optional::

    {"device": "aurora", "seed": 1234, "noise": true, "frame_rate_hz": 40,
     "clock": {"mode": "virtual", "scale": 100, "step_on_poll": true},
     "comm": {"reset_delay_s": 0.3, "settle_s": 0.05},
     "tools": [{"name": "scope", "kind": "wired", "port": 1,
                "trajectory": {"type": "circle", "center_mm": [0, 0, -300], "radius_mm": 50, "period_s": 4}},
               {"name": "ref", "port": 2,
                "trajectory": {"type": "static", "pose": {"t_mm": [30, 0, -350], "q": [1, 0, 0, 0]}}}],
     "faults": [{"fault": "crc_corrupt", "when": {"cmd": "BX", "nth": 10}, "count": 1}]}

``clock`` is ``"real"`` (default: device time from power-up; ``{"mode": "real", "start": "tstart"}``
counts it from the first ``TSTART``, so a scripted trajectory starts when tracking does) or
``"virtual"`` (moved only by the control API or, with ``step_on_poll``, one frame per poll).

Without ``tools``, :func:`default_tools` puts ``n_tools`` (default 2) static tools near the middle
of the device's measurement volume. Passive (Polaris) tools use a generic marker geometry of
:mod:`endolab.sim.trackers` (key ``geometry``) and get a generated ``.rom`` (:func:`tool_roms`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace

from ...errors import InputError
from ...plugins import resolve
from .clock import RealClock, VirtualClock
from .codec import make_rom
from .engine import NdiDeviceModel
from .faults import FaultInjector
from .profiles import PROFILES
from .world import GEOMETRIES, EmuTool, SceneWorld, Trajectory, World

__all__ = ["load_scenario", "build_device", "default_tools", "tool_roms", "DEFAULT_NAMES"]

DEFAULT_NAMES = ("scope", "ref", "pointer", "board", "tool4", "tool5", "tool6", "tool7")


def load_scenario(source) -> dict:
    """A scenario mapping from a dict (copied), or None (all defaults).

    A scenario *file* is read by :func:`endolab.io.emulator.read_scenario` (this layer opens no file).

    Raises
    ------
    InputError
        ``source`` is neither a mapping nor None.
    """
    if source is None:
        return {}
    if isinstance(source, Mapping):
        return dict(source)
    raise InputError(
        f"scenario must be a mapping (or None); got {type(source).__name__} {source!r}: read a scenario "
        "file with endolab.io.emulator.read_scenario"
    )


def default_tools(profile, n_tools: int = 2) -> list[dict]:
    """``n_tools`` static tools 80 mm apart around the middle of the profile's volume."""
    depth = profile.tracker_spec.volume.mid_depth_mm
    out = []
    for i in range(n_tools):
        x = 80.0 * (i - (n_tools - 1) / 2)
        tool = {
            "name": DEFAULT_NAMES[i] if i < len(DEFAULT_NAMES) else f"tool{i}",
            "trajectory": {"type": "static", "pose": {"t_mm": [x, 10.0 * i, -depth], "q": [1, 0, 0, 0]}},
        }
        if profile.family == "aurora":
            tool.update(kind="wired", port=i + 1)
        else:
            tool.update(kind="passive", geometry="generic_scope_marker" if i == 0 else "generic_4_marker")
        out.append(tool)
    return out


def _tool(spec: dict, i: int, profile) -> EmuTool:
    kind = spec.get("kind", "wired" if profile.family == "aurora" else "passive")
    geometry = GEOMETRIES[spec.get("geometry", "generic_4_marker")] if kind == "passive" else None
    name = spec["name"]
    return EmuTool(
        name=name,
        kind=kind,
        trajectory=Trajectory.from_spec(spec.get("trajectory", {})),
        geometry=geometry,
        port=int(spec.get("port", i + 1)),
        part_number=str(spec.get("part_number", f"ENDOLAB-{name}"[:20])),
        plugged=bool(spec.get("plugged", True)),
    )


def _tools(specs, profile) -> list[EmuTool]:
    """The scenario's tools; a tool that cannot be built is an :class:`InputError` naming it."""
    if not isinstance(specs, (list, tuple)) or not all(isinstance(s, Mapping) for s in specs):
        raise InputError(f"scenario key 'tools' must be a list of mappings; got {specs!r}")
    tools = []
    for i, spec in enumerate(specs):
        try:
            tools.append(_tool(spec, i, profile))
        except KeyError as exc:
            raise InputError(f"scenario tool {i}: key {exc} is missing") from None
        except (TypeError, ValueError) as exc:
            raise InputError(f"scenario tool {i} ({spec.get('name')!r}): {exc}") from None
    return tools


def _faults(rules) -> list:
    """The scenario's fault rules (checked by :class:`FaultInjector`)."""
    if rules is None:
        return []
    if not isinstance(rules, (list, tuple)):
        raise InputError(f"scenario key 'faults' must be a list of fault rules; got {rules!r}")
    return list(rules)


def tool_roms(world: World) -> dict[str, bytes]:
    """Generated ``.rom`` files of the world's passive tools, by tool name."""
    return {
        t.name: make_rom(t.geometry.p_tool_markers, part_number=t.part_number)
        for t in world.tools
        if t.kind == "passive"
    }


def build_device(
    scenario=None, *, device: str | None = None, seed: int | None = None, scene=None
) -> NdiDeviceModel:
    """An :class:`NdiDeviceModel` from a scenario (see the module docstring).

    ``device`` and ``seed`` override the scenario's keys. ``scene`` (a
    :class:`~endolab.sim.scene.SimScene`), or the scenario key ``"scene": "module:function"`` naming
    a function ``f(seed) -> SimScene``, drives the device from a simulator scene instead of
    ``tools`` (:class:`~endolab.sim.ndi_device.world.SceneWorld`).
    """
    sc = load_scenario(scenario)
    name = device or sc.get("device") or sc.get("profile") or "aurora"
    if not isinstance(name, str) or name not in PROFILES:
        raise InputError(f"device must be one of {sorted(PROFILES)}; got {name!r}")
    profile = PROFILES[name]
    if "frame_rate_hz" in sc:
        profile = replace(profile, frame_rate_hz=_value(sc, "frame_rate_hz", None, float, low=1e-3, high=1e6))
    seed = _value(sc, "seed", 0, int) if seed is None else int(seed)
    if scene is None and sc.get("scene"):
        scene = resolve(sc["scene"], "scene")(seed)
    if scene is not None:
        profile = replace(profile, frame_rate_hz=float(scene.tracker.spec.update_rate_hz))
        world = SceneWorld(profile, scene)
    else:
        specs = sc.get("tools") or default_tools(profile, _value(sc, "n_tools", 2, int, high=255))
        world = World(profile, _tools(specs, profile), seed=seed, noise=bool(sc.get("noise", True)))
    clk = sc.get("clock", {}) or {}
    if isinstance(clk, str):
        clk = {"mode": clk}
    if not isinstance(clk, Mapping):
        raise InputError(f"scenario key 'clock' must be 'real', 'virtual' or a mapping; got {clk!r}")
    clock = (
        VirtualClock(
            _value(clk, "scale", 1.0, float, low=1e-9), step_on_poll=bool(clk.get("step_on_poll", False))
        )
        if clk.get("mode", "real") == "virtual"
        else RealClock(start=clk.get("start", "power-up"))
    )
    comm = sc.get("comm", {}) or {}
    if not isinstance(comm, Mapping):
        raise InputError(f"scenario key 'comm' must be a mapping; got {comm!r}")
    return NdiDeviceModel(
        profile,
        world,
        clock=clock,
        faults=FaultInjector(_faults(sc.get("faults")), seed=seed, tools=[t.name for t in world.tools]),
        reset_delay_s=_value(comm, "reset_delay_s", 0.3, float, high=1e6),
        settle_s=_value(comm, "settle_s", 0.05, float, high=1e6),
    )


def _value(mapping, key: str, default, cast, *, low=0, high=math.inf):
    """``cast(mapping[key])`` (``default`` if absent), a finite number in ``[low, high]``, else InputError."""
    raw = mapping.get(key, default)
    try:
        value = cast(raw)
        ok = not isinstance(raw, bool) and low <= value <= high and math.isfinite(value)
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise InputError(f"scenario key {key!r} must be a number in [{low}, {high}]; got {raw!r}")
    return value
