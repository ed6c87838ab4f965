"""rmw_zenoh's wire conventions, spoken by a plain Zenoh session (no ROS installed).

Everything here follows ros2/rmw_zenoh ``docs/design.md``; each part names the section it
implements. Nothing here opens a session: these are the strings and bytes a session puts on
and reads from Zenoh.

- **Data keys** (design.md, "Topic and Service name mapping to Zenoh key expressions"):
  ``<domain_id>/<fully qualified name without its leading slash>/<DDS type name>/<type hash>``,
  e.g. ``0/robot1/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``. The type hash is the
  RIHS01 string (REP-2016) on Iron and later; rmw_zenoh's Humble branch, whose rosidl has no
  type hashes, writes the constant :data:`HUMBLE_TYPE_HASH` (``TypeHashNotSupported``;
  ros2/rmw_zenoh#388 "Updates to compile against Humble", the first Humble release 0.1.0).
- **Attachment** (design.md, "Publishers" / "Service Clients"): every put carries a sequence
  number, a source timestamp and the publisher's GID. Two layouts have shipped, see
  :class:`AttachmentLayout` and :func:`attachment_layout`.
- **GIDs** (rmw_zenoh ``liveliness_utils.cpp``, ``Entity::Entity``): XXH3-128 of the entity's
  exact liveliness token string, ``low64`` then ``high64``, each little-endian (the memcpy of a
  little-endian host). :func:`entity_gid` computes it in pure Python. (Some 2024 sources drew
  a random GID per publisher; receivers treat it as opaque 16 bytes either way. Humble's
  RMW_GID_STORAGE_SIZE is 24, but rmw_zenoh hard-codes 16 there too, #388.)
- **Liveliness tokens** (design.md, "Graph Cache"): ``@ros2_lv/...`` keys, one per node
  (``NN``), publisher (``MP``), subscription (``MS``), service server (``SS``) and client
  (``SC``), with the QoS in a compact string (``qos_to_keyexpr``): see :func:`node_token`,
  :func:`entity_token`, :func:`qos_string`, :func:`parse_token`.
- **Payload** (design.md, "Serialization/Deserialization"): CDR with its 4-byte encapsulation
  header, exactly as DDS carries it (the ``_msgs`` module writes it).

rmw_zenoh publishes through zenoh-ext's AdvancedPublisher (design.md, "Publishers"): a plain
put on the data key with this attachment is what its (advanced) subscriptions take, so a
plain session interoperates for volatile topics; TRANSIENT_LOCAL history (the publication
cache late joiners query) is not provided by a plain publisher.
"""

from __future__ import annotations

import re
import struct
import time
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import Final, Literal, TypeVar

__all__ = [
    "ADMIN_SPACE",
    "Attachment",
    "AttachmentError",
    "AttachmentLayout",
    "DEFAULT_DEPTH",
    "DURATION_INFINITE",
    "Distro",
    "Durability",
    "EntityKind",
    "HUMBLE_TYPE_HASH",
    "History",
    "Liveliness",
    "Qos",
    "Reliability",
    "Ros2Endpoint",
    "Ros2Node",
    "Token",
    "TokenError",
    "attachment_layout",
    "data_key",
    "dds_type_name",
    "decode_attachment",
    "demangle",
    "encode_attachment",
    "entity_gid",
    "entity_token",
    "liveliness_subscription_key",
    "mangle",
    "node_token",
    "parse_qos",
    "parse_token",
    "qos_string",
    "ros_type_name",
    "subscription_key",
    "type_hash",
]

Distro = Literal["humble", "jazzy", "kilted", "rolling"]
DISTROS: Final[tuple[Distro, ...]] = ("humble", "jazzy", "kilted", "rolling")

#: What rmw_zenoh's Humble branch writes where later distros write the RIHS01 type hash (in
#: data keys and in liveliness tokens): Humble's rosidl generates no type hashes.
HUMBLE_TYPE_HASH: Final = "TypeHashNotSupported"

#: The hermetic Zenoh namespace of the liveliness tokens (design.md, "Graph Cache").
ADMIN_SPACE: Final = "@ros2_lv"

_RIHS01 = re.compile(r"RIHS01_[0-9a-f]{64}")
_GID_SIZE: Final = 16  # RMW_GID_STORAGE_SIZE


# --------------------------------------------------------------------------------------------
# Names, types, keys (design.md, "Topic and Service name mapping to Zenoh key expressions")


def dds_type_name(ros_type: str) -> str:
    """The DDS name of a ROS type, as rmw_zenoh writes it in keys and tokens:
    ``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    parts = ros_type.strip("/").split("/")
    if len(parts) != 3 or not all(parts) or parts[1] not in ("msg", "srv", "action"):
        raise ValueError(f"not a ROS type name (pkg/msg/Type): {ros_type!r}")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_name(dds_type: str) -> str:
    """The inverse of :func:`dds_type_name`: ``geometry_msgs::msg::dds_::Twist_`` ->
    ``geometry_msgs/msg/Twist``. A name that is not of that shape comes back unchanged."""
    m = re.fullmatch(r"([^:/]+)::([^:/]+)::dds_::([^:/]+)_", dds_type)
    if m is None:
        return dds_type
    return "/".join(m.groups())


def type_hash(distro: Distro, rihs01: str | None = None) -> str:
    """The type-hash part of keys and tokens for ``distro``: :data:`HUMBLE_TYPE_HASH` on
    Humble (whatever ``rihs01`` is), else ``rihs01`` itself, which must be a RIHS01 string
    (``RIHS01_`` and 64 lowercase hex digits)."""
    if distro not in DISTROS:
        raise ValueError(f"unknown distro {distro!r}; one of {DISTROS}")
    if distro == "humble":
        return HUMBLE_TYPE_HASH
    if rihs01 is None or not _RIHS01.fullmatch(rihs01):
        raise ValueError(f"{distro} needs a RIHS01 type hash, got {rihs01!r}")
    return rihs01


def _check_topic(topic: str) -> str:
    """A fully qualified ROS name (``/cf1/pose``) -> its key form (``cf1/pose``)."""
    if not topic.startswith("/") or topic == "/" or "//" in topic or topic.endswith("/"):
        raise ValueError(f"not a fully qualified ROS name: {topic!r}")
    if any(c in topic for c in "*$?#%"):
        raise ValueError(f"ROS name with a character Zenoh keys reserve: {topic!r}")
    return topic[1:]


def data_key(domain_id: int, topic: str, dds_type: str, type_hash: str) -> str:
    """The key rmw_zenoh publishes ``topic`` on: ``<domain_id>/<topic without its leading
    slash>/<dds_type>/<type_hash>`` (design.md, "Topic and Service name mapping to Zenoh key
    expressions"), e.g. ``0/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/RIHS01_...``.
    ``topic`` is fully qualified (``/cf1/pose``); ``dds_type`` from :func:`dds_type_name`;
    ``type_hash`` from :func:`type_hash` (or ``*`` to match any)."""
    if domain_id < 0:
        raise ValueError(f"domain id must be >= 0, got {domain_id}")
    if not dds_type or "/" in dds_type or not type_hash or "/" in type_hash:
        raise ValueError(f"bad type name / hash: {dds_type!r} {type_hash!r}")
    return f"{domain_id}/{_check_topic(topic)}/{dds_type}/{type_hash}"


def subscription_key(domain_id: int, topic: str, dds_type: str) -> str:
    """A key expression matching ``topic`` of ``dds_type`` whatever the type hash (``*``):
    hears Humble (``TypeHashNotSupported``) and Jazzy+ (RIHS01) publishers alike."""
    return data_key(domain_id, topic, dds_type, "*")


# --------------------------------------------------------------------------------------------
# The attachment (design.md, "Publishers": sequence number, source timestamp, publisher GID)


class AttachmentError(ValueError):
    """An attachment that is neither of rmw_zenoh's layouts."""


class AttachmentLayout(StrEnum):
    """The two attachment layouts rmw_zenoh has shipped since its first binary releases
    (2025-01-02: Humble 0.1.0, Jazzy 0.2.0, Rolling 0.3.0, all on Zenoh 1.x). Both are
    zenoh-ext serialisations (integers fixed-width little-endian, strings and byte sequences
    prefixed by their LEB128 length).

    ``POSITIONAL`` (33 bytes; ros2/rmw_zenoh#601 "Change serialization format in
    attachment_helpers.cpp"; Rolling 0.6.0 (2025-04-18) and later, so all of Kilted; Jazzy
    0.2.4+ (#605); Humble 0.1.2+ (#606)). design.md, "Publishers":

    ====== ===== =================================================
    offset bytes field
    ====== ===== =================================================
    0      8     sequence number, int64 little-endian
    8      8     source timestamp, int64 ns since the UNIX epoch, LE
    16     1     GID length, LEB128 (always 16: ``0x10``)
    17     16    publisher GID
    ====== ===== =================================================

    ``KEYED`` (77 bytes; Humble 0.1.0-0.1.1, Jazzy 0.2.0-0.2.3, Rolling 0.3.0-0.5.x): each value
    preceded by its name as a zenoh-ext string:

    ====== ===== =================================================
    offset bytes field
    ====== ===== =================================================
    0      1+15  ``0x0f`` ``"sequence_number"``
    16     8     sequence number, int64 LE
    24     1+16  ``0x10`` ``"source_timestamp"``
    41     8     source timestamp, int64 ns, LE
    49     1+10  ``0x0a`` ``"source_gid"``
    60     1+16  ``0x10`` and the 16-byte GID
    ====== ===== =================================================

    (Before the Zenoh 1.0 port, ros2/rmw_zenoh#276 of 2024-11, source builds used a zenoh-c
    0.11 bytes map; no binary release carried it and it is not supported here.) The two
    layouts do not interoperate: a peer of one layout drops the other's messages.
    """

    POSITIONAL = "positional"
    KEYED = "keyed"


_KEYED_NAMES: Final = (b"sequence_number", b"source_timestamp", b"source_gid")
_POSITIONAL = struct.Struct("<qqB16s")
_KEYED_SIZE: Final = sum(1 + len(n) for n in _KEYED_NAMES) + 8 + 8 + 1 + _GID_SIZE

# The first release of each distro branch with the positional layout (None: always).
_POSITIONAL_SINCE: Final[dict[str, tuple[int, int, int] | None]] = {
    "humble": (0, 1, 2),
    "jazzy": (0, 2, 4),
    "kilted": None,
    "rolling": (0, 6, 0),
}


def attachment_layout(distro: Distro, release: str | None = None) -> AttachmentLayout:
    """The layout ``distro``'s rmw_zenoh uses: :attr:`~AttachmentLayout.POSITIONAL` for the
    current releases of all four; give ``release`` (the ``ros-<distro>-rmw-zenoh-cpp``
    version, e.g. ``"0.2.3"``) for an older install: Humble < 0.1.2, Jazzy < 0.2.4 and
    Rolling < 0.6.0 are :attr:`~AttachmentLayout.KEYED`."""
    if distro not in _POSITIONAL_SINCE:
        raise ValueError(f"unknown distro {distro!r}; one of {DISTROS}")
    since = _POSITIONAL_SINCE[distro]
    if release is None or since is None:
        return AttachmentLayout.POSITIONAL
    m = re.fullmatch(r"(\d+)\.(\d+)\.(\d+)(?:[-+.].*)?", release.strip())
    if m is None:
        raise ValueError(f"not a release version: {release!r}")
    version = (int(m[1]), int(m[2]), int(m[3]))
    return AttachmentLayout.POSITIONAL if version >= since else AttachmentLayout.KEYED


@dataclass(frozen=True, slots=True)
class Attachment:
    """What rmw_zenoh attaches to each message: the publisher's sequence number, the source
    timestamp (ns since the UNIX epoch) and the publisher's 16-byte GID."""

    sequence_number: int
    source_timestamp: int
    source_gid: bytes

    def __post_init__(self) -> None:
        for name in ("sequence_number", "source_timestamp"):
            v = getattr(self, name)
            if not isinstance(v, int) or not -(2**63) <= v < 2**63:
                raise AttachmentError(f"{name} must be an int64, got {v!r}")
        gid = self.source_gid
        if not isinstance(gid, bytes | bytearray | memoryview) or len(gid) != _GID_SIZE:
            raise AttachmentError(f"source_gid must be {_GID_SIZE} bytes, got {gid!r}")
        object.__setattr__(self, "source_gid", bytes(gid))


def encode_attachment(att: Attachment,
                      layout: AttachmentLayout = AttachmentLayout.POSITIONAL) -> bytes:
    """``att`` in ``layout`` (see :class:`AttachmentLayout` for the byte offsets)."""
    if layout == AttachmentLayout.POSITIONAL:
        return _POSITIONAL.pack(att.sequence_number, att.source_timestamp, _GID_SIZE,
                                att.source_gid)
    if layout == AttachmentLayout.KEYED:
        seq, ts, gid = _KEYED_NAMES
        return b"".join((
            bytes([len(seq)]), seq, struct.pack("<q", att.sequence_number),
            bytes([len(ts)]), ts, struct.pack("<q", att.source_timestamp),
            bytes([len(gid)]), gid, bytes([_GID_SIZE]), att.source_gid,
        ))
    raise ValueError(f"unknown attachment layout {layout!r}")


def decode_attachment(data: bytes | bytearray | memoryview) -> Attachment:
    """An rmw_zenoh attachment in either layout (told apart by size: 33 or 77 bytes, and by
    their fixed bytes). Anything else raises :class:`AttachmentError`."""
    raw = bytes(data)
    if len(raw) == _POSITIONAL.size:
        seq, ts, n, gid = _POSITIONAL.unpack(raw)
        if n != _GID_SIZE:
            raise AttachmentError(f"GID length byte is {n}, not {_GID_SIZE}")
        return Attachment(seq, ts, gid)
    if len(raw) == _KEYED_SIZE:
        pos = 0
        values: list[bytes] = []
        for name, width in zip(_KEYED_NAMES, (8, 8, 1 + _GID_SIZE), strict=True):
            label = bytes([len(name)]) + name
            if raw[pos:pos + len(label)] != label:
                raise AttachmentError(f"keyed attachment: expected {name.decode()!r} at {pos}")
            pos += len(label)
            values.append(raw[pos:pos + width])
            pos += width
        if values[2][0] != _GID_SIZE:
            raise AttachmentError(f"GID length byte is {values[2][0]}, not {_GID_SIZE}")
        (seq,) = struct.unpack("<q", values[0])
        (ts,) = struct.unpack("<q", values[1])
        return Attachment(seq, ts, values[2][1:])
    raise AttachmentError(
        f"attachment of {len(raw)} bytes: rmw_zenoh's are {_POSITIONAL.size} (positional) "
        f"or {_KEYED_SIZE} (keyed)")


# --------------------------------------------------------------------------------------------
# QoS in tokens (rmw_zenoh liveliness_utils.cpp qos_to_keyexpr / keyexpr_to_qos)


class Reliability(IntEnum):
    """``rmw_qos_reliability_policy_e``."""

    SYSTEM_DEFAULT = 0
    RELIABLE = 1
    BEST_EFFORT = 2
    UNKNOWN = 3
    BEST_AVAILABLE = 4


class Durability(IntEnum):
    """``rmw_qos_durability_policy_e``."""

    SYSTEM_DEFAULT = 0
    TRANSIENT_LOCAL = 1
    VOLATILE = 2
    UNKNOWN = 3
    BEST_AVAILABLE = 4


class History(IntEnum):
    """``rmw_qos_history_policy_e``."""

    SYSTEM_DEFAULT = 0
    KEEP_LAST = 1
    KEEP_ALL = 2
    UNKNOWN = 3


class Liveliness(IntEnum):
    """``rmw_qos_liveliness_policy_e`` (1 was the deprecated MANUAL_BY_NODE)."""

    SYSTEM_DEFAULT = 0
    AUTOMATIC = 1
    MANUAL_BY_TOPIC = 3
    UNKNOWN = 4
    BEST_AVAILABLE = 5


#: ``RMW_DURATION_INFINITE`` as (sec, nsec): rmw_zenoh's default deadline, lifespan, lease.
DURATION_INFINITE: Final = (9223372036, 854775807)
#: rmw_zenoh's default depth (qos.cpp, ``RMW_ZENOH_DEFAULT_HISTORY_DEPTH``), written as an
#: empty field; the design.md examples (depth 10, depth 7) write theirs.
DEFAULT_DEPTH: Final = 42


@dataclass(frozen=True, slots=True)
class Qos:
    """The QoS a token carries. Defaults are rmw_zenoh's (qos.cpp): reliable, volatile,
    keep-last 42, infinite deadline / lifespan / lease, automatic liveliness; a field equal to
    its default is written empty."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = DEFAULT_DEPTH
    deadline: tuple[int, int] = DURATION_INFINITE
    lifespan: tuple[int, int] = DURATION_INFINITE
    liveliness: Liveliness = Liveliness.AUTOMATIC
    lease: tuple[int, int] = DURATION_INFINITE

    def __str__(self) -> str:
        return _format_qos(self)


_QOS_DEFAULT: Final = Qos()
_E = TypeVar("_E", bound=IntEnum)


def qos_string(*, reliable: bool = True, transient_local: bool = False,
               depth: int | None = 10, keep_all: bool = False) -> str:
    """The token QoS string for the QoS this console uses: reliable / best effort, volatile /
    transient local, keep-last ``depth`` (or keep-all). Format (rmw_zenoh
    ``qos_to_keyexpr``)::

        <reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
        <liveliness>,<lease s>,<ns>

    each an ``rmw_qos_*`` enum number or count, empty when equal to rmw_zenoh's default
    (:class:`Qos`). Reliable, volatile, keep-last 10 -> ``::,10:,:,:,,`` (design.md's
    ``listener`` example); best effort, transient local, keep-last 5 -> ``2:1:,5:,:,:,,``.
    ``depth=None`` (or 0) means rmw_zenoh's default depth, 42."""
    if depth is not None and depth < 0:
        raise ValueError(f"depth must be >= 0, got {depth}")
    return str(Qos(
        reliability=Reliability.RELIABLE if reliable else Reliability.BEST_EFFORT,
        durability=Durability.TRANSIENT_LOCAL if transient_local else Durability.VOLATILE,
        history=History.KEEP_ALL if keep_all else History.KEEP_LAST,
        depth=depth or DEFAULT_DEPTH,
    ))


def _format_qos(q: Qos) -> str:
    d = _QOS_DEFAULT

    def f(v: object, default: object) -> str:
        if v == default:
            return ""
        return str(int(v)) if isinstance(v, IntEnum) else str(v)

    def dur(v: tuple[int, int], default: tuple[int, int]) -> str:
        return f"{f(v[0], default[0])},{f(v[1], default[1])}"

    return (f"{f(q.reliability, d.reliability)}:{f(q.durability, d.durability)}:"
            f"{f(q.history, d.history)},{f(q.depth, d.depth)}:"
            f"{dur(q.deadline, d.deadline)}:{dur(q.lifespan, d.lifespan)}:"
            f"{f(q.liveliness, d.liveliness)},{dur(q.lease, d.lease)}")


def parse_qos(text: str) -> Qos:
    """The inverse of :func:`qos_string` / ``str(Qos)``: empty fields are rmw_zenoh's
    defaults. Lenient with fields left off at the end (older tokens had only
    ``<rel>:<dur>:<hist>,<depth>``); junk raises ``ValueError``."""
    parts = text.split(":")
    if len(parts) > 6:
        raise ValueError(f"QoS string with {len(parts)} fields: {text!r}")
    parts += [""] * (6 - len(parts))

    def sub(s: str, n: int) -> list[str]:
        out = s.split(",") if s else []
        if len(out) > n:
            raise ValueError(f"QoS field {s!r} has more than {n} parts in {text!r}")
        return out + [""] * (n - len(out))

    def num(s: str, default: int) -> int:
        if s == "":
            return default
        if not s.isdigit():
            raise ValueError(f"QoS field {s!r} is not a number in {text!r}")
        return int(s)

    def enum(cls: type[_E], s: str, default: _E) -> _E:
        try:
            return cls(num(s, int(default)))
        except ValueError as e:
            raise ValueError(f"{cls.__name__} {s!r} in {text!r}: {e}") from None

    d = _QOS_DEFAULT
    hist, depth = sub(parts[2], 2)
    dl, ls, lv = sub(parts[3], 2), sub(parts[4], 2), sub(parts[5], 3)
    return Qos(
        reliability=enum(Reliability, parts[0], d.reliability),
        durability=enum(Durability, parts[1], d.durability),
        history=enum(History, hist, d.history),
        depth=num(depth, d.depth),
        deadline=(num(dl[0], d.deadline[0]), num(dl[1], d.deadline[1])),
        lifespan=(num(ls[0], d.lifespan[0]), num(ls[1], d.lifespan[1])),
        liveliness=enum(Liveliness, lv[0], d.liveliness),
        lease=(num(lv[1], d.lease[0]), num(lv[2], d.lease[1])),
    )


# --------------------------------------------------------------------------------------------
# Liveliness tokens (design.md, "Graph Cache")


class TokenError(ValueError):
    """A key that is not an ``@ros2_lv`` liveliness token."""


class EntityKind(StrEnum):
    """The ``<entity_kind>`` of a token (design.md, "Graph Cache")."""

    NODE = "NN"
    PUBLISHER = "MP"
    SUBSCRIPTION = "MS"
    SERVICE = "SS"
    CLIENT = "SC"


def mangle(name: str) -> str:
    """design.md's mangling: each ``/`` becomes ``%``; an empty name (or unset enclave /
    root namespace) becomes ``%``: ``/`` -> ``%``, ``/r1`` -> ``%r1``, ``/r1/cmd_vel`` ->
    ``%r1%cmd_vel``."""
    return name.replace("/", "%") or "%"


def demangle(name: str) -> str:
    """The inverse of :func:`mangle` (``%`` -> ``/``)."""
    return name.replace("%", "/")


def _segment(what: str, value: str) -> str:
    if not value or "/" in value or any(c in value for c in "*$?#"):
        raise ValueError(f"{what} {value!r} cannot be a key chunk")
    return value


def node_token(*, domain_id: int, zid: str, node_id: int | str, name: str,
               namespace: str = "/", enclave: str = "/") -> str:
    """A node's token (design.md, "Graph Cache")::

        @ros2_lv/<domain_id>/<session_id>/<node_id>/<node_id>/NN/<mangled_enclave>/
        <mangled_namespace>/<node_name>

    e.g. ``@ros2_lv/0/aac3...7f21/0/0/NN/%/%/listener``. ``zid`` is the Zenoh session id as
    ``str(session.zid())``."""
    return "/".join((ADMIN_SPACE, str(int(domain_id)), _segment("zid", zid),
                     _segment("node id", str(node_id)), str(node_id), EntityKind.NODE.value,
                     mangle(enclave), mangle(namespace), _segment("node name", mangle(name))))


def entity_token(*, kind: EntityKind, domain_id: int, zid: str, node_id: int | str,
                 entity_id: int | str, node_name: str, topic: str, dds_type: str,
                 type_hash: str, qos: str | Qos, namespace: str = "/",
                 enclave: str = "/") -> str:
    """A publisher / subscription / service / client token (design.md, "Graph Cache")::

        @ros2_lv/<domain_id>/<session_id>/<node_id>/<entity_id>/<entity_kind>/
        <mangled_enclave>/<mangled_namespace>/<node_name>/<mangled_qualified_name>/
        <type_name>/<type_hash>/<qos>

    e.g. ``@ros2_lv/2/8b20...5d/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/
    RIHS01_df66...1a18/::,7:,:,:,,``."""
    if kind == EntityKind.NODE:
        raise ValueError("a node's token: use node_token()")
    _check_topic(topic)
    return "/".join((ADMIN_SPACE, str(int(domain_id)), _segment("zid", zid),
                     _segment("node id", str(node_id)), _segment("entity id", str(entity_id)),
                     EntityKind(kind).value, mangle(enclave), mangle(namespace),
                     _segment("node name", mangle(node_name)), mangle(topic),
                     _segment("type name", dds_type), _segment("type hash", type_hash),
                     str(qos)))


def liveliness_subscription_key(domain_id: int) -> str:
    """What rmw_zenoh subscribes to for its graph cache: every token of one domain."""
    return f"{ADMIN_SPACE}/{int(domain_id)}/**"


@dataclass(frozen=True, slots=True)
class Token:
    """A parsed liveliness token. Names are demangled (``namespace`` ``/r1``, ``topic``
    ``/r1/cmd_vel``, ``enclave`` ``/``); ``topic``, ``type_name`` (DDS), ``type_hash`` and
    ``qos`` are ``None`` for a node. ``extra`` keeps chunks past the 13th, which rmw_zenoh
    ignores and other implementations may add."""

    key: str
    domain_id: int
    zid: str
    node_id: str
    entity_id: str
    kind: EntityKind
    enclave: str
    namespace: str
    node_name: str
    topic: str | None = None
    type_name: str | None = None
    type_hash: str | None = None
    qos: Qos | None = None
    extra: tuple[str, ...] = field(default=())

    @property
    def ros_type(self) -> str | None:
        """``type_name`` as a ROS type (``geometry_msgs/msg/Twist``)."""
        return None if self.type_name is None else ros_type_name(self.type_name)

    @property
    def node_fqn(self) -> str:
        """The node's fully qualified name (``/r1/teleop``)."""
        ns = self.namespace.rstrip("/")
        return f"{ns}/{self.node_name}"

    @property
    def entity(self) -> tuple[str, str, str]:
        """(zid, node id, entity id): one entity, unique while its session lives."""
        return (self.zid, self.node_id, self.entity_id)


def parse_token(key: str) -> Token:
    """A liveliness token from rmw_zenoh, pyzeros or another implementation (design.md,
    "Graph Cache"). The rules are rmw_zenoh's ``Entity::make``: ``@ros2_lv`` first, no empty
    chunk, a known kind, 9 chunks for a node and 13 for the rest; more chunks are kept in
    ``extra``. Raises :class:`TokenError`."""
    parts = str(key).split("/")
    if len(parts) < 9 or parts[0] != ADMIN_SPACE:
        raise TokenError(f"not a liveliness token: {key!r}")
    if any(not p for p in parts):
        raise TokenError(f"liveliness token with an empty chunk: {key!r}")
    try:
        kind = EntityKind(parts[5])
    except ValueError:
        raise TokenError(f"unknown entity kind {parts[5]!r} in {key!r}") from None
    if not parts[1].isdigit():
        raise TokenError(f"domain id {parts[1]!r} in {key!r}")
    common = dict(key=str(key), domain_id=int(parts[1]), zid=parts[2], node_id=parts[3],
                  entity_id=parts[4], kind=kind, enclave=demangle(parts[6]),
                  namespace=demangle(parts[7]), node_name=demangle(parts[8]))
    if kind == EntityKind.NODE:
        return Token(**common, extra=tuple(parts[9:]))  # type: ignore[arg-type]
    if len(parts) < 13:
        raise TokenError(f"{kind.name.lower()} token without topic/type/hash/qos: {key!r}")
    try:
        qos = parse_qos(parts[12])
    except ValueError as e:
        raise TokenError(f"bad QoS in {key!r}: {e}") from None
    return Token(**common, topic=demangle(parts[9]), type_name=parts[10],  # type: ignore[arg-type]
                 type_hash=parts[11], qos=qos, extra=tuple(parts[13:]))


# --------------------------------------------------------------------------------------------
# GIDs (rmw_zenoh liveliness_utils.cpp: XXH3-128 of the token, low64 then high64)


def entity_gid(token: str) -> bytes:
    """An entity's 16-byte GID as rmw_zenoh makes it: XXH3-128 (seed 0, default secret) of the
    exact liveliness token string (UTF-8), ``low64`` then ``high64``, each little-endian.
    Unique per entity since the token holds the session id and entity id."""
    h = _xxh3_128(token.encode("utf-8"))
    return (h & _M64).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")


# A plain transcription of the XXH3 128-bit algorithm (xxHash's specification; seed 0 and the
# default secret only): slow, but tokens are short and a GID is made once per entity.
_M64: Final = (1 << 64) - 1
_P32_1, _P32_2, _P32_3 = 0x9E3779B1, 0x85EBCA77, 0xC2B2AE3D
_P64_1, _P64_2, _P64_3 = 0x9E3779B185EBCA87, 0xC2B2AE3D27D4EB4F, 0x165667B19E3779F9
_P64_4, _P64_5 = 0x85EBCA77C2B2AE63, 0x27D4EB2F165667C5
_PMX1, _PMX2 = 0x165667919E3779F9, 0x9FB21C651E98DF25
_SECRET: Final = bytes.fromhex(
    "b8fe6c3923a44bbe7c01812cf721ad1cded46de9839097db7240a4a4b7b3671f"
    "cb79e64eccc0e578825ad07dccff7221b8084674f743248ee03590e6813a264c"
    "3c2852bb91c300cb88d0658b1b532ea371644897a20df94e3819ef46a9deacd8"
    "a8fa763fe39c343ff9dcbbc7c70b4f1d8a51e04bcdb45931c89f7ec9d9787364"
    "eac5ac8334d3ebc3c581a0fffa1363eb170ddd51b7f0da49d316552629d4689e"
    "2b16be587d47a1fc8ff8b8d17ad031ce45cb3a8f95160428afd7fbcabb4b407e")


def _r64(b: bytes, i: int) -> int:
    return int.from_bytes(b[i:i + 8], "little")


def _r32(b: bytes, i: int) -> int:
    return int.from_bytes(b[i:i + 4], "little")


def _mul128(a: int, b: int) -> tuple[int, int]:
    p = a * b
    return p & _M64, p >> 64


def _fold64(a: int, b: int) -> int:
    lo, hi = _mul128(a, b)
    return lo ^ hi


def _avalanche(h: int) -> int:
    h ^= h >> 37
    h = (h * _PMX1) & _M64
    return h ^ (h >> 32)


def _xxh64_avalanche(h: int) -> int:
    h ^= h >> 33
    h = (h * _P64_2) & _M64
    h ^= h >> 29
    h = (h * _P64_3) & _M64
    return h ^ (h >> 32)


def _mix16(b: bytes, i: int, s: int) -> int:
    return _fold64(_r64(b, i) ^ _r64(_SECRET, s), _r64(b, i + 8) ^ _r64(_SECRET, s + 8))


def _mix32(acc: tuple[int, int], b: bytes, i1: int, i2: int, s: int) -> tuple[int, int]:
    lo = (acc[0] + _mix16(b, i1, s)) & _M64
    lo ^= (_r64(b, i2) + _r64(b, i2 + 8)) & _M64
    hi = (acc[1] + _mix16(b, i2, s + 16)) & _M64
    hi ^= (_r64(b, i1) + _r64(b, i1 + 8)) & _M64
    return lo, hi


def _swap64(x: int) -> int:
    return int.from_bytes(x.to_bytes(8, "little"), "big")


def _finish(lo: int, hi: int, n: int) -> int:
    low = (lo + hi) & _M64
    high = (lo * _P64_1 + hi * _P64_4 + ((n * _P64_2) & _M64)) & _M64
    return (((-_avalanche(high)) & _M64) << 64) | _avalanche(low)


def _xxh3_128(b: bytes) -> int:
    n = len(b)
    if n == 0:
        return (_xxh64_avalanche(_r64(_SECRET, 80) ^ _r64(_SECRET, 88)) << 64) | \
            _xxh64_avalanche(_r64(_SECRET, 64) ^ _r64(_SECRET, 72))
    if n <= 3:
        c1, c2, c3 = b[0], b[n >> 1], b[n - 1]
        lo = ((c1 << 16) | (c2 << 24) | c3 | (n << 8)) & 0xFFFFFFFF
        hi = int.from_bytes(lo.to_bytes(4, "little"), "big")  # rotl32(bswap32(lo), 13)
        hi = ((hi << 13) | (hi >> 19)) & 0xFFFFFFFF
        flo = (_r32(_SECRET, 0) ^ _r32(_SECRET, 4)) & 0xFFFFFFFF
        fhi = (_r32(_SECRET, 8) ^ _r32(_SECRET, 12)) & 0xFFFFFFFF
        return (_xxh64_avalanche(hi ^ fhi) << 64) | _xxh64_avalanche(lo ^ flo)
    if n <= 8:
        x = _r32(b, 0) + (_r32(b, n - 4) << 32)
        keyed = x ^ (_r64(_SECRET, 16) ^ _r64(_SECRET, 24))
        lo, hi = _mul128(keyed, (_P64_1 + (n << 2)) & _M64)
        hi = (hi + (lo << 1)) & _M64
        lo ^= hi >> 3
        lo ^= lo >> 35
        lo = (lo * _PMX2) & _M64
        lo ^= lo >> 28
        return (_avalanche(hi) << 64) | lo
    if n <= 16:
        flipl = _r64(_SECRET, 32) ^ _r64(_SECRET, 40)
        fliph = _r64(_SECRET, 48) ^ _r64(_SECRET, 56)
        in_lo, in_hi = _r64(b, 0), _r64(b, n - 8)
        lo, hi = _mul128(in_lo ^ in_hi ^ flipl, _P64_1)
        lo = (lo + ((n - 1) << 54)) & _M64
        in_hi ^= fliph
        hi = (hi + in_hi + (in_hi & 0xFFFFFFFF) * (_P32_2 - 1)) & _M64
        lo ^= _swap64(hi)
        h_lo, h_hi = _mul128(lo, _P64_2)
        h_hi = (h_hi + hi * _P64_2) & _M64
        return (_avalanche(h_hi) << 64) | _avalanche(h_lo)
    if n <= 128:
        acc = ((n * _P64_1) & _M64, 0)
        if n > 32:
            if n > 64:
                if n > 96:
                    acc = _mix32(acc, b, 48, n - 64, 96)
                acc = _mix32(acc, b, 32, n - 48, 64)
            acc = _mix32(acc, b, 16, n - 32, 32)
        acc = _mix32(acc, b, 0, n - 16, 0)
        return _finish(acc[0], acc[1], n)
    if n <= 240:
        acc = ((n * _P64_1) & _M64, 0)
        for i in range(4):
            acc = _mix32(acc, b, 32 * i, 32 * i + 16, 32 * i)
        acc = (_avalanche(acc[0]), _avalanche(acc[1]))
        for i in range(4, n // 32):
            acc = _mix32(acc, b, 32 * i, 32 * i + 16, 3 + 32 * (i - 4))
        acc = _mix32(acc, b, n - 16, n - 32, 136 - 17 - 16)
        return _finish(acc[0], acc[1], n)
    return _xxh3_128_long(b)


def _xxh3_128_long(b: bytes) -> int:
    n = len(b)
    acc = [_P32_3, _P64_1, _P64_2, _P64_3, _P64_4, _P32_2, _P64_5, _P32_1]
    stripes_per_block = (len(_SECRET) - 64) // 8
    block = 64 * stripes_per_block

    def stripe(at: int, s: int) -> None:
        for lane in range(8):
            v = _r64(b, at + 8 * lane)
            k = v ^ _r64(_SECRET, s + 8 * lane)
            acc[lane ^ 1] = (acc[lane ^ 1] + v) & _M64
            acc[lane] = (acc[lane] + (k & 0xFFFFFFFF) * (k >> 32)) & _M64

    def scramble() -> None:
        for lane in range(8):
            a = acc[lane]
            a ^= a >> 47
            a ^= _r64(_SECRET, len(_SECRET) - 64 + 8 * lane)
            acc[lane] = (a * _P32_1) & _M64

    blocks = (n - 1) // block
    for blk in range(blocks):
        for s in range(stripes_per_block):
            stripe(blk * block + 64 * s, 8 * s)
        scramble()
    last = ((n - 1) - block * blocks) // 64
    for s in range(last):
        stripe(blocks * block + 64 * s, 8 * s)
    stripe(n - 64, len(_SECRET) - 64 - 7)

    def merge(s: int, start: int) -> int:
        r = start
        for i in range(4):
            r = (r + _fold64(acc[2 * i] ^ _r64(_SECRET, s + 16 * i),
                             acc[2 * i + 1] ^ _r64(_SECRET, s + 16 * i + 8))) & _M64
        return _avalanche(r)

    lo = merge(11, (n * _P64_1) & _M64)
    hi = merge(len(_SECRET) - 64 - 11, (~(n * _P64_2)) & _M64)
    return (hi << 64) | lo


# --------------------------------------------------------------------------------------------
# One node of ours on the graph


@dataclass
class Ros2Endpoint:
    """One publisher or subscription of a :class:`Ros2Node`: its data key, token and GID;
    a publisher also counts its sequence numbers."""

    kind: EntityKind
    topic: str
    key: str
    token: str
    gid: bytes
    layout: AttachmentLayout = AttachmentLayout.POSITIONAL
    sequence_number: int = 0

    def attachment(self, now_ns: int | None = None) -> bytes:
        """The attachment for this publisher's next message (sequence numbers from 1, as
        rmw_zenoh's publishers count), stamped ``now_ns`` (default: the wall clock)."""
        if self.kind != EntityKind.PUBLISHER:
            raise ValueError("only a publisher attaches")
        self.sequence_number += 1
        ts = time.time_ns() if now_ns is None else now_ns
        return encode_attachment(Attachment(self.sequence_number, ts, self.gid), self.layout)


@dataclass
class Ros2Node:
    """One ROS node of ours on a Zenoh session: its token and its endpoints' keys, tokens and
    GIDs. Entity ids count up from ``node_id + 1`` (rmw_zenoh counts entities per context;
    ids only need be unique per session). ``zid`` is ``str(session.zid())``."""

    domain_id: int
    zid: str
    name: str
    namespace: str = "/"
    distro: Distro = "kilted"
    release: str | None = None
    enclave: str = "/"
    node_id: int = 0
    _next_id: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.namespace != "/":
            _check_topic(self.namespace)
        self._next_id = self.node_id + 1
        type_hash(self.distro, "RIHS01_" + "0" * 64)  # checks the distro
        attachment_layout(self.distro, self.release)

    @property
    def token(self) -> str:
        """This node's ``NN`` token."""
        return node_token(domain_id=self.domain_id, zid=self.zid, node_id=self.node_id,
                          name=self.name, namespace=self.namespace, enclave=self.enclave)

    def _endpoint(self, kind: EntityKind, topic: str, ros_type: str, rihs01: str | None,
                  qos: str | Qos) -> Ros2Endpoint:
        dds = dds_type_name(ros_type)
        th = type_hash(self.distro, rihs01)
        entity_id = self._next_id
        self._next_id += 1
        token = entity_token(kind=kind, domain_id=self.domain_id, zid=self.zid,
                             node_id=self.node_id, entity_id=entity_id, node_name=self.name,
                             topic=topic, dds_type=dds, type_hash=th, qos=qos,
                             namespace=self.namespace, enclave=self.enclave)
        return Ros2Endpoint(kind=kind, topic=topic, key=data_key(self.domain_id, topic, dds, th),
                            token=token, gid=entity_gid(token),
                            layout=attachment_layout(self.distro, self.release))

    def publisher(self, topic: str, ros_type: str, rihs01: str | None = None,
                  qos: str | Qos | None = None) -> Ros2Endpoint:
        """A publisher on ``topic`` (fully qualified) of ``ros_type`` (``pkg/msg/Type``);
        ``rihs01`` is needed except on Humble; ``qos`` defaults to reliable, volatile,
        keep-last 10."""
        return self._endpoint(EntityKind.PUBLISHER, topic, ros_type, rihs01,
                              qos_string() if qos is None else qos)

    def subscription(self, topic: str, ros_type: str, rihs01: str | None = None,
                     qos: str | Qos | None = None) -> Ros2Endpoint:
        """A subscription (its ``key`` is the exact data key; use :func:`subscription_key`
        to hear any type hash)."""
        return self._endpoint(EntityKind.SUBSCRIPTION, topic, ros_type, rihs01,
                              qos_string() if qos is None else qos)
