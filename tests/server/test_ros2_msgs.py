"""covcon.server.ros2._msgs: the definitions, CDR and RIHS01, against the references.

- std / geometry / nav / builtin: bytes and values against rclpy (Kilted wheels, in a worker
  process: tests/server/_ros2_ref.py), type hashes against the hashes the wheels ship.
- crazyflie_interfaces / px4_msgs (no wheels): bytes and values against rosbags' typestore and
  mcap-ros2-support's dynamic codec, both built from our same .msg text; hashes against
  rosbags' ``hash_rihs01``.
- the parser's whole subset (bounded strings, sequences, arrays of strings and messages,
  constants, empty messages) on a synthetic package, against rosbags.
- malformed bytes and bad values: CdrError, never IndexError / struct.error.

Without rclpy / rosbags / mcap_ros2 the tests that need them skip, naming the package; under
CI=true they fail instead.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcon.server.ros2 import _msgs as m
from covcon.server.ros2._msgs import (
    CdrError,
    FieldType,
    MsgType,
    Registry,
    UnknownType,
    parse_msg,
)
from tests.server._ros2_ref import ROS_SHARE, RclpyReference, missing, require

WHEEL_SHARE = ROS_SHARE
ROS_TYPES = (
    "builtin_interfaces/msg/Time",
    "std_msgs/msg/Header",
    "geometry_msgs/msg/Point",
    "geometry_msgs/msg/Quaternion",
    "geometry_msgs/msg/Pose",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/Vector3",
    "geometry_msgs/msg/Twist",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/PoseWithCovariance",
    "geometry_msgs/msg/TwistWithCovariance",
    "nav_msgs/msg/Odometry",
)
VEHICLE_TYPES = (
    "crazyflie_interfaces/msg/Position",
    "crazyflie_interfaces/msg/VelocityWorld",
    "crazyflie_interfaces/msg/NotifySetpointsStop",
    "px4_msgs/msg/VehicleLocalPosition",
    "px4_msgs/msg/TrajectorySetpoint",
    "px4_msgs/msg/OffboardControlMode",
)
F32_LIMIT = 3.4e38  # rclpy refuses float32 values beyond 3.402823466e38

# A synthetic package with every construct the parser takes.
SYNTH = {
    "synth_msgs/msg/Leaf": "int8 a\nstring<=5 name\nfloat64 d 2.5\n",
    "synth_msgs/msg/Empty": "",
    "synth_msgs/msg/All": """
# a comment line
uint8 MODE_A=1   # constants are kept, not serialised
string GREETING="hi # there"
int32 NEG = -7
bool flag
byte b
char c
int8 i8
uint8 u8
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64
string s
string<=8 bs
float32[3] farr
uint8[] useq
int16[<=4] bseq
float64[] dseq
string[2] sarr
string<=3[<=2] bsseq
Leaf leaf
Leaf[2] leaves
synth_msgs/Leaf[] leafseq
Empty empty
Header header
bool[2] barr
int32 last
""",
}


# -- helpers ------------------------------------------------------------------------------------


def f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN, -0.0 distinct from 0.0, bool distinct from int, lists and
    tuples alike."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple, np.ndarray)) and isinstance(b, (list, tuple, np.ndarray)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) or isinstance(b, float):
        a, b = float(a), float(b)
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b and math.copysign(1, a) == math.copysign(1, b)
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    return bool(a == b)


def expected(reg: Registry, mt: MsgType, value: dict[str, Any]) -> dict[str, Any]:
    """What decoding the encoding of ``value`` gives: float32 rounded, defaults filled."""
    out = {}
    for f in mt.fields:
        v = value.get(f.name, reg._field_default(f))
        out[f.name] = (
            [_expected_scalar(reg, f.type, x) for x in v] if f.type.array
            else _expected_scalar(reg, f.type, v)
        )
    return out


def _expected_scalar(reg: Registry, ft: FieldType, v: Any) -> Any:
    if ft.is_nested:
        return expected(reg, reg.types[ft.base], v)
    if ft.base == "float32":
        return f32(v)
    if ft.base == "float64":
        return float(v)
    return v


def _floats(width: int) -> st.SearchStrategy[float]:
    if width == 32:
        finite = st.floats(-F32_LIMIT, F32_LIMIT, allow_nan=False) | st.floats(
            width=32, allow_nan=False, allow_infinity=False).filter(lambda x: abs(x) <= F32_LIMIT)
    else:
        finite = st.floats(allow_nan=False, allow_infinity=False)
    return finite | st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0])


TEXT = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)


def values(reg: Registry, name: str, *, nonneg_time: bool = False) -> st.SearchStrategy[Any]:
    """Random values of the type ``name`` (every field present)."""
    mt = reg.types[name]

    def scalar(ft: FieldType) -> st.SearchStrategy[Any]:
        if ft.is_nested:
            return values(reg, ft.base, nonneg_time=nonneg_time)
        if ft.is_string:
            if ft.string_bound:
                return TEXT.filter(lambda s: len(s.encode()) <= ft.string_bound)
            return TEXT
        if ft.base == "bool":
            return st.booleans()
        if ft.base in ("float32", "float64"):
            return _floats(32 if ft.base == "float32" else 64)
        lo, hi = m._INT_RANGES[ft.base]
        if nonneg_time and name == "builtin_interfaces/msg/Time":
            lo = 0
        return st.integers(lo, hi) | st.sampled_from([lo, hi])

    fields = {}
    for f in mt.fields:
        el = scalar(f.type)
        if f.type.array == "fixed":
            fields[f.name] = st.lists(el, min_size=f.type.size, max_size=f.type.size)
        elif f.type.array == "bounded":
            fields[f.name] = st.lists(el, max_size=f.type.size)
        elif f.type.array:
            fields[f.name] = st.lists(el, max_size=5)
        else:
            fields[f.name] = el
    return st.fixed_dictionaries(fields)


def padding(reg: Registry, name: str, data: bytes) -> list[tuple[int, int]]:
    """The byte ranges of alignment padding in the CDR message ``data`` (a walker of the layout
    independent of the codec under test): Fast-CDR leaves these bytes uninitialised."""
    pads: list[tuple[int, int]] = []
    end = "<" if data[1] == 1 else ">"

    def align(pos: int, a: int) -> int:
        p = (4 - pos) & (a - 1)
        if p:
            pads.append((pos, pos + p))
        return pos + p

    def scalar(ft: FieldType, pos: int) -> int:
        if ft.is_nested:
            return msg(reg.types[ft.base], pos)
        if ft.is_string:
            pos = align(pos, 4)
            (n,) = struct.unpack_from(end + "I", data, pos)
            return pos + 4 + n
        size = m._PRIMITIVES[ft.base][1]
        return align(pos, size) + size

    def msg(mt: MsgType, pos: int) -> int:
        if not mt.fields:
            return pos + 1
        for f in mt.fields:
            ft = f.type
            if ft.array == "fixed":
                for _ in range(ft.size):
                    pos = scalar(ft, pos)
            elif ft.array:
                pos = align(pos, 4)
                (n,) = struct.unpack_from(end + "I", data, pos)
                pos += 4
                for _ in range(n):
                    pos = scalar(ft, pos)
            else:
                pos = scalar(ft, pos)
        return pos

    last = msg(reg.types[name], 4)
    if last < len(data):
        pads.append((last, len(data)))
    return pads


def masked(reg: Registry, name: str, data: bytes) -> bytes:
    """``data`` with its padding zeroed and trailing padding cut."""
    b = bytearray(data)
    for lo, hi in padding(reg, name, data):
        b[lo:hi] = bytes(hi - lo)
    last = padding(reg, name, data)
    if last and last[-1][1] == len(data) and (len(data) - 4) % 4 == 0:
        del b[last[-1][0]:]
    return bytes(b)


# -- the definitions ----------------------------------------------------------------------------


def test_known_types_are_the_profiles_types_and_their_dependencies() -> None:
    assert set(m.known_types()) == set(ROS_TYPES) | set(VEHICLE_TYPES)
    assert list(m.known_types()) == sorted(m.known_types())


def test_msg_type_model_and_names() -> None:
    mt = m.msg_type("geometry_msgs/msg/Twist")
    assert mt is m.msg_type("geometry_msgs/Twist")
    assert [f.name for f in mt.fields] == ["linear", "angular"]
    assert mt.fields[0].type == FieldType("geometry_msgs/msg/Vector3")
    with pytest.raises(AttributeError):
        mt.name = "x"  # type: ignore[misc]  # frozen
    assert m.dds_type_name("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert m.dds_type_name("px4_msgs/msg/TrajectorySetpoint") == \
        "px4_msgs::msg::dds_::TrajectorySetpoint_"
    assert m.msg_type("crazyflie_interfaces/msg/Position").fields[0].type.base == \
        "std_msgs/msg/Header"
    vlp = m.msg_type("px4_msgs/msg/VehicleLocalPosition")
    assert vlp.constant("DIST_BOTTOM_SENSOR_FLOW") == 2
    assert len(vlp.fields) == 49  # v1.15


@pytest.mark.parametrize("fn", [m.msg_type, m.default, m.type_hash, m.dds_type_name,
                                lambda n: m.encode(n, {}), lambda n: m.decode(n, b"")])
def test_unknown_type(fn: Any) -> None:
    with pytest.raises(UnknownType) as ei:
        fn("geometry_msgs/msg/Nope")
    assert "unknown message type 'geometry_msgs/msg/Nope'" in str(ei.value)
    assert isinstance(ei.value, KeyError)


def test_defaults() -> None:
    d = m.default("nav_msgs/msg/Odometry")
    assert d["pose"]["pose"]["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert d["pose"]["covariance"] == [0.0] * 36
    assert d["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}
    d["pose"]["covariance"][0] = 1.0
    assert m.default("nav_msgs/msg/Odometry")["pose"]["covariance"][0] == 0.0  # fresh
    assert m.decode("nav_msgs/msg/Odometry", m.encode("nav_msgs/msg/Odometry", {})) == \
        m.default("nav_msgs/msg/Odometry")


def test_definitions_are_the_wheels_without_comments() -> None:
    for name in ROS_TYPES:
        if not (WHEEL_SHARE / f"{name}.msg").exists():
            missing("the ROS 2 message wheels", f"no {WHEEL_SHARE}")
        ours = m.msg_type(name)
        theirs = parse_msg(name, (WHEEL_SHARE / f"{name}.msg").read_text())
        assert ours == theirs, name


def test_versions_file_names_every_package() -> None:
    text = (m.MSG_DIR / "VERSIONS.md").read_text()
    for pkg in {n.split("/")[0] for n in m.known_types()}:
        assert f"| {pkg} |" in text


# -- type hashes --------------------------------------------------------------------------------


def _wheel_hash(name: str) -> str:
    path = WHEEL_SHARE / f"{name}.json"
    if not path.exists():
        missing("the ROS 2 message wheels", f"no {path}")
    hashes = json.loads(path.read_text())["type_hashes"]
    return next(h["hash_string"] for h in hashes if h["type_name"] == name)


@pytest.mark.parametrize("name", ROS_TYPES)
def test_type_hash_equals_the_wheels(name: str) -> None:
    assert m.type_hash(name) == _wheel_hash(name)
    assert m.type_hash("geometry_msgs/msg/Twist").startswith("RIHS01_9c45bf16")


def test_type_hash_of_every_wheel_message(tmp_path: Path) -> None:
    """The parser and the hash on all 70 messages of builtin_interfaces, std_msgs,
    geometry_msgs and nav_msgs as the wheels ship them (comments, arrays of messages,
    constants, defaults)."""
    for pkg in ("builtin_interfaces", "std_msgs", "geometry_msgs", "nav_msgs"):
        if not (WHEEL_SHARE / pkg / "msg").is_dir():
            missing("the ROS 2 message wheels", f"no {WHEEL_SHARE}")
        (tmp_path / pkg).symlink_to(WHEEL_SHARE / pkg)
    reg = Registry.from_dir(tmp_path)
    assert len(reg.types) >= 60
    for name in reg.types:
        assert reg.type_hash(name) == _wheel_hash(name), name


def _rosbags_store(reg: Registry) -> Any:
    typesys = require("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.EMPTY)
    add = {}
    for name in reg.types:
        text = _msg_text(reg, name)
        add.update(typesys.get_types_from_msg(text, name))
    store.register({k: v for k, v in add.items() if k not in store.fielddefs})
    return store


def _msg_text(reg: Registry, name: str) -> str:
    if name in SYNTH:
        return SYNTH[name]
    return (m.MSG_DIR / name.split("/")[0] / (name.split("/")[-1] + ".msg")).read_text()


@pytest.fixture(scope="module")
def store() -> Any:
    return _rosbags_store(m.registry())


@pytest.mark.parametrize("name", ROS_TYPES + VEHICLE_TYPES)
def test_type_hash_equals_rosbags(store: Any, name: str) -> None:
    assert m.type_hash(name) == store.hash_rihs01(name)
    assert len(m.type_hash(name)) == len("RIHS01_") + 64


@pytest.fixture(scope="module")
def synth() -> Registry:
    base = {n: m.msg_type(n) for n in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")}
    return Registry({**base, **{n: parse_msg(n, t) for n, t in SYNTH.items()}})


@pytest.fixture(scope="module")
def synth_store(synth: Registry) -> Any:
    typesys = require("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.EMPTY)
    add = {}
    for name in SYNTH:
        # rosbags hashes msg char as FieldType CHAR (13); rosidl maps it to uint8 (3), as the
        # wheels' std_msgs/Char shows: give rosbags uint8, the same type to rosidl
        add.update(typesys.get_types_from_msg(SYNTH[name].replace("char c", "uint8 c"), name))
    add.update(typesys.get_types_from_msg(_msg_text(synth, "std_msgs/msg/Header"),
                                          "std_msgs/msg/Header"))
    store.register({k: v for k, v in add.items() if k not in store.fielddefs})
    return store


def test_synthetic_parse_and_hash(synth: Registry, synth_store: Any) -> None:
    mt = synth.types["synth_msgs/msg/All"]
    assert mt.constant("MODE_A") == 1
    assert mt.constant("GREETING") == "hi # there"
    assert mt.constant("NEG") == -7
    by = {f.name: f.type for f in mt.fields}
    assert by["bs"] == FieldType("string", 8)
    assert by["bsseq"] == FieldType("string", 3, "bounded", 2)
    assert by["leafseq"] == FieldType("synth_msgs/msg/Leaf", 0, "sequence")
    assert by["farr"] == FieldType("float32", 0, "fixed", 3)
    assert synth.types["synth_msgs/msg/Leaf"].fields[2].default == 2.5
    for name in SYNTH:
        assert synth.type_hash(name) == synth_store.hash_rihs01(name), name
    as_uint8 = Registry({**synth.types, "synth_msgs/msg/All": parse_msg(
        "synth_msgs/msg/All", SYNTH["synth_msgs/msg/All"].replace("char c", "uint8 c"))})
    assert as_uint8.type_hash("synth_msgs/msg/All") == synth.type_hash("synth_msgs/msg/All")


@pytest.mark.parametrize("text", ["float64", "float64 x y z", "wstring w", "int8 x 300",
                                  "Foo[0] x", "int32<=3 x", "uint8 x\nuint8 x", "uint8 9x"])
def test_bad_definitions(text: str) -> None:
    with pytest.raises(m.MsgDefinitionError):
        parse_msg("p/msg/T", text)


def test_undefined_nested_type() -> None:
    with pytest.raises(m.MsgDefinitionError, match="not defined"):
        Registry({"p/msg/T": parse_msg("p/msg/T", "Missing x")})


# -- CDR against rosbags and mcap ---------------------------------------------------------------


def _to_rosbags(store: Any, reg: Registry, name: str, value: dict[str, Any]) -> Any:
    mt = reg.types[name]
    cls = store.types[name]
    kw = {}
    for f in mt.fields:
        v = value[f.name]
        ft = f.type
        if ft.is_nested:
            v = ([_to_rosbags(store, reg, ft.base, x) for x in v] if ft.array
                 else _to_rosbags(store, reg, ft.base, v))
        elif ft.array and not ft.is_string:
            dt = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8,
                  "float32": np.float32, "float64": np.float64}.get(ft.base, ft.base)
            v = np.array(v, dtype=dt)
        kw[f.name] = v
    if not mt.fields:
        kw = {"structure_needs_at_least_one_member": 0}
    return cls(**kw)


def _plain(obj: Any, reg: Registry, name: str) -> dict[str, Any]:
    mt = reg.types[name]
    out = {}
    for f in mt.fields:
        v = getattr(obj, f.name)
        if f.type.is_nested:
            v = ([_plain(x, reg, f.type.base) for x in v] if f.type.array
                 else _plain(v, reg, f.type.base))
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        elif f.type.array:
            v = list(v)
        if isinstance(v, (np.generic,)):
            v = v.item()
        out[f.name] = v
    return out


def _mcap_schema(reg: Registry, name: str) -> str:
    """The concatenated .msg text mcap-ros2-support reads (the type, then its dependencies)."""
    deps: list[str] = []

    def walk(n: str) -> None:
        for f in reg.types[n].fields:
            if f.type.is_nested and f.type.base not in deps:
                deps.append(f.type.base)
                walk(f.type.base)

    walk(name)

    def short(n: str) -> str:
        p, _, t = n.split("/")
        return f"{p}/{t}"

    parts = [_msg_text(reg, name)]
    for d in deps:
        parts.append("=" * 80 + f"\nMSG: {short(d)}\n" + _msg_text(reg, d))
    return "\n".join(parts)


@pytest.fixture(scope="module")
def mcap() -> Any:
    return require("mcap_ros2._dynamic")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.parametrize("name", VEHICLE_TYPES)
def test_vehicle_types_against_rosbags_and_mcap(store: Any, mcap: Any, name: str,
                                                data: st.DataObject) -> None:
    reg = m.registry()
    value = data.draw(values(reg, name, nonneg_time=True))
    ours = m.encode(name, value)
    want = expected(reg, reg.types[name], value)
    # rosbags, both directions
    rb = bytes(store.serialize_cdr(_to_rosbags(store, reg, name, value), name,
                                   little_endian=True))
    assert ours == rb
    assert same(_plain(store.deserialize_cdr(ours, name), reg, name), want)
    assert same(m.decode(name, rb), want)
    # big-endian, from rosbags
    rb_be = bytes(store.serialize_cdr(_to_rosbags(store, reg, name, value), name,
                                      little_endian=False))
    assert same(m.decode(name, rb_be), want)
    # mcap-ros2-support, both directions
    schema = _mcap_schema(reg, name)
    short = name.replace("/msg/", "/")
    enc = mcap.serialize_dynamic(short, schema)[short]
    assert bytes(enc(value)) == ours
    dec = mcap.generate_dynamic(short, schema)[short]
    assert same(_plain(dec(ours), reg, name), want)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_synthetic_against_rosbags(synth: Registry, synth_store: Any,
                                   data: st.DataObject) -> None:
    """Every construct of the parser's subset: bytes equal rosbags', values round-trip."""
    name = "synth_msgs/msg/All"
    value = data.draw(values(synth, name))
    value["b"] &= 0x7F  # rosbags packs msg byte as int8 (ROS 1's byte); ROS 2's is octet
    ours = synth.encode(name, value)
    want = expected(synth, synth.types[name], value)
    obj = _to_rosbags(synth_store, synth, name, value)
    assert ours == bytes(synth_store.serialize_cdr(obj, name, little_endian=True))
    assert same(synth.decode(name, ours), want)
    assert same(_plain(synth_store.deserialize_cdr(ours, name), synth, name), want)
    be = bytes(synth_store.serialize_cdr(obj, name, little_endian=False))
    assert same(synth.decode(name, be), want)
    # numpy arrays and tuples are accepted where lists are
    alt = dict(value, farr=np.array(value["farr"], dtype=np.float64), useq=tuple(value["useq"]))
    assert synth.encode(name, alt) == ours


# -- CDR against rclpy --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rclpy_ref() -> Iterator[RclpyReference]:
    ref = RclpyReference.start_or_skip()
    yield ref
    ref.close()


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.parametrize("name", ROS_TYPES)
def test_ros_types_against_rclpy(rclpy_ref: RclpyReference, name: str,
                                 data: st.DataObject) -> None:
    reg = m.registry()
    value = data.draw(values(reg, name))
    ours = m.encode(name, value)
    theirs = rclpy_ref.serialize(name, value)
    assert masked(reg, name, theirs) == ours
    assert all(ours[lo:hi] == bytes(hi - lo) for lo, hi in padding(reg, name, ours))
    want = expected(reg, reg.types[name], value)
    assert same(m.decode(name, theirs), want)
    assert same(rclpy_ref.deserialize(name, ours), want)


@pytest.mark.slow
def test_rclpy_defaults_and_known_bytes(rclpy_ref: RclpyReference) -> None:
    assert len(rclpy_ref.serialize("geometry_msgs/msg/Twist", {})) == 52
    assert m.encode("geometry_msgs/msg/Twist", {}) == b"\x00\x01\x00\x00" + bytes(48)
    for name in ROS_TYPES:
        theirs = rclpy_ref.serialize(name, {})
        assert masked(m.registry(), name, theirs) == m.encode(name, {}), name
        assert m.decode(name, theirs) == m.default(name)


# -- errors -------------------------------------------------------------------------------------

POSE = "geometry_msgs/msg/PoseStamped"
SAMPLE = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "map"},
          "pose": {"position": {"x": 1.0, "y": 2.0, "z": 3.0}}}


@pytest.mark.parametrize("name", ROS_TYPES + VEHICLE_TYPES)
def test_every_truncation_is_a_cdr_error(name: str) -> None:
    value = m.default(name)
    if "header" in value:
        value["header"]["frame_id"] = "base_link"
    data = m.encode(name, value)
    for n in range(len(data)):
        with pytest.raises(CdrError):
            m.decode(name, data[:n])


def test_header_errors() -> None:
    data = m.encode(POSE, SAMPLE)
    for head in (b"\x00\x02\x00\x00", b"\x00\x03\x00\x00", b"\x01\x01\x00\x00",
                 b"\x00\x07\x00\x00"):
        with pytest.raises(CdrError, match="encapsulation"):
            m.decode(POSE, head + data[4:])
    with pytest.raises(CdrError, match="shorter than the CDR header"):
        m.decode(POSE, b"\x00\x01")


def test_trailing_bytes() -> None:
    data = m.encode("px4_msgs/msg/OffboardControlMode", {"position": True})  # 19 bytes
    assert len(data) == 19
    m.decode("px4_msgs/msg/OffboardControlMode", data + b"\xaa")  # padding to 4 is fine
    for extra in (b"\x00\x00", b"\x00" * 5):
        with pytest.raises(CdrError, match="trailing"):
            m.decode("px4_msgs/msg/OffboardControlMode", data + extra)
    with pytest.raises(CdrError, match="trailing"):
        m.decode(POSE, m.encode(POSE, SAMPLE) + b"\x00" * 4)


def test_string_claims() -> None:
    data = bytearray(m.encode(POSE, SAMPLE))
    # the frame_id length is at offset 12: claim more than there is
    for claim in (2**32 - 1, 2**20, len(data)):
        bad = data[:12] + struct.pack("<I", claim) + data[16:]
        with pytest.raises(CdrError):
            m.decode(POSE, bytes(bad))
    nonul = bytearray(data)
    nonul[19] = ord("x")  # the NUL of "map"
    with pytest.raises(CdrError, match="NUL"):
        m.decode(POSE, bytes(nonul))
    badutf = bytearray(data)
    badutf[16:19] = b"\xff\xfe\xfd"
    with pytest.raises(CdrError, match="UTF-8"):
        m.decode(POSE, bytes(badutf))


def test_sequence_claims(synth: Registry) -> None:
    data = synth.encode("synth_msgs/msg/All", {})
    # useq's count follows: find it by encoding with a marker length
    one = synth.encode("synth_msgs/msg/All", {"useq": [7]})
    i = next(k for k in range(len(data)) if data[k] != one[k])
    assert one[i] == 1
    for claim in (2**32 - 1, 10**6):
        bad = data[:i] + struct.pack("<I", claim) + data[i + 4:]
        with pytest.raises(CdrError, match="items claimed"):
            synth.decode("synth_msgs/msg/All", bad)


@pytest.mark.parametrize(("value", "path"), [
    ({"header": {"stamp": {"sec": 2**31}}}, "PoseStamped.header.stamp.sec"),
    ({"header": {"stamp": {"nanosec": -1}}}, "PoseStamped.header.stamp.nanosec"),
    ({"header": {"stamp": {"sec": 1.5}}}, "PoseStamped.header.stamp.sec"),
    ({"header": {"frame_id": 7}}, "PoseStamped.header.frame_id"),
    ({"header": {"frame_id": "a\x00b"}}, "PoseStamped.header.frame_id"),
    ({"header": {"frame_id": "\ud800"}}, "PoseStamped.header.frame_id"),
    ({"pose": {"position": {"x": "1"}}}, "PoseStamped.pose.position.x"),
    ({"pose": {"position": None}}, "PoseStamped.pose.position"),
    ({"pose": {"positon": {}}}, "PoseStamped.pose: unknown fields positon"),
])
def test_encode_errors_name_the_field(value: dict[str, Any], path: str) -> None:
    with pytest.raises(CdrError, match=path.replace(".", r"\.")):
        m.encode(POSE, value)


def test_encode_errors_vehicle_and_synthetic(synth: Registry) -> None:
    tsp = "px4_msgs/msg/TrajectorySetpoint"
    with pytest.raises(CdrError, match=r"TrajectorySetpoint\.position: expected 3 items, got 2"):
        m.encode(tsp, {"position": [1.0, 2.0]})
    with pytest.raises(CdrError, match=r"TrajectorySetpoint\.yaw: 1e\+39 is out of range"):
        m.encode(tsp, {"yaw": 1e39})
    with pytest.raises(CdrError, match=r"timestamp: -1 is out of range of uint64"):
        m.encode(tsp, {"timestamp": -1})
    with pytest.raises(CdrError, match=r"OffboardControlMode\.position: expected a bool"):
        m.encode("px4_msgs/msg/OffboardControlMode", {"position": "yes"})
    with pytest.raises(CdrError, match="expected a mapping"):
        m.encode(tsp, [1, 2])  # type: ignore[arg-type]
    # NaN and infinities are legal (PX4: NaN means "not controlled")
    v = m.decode(tsp, m.encode(tsp, {"position": [math.nan, 1.0, math.inf]}))
    assert math.isnan(v["position"][0]) and v["position"][2] == math.inf
    all_ = "synth_msgs/msg/All"
    with pytest.raises(CdrError, match=r"All\.bs: 9 bytes exceed the bound of 8"):
        synth.encode(all_, {"bs": "123456789"})
    with pytest.raises(CdrError, match=r"All\.bseq: 5 items exceed the bound of 4"):
        synth.encode(all_, {"bseq": [1, 2, 3, 4, 5]})
    with pytest.raises(CdrError, match=r"All\.bsseq\[1\]: 4 bytes exceed the bound of 3"):
        synth.encode(all_, {"bsseq": ["a", "abcd"]})
    with pytest.raises(CdrError, match=r"All\.useq\[1\]: 256 is out of range of uint8"):
        synth.encode(all_, {"useq": [1, 256]})
    with pytest.raises(CdrError, match=r"All\.leafseq\[0\]\.a: 128 is out of range"):
        synth.encode(all_, {"leafseq": [{"a": 128}]})
    with pytest.raises(CdrError, match=r"All\.leaves: expected 2 items, got 1"):
        synth.encode(all_, {"leaves": [{}]})
    with pytest.raises(CdrError, match=r"All\.barr\[0\]: expected a bool"):
        synth.encode(all_, {"barr": ["x", True]})


def test_decode_bounds(synth: Registry) -> None:
    """A bounded string / sequence longer than its bound on the wire is an error too."""
    loose = Registry({**synth.types, "synth_msgs/msg/All": parse_msg(
        "synth_msgs/msg/All", SYNTH["synth_msgs/msg/All"].replace("string<=8 bs", "string bs")
        .replace("int16[<=4] bseq", "int16[] bseq"))})
    too_long = loose.encode("synth_msgs/msg/All", {"bs": "123456789"})
    with pytest.raises(CdrError, match="bound of 8"):
        synth.decode("synth_msgs/msg/All", too_long)
    too_many = loose.encode("synth_msgs/msg/All", {"bseq": [1, 2, 3, 4, 5]})
    with pytest.raises(CdrError, match="bound of 4"):
        synth.decode("synth_msgs/msg/All", too_many)


@settings(max_examples=200, deadline=None)
@given(junk=st.binary(max_size=120), name=st.sampled_from(ROS_TYPES + VEHICLE_TYPES))
def test_random_bytes_give_values_or_cdr_errors(junk: bytes, name: str) -> None:
    for data in (b"\x00\x01\x00\x00" + junk, b"\x00\x00\x00\x00" + junk, junk):
        try:
            m.decode(name, data)
        except CdrError:
            pass


def test_decode_takes_bytearray_and_memoryview() -> None:
    data = m.encode(POSE, SAMPLE)
    assert m.decode(POSE, bytearray(data)) == m.decode(POSE, memoryview(data)) == \
        m.decode(POSE, data)
    assert m.decode(POSE, data)["header"]["frame_id"] == "map"


def test_a_missing_reference_skips_locally_and_fails_under_ci(
        monkeypatch: pytest.MonkeyPatch) -> None:
    from tests.server import _ros2_ref

    monkeypatch.setattr(_ros2_ref, "CI", False)
    with pytest.raises(pytest.skip.Exception, match="no_such_pkg is not available"):
        _ros2_ref.require("no_such_pkg.sub")
    monkeypatch.setattr(_ros2_ref, "CI", True)
    with pytest.raises(pytest.fail.Exception, match="CI=true: a missing reference fails"):
        _ros2_ref.require("no_such_pkg.sub")


def test_numpy_scalars_and_arrays() -> None:
    ocm = "px4_msgs/msg/OffboardControlMode"
    v = m.decode(ocm, m.encode(ocm, {"position": np.bool_(True), "timestamp": np.uint64(5)}))
    assert v["position"] is True and v["timestamp"] == 5
    tsp = "px4_msgs/msg/TrajectorySetpoint"
    data = m.encode(tsp, {"position": np.array([1, 2, 3], dtype=np.float32),
                          "yaw": np.float32(0.5), "timestamp": np.int64(3)})
    assert data == m.encode(tsp, {"position": [1.0, 2.0, 3.0], "yaw": 0.5, "timestamp": 3})
    with pytest.raises(CdrError, match=r"position: expected 3 items, got 2"):
        m.encode(tsp, {"position": np.zeros(2)})
