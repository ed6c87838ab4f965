"""The rmw_zenoh dialect (covcon.server.ros2._rmw_zenoh): golden strings from ros2/rmw_zenoh
docs/design.md, the attachment layouts, GIDs, tokens and QoS strings; and, marked slow, the
wire against pyzeros (a pure-Python rmw_zenoh) on loopback, both ways."""

from __future__ import annotations

import asyncio
import json
import os
import struct
import threading
import time

import pytest
import zenoh

from covcon.server.bridge import session_config
from covcon.server.ros2._rmw_zenoh import (
    HUMBLE_TYPE_HASH,
    Attachment,
    AttachmentError,
    AttachmentLayout,
    Durability,
    EntityKind,
    History,
    Qos,
    Reliability,
    Ros2Node,
    TokenError,
    _xxh3_128,
    attachment_layout,
    data_key,
    dds_type_name,
    decode_attachment,
    demangle,
    encode_attachment,
    entity_gid,
    entity_token,
    liveliness_subscription_key,
    mangle,
    node_token,
    parse_qos,
    parse_token,
    qos_string,
    ros_type_name,
    subscription_key,
    type_hash,
)

from ._ros2_ref import ROS_SHARE, missing
from .conftest import free_port, wait_for

# design.md's examples (section "Topic and Service name mapping to Zenoh key expressions" and
# "Graph Cache"), copied as they are.
STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
DOC_KEY_CHATTER = f"0/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DOC_KEY_ROBOT1 = f"0/robot1/chatter/std_msgs::msg::dds_::String_/{STRING_HASH}"
DOC_KEY_SERVICE = f"2/add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/{ADD_HASH}"
DOC_NODE = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DOC_SUB = ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
           f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,")
DOC_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
           f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,")
DOC_SRV = ("@ros2_lv/2/f9980ee0495eaafb3e38f0d19e2eae12/0/10/SS/%/%/add_two_ints_server/"
           "%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/"
           f"{ADD_HASH}/::,10:,:,:,,")
DOC_CLI = ("@ros2_lv/2/e1dc8d1b45ae8717fce78689cc655685/0/10/SC/%/%/add_two_ints_client/"
           "%add_two_ints/example_interfaces::srv::dds_::AddTwoInts_/"
           f"{ADD_HASH}/::,10:,:,:,,")

# Seen from pyzeros 0.1.0 on loopback (test_interop_pyzeros_publishes): its publisher token
# and the 33-byte attachment of its second message, whose GID is XXH3-128 of that token.
PYZEROS_TOKEN = ("@ros2_lv/0/69a56e2779924b9864cea885c93dd16a/0/1/MP/%/%r1/teleop/%r1%cmd_vel/"
                 "geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d26"
                 "5a9a6c46bd2e609fcddde6fb8d2a/::,10:,:,:,,")
PYZEROS_ATTACHMENT = bytes.fromhex(
    "01000000000000004669696f2409f418105efa7d2046d11ea5400fec981cf7beb3")

TWIST = "geometry_msgs/msg/Twist"
TWIST_DDS = "geometry_msgs::msg::dds_::Twist_"


def wheel_hash(ros_type: str) -> str:
    """The RIHS01 hash the installed Kilted message wheel ships for ``ros_type``."""
    pkg, _, name = ros_type.split("/")
    path = ROS_SHARE / pkg / "msg" / f"{name}.json"
    if not path.exists():
        missing("the ROS 2 message wheels", f"no {path}")
    hashes = json.loads(path.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == ros_type)


# ---------------------------------------------------------------------------------- keys


def test_keys_match_design_md():
    assert data_key(0, "/chatter", dds_type_name("std_msgs/msg/String"),
                    STRING_HASH) == DOC_KEY_CHATTER
    assert data_key(0, "/robot1/chatter", "std_msgs::msg::dds_::String_",
                    STRING_HASH) == DOC_KEY_ROBOT1
    assert data_key(2, "/add_two_ints", dds_type_name("example_interfaces/srv/AddTwoInts"),
                    ADD_HASH) == DOC_KEY_SERVICE
    assert data_key(0, "/cf1/pose", "geometry_msgs::msg::dds_::PoseStamped_", "X") == \
        "0/cf1/pose/geometry_msgs::msg::dds_::PoseStamped_/X"
    assert subscription_key(0, "/robot1/chatter", "std_msgs::msg::dds_::String_") == \
        "0/robot1/chatter/std_msgs::msg::dds_::String_/*"
    assert zenoh.KeyExpr(subscription_key(0, "/robot1/chatter",
                                          "std_msgs::msg::dds_::String_")).intersects(
        zenoh.KeyExpr(DOC_KEY_ROBOT1))


@pytest.mark.parametrize("topic", ["chatter", "/", "/a//b", "/a/", "/a/*", "/a%b", ""])
def test_keys_want_fully_qualified_names(topic):
    with pytest.raises(ValueError):
        data_key(0, topic, "std_msgs::msg::dds_::String_", STRING_HASH)


def test_type_names_and_hash_per_distro():
    assert dds_type_name(TWIST) == TWIST_DDS
    assert ros_type_name(TWIST_DDS) == TWIST
    assert ros_type_name("weird") == "weird"
    with pytest.raises(ValueError):
        dds_type_name("Twist")
    assert type_hash("humble", STRING_HASH) == HUMBLE_TYPE_HASH == "TypeHashNotSupported"
    assert type_hash("humble") == HUMBLE_TYPE_HASH
    for distro in ("jazzy", "kilted", "rolling"):
        assert type_hash(distro, STRING_HASH) == STRING_HASH
        with pytest.raises(ValueError):
            type_hash(distro)
        with pytest.raises(ValueError):
            type_hash(distro, "RIHS01_abc")
    with pytest.raises(ValueError):
        type_hash("iron", STRING_HASH)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- attachment


def test_attachment_positional_golden_and_offsets():
    att = decode_attachment(PYZEROS_ATTACHMENT)
    assert att.sequence_number == 1
    assert att.source_timestamp == struct.unpack("<q", PYZEROS_ATTACHMENT[8:16])[0]
    assert att.source_gid == PYZEROS_ATTACHMENT[17:]
    assert encode_attachment(att) == PYZEROS_ATTACHMENT
    assert att.source_gid == entity_gid(PYZEROS_TOKEN)

    gid = bytes(range(16))
    raw = encode_attachment(Attachment(7, 1_700_000_000_123_456_789, gid))
    assert len(raw) == 33
    assert raw[0:8] == (7).to_bytes(8, "little")
    assert raw[8:16] == (1_700_000_000_123_456_789).to_bytes(8, "little")
    assert raw[16] == 16 and raw[17:] == gid


def test_attachment_keyed_golden_and_round_trip():
    gid = bytes(range(100, 116))
    att = Attachment(-3, 42, gid)
    raw = encode_attachment(att, AttachmentLayout.KEYED)
    assert raw == (b"\x0fsequence_number" + struct.pack("<q", -3)
                   + b"\x10source_timestamp" + struct.pack("<q", 42)
                   + b"\x0asource_gid" + b"\x10" + gid)
    assert len(raw) == 77
    assert decode_attachment(raw) == att
    assert decode_attachment(bytearray(encode_attachment(att))) == att
    assert decode_attachment(memoryview(raw)) == att


@pytest.mark.parametrize("bad", [
    b"",
    b"\x00" * 32,
    b"\x00" * 34,
    b"\x00" * 16 + b"\x0f" + b"\x00" * 16,  # GID length 15
    b"\x0fsequence_numbeX" + b"\x00" * 61,
    b"\x0fsequence_number" + b"\x00" * 8 + b"\x10source_timestamX" + b"\x00" * 36,
    b"\x0fsequence_number" + b"\x00" * 8 + b"\x10source_timestamp" + b"\x00" * 8
    + b"\x0asource_gid" + b"\x0f" + b"\x00" * 16,
    b"\x00" * 77,
])
def test_bad_attachments_are_rejected(bad):
    with pytest.raises(AttachmentError):
        decode_attachment(bad)
    assert issubclass(AttachmentError, ValueError)


def test_attachment_fields_are_checked():
    with pytest.raises(AttachmentError):
        Attachment(0, 0, b"\x00" * 15)
    with pytest.raises(AttachmentError):
        Attachment(2**63, 0, b"\x00" * 16)
    with pytest.raises(AttachmentError):
        Attachment(0, 1.5, b"\x00" * 16)  # type: ignore[arg-type]


def test_attachment_layout_per_distro_and_release():
    for distro in ("humble", "jazzy", "kilted", "rolling"):
        assert attachment_layout(distro) == AttachmentLayout.POSITIONAL
    keyed, positional = AttachmentLayout.KEYED, AttachmentLayout.POSITIONAL
    assert attachment_layout("humble", "0.1.1") == keyed
    assert attachment_layout("humble", "0.1.2") == positional
    assert attachment_layout("jazzy", "0.2.3") == keyed
    assert attachment_layout("jazzy", "0.2.4-1") == positional
    assert attachment_layout("jazzy", "0.2.11") == positional
    assert attachment_layout("rolling", "0.5.0") == keyed
    assert attachment_layout("rolling", "0.6.0") == positional
    assert attachment_layout("kilted", "0.6.4") == positional
    with pytest.raises(ValueError):
        attachment_layout("iron")  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        attachment_layout("jazzy", "new")


# ---------------------------------------------------------------------------------- GIDs


def test_xxh3_128_known_answers():
    # xxHash's XXH3_128bits of "" and "abc" (seed 0).
    assert _xxh3_128(b"") == 0x99AA06D3014798D86001C324468D497F
    assert _xxh3_128(b"abc") == 0x06B05AB6733A618578AF5F94892F3950


def test_xxh3_128_matches_xxhash_all_length_classes():
    xxhash = pytest.importorskip("xxhash")  # pyzeros's dependency: the tests' reference
    rng = __import__("random").Random(3)
    for n in [*range(0, 260), 300, 1023, 1024, 1025, 2000, 4100]:
        data = bytes(rng.getrandbits(8) for _ in range(n))
        assert _xxh3_128(data) == xxhash.xxh3_128(data).intdigest(), n


def test_gids_are_per_entity():
    node = Ros2Node(domain_id=0, zid="1234abcd", name="covcon", namespace="/console")
    a = node.publisher("/cf1/cmd", TWIST, wheel_hash(TWIST))
    b = node.publisher("/cf1/cmd", TWIST, wheel_hash(TWIST))
    assert len(a.gid) == 16 and a.gid != b.gid
    assert a.gid == entity_gid(a.token)


# -------------------------------------------------------------------------------- tokens


def test_tokens_match_design_md():
    assert node_token(domain_id=2, zid="aac3178e146ba6f1fc6e6a4085e77f21", node_id=0,
                      name="listener") == DOC_NODE
    common = dict(domain_id=2, node_id=0, entity_id=10, dds_type="std_msgs::msg::dds_::String_",
                  type_hash=STRING_HASH, topic="/chatter")
    assert entity_token(kind=EntityKind.SUBSCRIPTION, zid="aac3178e146ba6f1fc6e6a4085e77f21",
                        node_name="listener", qos=qos_string(depth=10), **common) == DOC_SUB
    assert entity_token(kind=EntityKind.PUBLISHER, zid="8b20917502ee955ac4476e0266340d5c",
                        node_name="talker", qos=qos_string(depth=7), **common) == DOC_PUB
    svc = dict(common, topic="/add_two_ints", type_hash=ADD_HASH,
               dds_type=dds_type_name("example_interfaces/srv/AddTwoInts"))
    assert entity_token(kind=EntityKind.SERVICE, zid="f9980ee0495eaafb3e38f0d19e2eae12",
                        node_name="add_two_ints_server", qos="::,10:,:,:,,", **svc) == DOC_SRV
    assert entity_token(kind=EntityKind.CLIENT, zid="e1dc8d1b45ae8717fce78689cc655685",
                        node_name="add_two_ints_client", qos="::,10:,:,:,,", **svc) == DOC_CLI
    with pytest.raises(ValueError):
        entity_token(kind=EntityKind.NODE, zid="z", node_name="n", qos="", **common)


def test_parse_design_md_tokens():
    node = parse_token(DOC_NODE)
    assert (node.kind, node.domain_id, node.zid, node.node_id, node.entity_id) == \
        (EntityKind.NODE, 2, "aac3178e146ba6f1fc6e6a4085e77f21", "0", "0")
    assert (node.enclave, node.namespace, node.node_name, node.node_fqn) == \
        ("/", "/", "listener", "/listener")
    assert node.topic is None and node.qos is None
    sub = parse_token(DOC_SUB)
    assert sub.kind == EntityKind.SUBSCRIPTION and sub.topic == "/chatter"
    assert sub.type_name == "std_msgs::msg::dds_::String_" and sub.ros_type == "std_msgs/msg/String"
    assert sub.type_hash == STRING_HASH and sub.entity_id == "10"
    assert sub.qos == Qos(depth=10)
    assert parse_token(DOC_PUB).qos == Qos(depth=7)
    assert parse_token(DOC_SRV).kind == EntityKind.SERVICE
    assert parse_token(DOC_CLI).kind == EntityKind.CLIENT
    pz = parse_token(PYZEROS_TOKEN)
    assert (pz.namespace, pz.node_name, pz.topic, pz.node_fqn) == \
        ("/r1", "teleop", "/r1/cmd_vel", "/r1/teleop")
    extra = parse_token(DOC_NODE + "/more/chunks")
    assert extra.extra == ("more", "chunks") and extra.node_name == "listener"


@pytest.mark.parametrize("bad", [
    "", "@ros2_lv/0/z/0/0/NN/%/%", "@ros2_lv2/0/z/0/0/NN/%/%/n", "@ros2_lv/0/z/0/0/XX/%/%/n",
    "@ros2_lv/x/z/0/0/NN/%/%/n", "@ros2_lv/0/z/0/0/NN/%//n", "0/chatter/T/H",
    "@ros2_lv/0/z/0/1/MP/%/%/n/%t/T", "@ros2_lv/0/z/0/1/MP/%/%/n/%t/T/H/a:b",
    "@ros2_lv/0/z/0/1/MP/%/%/n/%t/T/H/9::,:,:,:,,",
])
def test_bad_tokens_are_rejected(bad):
    with pytest.raises(TokenError):
        parse_token(bad)


def test_mangling():
    assert mangle("/") == "%" and mangle("") == "%"
    assert mangle("/r1") == "%r1" and mangle("/r1/cmd_vel") == "%r1%cmd_vel"
    assert demangle("%r1%cmd_vel") == "/r1/cmd_vel" and demangle("%") == "/"
    assert liveliness_subscription_key(3) == "@ros2_lv/3/**"


# ----------------------------------------------------------------------------------- QoS


def test_qos_strings():
    assert qos_string() == "::,10:,:,:,,"
    assert qos_string(depth=7) == "::,7:,:,:,,"
    assert qos_string(depth=None) == "::,:,:,:,,"  # rmw_zenoh's default depth 42
    assert qos_string(depth=42) == "::,:,:,:,,"
    assert qos_string(reliable=False, depth=5) == "2::,5:,:,:,,"
    assert qos_string(transient_local=True, depth=1) == ":1:,1:,:,:,,"
    assert qos_string(reliable=False, transient_local=True, depth=5) == "2:1:,5:,:,:,,"
    assert qos_string(keep_all=True) == "::2,10:,:,:,,"
    with pytest.raises(ValueError):
        qos_string(depth=-1)


def test_qos_parse_round_trip():
    for text in ["::,10:,:,:,,", "2:1:,5:,:,:,,", "::2,:,:,:,,", "::,:1,500:,:3,2,0"]:
        assert str(parse_qos(text)) == text
    q = parse_qos("2:1:,5:,:,:,,")
    assert (q.reliability, q.durability, q.history, q.depth) == \
        (Reliability.BEST_EFFORT, Durability.TRANSIENT_LOCAL, History.KEEP_LAST, 5)
    assert parse_qos("1:2:1,10") == Qos(depth=10)  # older, shorter tokens
    for bad in ["a::,:,:,:,,", "::,x:,:,:,,", "9::,:,:,:,,", "::,:,:,:,,:", "::,,:,:,:,,"]:
        with pytest.raises(ValueError):
            parse_qos(bad)


def test_node_helper():
    node = Ros2Node(domain_id=0, zid="abc123", name="covcon", namespace="/console",
                    distro="humble")
    assert node.token == "@ros2_lv/0/abc123/0/0/NN/%/%console/covcon"
    pub = node.publisher("/cf1/cmd_vel", TWIST)
    sub = node.subscription("/cf1/pose", "geometry_msgs/msg/PoseStamped",
                            qos=qos_string(reliable=False, depth=1))
    assert pub.key == f"0/cf1/cmd_vel/{TWIST_DDS}/TypeHashNotSupported"
    assert pub.token == ("@ros2_lv/0/abc123/0/1/MP/%/%console/covcon/%cf1%cmd_vel/"
                         f"{TWIST_DDS}/TypeHashNotSupported/::,10:,:,:,,")
    assert parse_token(sub.token).entity_id == "2"
    assert parse_token(sub.token).qos == Qos(reliability=Reliability.BEST_EFFORT, depth=1)
    a1, a2 = decode_attachment(pub.attachment(5)), decode_attachment(pub.attachment())
    assert (a1.sequence_number, a1.source_timestamp, a2.sequence_number) == (1, 5, 2)
    assert a1.source_gid == pub.gid
    with pytest.raises(ValueError):
        sub.attachment()
    old = Ros2Node(domain_id=0, zid="abc", name="n", distro="jazzy", release="0.2.3")
    assert len(old.publisher("/t", TWIST, wheel_hash(TWIST)).attachment()) == 77
    with pytest.raises(ValueError):
        Ros2Node(domain_id=0, zid="abc", name="n", distro="jazzy").publisher("/t", TWIST)


# -------------------------------------------------------------------- interop: pyzeros


def _pyzeros():
    """pyzeros and its message classes, or a skip naming it (a failure under CI=true)."""
    try:
        import pyzeros
        from ros2_pyterfaces.cyclone.all_msgs import Twist
    except ImportError as e:
        if os.environ.get("CI") == "true":
            pytest.fail(f"pyzeros (covcon[ros2-test]) must be installed under CI: {e}")
        pytest.skip(f"pyzeros is not installed (pip install -e .[ros2-test]): {e}")
    return pyzeros, Twist


@pytest.fixture
def sessions():
    """Two peer sessions on loopback, multicast off: ours listens, pyzeros's connects."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ours = zenoh.open(session_config(listen=[endpoint]))
    theirs = zenoh.open(session_config(connect=[endpoint]))
    try:
        yield ours, theirs
    finally:
        theirs.close()
        ours.close()


def _cdr_twist(x: float, yaw_rate: float) -> bytes:
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    v3 = ts.types["geometry_msgs/msg/Vector3"]
    msg = ts.types[TWIST](linear=v3(x=x, y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=yaw_rate))
    return bytes(ts.serialize_cdr(msg, TWIST))


def _read_twist(payload: bytes) -> tuple[float, float]:
    from rosbags.typesys import Stores, get_typestore
    msg = get_typestore(Stores.ROS2_JAZZY).deserialize_cdr(payload, TWIST)
    return msg.linear.x, msg.angular.z


@pytest.mark.slow
def test_interop_pyzeros_publishes(sessions):
    pyzeros, Twist = _pyzeros()
    ours, theirs = sessions
    rihs = wheel_hash(TWIST)
    assert Twist.hash_rihs01() == rihs
    lock = threading.Lock()
    samples: list[tuple[str, bytes, bytes | None]] = []
    tokens: list[tuple[zenoh.SampleKind, str]] = []

    def on_data(s: zenoh.Sample) -> None:
        with lock:
            samples.append((str(s.key_expr), s.payload.to_bytes(),
                            None if s.attachment is None else s.attachment.to_bytes()))

    def on_token(s: zenoh.Sample) -> None:
        with lock:
            tokens.append((s.kind, str(s.key_expr)))

    data_sub = ours.declare_subscriber(subscription_key(0, "/r1/cmd_vel", TWIST_DDS), on_data)
    live_sub = ours.liveliness().declare_subscriber(liveliness_subscription_key(0), on_token,
                                                    history=True)
    t0 = time.time_ns()

    async def robot() -> str:
        with pyzeros.auto_context(node="teleop", namespace="/r1", zenoh_session=theirs) as node:
            pub = node.create_publisher(Twist, "/r1/cmd_vel")
            token = pub.token_keyexpr
            i = 0
            # an upper bound: a first publish compiles pyzeros's serialiser (cold: seconds)
            deadline = time.monotonic() + 60
            while len(samples) < 3 and time.monotonic() < deadline:
                msg = Twist()
                msg.linear.x = 0.5 + i
                msg.angular.z = -0.25
                pub.publish(msg)
                i += 1
                await asyncio.sleep(0.02)
            pub.close()
            await asyncio.sleep(0.2)
        return token

    pub_token = asyncio.run(robot())
    assert wait_for(lambda: sum(k == zenoh.SampleKind.DELETE for k, _ in tokens) >= 2, 30)
    data_sub.undeclare()
    live_sub.undeclare()
    with lock:
        got, seen = list(samples), list(tokens)

    assert len(got) >= 3
    assert {key for key, _, _ in got} == {data_key(0, "/r1/cmd_vel", TWIST_DDS, rihs)}
    atts = [decode_attachment(att) for _, _, att in got if att is not None]
    assert len(atts) == len(got)
    seqs = [a.sequence_number for a in atts]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(t0 - 1e9 < a.source_timestamp < time.time_ns() + 1e9 for a in atts)
    assert {a.source_gid for a in atts} == {entity_gid(pub_token)}
    x, wz = _read_twist(got[-1][1])
    assert wz == -0.25 and x == 0.5 + seqs[-1]  # pyzeros counts from 0, one per publish
    assert got[-1][1][:4] == b"\x00\x01\x00\x00"

    put = [parse_token(k) for kind, k in seen if kind == zenoh.SampleKind.PUT]
    gone = [parse_token(k) for kind, k in seen if kind == zenoh.SampleKind.DELETE]
    node = next(t for t in put if t.kind == EntityKind.NODE)
    pub = next(t for t in put if t.kind == EntityKind.PUBLISHER)
    assert (node.node_name, node.namespace, node.zid) == ("teleop", "/r1", str(theirs.zid()))
    assert (pub.node_name, pub.namespace, pub.topic) == ("teleop", "/r1", "/r1/cmd_vel")
    assert (pub.type_name, pub.ros_type, pub.type_hash) == (TWIST_DDS, TWIST, rihs)
    assert pub.qos == Qos(depth=10) and pub.key == pub_token
    assert {t.kind for t in gone} == {EntityKind.NODE, EntityKind.PUBLISHER}  # and they go


@pytest.mark.slow
def test_interop_pyzeros_subscribes(sessions):
    pyzeros, Twist = _pyzeros()
    from pyzeros.sub import RawSub
    ours, theirs = sessions
    rihs = wheel_hash(TWIST)
    node = Ros2Node(domain_id=0, zid=str(ours.zid()), name="covcon", namespace="/console")
    pub = node.publisher("/r1/cmd_vel", TWIST, rihs)
    live = [ours.liveliness().declare_token(node.token),
            ours.liveliness().declare_token(pub.token)]
    zpub = ours.declare_publisher(pub.key, encoding=zenoh.Encoding.APPLICATION_CDR)
    lock = threading.Lock()
    got: list[tuple[str, bytes, bytes | None]] = []
    tokens: list[str] = []

    def on_sample(s: zenoh.Sample) -> None:
        with lock:
            got.append((str(s.key_expr), s.payload.to_bytes(),
                        None if s.attachment is None else s.attachment.to_bytes()))

    def on_token(s: zenoh.Sample) -> None:
        if s.kind == zenoh.SampleKind.PUT:
            with lock:
                tokens.append(str(s.key_expr))

    # the robot's side sees our node and publisher on the graph (pyzeros 0.1.0 has no graph
    # API: its session's liveliness, as rmw_zenoh's graph cache reads it)
    graph = theirs.liveliness().declare_subscriber(liveliness_subscription_key(0), on_token,
                                                   history=True)

    async def robot() -> str:
        with pyzeros.auto_context(node="base", namespace="/r1", zenoh_session=theirs) as rnode:
            sub = RawSub(Twist, "/r1/cmd_vel", on_sample, session=rnode)
            key = sub.subscriber_keyexpr
            # an upper bound: a first publish compiles pyzeros's serialiser (cold: seconds)
            deadline = time.monotonic() + 60
            i = 0
            while len(got) < 3 and time.monotonic() < deadline:
                zpub.put(_cdr_twist(1.0 + i, 0.5), attachment=pub.attachment())
                i += 1
                await asyncio.sleep(0.02)
            sub.close()
        return key

    their_key = asyncio.run(robot())
    graph.undeclare()
    zpub.undeclare()
    for t in live:
        t.undeclare()
    with lock:
        samples, seen = list(got), list(tokens)

    assert their_key == pub.key  # pyzeros subscribes on exactly our data key
    assert len(samples) >= 3
    decoded = [Twist.deserialize(payload) for _, payload, _ in samples]
    assert all(m.angular.z == 0.5 for m in decoded)
    xs = [m.linear.x for m in decoded]
    assert xs == sorted(xs)
    atts = [decode_attachment(att) for _, _, att in samples if att is not None]
    assert len(atts) == len(samples) and all(a.source_gid == pub.gid for a in atts)
    assert [a.sequence_number for a in atts] == sorted(a.sequence_number for a in atts)
    ours_seen = [parse_token(k) for k in seen if parse_token(k).zid == str(ours.zid())]
    assert {(t.kind, t.node_fqn, t.topic) for t in ours_seen} == {
        (EntityKind.NODE, "/console/covcon", None),
        (EntityKind.PUBLISHER, "/console/covcon", "/r1/cmd_vel"),
    }
