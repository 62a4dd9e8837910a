"""The v1 message codec as it was before the msgspec types (zentrack 0.1.0, fc93cde): the oracle
of tests/test_wire_parity.py.  The messages part of messages/wire.py at that commit, verbatim
(keys, which did not change, left out); not used by the product."""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, TypeVar

import msgpack

WIRE_VERSION = 1
DEFAULT_PREFIX = "zentrack"
NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
PREFIX_RE = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
MAX_STRING = 256


class WireError(ValueError):
    """A message or key that does not follow the wire contract."""


# ---------------------------------------------------------------------------------------------
# Messages
# ---------------------------------------------------------------------------------------------

_FLOAT = "float"
_INT = "int"
_STR = "str"
_BOOL = "bool"


@dataclass(frozen=True)
class Message:
    """Base: every message has ``stamp`` (s, the run's time base) and ``seq`` (per publisher)."""

    stamp: float
    seq: int

    #: field name -> (wire type, unit/description) for the fields this class requires
    KIND: ClassVar[str] = "Message"
    DOC: ClassVar[str] = ""
    UNITS: ClassVar[dict[str, str]] = {}
    #: optional fields (not required on decode; None when absent)
    OPTIONAL: ClassVar[frozenset[str]] = frozenset()

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        for k in self.OPTIONAL:
            if out.get(k) is None:
                out.pop(k, None)
        return out


def _wire_type(tp: Any) -> str:
    s = str(tp)
    if "float" in s:
        return _FLOAT
    if "bool" in s:
        return _BOOL
    if "int" in s:
        return _INT
    if "str" in s:
        return _STR
    raise TypeError(tp)  # pragma: no cover


@dataclass(frozen=True)
class Pose(Message):
    x: float
    y: float
    theta: float
    v: float
    w: float

    KIND: ClassVar[str] = "Pose"
    DOC: ClassVar[str] = (
        "Robot base pose (midpoint of the wheel axle) in the world frame, and measured velocities."
    )
    UNITS: ClassVar[dict[str, str]] = {
        "x": "m, world frame",
        "y": "m, world frame",
        "theta": "rad, heading of the base, counter-clockwise from world x",
        "v": "m/s, measured forward velocity",
        "w": "rad/s, measured yaw rate",
    }


@dataclass(frozen=True)
class Reference(Message):
    t: float
    x: float
    y: float
    vx: float
    vy: float
    theta: float
    v: float
    w: float
    shape: str
    pose_seq: int | None = None

    KIND: ClassVar[str] = "Reference"
    DOC: ClassVar[str] = (
        "Desired position/velocity of the tracked point h and unicycle feed-forward, "
        "sampled at trajectory time t."
    )
    UNITS: ClassVar[dict[str, str]] = {
        "t": "s, trajectory time",
        "x": "m, desired x of point h",
        "y": "m, desired y of point h",
        "vx": "m/s, desired x velocity of h",
        "vy": "m/s, desired y velocity of h",
        "theta": "rad, feed-forward heading",
        "v": "m/s, feed-forward forward velocity",
        "w": "rad/s, feed-forward yaw rate",
        "shape": "trajectory name",
        "pose_seq": "optional: seq of the pose this sample answers (lockstep pairing)",
    }
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"pose_seq"})


@dataclass(frozen=True)
class Twist(Message):
    v: float
    w: float
    controller: str
    pose_seq: int

    KIND: ClassVar[str] = "Twist"
    DOC: ClassVar[str] = "Velocity command of one controller, answering the pose with seq pose_seq."
    UNITS: ClassVar[dict[str, str]] = {
        "v": "m/s, forward velocity command",
        "w": "rad/s, yaw-rate command",
        "controller": "name of the publishing controller",
        "pose_seq": "seq of the Pose this command answers",
    }


@dataclass(frozen=True)
class ControllerState(Message):
    controller: str
    ex: float
    ey: float
    kx: float
    ky: float
    law: str | None = None
    pose_seq: int | None = None
    extra: dict[str, float] = field(default_factory=dict)

    KIND: ClassVar[str] = "ControllerState"
    DOC: ClassVar[str] = "Internal state of a controller after answering a pose."
    UNITS: ClassVar[dict[str, str]] = {
        "controller": "controller name",
        "ex": "m, xd - x of point h",
        "ey": "m, yd - y of point h",
        "kx": "1/s, x gain in use",
        "ky": "1/s, y gain in use",
        "law": "optional: registered law name",
        "pose_seq": "optional: seq of the Pose answered",
        "extra": "optional: law-specific named floats (reference-model state, guard counts, ...)",
    }
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"law", "pose_seq"})


@dataclass(frozen=True)
class Applied(Message):
    v: float
    w: float
    controller: str
    saturated: bool
    pose_seq: int | None = None
    selected: str | None = None
    sat_v: bool | None = None
    sat_w: bool | None = None

    KIND: ClassVar[str] = "Applied"
    DOC: ClassVar[str] = (
        "What the robot actually executed this tick, after selection, deadman and limits."
    )
    UNITS: ClassVar[dict[str, str]] = {
        "v": "m/s, applied forward velocity",
        "w": "rad/s, applied yaw rate",
        "controller": "source controller, or a reason: 'deadman', 'timeout', 'none'",
        "saturated": "true when a velocity limit changed the command",
        "pose_seq": "optional: seq of the tick's Pose",
        "selected": "optional: controller selected at this tick",
        "sat_v": "optional: true when the v limit changed the command",
        "sat_w": "optional: true when the w limit changed the command",
    }
    OPTIONAL: ClassVar[frozenset[str]] = frozenset({"pose_seq", "selected", "sat_v", "sat_w"})


@dataclass(frozen=True)
class Select(Message):
    controller: str

    KIND: ClassVar[str] = "Select"
    DOC: ClassVar[str] = "Operator request: apply this controller's commands from the next tick."
    UNITS: ClassVar[dict[str, str]] = {"controller": "controller name to select"}


@dataclass(frozen=True)
class Event(Message):
    kind: str
    detail: str
    source: str

    KIND: ClassVar[str] = "Event"
    DOC: ClassVar[str] = (
        "Something a component wants in the log: a switch, a refused select, a deadman, "
        "a dropped message, start/stop."
    )
    UNITS: ClassVar[dict[str, str]] = {
        "kind": "event kind, e.g. 'switch', 'select_refused', 'deadman', 'rejected', 'start', 'done'",
        "detail": "human-readable detail",
        "source": "component/name that emitted it",
    }


MESSAGE_TYPES: dict[str, type[Message]] = {
    c.KIND: c for c in (Pose, Reference, Twist, ControllerState, Applied, Select, Event)
}

M = TypeVar("M", bound=Message)


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message (a map with string keys)."""
    return msgpack.packb(msg.to_dict(), use_bin_type=True)


def _check_value(kind: str, name: str, wtype: str, value: Any) -> Any:
    if wtype == _FLOAT:
        # ints are accepted for floats (msgpack packs 1.0 written by other tools as int)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise WireError(f"{kind}.{name}: expected a number, got {type(value).__name__}")
        value = float(value)
        if not math.isfinite(value):
            raise WireError(f"{kind}.{name}: non-finite number {value!r}")
        return value
    if wtype == _INT:
        if isinstance(value, bool) or not isinstance(value, int):
            raise WireError(f"{kind}.{name}: expected an integer, got {type(value).__name__}")
        if not -(2**63) <= value < 2**63:
            raise WireError(f"{kind}.{name}: integer out of range")
        return value
    if wtype == _STR:
        if not isinstance(value, str):
            raise WireError(f"{kind}.{name}: expected a string, got {type(value).__name__}")
        if len(value) > MAX_STRING:
            raise WireError(f"{kind}.{name}: string longer than {MAX_STRING}")
        return value
    if wtype == _BOOL:
        if not isinstance(value, bool):
            raise WireError(f"{kind}.{name}: expected a boolean, got {type(value).__name__}")
        return value
    raise AssertionError(wtype)  # pragma: no cover


def _check_extra(kind: str, value: Any) -> dict[str, float]:
    if not isinstance(value, dict) or len(value) > 64:
        raise WireError(f"{kind}.extra: expected a map of at most 64 named numbers")
    out: dict[str, float] = {}
    for k, v in value.items():
        if not isinstance(k, str) or len(k) > 64:
            raise WireError(f"{kind}.extra: keys must be short strings")
        out[k] = _check_value(kind, f"extra.{k}", _FLOAT, v)
    return out


def from_dict(cls: type[M], data: Any) -> M:
    """Validate a decoded map into a message of type ``cls`` (strict)."""
    kind = cls.KIND
    if not isinstance(data, dict):
        raise WireError(f"{kind}: expected a map, got {type(data).__name__}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):
        if f.name == "extra":
            if "extra" in data and data["extra"] is not None:
                kwargs["extra"] = _check_extra(kind, data["extra"])
            continue
        if f.name not in data or data[f.name] is None:
            if f.name in cls.OPTIONAL:
                continue
            raise WireError(f"{kind}: missing field {f.name!r}")
        kwargs[f.name] = _check_value(kind, f.name, _wire_type(f.type), data[f.name])
    return cls(**kwargs)


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode msgpack bytes into a message of type ``cls``; raises :class:`WireError`."""
    try:
        data = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            max_str_len=64 * 1024,
            max_bin_len=64 * 1024,
            max_array_len=1024,
            max_map_len=256,
        )
    except Exception as exc:  # msgpack raises several unrelated types
        raise WireError(f"{cls.KIND}: not valid msgpack ({type(exc).__name__}: {exc})") from None
    return from_dict(cls, data)
