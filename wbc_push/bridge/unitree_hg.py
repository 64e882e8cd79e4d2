"""Unitree's `unitree_hg` low-level messages (G1, H1-2) as Cyclone DDS IDL types, written here.

Type names and field order are Unitree's (`unitree_hg::msg::dds_::LowCmd_` etc., unitree_sdk2_python's IDL);
the `[dds]` extra (cyclonedds 11.x) provides the IDL machinery. `c_layout` derives a type's packed C layout
(natural alignment, little-endian) from its fields, which is what the CRC runs over: `LowCmd_` packs to 1004
bytes, `LowState_` to 2092 (`tests/test_bridge_unitree.py` checks sizes and offsets against a `struct`
layout written independently). `pack` / `unpack` convert between a message and those bytes.
"""

# (no `from __future__ import annotations`: cyclonedds reads the field annotations as objects)

import struct
import typing
from dataclasses import dataclass, fields
from functools import cache

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, int16, uint8, uint32

MOTORS = 35     # the IDL's fixed motor array length (the G1 29-DoF uses slots 0..28)


@dataclass
class MotorCmd_(IdlStruct, typename="unitree_hg.msg.dds_.MotorCmd_"):
    mode: uint8          # 1 = enable, 0 = disable
    q: float32
    dq: float32
    tau: float32
    kp: float32
    kd: float32
    reserve: uint32


@dataclass
class LowCmd_(IdlStruct, typename="unitree_hg.msg.dds_.LowCmd_"):
    mode_pr: uint8       # 0 = PR (serial pitch/roll for ankles and waist), 1 = AB
    mode_machine: uint8  # echo of LowState_.mode_machine
    motor_cmd: array[MotorCmd_, MOTORS]
    reserve: array[uint32, 4]
    crc: uint32


@dataclass
class IMUState_(IdlStruct, typename="unitree_hg.msg.dds_.IMUState_"):
    quaternion: array[float32, 4]     # (w, x, y, z)
    gyroscope: array[float32, 3]
    accelerometer: array[float32, 3]
    rpy: array[float32, 3]
    temperature: int16


@dataclass
class MotorState_(IdlStruct, typename="unitree_hg.msg.dds_.MotorState_"):
    mode: uint8
    q: float32
    dq: float32
    ddq: float32
    tau_est: float32
    temperature: array[int16, 2]
    vol: float32
    sensor: array[uint32, 2]
    motorstate: uint32
    reserve: array[uint32, 4]


@dataclass
class LowState_(IdlStruct, typename="unitree_hg.msg.dds_.LowState_"):
    version: array[uint32, 2]
    mode_pr: uint8
    mode_machine: uint8
    tick: uint32
    imu_state: IMUState_
    motor_state: array[MotorState_, MOTORS]
    wireless_remote: array[uint8, 40]
    reserve: array[uint32, 4]
    crc: uint32


# --- the packed C layout ---------------------------------------------------------------------------------------

_PRIMITIVES = {uint8: "B", uint32: "I", int16: "h", float32: "f"}


@dataclass(frozen=True)
class Layout:
    """A type's packed C layout: the `struct` format (explicit padding, '<'), its size, its alignment, and
    the byte offset of every field path ("motor_cmd[1].q", "crc", ...)."""

    format: str
    size: int
    align: int
    offsets: dict[str, int]


def _element(annotation: object) -> tuple[object, int] | None:
    """(element type, length) of an `array[T, n]` annotation, else None."""
    holder = getattr(annotation, "__metadata__", None)
    if holder:
        inner = holder[0]
        if hasattr(inner, "subtype") and hasattr(inner, "length"):
            return inner.subtype, inner.length
    return None


def _join(prefix: str, path: str) -> str:
    """A field path: "motor_cmd" + "[1]" -> "motor_cmd[1]", "[1]" + "q" -> "[1].q"."""
    if not path:
        return prefix
    return prefix + (path if path.startswith("[") else "." + path)


def _field_layout(annotation: object) -> tuple[str, int, int, dict[str, int]]:
    """(format without padding before it, size, alignment, offsets inside) of one field's type."""
    for prim, code in _PRIMITIVES.items():
        if annotation is prim:
            size = struct.calcsize("<" + code)
            return code, size, size, {}
    arr = _element(annotation)
    if arr is not None:
        sub, n = arr
        fmt, size, align, inner = _field_layout(sub)
        offsets = {_join(f"[{i}]", path): i * size + off for i in range(n) for path, off in {"": 0, **inner}.items()}
        return fmt * n, size * n, align, offsets
    layout = c_layout(annotation)
    return layout.format[1:], layout.size, layout.align, layout.offsets


@cache
def c_layout(cls: type) -> Layout:
    """The packed C layout of an IDL struct: each field at the next multiple of its alignment (a primitive's
    size, a struct's largest member's), the struct's size a multiple of its alignment."""
    hints = typing.get_type_hints(cls, include_extras=True)
    fmt, offset, align, offsets = "<", 0, 1, {}
    for f in fields(cls):
        code, size, field_align, inner = _field_layout(hints[f.name])
        pad = -offset % field_align
        fmt += f"{pad}x" if pad else ""
        offset += pad
        offsets[f.name] = offset
        offsets.update({_join(f.name, path): offset + off for path, off in inner.items()})
        fmt += code
        offset += size
        align = max(align, field_align)
    pad = -offset % align
    fmt += f"{pad}x" if pad else ""
    return Layout(fmt, offset + pad, align, offsets)


def _cdr_fields(cls: type, offset: int) -> tuple[str, int]:
    """The CDR body format of `cls` from `offset` (bytes after the 4-byte header): every primitive at the next
    multiple of its own size, no padding at a struct's end (what the serializer does)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    fmt = ""
    for f in fields(cls):
        part, offset = _cdr_field(hints[f.name], offset)
        fmt += part
    return fmt, offset


def _cdr_field(annotation: object, offset: int) -> tuple[str, int]:
    for prim, code in _PRIMITIVES.items():
        if annotation is prim:
            size = struct.calcsize("<" + code)
            pad = -offset % size
            return (f"{pad}x" if pad else "") + code, offset + pad + size
    arr = _element(annotation)
    if arr is not None:
        sub, n = arr
        fmt = ""
        for _ in range(n):
            part, offset = _cdr_field(sub, offset)
            fmt += part
        return fmt, offset
    return _cdr_fields(annotation, offset)


@cache
def cdr_layout(cls: type) -> struct.Struct:
    """The little-endian CDR body of `cls` as one `struct.Struct`."""
    fmt, _ = _cdr_fields(cls, 0)
    return struct.Struct("<" + fmt)


def _flatten(value: object, out: list) -> None:
    if isinstance(value, bytes | bytearray):
        out.extend(value)
    elif isinstance(value, list | tuple):
        for item in value:
            _flatten(item, out)
    elif hasattr(value, "__dataclass_fields__"):
        for f in fields(value):
            _flatten(getattr(value, f.name), out)
    else:
        out.append(value)


def flat_values(message: object) -> list:
    """Every primitive value of a message in field order, depth first (any IDL struct; slow: see `pack`)."""
    values: list = []
    _flatten(message, values)
    return values


def _lowcmd_values(m: LowCmd_) -> list:
    out = [m.mode_pr, m.mode_machine]
    for c in m.motor_cmd:
        out += (c.mode, c.q, c.dq, c.tau, c.kp, c.kd, c.reserve)
    return [*out, *m.reserve, m.crc]


def _lowstate_values(m: LowState_) -> list:
    imu = m.imu_state
    out = [*m.version, m.mode_pr, m.mode_machine, m.tick, *imu.quaternion, *imu.gyroscope, *imu.accelerometer,
           *imu.rpy, imu.temperature]
    for s in m.motor_state:
        out += (s.mode, s.q, s.dq, s.ddq, s.tau_est, *s.temperature, s.vol, *s.sensor, s.motorstate, *s.reserve)
    return [*out, *m.wireless_remote, *m.reserve, m.crc]


_FAST_VALUES = {LowCmd_: _lowcmd_values, LowState_: _lowstate_values}


def _fast_serialize(self: IdlStruct, buffer: object = None, endianness: object = None,
                    use_version_2: bool | None = None) -> bytes:
    """`serialize` of `LowCmd_` and `LowState_` through one precomputed `struct` format (`cdr_layout`) instead
    of cyclonedds's per-field machine (~3-6 ms per message here, more than a 2 ms tick): the same bytes,
    checked against the library's own serializer in `tests/test_bridge_unitree.py`, for little-endian XCDR1
    (what a DataWriter of these types writes). Anything else (XCDR2, a given buffer, big-endian) goes to
    cyclonedds."""
    from cyclonedds.idl._support import Endianness

    idl = type(self).__idl__
    if not idl._populated:
        idl.populate()
    version_2 = idl.default_version == 2 if use_version_2 is None else use_version_2
    if buffer is not None or version_2 or endianness not in (None, Endianness.Little) \
            or Endianness.native() is not Endianness.Little:
        return IdlStruct.serialize(self, buffer=buffer, endianness=endianness, use_version_2=use_version_2)
    values = _FAST_VALUES[type(self)](self)
    return bytes((0, 1 | idl.xcdrv1_head, 0, 0)) + cdr_layout(type(self)).pack(*values)


def _lowcmd_from(v: tuple) -> LowCmd_:
    motors = [MotorCmd_(*v[2 + 7 * i: 9 + 7 * i]) for i in range(MOTORS)]
    end = 2 + 7 * MOTORS
    return LowCmd_(v[0], v[1], motors, list(v[end: end + 4]), v[end + 4])


def _lowstate_from(v: tuple) -> LowState_:
    imu = IMUState_(list(v[5:9]), list(v[9:12]), list(v[12:15]), list(v[15:18]), v[18])
    motors = []
    for i in range(MOTORS):
        m = v[19 + 15 * i: 34 + 15 * i]
        motors.append(MotorState_(m[0], m[1], m[2], m[3], m[4], [m[5], m[6]], m[7], [m[8], m[9]], m[10],
                                  list(m[11:15])))
    end = 19 + 15 * MOTORS
    return LowState_(list(v[0:2]), v[2], v[3], v[4], imu, motors, bytes(v[end: end + 40]),
                     list(v[end + 40: end + 44]), v[end + 44])


_FROM_VALUES = {LowCmd_: _lowcmd_from, LowState_: _lowstate_from}


def values_of(message: LowCmd_ | LowState_, cls: type | None = None) -> list:
    """The flat field values of a `LowCmd_` / `LowState_` (hand-written field lists; `flat_values` is the
    generic, slower form, and the tests check they agree)."""
    return _FAST_VALUES[type(message) if cls is None else cls](message)


def from_values(cls: type, values: typing.Sequence) -> LowCmd_ | LowState_:
    """A `LowCmd_` / `LowState_` from its flat field values (`unpack` is the generic, slower form)."""
    return _FROM_VALUES[cls](tuple(values))
_XCDR1_LE = bytes((0, 1, 0, 0))


def _fast_deserialize(cls: type, data: bytes, has_header: bool = True, use_version_2: bool | None = None) -> object:
    """`deserialize` of `LowCmd_` and `LowState_`: a little-endian XCDR1 sample of the exact size is unpacked
    with `cdr_layout` (checked against cyclonedds's own deserializer in the tests); anything else goes to
    cyclonedds."""
    body = cdr_layout(cls)
    if has_header and use_version_2 is None and len(data) == 4 + body.size and bytes(data[:4]) == _XCDR1_LE:
        return _FROM_VALUES[cls](body.unpack_from(data, 4))
    return cls.__idl__.deserialize(data, has_header=has_header, use_version_2=use_version_2)


LowCmd_.serialize = _fast_serialize      # type: ignore[method-assign]
LowState_.serialize = _fast_serialize    # type: ignore[method-assign]
LowCmd_.deserialize = classmethod(_fast_deserialize)     # type: ignore[method-assign, assignment]
LowState_.deserialize = classmethod(_fast_deserialize)   # type: ignore[method-assign, assignment]


def pack(message: LowCmd_ | LowState_, cls: type | None = None) -> bytes:
    """The message as its packed C struct (the bytes the CRC runs over), laid out as `cls` (default: the
    message's class; a DataReader in another process than the writer hands out samples of a class of its own
    making, whose annotations cannot be laid out: its users name the class). `LowCmd_` and `LowState_` are
    flattened by hand-written field lists (a tick's budget is 2 ms), checked against `flat_values` in the tests."""
    cls = type(message) if cls is None else cls
    values = _FAST_VALUES.get(cls, flat_values)(message)
    return struct.pack(c_layout(cls).format, *values)


def unpack_values(cls: type, data: bytes) -> tuple:
    """The flat field values of a packed `cls` (in field order); a `struct.error` for the wrong length."""
    return struct.unpack(c_layout(cls).format, data)


def _build(cls: type, values: typing.Iterator) -> object:
    hints = typing.get_type_hints(cls, include_extras=True)
    kwargs = {}
    for f in fields(cls):
        kwargs[f.name] = _build_field(hints[f.name], values)
    return cls(**kwargs)


def _build_field(annotation: object, values: typing.Iterator) -> object:
    if annotation in _PRIMITIVES:
        return next(values)
    arr = _element(annotation)
    if arr is not None:
        sub, n = arr
        items = [_build_field(sub, values) for _ in range(n)]
        return bytes(items) if sub is uint8 else items      # cyclonedds holds a uint8 array as bytes
    return _build(annotation, values)


def unpack(cls: type, data: bytes) -> LowCmd_ | LowState_:
    """A message from its packed C struct (`pack`'s inverse); a `struct.error` for the wrong length."""
    return _build(cls, iter(unpack_values(cls, data)))  # type: ignore[return-value]


# The layouts are read from the classes' annotations now, at import: cyclonedds rewrites what the classes
# carry once its (de)serializer is built (a type first seen from a reader failed to lay out afterwards).
for _cls in (LowCmd_, LowState_):
    c_layout(_cls)
    cdr_layout(_cls)
