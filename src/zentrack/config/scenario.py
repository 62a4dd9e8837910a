"""Typed scenarios: loaded from TOML, overridden from the command line, validated at start.

A scenario file is a TOML document whose tables map onto the dataclasses below (field names
are the TOML keys).  The dataclasses' annotations are the types (msgspec's, as for the wire
messages: ``control/config.py``); unknown or ill-typed fields fail with :class:`ScenarioError`
naming the field path (``robots[1].controllers[0].law``).  :func:`validate` holds the rules
across fields (names, hosts, the selected controller).  ``--set key=value`` overrides use the same
paths with dots (``robots.0.trajectory.period=30``, ``duration=10``, ``timing=realtime``).
``[defaults]`` (a robot table) is merged under every robot so files stay short.
"""

from __future__ import annotations

import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from zentrack.config.backends import backends
from zentrack.control import fallback, lookahead
from zentrack.control.config import ConfigError, convert
from zentrack.control.kinematics import T_DEFAULT
from zentrack.control.laws import make_params
from zentrack.control.pairing import PAIR_WINDOW
from zentrack.control.plant import PlantParams
from zentrack.control.spec import ControllerSpec, RobotSpec, law_params, n_ticks
from zentrack.control.trajectories import shapes
from zentrack.messages.wire import DEFAULT_PREFIX, WireError, check_name, check_prefix

Timing = Literal["lockstep", "realtime"]
TIMING_MODES: tuple[str, ...] = typing.get_args(Timing)
#: the built-in robot backends; plugins add more (components/backend.py ``backends()``), so a
#: scenario's ``backend`` is a name checked against the registry, not a fixed Literal
BACKENDS: tuple[str, ...] = ("sim", "mujoco", "ros2")
Positive = Annotated[float, msgspec.Meta(gt=0)]


class ScenarioError(ValueError):
    """A scenario that cannot run; the message names the field."""


@dataclass(frozen=True)
class ControllerScenario(ControllerSpec):
    """A controller process of a robot.  ``restart``: the launcher restarts it if it crashes."""

    restart: bool = False
    #: start this controller only at this run time (s, realtime) — a mid-run start
    start_at: float | None = None
    #: the machine it runs on (a ``[hosts]`` name; empty: the scenario's ``default_host``)
    host: str = ""


@dataclass(frozen=True)
class SwitchScenario:
    """Operator action: put ``controller`` on the robot's ``select`` key at run time ``t``."""

    t: float
    controller: str


@dataclass(frozen=True)
class RobotScenario(RobotSpec):
    controllers: tuple[ControllerScenario, ...] = ()
    backend: str = "sim"
    #: options of the robot backend (for ``ros2``: topics, namespace, QoS; see the bridge docs)
    backend_options: dict[str, Any] = field(default_factory=dict)
    switches: tuple[SwitchScenario, ...] = ()
    restart: bool = False
    trajectory_restart: bool = False
    #: the machine of the robot side (sim or bridge) and of the trajectory generator
    host: str = ""
    trajectory_host: str = ""
    #: on pose k the generator also publishes the references up to k + N (default: 1 in
    #: lockstep, 0 in realtime); across a slow link, controllers beside the robot need N ≥ the
    #: round trip in ticks (docs/deployment.md)
    trajectory_lookahead: Annotated[int, msgspec.Meta(ge=0)] | None = None
    #: the generator publishes its references B at a time, on one pose in B (default: 32 in
    #: lockstep, 1 in realtime): fewer wake-ups of every subscriber, and up to N + B − 1 ticks
    #: ahead (control/lookahead.py)
    trajectory_burst: Annotated[int, msgspec.Meta(ge=1)] | None = None


@dataclass(frozen=True)
class Supervision:
    """How the launcher treats a component that crashes or hangs (``[supervision]``).

    A component whose entry says ``restart = true`` (and the logger, and the router once it
    is up) is restarted after ``restart_delay`` s, doubled for each restart within the last
    ``restart_interval`` s, at most ``restart_delay_max``; after ``restart_burst`` restarts
    within ``restart_interval``, the next crash is final (the component has failed).  That is
    systemd's ``RestartSec`` with ``StartLimitBurst``/``StartLimitIntervalSec`` and an
    exponential backoff.

    ``hung_after`` > 0 (realtime runs): a component that is alive (its token stays: a frozen
    process keeps its session) but has put nothing on its output keys for this long while the
    inputs it answers keep coming (a controller: its robot's poses *and* references; a
    trajectory: the poses) is hung: the launcher logs its stacks (SIGUSR1), kills it and
    applies the restart rule; a robot (sim or bridge) is hung when its poses stop.  Every
    (re)started component is watched from when it is ready again.  0: off.
    """

    restart_delay: Annotated[float, msgspec.Meta(ge=0)] = 0.1
    restart_delay_max: Annotated[float, msgspec.Meta(ge=0)] = 5.0
    restart_burst: Annotated[int, msgspec.Meta(ge=1)] = 3
    restart_interval: Positive = 60.0
    hung_after: Annotated[float, msgspec.Meta(ge=0)] = 0.0


@dataclass(frozen=True)
class Logging:
    """The run's log (``[logging]``): a long session split into files (the logger's
    ``--split-size`` MB / ``--split-duration`` s; unset: one file).  ``zentrack analyze`` reads
    the run folder's files as one run (docs/logging.md "Long sessions")."""

    split_size_mb: Positive | None = None
    split_duration_s: Positive | None = None


@dataclass(frozen=True)
class HostScenario:
    """A machine of the run (``[hosts.<name>]``): its router's endpoints.

    ``listen``: where its router listens for the other hosts' routers (its own components
    always reach it on a loopback port of the launcher's choosing).  ``connect``: the other
    routers it dials (default: every other host's ``listen``); Zenoh retries a lost link.
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Scenario:
    name: str = "scenario"
    description: str = ""
    T: Positive = T_DEFAULT
    duration: Positive = 25.0
    timing: Timing = "lockstep"
    seed: int = 0
    prefix: str = DEFAULT_PREFIX
    #: lockstep: how long the robot waits for the selected controller's answer (wall s)
    lockstep_timeout: Positive = 2.0
    #: the launcher starts one process per component kind for up to this many simulated
    #: robots (one sim, one trajectory generator, one process per controller name), each robot
    #: still on its own keys with its own tokens and summary; 1: a process per robot
    robots_per_process: Annotated[int, msgspec.Meta(ge=1)] = 1
    #: ``zentrack launch --secure``: per-run credentials and a default-deny ACL (docs/security.md)
    secure: bool = False
    #: how the launched processes of a one-host run reach each other (``zentrack launch
    #: --links``): ``peer``, a direct link (a unix socket) between the processes of each robot
    #: group and the logger, the router only for the launcher and tools; ``router``, every
    #: process a client of the router; ``auto``: peer for a lockstep run, router otherwise
    #: (a --secure run and a run across hosts always go through the routers: the ACL)
    links: Literal["auto", "router", "peer"] = "auto"
    #: ``auto``: a lockstep run on one host places its processes on CPUs — each robot group's
    #: robot process and controllers together on one (its pose → command → pose wake-ups stay
    #: on that CPU: a wake-up across CPUs is several times dearer on a VM), the others on the
    #: rest when there is one group; ``off``: the kernel places them
    pin_cpus: Literal["auto", "off"] = "auto"
    #: machines of a run across hosts (empty: one host, as ``zentrack launch`` without --host)
    hosts: dict[str, HostScenario] = field(default_factory=dict)
    #: where a component without its own ``host`` runs (empty: the first of ``hosts``)
    default_host: str = ""
    logger_host: str = ""
    #: the operator: the launcher session that starts the robots and puts scheduled switches
    operator_host: str = ""
    robots: tuple[RobotScenario, ...] = ()
    supervision: Supervision = field(default_factory=Supervision)
    logging: Logging = field(default_factory=Logging)

    def robot(self, name: str) -> RobotScenario:
        for r in self.robots:
            if r.name == name:
                return r
        raise ScenarioError(
            f"--robot {name!r}: no such robot in the scenario (robots: {[r.name for r in self.robots]})"
        )


# ---------------------------------------------------------------------------------------------
# overrides
# ---------------------------------------------------------------------------------------------


def _parse_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string: timing=realtime


def read_toml(
    path: Path,
    error: type[Exception],
    missing: str = "no such file",
    label: str | None = None,
) -> dict[str, Any]:
    """A TOML file's table; a missing, unreadable (a folder) or binary file, or bad TOML,
    raises ``error`` naming it: ``{label}: {missing}`` / ``{label}: cannot read: …`` /
    ``{label}: not valid TOML: …`` (label: the path)."""
    where = label if label is not None else str(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{where}: {missing}") from None
    except OSError as e:
        raise error(f"{where}: cannot read: {e.strerror or e}") from None
    except UnicodeDecodeError as e:
        raise error(f"{where}: not valid TOML: not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{where}: not valid TOML: {e}") from None


def parse_param(text: str, flag: str = "--param") -> tuple[str, Any]:
    """``name=value`` of a law-parameter flag, the value read as TOML (``kx=1.0``,
    ``freeze_when_saturated=false``; a bare word is a string)."""
    if "=" not in text:
        raise ScenarioError(f"{flag} {text!r}: expected name=value")
    k, v = text.split("=", 1)
    return k.strip(), _parse_value(v.strip())


def apply_override(doc: dict[str, Any], assignment: str) -> None:
    """Apply ``a.b.0.c=value`` to a raw scenario table (before typing)."""
    if "=" not in assignment:
        raise ScenarioError(f"--set {assignment!r}: expected key=value")
    key, text = assignment.split("=", 1)
    parts = key.strip().split(".")
    node: Any = doc
    for i, part in enumerate(parts[:-1]):
        nxt_is_index = parts[i + 1].isdigit()
        if isinstance(node, list):
            idx = int(part) if part.isdigit() else _robot_index(node, part, key)
            if idx >= len(node):
                raise ScenarioError(f"--set {key}: index {idx} out of range")
            node = node[idx]
        else:
            if part not in node:
                node[part] = [] if nxt_is_index else {}
            node = node[part]
    last = parts[-1]
    value = _parse_value(text.strip())
    if isinstance(node, list):
        idx = int(last) if last.isdigit() else _robot_index(node, last, key)
        node[idx] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ScenarioError(f"--set {key}: {'.'.join(parts[:-1])} is not a table")


def add_set_flag(ap: Any, what: str = "a scenario field", example: str = "duration=10") -> None:
    """The one ``--set KEY=VALUE`` flag (repeatable; into ``args.overrides``) every command
    that loads a scenario or a sweep takes; :func:`apply_override` is what it means."""
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"set {what} (repeatable), e.g. {example}",
    )


def _robot_index(items: list[Any], name: str, key: str) -> int:
    for i, it in enumerate(items):
        if isinstance(it, dict) and it.get("name") == name:
            return i
    raise ScenarioError(f"--set {key}: no list item named {name!r}")


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------


def merge_tables(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on ``base``: tables merged key by key, anything else (arrays too) replaced.
    New dicts down the merged tables; the leaves are shared with the inputs."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge_tables(out[k], v)
        else:
            out[k] = v
    return out


def _expand(doc: dict[str, Any]) -> dict[str, Any]:
    """Merge ``[defaults]`` into every robot and apply per-shape trajectory defaults."""
    doc = dict(doc)
    defaults = doc.pop("defaults", {})
    if not isinstance(defaults, dict):
        raise ScenarioError("defaults: expected a table")
    robots = doc.get("robots", [])
    if not isinstance(robots, list):
        raise ScenarioError("robots: expected an array of tables ([[robots]])")
    out = []
    for i, r in enumerate(robots):
        if not isinstance(r, dict):
            raise ScenarioError(f"robots[{i}]: expected a table")
        r = merge_tables(defaults, r)
        tr = r.get("trajectory")
        if isinstance(tr, dict):
            shape = tr.get("shape", "circle")
            known = shapes()
            if isinstance(shape, str) and shape in known:
                r["trajectory"] = {**known[shape].defaults, **tr}
        out.append(r)
    doc["robots"] = out
    return doc


def home(sc: Scenario, host: str) -> str:
    """The host a component runs on: its own ``host``, else the scenario's default (``""`` on
    a one-host run)."""
    if not sc.hosts:
        return ""
    return host or sc.default_host or next(iter(sc.hosts))


def router_connect(sc: Scenario, name: str) -> tuple[str, ...]:
    """The endpoints host ``name``'s router dials: its ``connect``, else the listen endpoints
    of the hosts listed before it — one dialler per pair of hosts (two routers dialling each
    other at once after a partition may fail to reconnect at all: measured, docs/deployment.md)."""
    h = sc.hosts[name]
    if h.connect is not None:
        return h.connect
    names = list(sc.hosts)
    return tuple(e for n in names[: names.index(name)] for e in sc.hosts[n].listen)


def _validate_hosts(sc: Scenario) -> None:
    for name, h in sc.hosts.items():
        try:
            check_name(name, "host name")
        except WireError as e:
            raise ScenarioError(f"hosts.{name}: {e}") from None
        for fld in ("listen", "connect"):
            for i, ep in enumerate(getattr(h, fld) or ()):
                proto, _, addr = ep.partition("/")
                if not proto or not addr:
                    raise ScenarioError(
                        f"hosts.{name}.{fld}[{i}]: a Zenoh endpoint like tcp/10.0.0.2:7447, "
                        f"got {ep!r}"
                    )
        if len(sc.hosts) > 1 and not h.listen and not router_connect(sc, name):
            raise ScenarioError(f"hosts.{name}: its router neither listens nor connects")
    fields = [("default_host", sc.default_host), ("logger_host", sc.logger_host)]
    fields.append(("operator_host", sc.operator_host))
    for i, r in enumerate(sc.robots):
        fields += [
            (f"robots[{i}].host", r.host),
            (f"robots[{i}].trajectory_host", r.trajectory_host),
        ]
        fields += [
            (f"robots[{i}].controllers[{j}].host", c.host) for j, c in enumerate(r.controllers)
        ]
    for path, value in fields:
        if value and value not in sc.hosts:
            known = sorted(sc.hosts) if sc.hosts else "none: the scenario has no [hosts] table"
            raise ScenarioError(f"{path}: {value!r} is not a host of the scenario (hosts: {known})")


def peer_links(sc: Scenario) -> bool:
    """Whether a launch of ``sc`` links its processes directly (:attr:`Scenario.links`)."""
    if sc.secure or sc.hosts:
        return False
    return sc.links == "peer" or (sc.links == "auto" and sc.timing == "lockstep")


def pinned(sc: Scenario) -> bool:
    """Whether a launch of ``sc`` places its processes on CPUs (:attr:`Scenario.pin_cpus`)."""
    return sc.pin_cpus == "auto" and sc.timing == "lockstep" and not sc.hosts


def validate(sc: Scenario) -> Scenario:
    """The rules across fields of a typed scenario (the types are the dataclasses')."""
    try:
        check_prefix(sc.prefix)
    except WireError as e:
        raise ScenarioError(f"prefix: {e}") from None
    _validate_hosts(sc)
    if sc.links == "peer" and (sc.secure or sc.hosts):
        why = "a --secure run" if sc.secure else "a run across hosts"
        raise ScenarioError(f'links: "peer" is for one host without --secure; {why} keeps every '
                            'link through the routers (their ACL and the hosts\' links)')  # fmt: skip
    if not sc.robots:
        raise ScenarioError("robots: a scenario needs at least one [[robots]] table")
    sup = sc.supervision
    if sup.restart_delay > sup.restart_delay_max:
        raise ScenarioError(
            f"supervision.restart_delay: {sup.restart_delay:g} s is more than "
            f"supervision.restart_delay_max ({sup.restart_delay_max:g} s)"
        )
    seen: set[str] = set()
    for i, r in enumerate(sc.robots):
        p = f"robots[{i}]"
        try:
            check_name(r.name, "robot name")
        except WireError as e:
            raise ScenarioError(f"{p}.name: {e}") from None
        if r.name in seen:
            raise ScenarioError(f"{p}.name: duplicate robot name {r.name!r}")
        seen.add(r.name)
        _validate_backend(r, p, sc.timing)
        names = _validate_controllers(r, p, sc.T)
        if r.selected and r.selected not in names:
            raise ScenarioError(f"{p}.selected: {r.selected!r} is not one of {names}")
        if r.fallback is not None:  # the rules parse, their names exist, `to` is a controller
            try:
                fallback.check(r.fallback, sc.T, names)
            except fallback.RuleError as e:
                raise ScenarioError(f"{p}.fallback.{e}") from None
        _validate_ahead(r, p, sc.timing)
        first = [c.name for c in r.controllers if c.start_at is None]
        sel = r.selected or (first[0] if first else "")
        if not first or sel not in first:
            raise ScenarioError(f"{p}.selected: the selected controller must start with the run")
        end = (n_ticks(sc.duration, sc.T) - 1) * sc.T  # the last tick's time
        for k, s in enumerate(r.switches):
            if s.controller not in names:
                raise ScenarioError(
                    f"{p}.switches[{k}].controller: {s.controller!r} not in {names}"
                )
            if s.t < 0:
                raise ScenarioError(f"{p}.switches[{k}].t: must be >= 0 s, got {s.t:g}")
            if s.t > end + 1e-12:  # the tolerance of control/simulate.py's schedule
                raise ScenarioError(
                    f"{p}.switches[{k}].t: {s.t:g} s is after the run's last tick "
                    f"(t = {end:g} s, duration {sc.duration:g} s): it would never happen"
                )
    return sc


def _validate_ahead(r: RobotScenario, p: str, timing: str) -> None:
    """The references published ahead fit in what a controller holds per robot."""
    try:
        lookahead.check(*lookahead.resolve(timing, r.trajectory_lookahead, r.trajectory_burst),
                        PAIR_WINDOW)  # fmt: skip
    except ValueError as e:
        field_ = "trajectory_burst" if r.trajectory_burst is not None else "trajectory_lookahead"
        raise ScenarioError(f"{p}.{field_}: {e}") from None


def _validate_backend(r: RobotScenario, p: str, timing: str) -> None:
    """Robot ``r`` (at ``p``) names a known backend that can run in ``timing``, with options
    it accepts."""
    known = backends()
    if r.backend not in known:
        raise ScenarioError(f"{p}.backend: one of {tuple(sorted(known))}, got {r.backend!r}")
    kind = known[r.backend]
    if r.backend == "sim":  # the sim ignores backend_options
        return
    if not kind.steppable and timing != "realtime":
        raise ScenarioError(
            f'{p}.backend: "{r.backend}" drives a real robot, in realtime only '
            f'(timing = "realtime" or zentrack launch --realtime; got {timing!r})'
        )
    if kind.steppable and r.plant != PlantParams():
        raise ScenarioError(
            f'{p}.plant: the "{r.backend}" backend steps its own plant '
            f"(backend_options); the analytic plant's fields have no effect there"
        )
    try:
        known[r.backend].options(r.backend_options)
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{p}.backend_options.{e}") from None


def _validate_controllers(r: RobotScenario, p: str, T: float) -> list[str]:
    """Robot ``r``'s (at ``p``) controller names, checked unique, with valid parameters."""
    if not r.controllers:
        raise ScenarioError(f"{p}.controllers: at least one [[robots.controllers]] is needed")
    names = []
    for j, c in enumerate(r.controllers):
        try:
            check_name(c.name, "controller name")
        except WireError as e:
            raise ScenarioError(f"{p}.controllers[{j}].name: {e}") from None
        if c.name in names:
            raise ScenarioError(f"{p}.controllers[{j}].name: duplicate {c.name!r}")
        names.append(c.name)
        try:
            law_params(r, c, T)
        except (ValueError, TypeError) as e:
            raise ScenarioError(f"{p}.controllers[{j}].params: {e}") from None
    return names


def load_scenario(
    source: str | Path | dict[str, Any], overrides: list[str] | tuple[str, ...] = ()
) -> Scenario:
    """Load, override and validate a scenario (a TOML path, or an already parsed table)."""
    if isinstance(source, dict):
        doc = _deepcopy(source)
        name = doc.get("name", "scenario")
    else:
        path = Path(source)
        doc = read_toml(path, ScenarioError, "no such scenario file")
        name = doc.get("name", path.stem)
    doc.setdefault("name", name)
    for ov in overrides:
        apply_override(doc, ov)
    try:
        sc = convert(_expand(doc), Scenario)
    except ConfigError as e:
        raise ScenarioError(str(e)) from None
    return validate(sc)


def _deepcopy(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _deepcopy(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_deepcopy(v) for v in x]
    return x


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """A plain, TOML/JSON-able table of a scenario (None values dropped)."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, list | tuple):
            return [clean(v) for v in x]
        return x

    return clean(msgspec.to_builtins(sc))


def controller_params(sc: Scenario, robot: RobotScenario, c: ControllerScenario) -> Any:
    return law_params(robot, c, sc.T)


__all__ = [
    "BACKENDS",
    "TIMING_MODES",
    "ControllerScenario",
    "HostScenario",
    "Logging",
    "RobotScenario",
    "Scenario",
    "ScenarioError",
    "SwitchScenario",
    "add_set_flag",
    "apply_override",
    "controller_params",
    "home",
    "load_scenario",
    "make_params",
    "merge_tables",
    "parse_param",
    "read_toml",
    "router_connect",
    "scenario_to_dict",
]
