"""ROS 2 messages without ROS: ``.msg`` definitions, CDR encoding / decoding, RIHS01 hashes.

The definitions are data (``msg/<package>/<Type>.msg``, versions in ``msg/VERSIONS.md``). This
module parses the subset of the ``.msg`` language the profiles need (see the ROS 2 design article
"Interface definition and language mapping" and ``rosidl_adapter``'s parser):

- primitive types ``bool byte char int8 uint8 int16 uint16 int32 uint32 int64 uint64 float32
  float64 string`` and bounded strings ``string<=N``;
- fixed arrays ``T[N]``, unbounded sequences ``T[]`` and bounded sequences ``T[<=N]``;
- nested types, as ``Type`` (same package), ``pkg/Type`` or ``Header`` (``std_msgs/Header``);
- default values (``float64 w 1``) and constants (``uint8 NAME=1``): constants are kept on the
  :class:`MsgType` and never serialised.

Wire format: plain CDR (OMG DDS-XTypes 1.3, section 7.4.3, "XCDR version 1", i.e. the
classic CORBA CDR of OMG CORBA 3.x, chapter 9.3), as rmw_fastrtps and zenoh-bridge-ros2dds carry
it: a 4-byte encapsulation header (RTPS 2.3, section 10.5: ``00 01`` CDR_LE or ``00 00`` CDR_BE,
then two option bytes), then the members in order, each primitive aligned to its own size
(1, 2, 4, 8: float64 and the 64-bit ints on 8 in XCDR1) counted from the first byte after the
header; a string is a uint32 length that counts the terminating NUL, the UTF-8 bytes and the NUL;
a sequence is a uint32 element count and the elements (no padding before the elements of an
empty sequence, as Fast-CDR); a fixed array is its elements; a nested message is its members;
an empty message is one uint8 (``structure_needs_at_least_one_member``, as ``rosidl_adapter``).
:func:`encode` writes little-endian; :func:`decode` reads either byte order.

Values are plain Python: a message is a dict keyed by field name (nested messages are dicts),
ints, floats, bools, str, and lists for arrays and sequences (:func:`encode` also takes tuples
and numpy arrays). ``byte`` and ``char`` are ints 0..255 (``char`` is ``uint8`` in ROS 2).
NaN and infinities are legal float values and pass through both ways.

Speed: each type is compiled once into Python source (``exec``) that reads / writes runs of
fixed-layout members with one precompiled :class:`struct.Struct` per run; the padding inside a
run is known at compile time whenever the alignment so far is (the start of the message, and
after members whose size keeps it), and computed at run time otherwise.

RIHS01 (REP 2011, "Evolving Message Types"; ``rosidl_generator_type_description``): the
SHA-256 of the JSON form of the type's ``TypeDescription`` (its fields and those of every type
it references, sorted by name; default values left out; constants are not part of it), written
by ``json.dumps`` with its default separators, prefixed ``RIHS01_``.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CdrError",
    "Constant",
    "Field",
    "FieldType",
    "MsgDefinitionError",
    "MsgType",
    "UnknownType",
    "dds_type_name",
    "decode",
    "default",
    "encode",
    "known_types",
    "msg_type",
    "type_hash",
]

MSG_DIR = Path(__file__).with_name("msg")
"""The folder of definitions: ``<package>/<Type>.msg``."""

CDR_LE = b"\x00\x01\x00\x00"
"""The encapsulation header :func:`encode` writes (CDR, little-endian, no options)."""


class CdrError(ValueError):
    """A value that cannot be encoded, or bytes that are not a valid CDR message of the type."""


class UnknownType(KeyError):
    """A message type that is not among the definitions (:func:`known_types`)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "unknown message type"


class MsgDefinitionError(ValueError):
    """A ``.msg`` definition this parser does not accept."""


# -- the type model ---------------------------------------------------------------------------

# name: (struct code, size = alignment, RIHS01 FieldType id)
_PRIMITIVES: dict[str, tuple[str, int, int]] = {
    "bool": ("?", 1, 15),
    "byte": ("B", 1, 16),
    "char": ("B", 1, 3),  # rosidl maps msg char to uint8
    "int8": ("b", 1, 2),
    "uint8": ("B", 1, 3),
    "int16": ("h", 2, 4),
    "uint16": ("H", 2, 5),
    "int32": ("i", 4, 6),
    "uint32": ("I", 4, 7),
    "int64": ("q", 8, 8),
    "uint64": ("Q", 8, 9),
    "float32": ("f", 4, 10),
    "float64": ("d", 8, 11),
}
_INT_RANGES: dict[str, tuple[int, int]] = {
    "byte": (0, 0xFF),
    "char": (0, 0xFF),
    "int8": (-(2**7), 2**7 - 1),
    "uint8": (0, 2**8 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint16": (0, 2**16 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "int64": (-(2**63), 2**63 - 1),
    "uint64": (0, 2**64 - 1),
}
_FLT_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
_TID_NESTED = 1
_TID_STRING = 17
_TID_BOUNDED_STRING = 21
_TID_ARRAY, _TID_BOUNDED_SEQ, _TID_SEQ = 48, 96, 144


@dataclass(frozen=True)
class FieldType:
    """The type of a field.

    ``base`` is a primitive name (``"float64"``, ``"string"``) or a message type
    (``"geometry_msgs/msg/Point"``); ``string_bound`` is N of ``string<=N`` (0: unbounded);
    ``array`` is ``""`` (a single value), ``"fixed"`` (``T[N]``), ``"bounded"`` (``T[<=N]``) or
    ``"sequence"`` (``T[]``), with ``size`` N (0 for ``""`` and ``"sequence"``).
    """

    base: str
    string_bound: int = 0
    array: str = ""
    size: int = 0

    @property
    def is_nested(self) -> bool:
        """Whether the base type is a message."""
        return "/" in self.base

    @property
    def is_string(self) -> bool:
        """Whether the base type is a (bounded) string."""
        return self.base == "string"


@dataclass(frozen=True)
class Field:
    """A field of a message: name, type and default value (a Python value)."""

    name: str
    type: FieldType
    default: Any = None


@dataclass(frozen=True)
class Constant:
    """A constant of a message (``TYPE NAME=value``): kept, never serialised."""

    name: str
    type: str
    value: Any


@dataclass(frozen=True)
class MsgType:
    """A message type: ``name`` as ``"pkg/msg/Type"``, its fields in order and its constants."""

    name: str
    fields: tuple[Field, ...]
    constants: tuple[Constant, ...] = ()

    @property
    def package(self) -> str:
        """The package, e.g. ``"geometry_msgs"``."""
        return self.name.split("/", 1)[0]

    @property
    def short(self) -> str:
        """The type's own name, e.g. ``"Twist"``."""
        return self.name.rsplit("/", 1)[1]

    def constant(self, name: str) -> Any:
        """The value of the constant ``name`` (KeyError if there is none)."""
        for c in self.constants:
            if c.name == name:
                return c.value
        raise KeyError(f"{self.name} has no constant {name!r}")


# -- the .msg parser ---------------------------------------------------------------------------

_NAME_RE = re.compile(r"[a-zA-Z][a-zA-Z0-9_]*$")
_CONST_RE = re.compile(r"([a-zA-Z][a-zA-Z0-9_]*)\s*=(.*)$")
_TYPE_RE = re.compile(
    r"(?P<base>[a-zA-Z][a-zA-Z0-9_]*(?:/[a-zA-Z][a-zA-Z0-9_]*)?)"
    r"(?:<=(?P<sbound>\d+))?"
    r"(?:\[(?P<arr>(?:<=)?\d*)\])?$"
)


def _strip_comment(line: str) -> str:
    """``line`` without its ``#`` comment (a ``#`` inside quotes is kept)."""
    quote = ""
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _parse_scalar(base: str, text: str, where: str) -> Any:
    text = text.strip()
    try:
        if base == "bool":
            low = text.lower()
            if low in ("true", "1"):
                return True
            if low in ("false", "0"):
                return False
            raise ValueError(text)
        if base in ("float32", "float64"):
            return float(text)
        if base == "string":
            if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
                return text[1:-1]
            return text
        value = int(text, 0)
        lo, hi = _INT_RANGES[base]
        if not lo <= value <= hi:
            raise ValueError(f"{value} out of range of {base}")
        return value
    except ValueError as exc:
        raise MsgDefinitionError(f"{where}: bad {base} value {text!r} ({exc})") from None


def _resolve(base: str, package: str, where: str) -> str:
    if base in _PRIMITIVES or base == "string":
        return base
    if base == "Header":
        return "std_msgs/msg/Header"
    if base in ("wstring", "float128", "time", "duration"):
        raise MsgDefinitionError(f"{where}: type {base!r} is not supported")
    if "/" in base:
        pkg, short = base.split("/")
        return f"{pkg}/msg/{short}"
    return f"{package}/msg/{base}"


def parse_msg(name: str, text: str) -> MsgType:
    """Parse the ``.msg`` ``text`` of the type ``name`` (``"pkg/msg/Type"``).

    Nested type names are resolved (``Header`` to ``std_msgs/msg/Header``, a short name to the
    same package) but not checked: the registry checks that they exist.
    """
    package = name.split("/", 1)[0]
    fields: list[Field] = []
    constants: list[Constant] = []
    seen: set[str] = set()
    for lineno, raw in enumerate(text.splitlines(), 1):
        where = f"{name} line {lineno}"
        line = _strip_comment(raw).strip()
        if not line:
            continue
        parts = line.split(None, 1)
        if len(parts) != 2:
            raise MsgDefinitionError(f"{where}: expected 'TYPE NAME', got {raw!r}")
        type_text, rest = parts
        m = _TYPE_RE.match(type_text)
        if m is None:
            raise MsgDefinitionError(f"{where}: bad type {type_text!r}")
        base = _resolve(m["base"], package, where)
        sbound = int(m["sbound"]) if m["sbound"] else 0
        if sbound and base != "string":
            raise MsgDefinitionError(f"{where}: only strings take a bound (<=N)")
        arr = m["arr"]
        if arr is None:
            ftype = FieldType(base, sbound)
        elif arr == "":
            ftype = FieldType(base, sbound, "sequence")
        elif arr.startswith("<="):
            ftype = FieldType(base, sbound, "bounded", int(arr[2:]))
        else:
            ftype = FieldType(base, sbound, "fixed", int(arr))
        if ftype.array == "fixed" and ftype.size == 0:
            raise MsgDefinitionError(f"{where}: a fixed array needs a size > 0")
        cm = _CONST_RE.match(rest)
        if cm is not None:
            # a constant: TYPE NAME=VALUE (spaces around '=' allowed)
            cname, ctext = cm[1], cm[2]
            if arr is not None or ftype.is_nested:
                raise MsgDefinitionError(f"{where}: a constant must be a primitive or string")
            if not _NAME_RE.match(cname):
                raise MsgDefinitionError(f"{where}: bad constant name {cname!r}")
            constants.append(Constant(cname, base, _parse_scalar(base, ctext, where)))
            continue
        fparts = rest.split(None, 1)
        fname = fparts[0]
        if not _NAME_RE.match(fname):
            raise MsgDefinitionError(f"{where}: bad field name {fname!r}")
        if fname in seen:
            raise MsgDefinitionError(f"{where}: field {fname!r} defined twice")
        seen.add(fname)
        dflt: Any = None
        if len(fparts) == 2:
            dtext = fparts[1].strip()
            if ftype.is_nested:
                raise MsgDefinitionError(f"{where}: a nested field cannot have a default")
            if ftype.array:
                if not (dtext.startswith("[") and dtext.endswith("]")):
                    raise MsgDefinitionError(f"{where}: an array default is [a, b, ...]")
                inner = dtext[1:-1].strip()
                items = [s for s in inner.split(",")] if inner else []
                dflt = [_parse_scalar(base, s, where) for s in items]
                if ftype.array == "fixed" and len(dflt) != ftype.size:
                    raise MsgDefinitionError(f"{where}: default needs {ftype.size} items")
                if ftype.array == "bounded" and len(dflt) > ftype.size:
                    raise MsgDefinitionError(f"{where}: default exceeds the bound")
            else:
                dflt = _parse_scalar(base, dtext, where)
        fields.append(Field(fname, ftype, dflt))
    return MsgType(name, tuple(fields), tuple(constants))


# -- the registry ------------------------------------------------------------------------------


def _norm(name: str) -> str:
    """``"pkg/Type"`` or ``"pkg/msg/Type"`` to ``"pkg/msg/Type"`` (other forms unchanged)."""
    parts = name.split("/")
    if len(parts) == 2:
        return f"{parts[0]}/msg/{parts[1]}"
    return name


class Registry:
    """A set of message types with their compiled codecs (the module's functions use one
    built from :data:`MSG_DIR`; tests build others from other folders)."""

    def __init__(self, types: Mapping[str, MsgType]) -> None:
        self.types: dict[str, MsgType] = dict(types)
        for mt in self.types.values():
            for f in mt.fields:
                if f.type.is_nested and f.type.base not in self.types:
                    raise MsgDefinitionError(
                        f"{mt.name}.{f.name}: type {f.type.base} is not defined"
                    )
        self._plans: dict[str, _Plan] = {}
        self._hashes: dict[str, str] = {}
        self._check_acyclic()

    @classmethod
    def from_dir(cls, root: Path) -> Registry:
        """All ``<root>/<package>/<Type>.msg`` (or ``<root>/<package>/msg/<Type>.msg``)."""
        types: dict[str, MsgType] = {}
        for path in sorted(root.glob("*/*.msg")) + sorted(root.glob("*/msg/*.msg")):
            pkg = path.parent.name if path.parent.name != "msg" else path.parent.parent.name
            name = f"{pkg}/msg/{path.stem}"
            types[name] = parse_msg(name, path.read_text(encoding="utf-8"))
        return cls(types)

    def _check_acyclic(self) -> None:
        state: dict[str, int] = {}

        def visit(name: str) -> None:
            if state.get(name) == 2:
                return
            if state.get(name) == 1:
                raise MsgDefinitionError(f"{name}: recursive definition")
            state[name] = 1
            for f in self.types[name].fields:
                if f.type.is_nested:
                    visit(f.type.base)
            state[name] = 2

        for n in self.types:
            visit(n)

    def get(self, name: str) -> MsgType:
        """The type ``name`` (``"pkg/msg/Type"`` or ``"pkg/Type"``), or :class:`UnknownType`."""
        mt = self.types.get(name) or self.types.get(_norm(name))
        if mt is None:
            raise UnknownType(
                f"unknown message type {name!r}: known are {', '.join(sorted(self.types))}"
            )
        return mt

    def plan(self, name: str) -> _Plan:
        """The compiled codec of the type ``name``."""
        p = self._plans.get(name)
        if p is None:
            mt = self.get(name)
            p = self._plans.get(mt.name)
            if p is None:
                p = _Plan(self, mt)
                self._plans[mt.name] = p
            self._plans[name] = p
        return p

    # -- defaults --

    def default(self, name: str) -> dict[str, Any]:
        """A fresh value of the type with every field at its default."""
        return {f.name: self._field_default(f) for f in self.get(name).fields}

    def _scalar_default(self, ft: FieldType) -> Any:
        if ft.is_nested:
            return self.default(ft.base)
        if ft.base == "string":
            return ""
        if ft.base == "bool":
            return False
        if ft.base in ("float32", "float64"):
            return 0.0
        return 0

    def _field_default(self, f: Field) -> Any:
        ft = f.type
        if f.default is not None:
            return list(f.default) if ft.array else f.default
        if ft.array == "fixed":
            return [self._scalar_default(ft) for _ in range(ft.size)]
        if ft.array:
            return []
        return self._scalar_default(ft)

    # -- CDR --

    def encode(self, name: str, value: Mapping[str, Any]) -> bytes:
        """The CDR message (little-endian, with the header ``00 01 00 00``) of ``value``.

        Missing fields take their defaults. :class:`CdrError` naming the field path for a wrong
        type, an int out of range, a float32 out of range, a fixed array of the wrong length, a
        bounded sequence or string over its bound, a string with a NUL, or an unknown field.
        """
        plan = self.plan(name)
        out = bytearray(CDR_LE)
        try:
            if not isinstance(value, Mapping):
                raise _fail(plan.mt.name, f"expected a mapping, got {type(value).__name__}")
            plan.encode_into(value, out)
        except CdrError:
            raise
        except (struct.error, TypeError, ValueError, OverflowError, AttributeError) as exc:
            _check_value(plan.reg, plan.mt, value, plan.mt.name)
            raise CdrError(f"{plan.mt.name}: {exc}") from exc
        return bytes(out)

    def decode(self, name: str, data: bytes | bytearray | memoryview) -> dict[str, Any]:
        """The value of the CDR message ``data`` (either byte order) of the type ``name``.

        Up to 3 bytes after the last member are accepted as padding to a multiple of 4 (Fast-CDR
        pads so), and padding bytes are never checked (Fast-CDR leaves them uninitialised:
        rclpy's bytes carry garbage there); :class:`CdrError` for a bad header, truncated
        bytes, other trailing bytes, a string without its NUL or not UTF-8, or a count larger
        than the bytes left.
        """
        plan = self.plan(name)
        n = len(data)
        if n < 4:
            raise CdrError(f"{plan.mt.name}: {n} bytes, shorter than the CDR header")
        if data[0] != 0 or data[1] not in (0, 1):
            raise CdrError(
                f"{plan.mt.name}: encapsulation {bytes(data[:2]).hex()} is not plain CDR "
                "(00 00 big-endian or 00 01 little-endian)"
            )
        fn = plan.decode_le if data[1] == 1 else plan.decode_be
        try:
            value, pos = fn(data, 4)
        except CdrError:
            raise
        except struct.error as exc:
            raise CdrError(f"{plan.mt.name}: truncated ({n} bytes): {exc}") from None
        except UnicodeDecodeError as exc:
            raise CdrError(f"{plan.mt.name}: a string is not UTF-8 ({exc.reason})") from None
        except (ValueError, TypeError, IndexError, OverflowError, MemoryError) as exc:
            raise CdrError(f"{plan.mt.name}: malformed: {exc}") from None
        extra = n - pos
        if extra and (extra > 3 or (n - 4) % 4):
            raise CdrError(f"{plan.mt.name}: {extra} trailing bytes after the message")
        return value

    # -- RIHS01 --

    def type_description(self, name: str) -> dict[str, Any]:
        """The ``type_description_interfaces/msg/TypeDescription`` of the type, as the dict
        that is hashed (no default values): ``type_description`` and the sorted
        ``referenced_type_descriptions``."""
        mt = self.get(name)
        refs: dict[str, dict[str, Any]] = {}

        def walk(t: MsgType) -> None:
            for f in t.fields:
                if f.type.is_nested and f.type.base not in refs:
                    refs[f.type.base] = self._individual(self.types[f.type.base])
                    walk(self.types[f.type.base])

        walk(mt)
        refs.pop(mt.name, None)
        return {
            "type_description": self._individual(mt),
            "referenced_type_descriptions": [refs[k] for k in sorted(refs)],
        }

    @staticmethod
    def _individual(mt: MsgType) -> dict[str, Any]:
        fields = []
        for f in mt.fields or (Field("structure_needs_at_least_one_member", FieldType("uint8")),):
            ft = f.type
            if ft.is_nested:
                tid, nested = _TID_NESTED, ft.base
            elif ft.is_string:
                tid, nested = (_TID_BOUNDED_STRING if ft.string_bound else _TID_STRING), ""
            else:
                tid, nested = _PRIMITIVES[ft.base][2], ""
            tid += {"": 0, "fixed": _TID_ARRAY, "bounded": _TID_BOUNDED_SEQ,
                    "sequence": _TID_SEQ}[ft.array]
            fields.append({
                "name": f.name,
                "type": {
                    "type_id": tid,
                    "capacity": ft.size,
                    "string_capacity": ft.string_bound,
                    "nested_type_name": nested,
                },
            })
        return {"type_name": mt.name, "fields": fields}

    def type_hash(self, name: str) -> str:
        """The RIHS01 hash of the type: ``"RIHS01_"`` + 64 hex digits."""
        mt = self.get(name)
        h = self._hashes.get(mt.name)
        if h is None:
            text = json.dumps(self.type_description(mt.name), ensure_ascii=True,
                              allow_nan=False, sort_keys=False)
            h = "RIHS01_" + hashlib.sha256(text.encode("utf-8")).hexdigest()
            self._hashes[mt.name] = h
        return h


# -- the compiled codecs -----------------------------------------------------------------------

_PAD = tuple(b"\x00" * i for i in range(8))
_Decoder = Callable[[Any, int], tuple[dict[str, Any], int]]
_Encoder = Callable[[Mapping[str, Any], bytearray], None]
_U32 = struct.Struct("<I")
_EMPTY: Mapping[str, Any] = {}


def _fail(path: str, what: str) -> CdrError:
    return CdrError(f"{path}: {what}")


def _enc_str(value: Any, path: str, bound: int) -> bytes:
    """A string's bytes on the wire: UTF-8 and the NUL."""
    if not isinstance(value, str):
        raise _fail(path, f"expected a str, got {type(value).__name__}")
    try:
        b = value.encode("utf-8")
    except UnicodeEncodeError as exc:
        raise _fail(path, f"not encodable as UTF-8 ({exc.reason})") from None
    if b"\x00" in b:
        raise _fail(path, "a CDR string cannot contain NUL")
    if bound and len(b) > bound:
        raise _fail(path, f"{len(b)} bytes exceed the bound of {bound}")
    return b + b"\x00"


def _enc_bool(value: Any, path: str) -> bool:
    if value is True or value is False:
        return value
    if isinstance(value, np.bool_) or (isinstance(value, int) and value in (0, 1)):
        return bool(value)
    raise _fail(path, f"expected a bool, got {type(value).__name__}")


def _enc_bools(values: Any, path: str) -> list[bool]:
    return [_enc_bool(v, f"{path}[{i}]") for i, v in enumerate(values)]


def _seq_len(value: Any, path: str, ft: FieldType) -> int:
    if isinstance(value, (str, Mapping)) or not hasattr(value, "__len__"):
        raise _fail(path, f"expected a list, got {type(value).__name__}")
    n = len(value)
    if ft.array == "fixed" and n != ft.size:
        raise _fail(path, f"expected {ft.size} items, got {n}")
    if ft.array == "bounded" and n > ft.size:
        raise _fail(path, f"{n} items exceed the bound of {ft.size}")
    return n


class _Gen:
    """Writes the source of one type's decoder or encoder (see :class:`_Plan`)."""

    def __init__(self, ns: dict[str, Any]) -> None:
        self.ns = ns
        self.lines: list[str] = []
        self.n = 0

    def var(self, prefix: str) -> str:
        self.n += 1
        return f"{prefix}{self.n}"

    def const(self, value: Any, prefix: str = "k") -> str:
        name = self.var("_" + prefix)
        self.ns[name] = value
        return name

    def emit(self, indent: int, line: str) -> None:
        self.lines.append("    " * indent + line)


class _Plan:
    """The compiled decoders (little- and big-endian) and encoder of one type.

    The generated code keeps ``pos`` as the absolute offset in the buffer; the alignment base is
    the byte after the 4-byte header, so padding before an item of alignment ``a`` is
    ``(4 - pos) & (a - 1)``. While the offset modulo 8 is known at compile time (``known``, the
    modulus known, and ``off``, the offset modulo it), consecutive fixed-size members are read or
    written by one ``struct`` call with the padding as ``x`` codes.
    """

    def __init__(self, reg: Registry, mt: MsgType) -> None:
        self.reg = reg
        self.mt = mt
        self._elem_dec: dict[str, _Decoder] = {}
        self.decode_le: _Decoder = self._build_decoder("<", True)
        self.decode_be: _Decoder = self._build_decoder(">", True)
        self.encode_into: _Encoder = self._build_encoder(True)

    # -- decoding --

    def element_decoder(self, endian: str) -> Callable[[Any, int], tuple[dict[str, Any], int]]:
        """A decoder of this type at an unknown alignment (an element of an array)."""
        fn = self._elem_dec.get(endian)
        if fn is None:
            fn = self._build_decoder(endian, False)
            self._elem_dec[endian] = fn
        return fn

    def _build_decoder(self, endian: str, top: bool) -> _Decoder:
        ns: dict[str, Any] = {"CdrError": CdrError, "_str": str, "_list": list, "_len": len,
                              "_struct": struct}
        g = _Gen(ns)
        state = {"known": 8 if top else 1, "off": 0}
        run: dict[str, Any] = {"fmt": "", "count": 0, "size": 0, "tuple": ""}

        def flush() -> None:
            if not run["fmt"]:
                return
            s = struct.Struct(endian + run["fmt"])
            sname = g.const(s.unpack_from, "u")
            g.emit(1, f"{run['tuple']} = {sname}(data, pos)")
            g.emit(1, f"pos += {s.size}")
            run.update(fmt="", count=0, size=0, tuple="")

        def prim(code: str, size: int, count: int = 1) -> str:
            """Add ``count`` primitives to the run; returns the tuple-slice expression."""
            known, off = state["known"], state["off"]
            if size > known:
                flush()
                g.emit(1, f"pos += (4 - pos) & {size - 1}")
                known, off = size, 0
            pad = (-off) % size
            if not run["fmt"]:
                run["tuple"] = g.var("t")
            run["fmt"] += "x" * pad + (f"{count}{code}" if count > 1 else code)
            start = run["count"]
            run["count"] += count
            run["size"] += pad + size * count
            state["known"], state["off"] = known, (off + pad + size * count) % known
            t = run["tuple"]
            return f"{t}[{start}]" if count == 1 else f"_list({t}[{start}:{start + count}])"

        def unknown() -> None:
            state["known"], state["off"] = 1, 0

        def read_string(lenexpr: str, path: str, bound: int) -> str:
            flush()
            v = g.var("s")
            n = g.var("n")
            g.emit(1, f"{n} = {lenexpr}")
            g.emit(1, f"if {n}:")
            g.emit(2, f"e = pos + {n}")
            g.emit(2, "if e > _len(data) or data[e - 1]:")
            g.emit(3, f"raise CdrError({path!r} + ': string of ' + _str({n}) + "
                      "' bytes runs past the end or lacks its NUL')")
            if bound:
                g.emit(2, f"if {n} - 1 > {bound}:")
                g.emit(3, f"raise CdrError({path!r} + ': string exceeds its bound of {bound}')")
            g.emit(2, f"{v} = _str(data[pos:e - 1], 'utf-8')")
            g.emit(2, "pos = e")
            g.emit(1, "else:")
            g.emit(2, f"{v} = ''")
            unknown()
            return v

        def count_check(n: str, path: str, ft: FieldType, min_size: int) -> None:
            if ft.array == "bounded":
                g.emit(1, f"if {n} > {ft.size}:")
                g.emit(2, f"raise CdrError({path!r} + ': ' + _str({n}) + "
                          f"' items exceed the bound of {ft.size}')")
            g.emit(1, f"if {n} * {min_size} > _len(data) - pos:")
            g.emit(2, f"raise CdrError({path!r} + ': ' + _str({n}) + "
                      "' items claimed, more than the bytes left')")

        def field(f: Field, path: str) -> str:
            ft = f.type
            if not ft.array:
                if ft.is_nested:
                    return struct_expr(self.reg.types[ft.base], path)
                if ft.is_string:
                    ln = prim("I", 4)
                    return read_string(ln, path, ft.string_bound)
                code, size, _ = _PRIMITIVES[ft.base]
                return prim(code, size)
            if ft.array == "fixed" and not ft.is_nested and not ft.is_string:
                code, size, _ = _PRIMITIVES[ft.base]
                return prim(code, size, ft.size)
            # loops: strings, nested, sequences
            if ft.array == "fixed":
                n = str(ft.size)
            else:
                cnt = prim("I", 4)
                flush()
                n = g.var("c")
                g.emit(1, f"{n} = {cnt}")
            v = g.var("a")
            if not ft.is_nested and not ft.is_string:
                code, size, _ = _PRIMITIVES[ft.base]
                if ft.array != "fixed":
                    count_check(n, path, ft, size)
                g.emit(1, f"if {n}:")
                if size > 4:
                    g.emit(2, f"pos += (4 - pos) & {size - 1}")
                g.emit(2, f"{v} = _list(_struct.unpack_from('{endian}%d{code}' % {n}, data, pos))")
                g.emit(2, f"pos += {n} * {size}")
                g.emit(1, "else:")
                g.emit(2, f"{v} = []")
                if size % 4 == 0:
                    state["known"], state["off"] = 4, 0
                else:
                    unknown()
                return v
            flush()
            if ft.array != "fixed":
                count_check(n, path, ft, 1)
            if ft.is_string:
                ns_len = g.const(struct.Struct(endian + "I").unpack_from, "u")
                g.emit(1, f"{v} = []")
                g.emit(1, f"for _ in range({n}):")
                g.emit(2, "pos += (4 - pos) & 3")
                g.emit(2, f"(m,) = {ns_len}(data, pos)")
                g.emit(2, "pos += 4")
                g.emit(2, "if m:")
                g.emit(3, "e = pos + m")
                g.emit(3, "if e > _len(data) or data[e - 1]:")
                g.emit(4, f"raise CdrError({path!r} + "
                          "': string runs past the end or lacks its NUL')")
                if ft.string_bound:
                    g.emit(3, f"if m - 1 > {ft.string_bound}:")
                    g.emit(4, f"raise CdrError({path!r} + ': string exceeds its bound')")
                g.emit(3, f"{v}.append(_str(data[pos:e - 1], 'utf-8'))")
                g.emit(3, "pos = e")
                g.emit(2, "else:")
                g.emit(3, f"{v}.append('')")
            else:
                dec = g.const(_LazyElem(self.reg.plan(ft.base), endian), "d")
                g.emit(1, f"{v} = []")
                g.emit(1, f"for _ in range({n}):")
                g.emit(2, f"x, pos = {dec}(data, pos)")
                g.emit(2, f"{v}.append(x)")
            unknown()
            return v

        def struct_expr(mt: MsgType, path: str) -> str:
            if not mt.fields:
                prim("B", 1)
                return "{}"
            items = [f"{f.name!r}: {field(f, f'{path}.{f.name}')}" for f in mt.fields]
            return "{" + ", ".join(items) + "}"

        expr = struct_expr(self.mt, self.mt.name)
        flush()
        body = g.lines
        src = "def _decode(data, pos):\n" + "\n".join(body) + f"\n    return {expr}, pos\n"
        exec(compile(src, f"<cdr decode {self.mt.name} {endian}>", "exec"), ns)
        fn: Callable[[Any, int], tuple[dict[str, Any], int]] = ns["_decode"]
        return fn

    # -- encoding --

    def _build_encoder(self, top: bool) -> Callable[[Mapping[str, Any], bytearray], None]:
        ns: dict[str, Any] = {"_enc_str": _enc_str, "_enc_bool": _enc_bool,
                              "_enc_bools": _enc_bools, "_seq_len": _seq_len,
                              "_PAD": _PAD, "_E": _EMPTY, "_len": len, "_struct": struct,
                              "CdrError": CdrError}
        g = _Gen(ns)
        state = {"known": 8 if top else 1, "off": 0}
        run: dict[str, Any] = {"fmt": "", "args": []}

        def flush() -> None:
            if not run["fmt"]:
                return
            s = struct.Struct("<" + run["fmt"])
            sname = g.const(s.pack, "p")
            g.emit(1, f"out += {sname}({', '.join(run['args'])})")
            run.update(fmt="", args=[])

        def prim(code: str, size: int, arg: str, count: int = 1) -> None:
            known, off = state["known"], state["off"]
            if size > known:
                flush()
                g.emit(1, f"out += _PAD[(4 - _len(out)) & {size - 1}]")
                known, off = size, 0
            pad = (-off) % size
            run["fmt"] += "x" * pad + (f"{count}{code}" if count > 1 else code)
            run["args"].append(arg)
            state["known"], state["off"] = known, (off + pad + size * count) % known

        def unknown() -> None:
            state["known"], state["off"] = 1, 0

        def get(m: str, f: Field) -> str:
            d = self.reg._field_default(f)
            if f.type.is_nested and not f.type.array:
                return f"{m}.get({f.name!r}, _E)"
            if isinstance(d, list):
                d = tuple(d)
            if isinstance(d, (int, float, str, bool)) or d == ():
                if isinstance(d, float) and not math.isfinite(d):
                    return f"{m}.get({f.name!r}, {g.const(d)})"
                return f"{m}.get({f.name!r}, {d!r})"
            return f"{m}.get({f.name!r}, {g.const(d)})"

        def field(m: str, f: Field, path: str) -> None:
            ft = f.type
            if not ft.array:
                if ft.is_nested:
                    sub = g.var("m")
                    g.emit(1, f"{sub} = {get(m, f)}")
                    struct_body(self.reg.types[ft.base], sub, path)
                    return
                if ft.is_string:
                    s = g.var("s")
                    g.emit(1, f"{s} = _enc_str({get(m, f)}, {path!r}, {ft.string_bound})")
                    prim("I", 4, f"_len({s})")
                    flush()
                    g.emit(1, f"out += {s}")
                    unknown()
                    return
                code, size, _ = _PRIMITIVES[ft.base]
                if ft.base == "bool":
                    prim(code, size, f"_enc_bool({get(m, f)}, {path!r})")
                else:
                    prim(code, size, get(m, f))
                return
            a = g.var("a")
            g.emit(1, f"{a} = {get(m, f)}")
            ftl = g.const(ft, "ft")
            n = g.var("n")
            g.emit(1, f"{n} = _seq_len({a}, {path!r}, {ftl})")
            if ft.base == "bool":
                g.emit(1, f"{a} = _enc_bools({a}, {path!r})")
            if ft.array == "fixed" and not ft.is_nested and not ft.is_string:
                code, size, _ = _PRIMITIVES[ft.base]
                prim(code, size, f"*{a}", ft.size)
                return
            if ft.array != "fixed":
                prim("I", 4, n)
            flush()
            if not ft.is_nested and not ft.is_string:
                code, size, _ = _PRIMITIVES[ft.base]
                g.emit(1, f"if {n}:")
                if size > 4:
                    g.emit(2, f"out += _PAD[(4 - _len(out)) & {size - 1}]")
                g.emit(2, f"out += _struct.pack('<%d{code}' % {n}, *{a})")
                if size % 4 == 0:
                    state["known"], state["off"] = 4, 0
                else:
                    unknown()
                return
            if ft.is_string:
                g.emit(1, f"for i, x in enumerate({a}):")
                g.emit(2, f"x = _enc_str(x, {path!r} + '[' + str(i) + ']', {ft.string_bound})")
                g.emit(2, "out += _PAD[(4 - _len(out)) & 3]")
                g.emit(2, "out += _struct.pack('<I', _len(x))")
                g.emit(2, "out += x")
            else:
                enc = g.const(_LazyElemEnc(self.reg.plan(ft.base)), "e")
                g.emit(1, f"for x in {a}:")
                g.emit(2, f"{enc}(x, out)")
            unknown()

        def struct_body(mt: MsgType, m: str, path: str) -> None:
            names = g.const(frozenset(f.name for f in mt.fields), "names")
            g.emit(1, f"if not {m}.keys() <= {names}:")
            g.emit(2, f"raise CdrError({path!r} + ': unknown fields ' + "
                      f"', '.join(sorted(set({m}) - {names})))")
            if not mt.fields:
                prim("B", 1, "0")
                return
            for f in mt.fields:
                field(m, f, f"{path}.{f.name}")

        struct_body(self.mt, "v", self.mt.name)
        flush()
        src = "def _encode(v, out):\n" + "\n".join(g.lines) + "\n"
        exec(compile(src, f"<cdr encode {self.mt.name} top={top}>", "exec"), ns)
        fn: Callable[[Mapping[str, Any], bytearray], None] = ns["_encode"]
        return fn


class _LazyElem:
    """The element decoder of a nested type, built on first use."""

    def __init__(self, plan: _Plan, endian: str) -> None:
        self.plan = plan
        self.endian = endian
        self.fn: Callable[[Any, int], tuple[dict[str, Any], int]] | None = None

    def __call__(self, data: Any, pos: int) -> tuple[dict[str, Any], int]:
        if self.fn is None:
            self.fn = self.plan.element_decoder(self.endian)
        return self.fn(data, pos)


class _LazyElemEnc:
    """The element encoder of a nested type (alignment unknown), built on first use."""

    def __init__(self, plan: _Plan) -> None:
        self.plan = plan
        self.fn: Callable[[Mapping[str, Any], bytearray], None] | None = None

    def __call__(self, value: Any, out: bytearray) -> None:
        if self.fn is None:
            self.fn = self.plan._build_encoder(False)
        if not isinstance(value, Mapping):
            raise CdrError(f"{self.plan.mt.name}: expected a mapping, got {type(value).__name__}")
        self.fn(value, out)


# -- validation (the slow path that names the field when the fast encoder fails) ----------------


def _check_value(reg: Registry, mt: MsgType, value: Any, path: str) -> None:
    if not isinstance(value, Mapping):
        raise _fail(path, f"expected a mapping, got {type(value).__name__}")
    unknown = set(value) - {f.name for f in mt.fields}
    if unknown:
        raise _fail(path, f"unknown fields {', '.join(sorted(map(str, unknown)))}")
    for f in mt.fields:
        if f.name not in value:
            continue
        v = value[f.name]
        p = f"{path}.{f.name}"
        if f.type.array:
            _seq_len(v, p, f.type)
            for i, x in enumerate(v):
                _check_scalar(reg, f.type, x, f"{p}[{i}]")
        else:
            _check_scalar(reg, f.type, v, p)


def _check_scalar(reg: Registry, ft: FieldType, v: Any, path: str) -> None:
    if ft.is_nested:
        _check_value(reg, reg.types[ft.base], v, path)
    elif ft.is_string:
        _enc_str(v, path, ft.string_bound)
    elif ft.base == "bool":
        _enc_bool(v, path)
    elif ft.base in ("float32", "float64"):
        try:
            x = float(v)
        except (TypeError, ValueError):
            raise _fail(path, f"expected a float, got {type(v).__name__}") from None
        if isinstance(v, (str, bytes)):
            raise _fail(path, f"expected a float, got {type(v).__name__}")
        if ft.base == "float32" and math.isfinite(x) and abs(x) > _FLT_MAX:
            try:
                struct.pack("<f", x)
            except OverflowError:
                raise _fail(path, f"{x!r} is out of range of float32") from None
    else:
        lo, hi = _INT_RANGES[ft.base]
        try:
            i = v.__index__()
        except (AttributeError, TypeError):
            raise _fail(path, f"expected an int, got {type(v).__name__}") from None
        if not lo <= i <= hi:
            raise _fail(path, f"{i} is out of range of {ft.base} [{lo}, {hi}]")


# -- the public functions ----------------------------------------------------------------------


@cache
def registry() -> Registry:
    """The registry of the definitions under :data:`MSG_DIR` (loaded once)."""
    return Registry.from_dir(MSG_DIR)


def msg_type(name: str) -> MsgType:
    """The definition of the type ``name`` (``"geometry_msgs/msg/Twist"``; ``"pkg/Type"`` is
    accepted too); :class:`UnknownType` if it is not among :func:`known_types`."""
    return registry().get(name)


def known_types() -> tuple[str, ...]:
    """The names of all defined types, sorted (``"pkg/msg/Type"``)."""
    return tuple(sorted(registry().types))


def default(name: str) -> dict[str, Any]:
    """A fresh value of the type with every field at its default (the ``.msg`` default value,
    else 0 / 0.0 / False / ``""``; fixed arrays full of those, sequences empty)."""
    return registry().default(name)


def encode(name: str, value: Mapping[str, Any]) -> bytes:
    """The CDR message (little-endian, with the header ``00 01 00 00``) of ``value``.

    Missing fields take their defaults. :class:`CdrError` naming the field path for a wrong
    type, an int out of range, a float32 out of range, a fixed array of the wrong length, a
    bounded sequence or string over its bound, a string with a NUL, or an unknown field.
    """
    return registry().encode(name, value)


def decode(name: str, data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """The value of the CDR message ``data`` (either byte order) of the type ``name``.

    Up to 3 bytes after the last member are accepted as padding to a multiple of 4 (Fast-CDR
    pads so), and padding bytes are never checked (Fast-CDR leaves them uninitialised);
    :class:`CdrError` for a bad header, truncated bytes, other trailing bytes, a
    string without its NUL or not UTF-8, a count larger than the bytes left.
    """
    return registry().decode(name, data)


def type_hash(name: str) -> str:
    """The RIHS01 type hash of ``name``, computed from the definitions."""
    return registry().type_hash(name)


def type_description(name: str) -> dict[str, Any]:
    """The dict the RIHS01 hash is taken of (see :meth:`Registry.type_description`)."""
    return registry().type_description(name)


def dds_type_name(name: str) -> str:
    """The DDS type name of ``name``: ``"geometry_msgs::msg::dds_::Twist_"``."""
    mt = msg_type(name)
    return f"{mt.package}::msg::dds_::{mt.short}_"
