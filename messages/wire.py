"""Wire contract v1: every key expression and every message zentrack puts on Zenoh.

This is the only module that knows key strings and field names.  Everything else builds keys
with :class:`Keys` and (de)serialises with :func:`encode` / :func:`decode`.

Messages are msgpack maps with string keys, one typed definition each (msgspec Structs: the
encoder, the strict decoder and the JSON Schemas all come from it).  Decoding is strict: a wrong
type, a missing field or a non-finite number raises :class:`WireError` (a ``ValueError``);
unknown extra fields are allowed and ignored.  See ``docs/wire-contract.md`` for units and
frames.

Why one file of ~600 lines: this is the wire contract, and the rule is that one module
declares every key and every message — split, a key or a field would again live in two places.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, TypeVar

import msgpack
import msgspec
from msgspec import Meta

WIRE_VERSION = 1
DEFAULT_PREFIX = "zentrack"
NAME_RE = re.compile(r"^[A-Za-z0-9_-]+$")
PREFIX_RE = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
MAX_STRING = 256


class WireError(ValueError):
    """A message or key that does not follow the wire contract."""


def check_name(name: str, what: str = "name") -> str:
    """Validate a robot/controller/component name (``[A-Za-z0-9_-]+``)."""
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise WireError(f"invalid {what} {name!r}: must match [A-Za-z0-9_-]+")
    return name


def check_prefix(prefix: str) -> str:
    if not isinstance(prefix, str) or not PREFIX_RE.match(prefix):
        raise WireError(f"invalid prefix {prefix!r}: '/'-separated chunks of [A-Za-z0-9_-]+")
    return prefix


# ---------------------------------------------------------------------------------------------
# Key expressions
# ---------------------------------------------------------------------------------------------

#: leaf kinds under <prefix>/<robot>/
TOPIC_POSE = "pose"
TOPIC_REFERENCE = "reference"
TOPIC_CMD = "cmd"
TOPIC_STATE = "state"
TOPIC_APPLIED = "applied"
TOPIC_SELECT = "select"
TOPIC_EVENT = "event"
#: ground truth of a physics plant whose ``pose`` is its wheel odometry (type Pose, seq = the
#: tick's pose seq); published by physics backends only, when the two differ
TOPIC_TRUTH = "truth"
#: liveliness tokens live under <prefix>/<robot>/alive/<component>/<name>
TOPIC_ALIVE = "alive"
#: run-level keys (not per robot): <prefix>/@run/...
RUN_CHUNK = "@run"


#: the per-robot topics without a sub-key
_PLAIN_TOPICS = (TOPIC_POSE, TOPIC_REFERENCE, TOPIC_APPLIED, TOPIC_SELECT, TOPIC_EVENT, TOPIC_TRUTH)


@dataclass(frozen=True)
class Keys:
    """Key-expression builder for one robot under one prefix."""

    robot: str
    prefix: str = DEFAULT_PREFIX

    def __post_init__(self) -> None:
        check_name(self.robot, "robot name")
        check_prefix(self.prefix)

    @property
    def base(self) -> str:
        return f"{self.prefix}/{self.robot}"

    @property
    def pose(self) -> str:
        return f"{self.base}/{TOPIC_POSE}"

    @property
    def reference(self) -> str:
        return f"{self.base}/{TOPIC_REFERENCE}"

    def cmd(self, controller: str) -> str:
        return f"{self.base}/{TOPIC_CMD}/{check_name(controller, 'controller name')}"

    @property
    def cmd_any(self) -> str:
        return f"{self.base}/{TOPIC_CMD}/*"

    @property
    def state_any(self) -> str:
        return f"{self.base}/{TOPIC_STATE}/*"

    def state(self, controller: str) -> str:
        return f"{self.base}/{TOPIC_STATE}/{check_name(controller, 'controller name')}"

    @property
    def applied(self) -> str:
        return f"{self.base}/{TOPIC_APPLIED}"

    @property
    def select(self) -> str:
        return f"{self.base}/{TOPIC_SELECT}"

    @property
    def truth(self) -> str:
        return f"{self.base}/{TOPIC_TRUTH}"

    @property
    def event(self) -> str:
        return f"{self.base}/{TOPIC_EVENT}"

    def of(self, topic: str) -> str:
        """The key of a per-robot topic without sub-key (pose, reference, applied, select,
        event) by its name."""
        if topic not in _PLAIN_TOPICS:
            raise WireError(f"Keys.of: {topic!r} is not a topic without sub-key")
        return f"{self.base}/{topic}"

    def alive(self, component: str, name: str) -> str:
        return f"{self.base}/{TOPIC_ALIVE}/{check_name(component)}/{check_name(name)}"

    @property
    def alive_any(self) -> str:
        return f"{self.base}/{TOPIC_ALIVE}/**"

    def alive_controller(self, controller: str) -> str:
        return self.alive("controller", controller)

    @property
    def alive_controllers(self) -> str:
        return f"{self.base}/{TOPIC_ALIVE}/controller/*"


def all_keys(prefix: str = DEFAULT_PREFIX) -> str:
    """Key expression matching every zentrack data key under ``prefix``."""
    return f"{check_prefix(prefix)}/**"


def every_robot(prefix: str, topic: str, controller: str | None = None) -> str:
    """``<prefix>/*/<topic>[/<controller>]``: one topic of every robot (a process serving
    several robots subscribes once and routes by :func:`robot_of`); ``controller`` may be
    ``"*"``."""
    if topic not in (TOPIC_POSE, TOPIC_REFERENCE, TOPIC_SELECT, TOPIC_CMD, TOPIC_STATE):
        raise WireError(f"every_robot: no such per-robot topic {topic!r}")
    tail = (
        ""
        if controller is None
        else "/" + (controller if controller == "*" else check_name(controller))
    )
    return f"{check_prefix(prefix)}/*/{topic}{tail}"


def robot_of(key: str, prefix: str) -> str:
    """The robot chunk of a concrete key under ``prefix`` ("" when there is none)."""
    start = len(prefix) + 1
    end = key.find("/", start)
    return key[start:end] if end > start and key.startswith(prefix) else ""


def alive_all(prefix: str = DEFAULT_PREFIX) -> str:
    return f"{check_prefix(prefix)}/*/{TOPIC_ALIVE}/**"


def run_alive(prefix: str, component: str, name: str) -> str:
    """Liveliness key of a run-level component (logger, launcher) not tied to one robot."""
    return f"{check_prefix(prefix)}/{RUN_CHUNK}/{TOPIC_ALIVE}/{check_name(component)}/{check_name(name)}"


#: the chunk of a logger's sync queryable: ``<prefix>/@run/sync/logger/<name>``
TOPIC_SYNC = "sync"


def logger_sync(prefix: str, name: str) -> str:
    """The queryable a logger answers once it has taken every sample that reached it before
    the query (a component's last words: see :func:`zentrack.components.node.sync_loggers`)."""
    return f"{check_prefix(prefix)}/{RUN_CHUNK}/{TOPIC_SYNC}/logger/{check_name(name)}"


def logger_sync_all(prefix: str = DEFAULT_PREFIX) -> str:
    """Every logger's sync queryable: ``<prefix>/@run/sync/logger/*``."""
    return f"{check_prefix(prefix)}/{RUN_CHUNK}/{TOPIC_SYNC}/logger/*"


def run_record(prefix: str) -> str:
    """The logger's queryable through which a host without the logger hands over what its
    components published (deploy/launch/launcher.py, the record hand-over; docs/deployment.md)."""
    return f"{check_prefix(prefix)}/{RUN_CHUNK}/record"


def run_alive_all(prefix: str = DEFAULT_PREFIX) -> str:
    """Every run-level liveliness token (logger, launcher): ``<prefix>/@run/alive/**`` — a
    ``*`` never matches the ``@run`` chunk, so :func:`alive_all` does not see these."""
    return f"{check_prefix(prefix)}/{RUN_CHUNK}/{TOPIC_ALIVE}/**"


@dataclass(frozen=True)
class AliveKey:
    """A liveliness token: ``robot`` is None for a run-level one (:func:`run_alive`)."""

    robot: str | None
    component: str
    name: str


def parse_alive(key: str, prefix: str = DEFAULT_PREFIX) -> AliveKey:
    """Parse a token ``<prefix>/<robot>/alive/<component>/<name>`` (or ``<prefix>/@run/…``);
    raises :class:`WireError` for anything else."""
    check_prefix(prefix)
    rest = key[len(prefix) + 1 :].split("/") if key.startswith(prefix + "/") else []
    if len(rest) != 4 or rest[1] != TOPIC_ALIVE or not all(NAME_RE.match(c) for c in rest[2:]):
        raise WireError(f"key {key!r} is not a liveliness token under {prefix!r}")
    if rest[0] == RUN_CHUNK:
        return AliveKey(None, rest[2], rest[3])
    if not NAME_RE.match(rest[0]):
        raise WireError(f"key {key!r}: bad robot chunk {rest[0]!r}")
    return AliveKey(rest[0], rest[2], rest[3])


@dataclass(frozen=True)
class ParsedKey:
    prefix: str
    robot: str
    topic: str
    controller: str | None = None


def parse_key(key: str, prefix: str = DEFAULT_PREFIX) -> ParsedKey:
    """Parse a concrete data key ``<prefix>/<robot>/<topic>[/<controller>]``.

    Raises :class:`WireError` for anything that is not a v1 data key.
    """
    check_prefix(prefix)
    if not isinstance(key, str) or not key.startswith(prefix + "/"):
        raise WireError(f"key {key!r} is not under prefix {prefix!r}")
    rest = key[len(prefix) + 1 :].split("/")
    if len(rest) < 2 or not NAME_RE.match(rest[0]):
        raise WireError(f"key {key!r}: expected {prefix}/<robot>/<topic>")
    robot, topic, tail = rest[0], rest[1], rest[2:]
    if topic in _PLAIN_TOPICS:
        if tail:
            raise WireError(f"key {key!r}: {topic} takes no sub-key")
        return ParsedKey(prefix, robot, topic)
    if topic in (TOPIC_CMD, TOPIC_STATE):
        if len(tail) != 1 or not NAME_RE.match(tail[0]):
            raise WireError(f"key {key!r}: expected {prefix}/<robot>/{topic}/<controller>")
        return ParsedKey(prefix, robot, topic, tail[0])
    raise WireError(f"key {key!r}: unknown topic {topic!r}")


# ---------------------------------------------------------------------------------------------
# Messages: one typed definition each (msgspec Structs).  Encode, strict decode and the JSON
# Schema all come from these classes.
# ---------------------------------------------------------------------------------------------

#: a finite float: NaN and ±inf fail the bounds.  Integers are accepted and converted (other
#: msgpack writers pack 1.0 as 1)
Finite = Annotated[float, msgspec.Meta(ge=-sys.float_info.max, le=sys.float_info.max)]
#: a signed 64-bit integer (msgpack's uint64 range above 2**63 - 1 is refused)
Int64 = Annotated[int, msgspec.Meta(ge=-(2**63), le=2**63 - 1)]
#: a string of at most MAX_STRING characters
Text = Annotated[str, msgspec.Meta(max_length=MAX_STRING)]
#: law-specific named floats: at most 64, names at most 64 characters
Extra = Annotated[
    dict[Annotated[str, msgspec.Meta(max_length=64)], Finite], msgspec.Meta(max_length=64)
]


class Message(msgspec.Struct, frozen=True, kw_only=True, omit_defaults=True):
    """Base: every message has ``stamp`` (s, the run's time base) and ``seq`` (per publisher).

    Optional fields default to None and are left out of the map when None.
    """

    stamp: Annotated[Finite, Meta(description="s, the run's time base")]
    seq: Annotated[Int64, Meta(description="per-publisher sequence number, +1 each message")]

    KIND: ClassVar[str] = "Message"
    DOC: ClassVar[str] = ""
    #: optional fields (not required on decode; None when absent); set from the fields below
    OPTIONAL: ClassVar[frozenset[str]] = frozenset()

    def to_dict(self) -> dict[str, Any]:
        """The message as the map it is on the wire (None optionals left out)."""
        out = msgspec.structs.asdict(self)
        for k in self.OPTIONAL:
            if out.get(k) is None:
                out.pop(k, None)
        return out


class Pose(Message, frozen=True, kw_only=True, omit_defaults=True):
    x: Annotated[Finite, Meta(description="m, world frame")]
    y: Annotated[Finite, Meta(description="m, world frame")]
    theta: Annotated[
        Finite, Meta(description="rad, heading of the base, counter-clockwise from world x")
    ]
    v: Annotated[Finite, Meta(description="m/s, measured forward velocity")]
    w: Annotated[Finite, Meta(description="rad/s, measured yaw rate")]

    KIND: ClassVar[str] = "Pose"
    DOC: ClassVar[str] = (
        "Robot base pose (midpoint of the wheel axle) in the world frame, and measured velocities."
    )


class Reference(Message, frozen=True, kw_only=True, omit_defaults=True):
    t: Annotated[Finite, Meta(description="s, trajectory time")]
    x: Annotated[Finite, Meta(description="m, desired x of point h")]
    y: Annotated[Finite, Meta(description="m, desired y of point h")]
    vx: Annotated[Finite, Meta(description="m/s, desired x velocity of h")]
    vy: Annotated[Finite, Meta(description="m/s, desired y velocity of h")]
    theta: Annotated[Finite, Meta(description="rad, feed-forward heading")]
    v: Annotated[Finite, Meta(description="m/s, feed-forward forward velocity")]
    w: Annotated[Finite, Meta(description="rad/s, feed-forward yaw rate")]
    shape: Annotated[Text, Meta(description="trajectory name")]
    pose_seq: Annotated[
        Int64 | None,
        Meta(
            description="optional: seq of the pose this sample answers (lockstep pairing)"
        ),
    ] = None

    KIND: ClassVar[str] = "Reference"
    DOC: ClassVar[str] = (
        "Desired position/velocity of the tracked point h and unicycle feed-forward, "
        "sampled at trajectory time t."
    )


class Twist(Message, frozen=True, kw_only=True, omit_defaults=True):
    v: Annotated[Finite, Meta(description="m/s, forward velocity command")]
    w: Annotated[Finite, Meta(description="rad/s, yaw-rate command")]
    controller: Annotated[Text, Meta(description="name of the publishing controller")]
    pose_seq: Annotated[Int64, Meta(description="seq of the Pose this command answers")]

    KIND: ClassVar[str] = "Twist"
    DOC: ClassVar[str] = "Velocity command of one controller, answering the pose with seq pose_seq."


class ControllerState(Message, frozen=True, kw_only=True, omit_defaults=True):
    controller: Annotated[Text, Meta(description="controller name")]
    ex: Annotated[Finite, Meta(description="m, xd - x of point h")]
    ey: Annotated[Finite, Meta(description="m, yd - y of point h")]
    kx: Annotated[Finite, Meta(description="1/s, x gain in use")]
    ky: Annotated[Finite, Meta(description="1/s, y gain in use")]
    law: Annotated[Text | None, Meta(description="optional: registered law name")] = None
    pose_seq: Annotated[Int64 | None, Meta(description="optional: seq of the Pose answered")] = None
    #: None on the wire (or absent) reads as {}; an empty map is left out when encoding
    extra: Annotated[
        Extra | None,
        Meta(
            description="optional: law-specific named floats "
            "(reference-model state, guard counts, ...)"
        ),
    ] = msgspec.field(default_factory=dict)

    KIND: ClassVar[str] = "ControllerState"
    DOC: ClassVar[str] = "Internal state of a controller after answering a pose."

    def __post_init__(self) -> None:
        if self.extra is None:
            msgspec.structs.force_setattr(self, "extra", {})


class Applied(Message, frozen=True, kw_only=True, omit_defaults=True):
    v: Annotated[Finite, Meta(description="m/s, applied forward velocity")]
    w: Annotated[Finite, Meta(description="rad/s, applied yaw rate")]
    controller: Annotated[
        Text, Meta(description="source controller, or a reason: 'deadman', 'timeout', 'none'")
    ]
    saturated: Annotated[
        bool, Meta(description="true when a limit (velocity or acceleration) changed the command")
    ]
    pose_seq: Annotated[Int64 | None, Meta(description="optional: seq of the tick's Pose")] = None
    selected: Annotated[
        Text | None, Meta(description="optional: controller selected at this tick")
    ] = None
    sat_v: Annotated[
        bool | None, Meta(description="optional: true when the v limit changed the command")
    ] = None
    sat_w: Annotated[
        bool | None, Meta(description="optional: true when the w limit changed the command")
    ] = None
    cmd_seq: Annotated[
        Int64 | None,
        Meta(
            description="optional: pose_seq of the command applied (its information is "
            "pose_seq - cmd_seq ticks old); absent for a zero twist of the safety layer"
        ),
    ] = None
    sat_dv: Annotated[
        bool | None,
        Meta(
            description="optional: true when the acceleration limit changed v (absent: the robot "
            "has no acceleration limits)"
        ),
    ] = None
    sat_dw: Annotated[
        bool | None,
        Meta(
            description="optional: true when the acceleration limit changed w (absent: as sat_dv)"
        ),
    ] = None

    KIND: ClassVar[str] = "Applied"
    DOC: ClassVar[str] = (
        "What the robot actually executed this tick, after selection, deadman and limits."
    )


class Select(Message, frozen=True, kw_only=True, omit_defaults=True):
    controller: Annotated[Text, Meta(description="controller name to select")]
    #: True: past the robot's promotion gate; False is stored as None, so it is never on the
    #: wire (a v1 Select's bytes are unchanged)
    force: Annotated[
        bool | None,
        Meta(
            description="optional: true overrides the robot's promotion gate (shadow trials); "
            "absent (never false on the wire): the gate applies"
        ),
    ] = None

    KIND: ClassVar[str] = "Select"
    DOC: ClassVar[str] = (
        "Operator request: apply this controller's commands from the first tick at or after "
        "its stamp (never before the next tick)."
    )

    def __post_init__(self) -> None:
        if self.force is False:
            msgspec.structs.force_setattr(self, "force", None)


class Event(Message, frozen=True, kw_only=True, omit_defaults=True):
    kind: Annotated[
        Text,
        Meta(
            description="event kind, e.g. 'switch', 'select_refused', 'deadman', 'rejected', "
            "'start', 'done'"
        ),
    ]
    detail: Annotated[Text, Meta(description="human-readable detail")]
    source: Annotated[Text, Meta(description="component/name that emitted it")]

    KIND: ClassVar[str] = "Event"
    DOC: ClassVar[str] = (
        "Something a component wants in the log: a switch, a refused select, a deadman, "
        "a dropped message, start/stop."
    )


MESSAGE_TYPES: dict[str, type[Message]] = {
    c.KIND: c for c in (Pose, Reference, Twist, ControllerState, Applied, Select, Event)
}

#: which message type travels on which topic
TOPIC_TYPES: dict[str, type[Message]] = {
    TOPIC_POSE: Pose,
    TOPIC_REFERENCE: Reference,
    TOPIC_CMD: Twist,
    TOPIC_STATE: ControllerState,
    TOPIC_APPLIED: Applied,
    TOPIC_SELECT: Select,
    TOPIC_EVENT: Event,
    TOPIC_TRUTH: Pose,
}

M = TypeVar("M", bound=Message)


def _field_infos(cls: type[Message]) -> tuple[msgspec.inspect.Field, ...]:
    info = msgspec.inspect.type_info(cls)
    assert isinstance(info, msgspec.inspect.StructType)
    return info.fields


for _cls in MESSAGE_TYPES.values():  # the optional fields, from the definitions themselves
    _cls.OPTIONAL = frozenset(f.name for f in _field_infos(_cls) if f.default is None)

_ENCODER = msgspec.msgpack.Encoder()
_DECODERS: dict[type[Message], msgspec.msgpack.Decoder[Any]] = {
    c: msgspec.msgpack.Decoder(c) for c in MESSAGE_TYPES.values()
}
#: the size caps of v1 (as msgpack-python's unpacker limits): any string or binary at most
#: 64 KiB, arrays at most 1024 items, maps at most 256 entries, map keys str (or bin)
_CAPS = {
    "max_str_len": 64 * 1024,
    "max_bin_len": 64 * 1024,
    "max_array_len": 1024,
    "max_map_len": 256,
}
#: no payload shorter than this can break a cap (a 257-entry map takes >= 517 bytes)
_CAPS_MIN_SIZE = 517


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message (a map with string keys; None optionals left out)."""
    return _ENCODER.encode(msg)


_REASONS = (
    (re.compile(r"Expected `(?:float|int|str|bool)`, got `(?:None|null)`"), "missing"),
    (re.compile(r"Expected `float` [<>]=? "), "non-finite number"),
    (re.compile(r"Expected `int` [<>]=? "), "integer out of range"),
    (re.compile(r"Expected `float`, got `(\w+)`"), "expected a number, got {0}"),
    (re.compile(r"Expected `int`, got `(\w+)`"), "expected an integer, got {0}"),
    (re.compile(r"Expected `bool`, got `(\w+)`"), "expected a boolean, got {0}"),
    (re.compile(r"Expected `str` of length <= (\d+)"), "string longer than {0}"),
    (re.compile(r"Expected `object` of length <= (\d+)"), "more than {0} entries"),
    (re.compile(r"Expected `str`, got `(\w+)`"), "expected a string, got {0}"),
    (re.compile(r"Expected `object`, got `(\w+)`"), "expected a map, got {0}"),
)


def _explain(kind: str, err: msgspec.ValidationError) -> str:
    """msgspec's validation message in the contract's words: ``Pose.x: non-finite number``."""
    text = str(err)
    missing = re.match(r"Object missing required field `(\w+)`", text)
    if missing:
        return f"{kind}: missing field {missing.group(1)!r}"
    what, _, where = text.partition(" - at `")
    where = where.rstrip("`")
    path = where[2:] if where.startswith("$.") else ""
    if where.startswith("`key` in"):
        return f"{kind}: map keys must be strings ({what})"
    for rx, reason in _REASONS:
        m = rx.search(what)
        if m:
            if reason == "missing" and "." not in path and path:
                return f"{kind}: missing field {path!r}"
            return f"{kind}{'.' + path if path else ''}: {reason.format(*m.groups())}"
    return f"{kind}{'.' + path if path else ''}: {what}"


def _map_len(payload: bytes | bytearray | memoryview) -> int:
    """Entries announced by the map header at the start of a payload that decoded as a map."""
    b0 = payload[0]
    if b0 & 0xF0 == 0x80:
        return b0 & 0x0F
    n = 2 if b0 == 0xDE else 4
    return int.from_bytes(bytes(payload[1 : 1 + n]), "big")


def _present(msg: Message) -> int:
    """How many map entries a message with only its known fields has."""
    n = len(msg.__struct_fields__) - len(msg.OPTIONAL)
    n += sum(getattr(msg, k) is not None for k in msg.OPTIONAL)
    if isinstance(msg, ControllerState):
        n -= 0 if msg.extra else 1
    return n


def decode(cls: type[M], payload: bytes | bytearray | memoryview) -> M:
    """Decode msgpack bytes into a message of type ``cls``; raises :class:`WireError`.

    One typed, validating decode in C (msgspec).  A payload that carries more than the known
    fields (unknown extras, explicit nils, duplicates) or is large enough to break a size cap
    is also checked against the caps (msgpack's C unpacker with v1's limits), so what is
    refused is exactly what the v1 decoder refused.
    """
    try:
        msg: M = _DECODERS[cls].decode(payload)
    except msgspec.ValidationError as e:
        raise WireError(_explain(cls.KIND, e)) from None
    except msgspec.DecodeError as e:
        raise WireError(f"{cls.KIND}: not valid msgpack ({e})") from None
    if len(payload) >= _CAPS_MIN_SIZE or _map_len(payload) != _present(msg):
        try:
            msgpack.unpackb(bytes(payload), raw=False, strict_map_key=True, **_CAPS)
        except Exception as exc:  # msgpack raises several unrelated types
            raise WireError(
                f"{cls.KIND}: not valid msgpack ({type(exc).__name__}: {exc})"
            ) from None
    return msg


def decode_key(key: str, payload: bytes, prefix: str = DEFAULT_PREFIX) -> tuple[ParsedKey, Message]:
    """Parse a key and decode its payload with the message type of its topic."""
    parsed = parse_key(key, prefix)
    return parsed, decode(TOPIC_TYPES[parsed.topic], payload)


def from_dict(cls: type[M], data: Any) -> M:
    """Validate a decoded map into a message of type ``cls`` (strict, as :func:`decode`)."""
    if not isinstance(data, dict):
        raise WireError(f"{cls.KIND}: expected a map, got {type(data).__name__}")
    try:
        packed = msgpack.packb(data, use_bin_type=True)
    except Exception as exc:
        raise WireError(f"{cls.KIND}: not representable in msgpack ({exc})") from None
    return decode(cls, packed)


# ---------------------------------------------------------------------------------------------
# JSON Schemas (stored in MCAP by the logger), from the same definitions
# ---------------------------------------------------------------------------------------------


def _flat(prop: dict[str, Any]) -> dict[str, Any]:
    """An optional field's ``T | None`` as ``T``: the wire leaves a None optional out (it is
    never null), and the schema keeps one ``type`` per field for the readers that need one
    (Foxglove, ``zentrack schema --markdown``)."""
    if "anyOf" not in prop:
        return prop
    (inner,) = [t for t in prop["anyOf"] if t.get("type") != "null"]
    rest = {k: v for k, v in prop.items() if k not in ("anyOf", "default")}
    return {**inner, **rest}


def json_schema(cls: type[Message]) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of a message type: ``msgspec.json.schema`` of its Struct
    (types, bounds, the fields' ``Meta`` descriptions), with the contract's title and doc."""
    (_,), defs = msgspec.json.schema_components([cls])
    body = defs[cls.__name__]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"zentrack.{cls.KIND}",
        "description": cls.DOC + f" (zentrack wire contract v{WIRE_VERSION})",
        "type": "object",
        "properties": {name: _flat(p) for name, p in body["properties"].items()},
        "required": body.get("required", []),
        "additionalProperties": True,
    }


# ---------------------------------------------------------------------------------------------
# MCAP log format (written by the logger, read by analysis; see docs/logging.md)
# ---------------------------------------------------------------------------------------------

#: message encoding of data channels (payload bytes exactly as received on Zenoh)
LOG_MESSAGE_ENCODING = "msgpack"
#: schema encoding of the per-type JSON Schemas
LOG_SCHEMA_ENCODING = "jsonschema"
#: MCAP header profile
LOG_PROFILE = "zentrack"
#: Metadata record with the run: scenario (JSON), versions, host, start time
LOG_METADATA_RUN = "zentrack.run"
#: Metadata record written at close with the logger's counts (drops, gaps, malformed)
LOG_METADATA_LOGGER = "zentrack.logger"
#: Metadata record at the start of every file: which run it belongs to, its piece index
LOG_METADATA_PIECE = "zentrack.piece"
#: topic prefix of the channels holding samples whose key parsed but whose payload did not
LOG_MALFORMED_PREFIX = "@malformed/"
#: message encoding of those channels (raw bytes, no schema)
LOG_MALFORMED_ENCODING = "application/octet-stream"


def schema_name(cls: type[Message]) -> str:
    """Name of a message type's schema in MCAP logs (``zentrack.Pose`` …)."""
    return f"zentrack.{cls.KIND}"


#: Event kind a component puts on ``<prefix>/<robot>/event`` as its very last message, with
#: ``source = "<component>/<name>"`` (the chunks of its liveliness token), before undeclaring
#: its token.  Declarations travel at Zenoh's control priority and can overtake queued data;
#: this data-priority marker cannot, so the logger's drain waits for it (docs/logging.md).
EVENT_DONE = "done"


def event_source(component: str, name: str) -> str:
    """The ``Event.source`` of a component: ``<component>/<name>``."""
    return f"{check_name(component)}/{check_name(name)}"
