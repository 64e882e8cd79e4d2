"""The decoders fuzzed with hypothesis: random and damaged packets never decode, valid ones round-trip exactly.

Each property runs twice: a few thousand cases in the default suite, and >= 10^5 cases per decoder under
`-m slow` (`pytest -m slow tests/test_bridge_fuzz.py`).
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wbc_push.bridge import udp_schema as us
from wbc_push.types import JointCommand, RobotState

N = 29
ROBOT = 0x5EED1234
FAST = settings(max_examples=150, database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow])
SLOW = settings(max_examples=100_000, deadline=None, suppress_health_check=list(HealthCheck))

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


SPECIAL = np.array([0.0, -0.0, 1.0, -1.0, np.finfo(float).max, -np.finfo(float).max, np.finfo(float).tiny,
                    5e-324, -5e-324, 1e300, -1e-300])


def _finite_floats(seed: int, n: int) -> np.ndarray:
    """n finite float64 values from any bit pattern, a tenth of them special values (0, -0, the extremes,
    subnormals), from `seed` (hypothesis draws the seed: one draw instead of n keeps 10^5 cases affordable)."""
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 2**64, n, dtype=np.uint64, endpoint=False).view(np.float64).copy()
    values[~np.isfinite(values)] = 0.0
    special = rng.random(n) < 0.1
    values[special] = rng.choice(SPECIAL, int(special.sum()))
    return values


def vectors(n: int):
    return st.integers(0, 2**63 - 1).map(lambda seed: _finite_floats(seed, n))


@st.composite
def states(draw) -> RobotState:
    v = draw(vectors(11 + 3 * N))
    return RobotState(float(v[0]), v[11: 11 + N], v[11 + N: 11 + 2 * N], v[11 + 2 * N:], v[1:5], v[5:8], v[8:11])


@st.composite
def commands(draw) -> JointCommand:
    v = draw(vectors(5 * N))
    return JointCommand(*(v[i * N: (i + 1) * N] for i in range(5)), draw(st.booleans()))


headers = st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 1), finite)   # session, sequence, stamp


def state_packet(s: RobotState, h) -> bytes:
    return us.encode_state(s, ROBOT, h[0], h[1], h[2])


def command_packet(c: JointCommand, h, answers: int) -> bytes:
    return us.encode_command(c, ROBOT, h[0], h[1], h[2], answers)


def decode(kind: str, data: bytes):
    return us.decode_state(data, ROBOT, N) if kind == "state" else us.decode_command(data, ROBOT, N)


@st.composite
def damaged(draw, packet: bytes) -> bytes:
    """`packet` truncated, extended, or with bytes changed (each change a non-zero xor)."""
    how = draw(st.sampled_from(["truncate", "extend", "flip"]))
    if how == "truncate":
        return packet[: draw(st.integers(0, len(packet) - 1))]
    if how == "extend":
        return packet + draw(st.binary(min_size=1, max_size=64))
    out = bytearray(packet)
    for pos in draw(st.lists(st.integers(0, len(packet) - 1), min_size=1, max_size=8, unique=True)):
        out[pos] ^= draw(st.integers(1, 255))
    return bytes(out)


def resealed(packet: bytearray) -> bytes:
    body = bytes(packet[:-4])
    return body + struct.pack("<I", zlib.crc32(body))


# --- the properties -------------------------------------------------------------------------------------------

def round_trip_state(s: RobotState, h) -> None:
    header, got = us.decode_state(state_packet(s, h), ROBOT, N)
    assert (header.session, header.sequence) == (h[0], h[1]) and header.stamp == h[2]
    for name in ("q", "dq", "tau", "imu_quat", "imu_gyro", "imu_acc"):
        assert getattr(got, name).tobytes() == np.asarray(getattr(s, name), "<f8").tobytes()
    assert got.t == s.t


def round_trip_command(c: JointCommand, h, answers: int) -> None:
    header, got_answers, got = us.decode_command(command_packet(c, h, answers), ROBOT, N)
    assert got_answers == answers and got.safe_fallback == c.safe_fallback and header.sequence == h[1]
    for name in ("q", "dq", "tau", "kp", "kd"):
        assert getattr(got, name).tobytes() == getattr(c, name).tobytes()


def random_bytes_never_decode(kind: str, data: bytes) -> None:
    with pytest.raises(us.PacketError):
        decode(kind, data)


def damaged_never_decodes(kind: str, data: bytes, packet: bytes) -> None:
    assert data != packet
    with pytest.raises(us.PacketError):
        decode(kind, data)


def wrong_fields_with_a_good_crc_never_decode(kind: str, packet: bytes, field: str, value: int) -> None:
    """A header field (or a payload float) wrong, the CRC recomputed: still rejected, for that reason."""
    out = bytearray(packet)
    offsets = {"version": (4, "<H", us.VERSION_BAD), "kind": (6, "<B", us.KIND_BAD), "flags": (7, "<B", us.FLAGS_BAD),
               "robot": (8, "<I", us.ROBOT_BAD), "joints": (28, "<H", us.JOINTS_BAD),
               "reserved": (30, "<H", us.FLAGS_BAD)}
    if field == "nan":
        index = value % ((len(packet) - us.HEADER.size - 4 - (8 if kind == "command" else 0)) // 8)
        start = us.HEADER.size + (8 if kind == "command" else 0) + 8 * index
        out[start: start + 8] = struct.pack("<d", [np.nan, np.inf, -np.inf][value % 3])
        reason = us.NOT_FINITE
    else:
        offset, fmt, reason = offsets[field]
        (current,) = struct.unpack_from(fmt, out, offset)
        bad = value % (1 << (8 * struct.calcsize(fmt)))
        if bad == current:
            bad ^= 1
        struct.pack_into(fmt, out, offset, bad)
    with pytest.raises(us.PacketError) as err:
        decode(kind, resealed(out))
    if not (kind == "state" and field == "kind" and bad == us.KIND_COMMAND) and field != "joints":
        assert err.value.reason == reason
    else:
        assert err.value.reason in (reason, us.LENGTH)


def sequence_filter_never_goes_back(events) -> None:
    f = us.SequenceFilter()
    last: dict[int, int] = {}
    current = None
    for session, sequence in events:
        header = us.Header(us.KIND_STATE, ROBOT, session, sequence, 0.0, N)
        accepted = f.accept(header)
        if session != current:
            assert accepted
            current = session
        elif accepted:
            assert 0 < (sequence - last[session]) % 2**32 < 2**31
        else:
            assert sequence == last[session] or (sequence - last[session]) % 2**32 >= 2**31
        if accepted:
            last[session] = sequence


# --- the default suite and the slow one --------------------------------------------------------------------

fields = st.sampled_from(["version", "kind", "flags", "robot", "joints", "reserved", "nan"])
events = st.lists(st.tuples(st.integers(0, 2), st.integers(0, 2**32 - 1) | st.integers(0, 20)), max_size=50)


kinds = pytest.mark.parametrize("kind", ["state", "command"])


def packet_of(kind: str, s: RobotState, c: JointCommand, h) -> bytes:
    return state_packet(s, h) if kind == "state" else command_packet(c, h, 3)


@FAST
@given(states(), headers)
def test_state_round_trip(s, h):
    round_trip_state(s, h)


@FAST
@given(commands(), headers, st.integers(-1, 2**31 - 1))
def test_command_round_trip(c, h, answers):
    round_trip_command(c, h, answers)


@kinds
@FAST
@given(data=st.binary(max_size=2 * us.command_size(N)))
def test_random_bytes(kind, data):
    random_bytes_never_decode(kind, data)


@kinds
@FAST
@given(data=st.data(), s=states(), c=commands(), h=headers)
def test_damaged_packets(kind, data, s, c, h):
    packet = packet_of(kind, s, c, h)
    damaged_never_decodes(kind, data.draw(damaged(packet)), packet)


@kinds
@FAST
@given(s=states(), c=commands(), h=headers, field=fields, value=st.integers(0, 2**32 - 1))
def test_wrong_fields(kind, s, c, h, field, value):
    wrong_fields_with_a_good_crc_never_decode(kind, packet_of(kind, s, c, h), field, value)


@FAST
@given(events)
def test_sequence_filter(ev):
    sequence_filter_never_goes_back(ev)


CASES = ("valid", "random", "damaged", "fields")
counts: dict[str, dict[str, int]] = {"state": dict.fromkeys(CASES, 0), "command": dict.fromkeys(CASES, 0)}


@pytest.mark.slow
@kinds
@SLOW
@given(data=st.data(), case=st.sampled_from(CASES), s=states(), c=commands(), h=headers)
def test_slow_decoder(kind, data, case, s, c, h):
    """>= 10^5 cases for each decoder: valid packets round-trip exactly, random bytes, damaged packets and
    packets with a wrong field under a good CRC never decode (a crash would be any other exception)."""
    counts[kind][case] += 1
    packet = packet_of(kind, s, c, h)
    if case == "valid":
        round_trip_state(s, h) if kind == "state" else round_trip_command(c, h, 3)
    elif case == "random":
        random_bytes_never_decode(kind, data.draw(st.binary(max_size=2 * us.command_size(N))))
    elif case == "damaged":
        damaged_never_decodes(kind, data.draw(damaged(packet)), packet)
    else:
        wrong_fields_with_a_good_crc_never_decode(kind, packet, data.draw(fields), data.draw(st.integers(0, 2**32 - 1)))


@pytest.mark.slow
def test_slow_decoder_counts():
    """Runs after the two above (file order): prints how many cases each decoder took, of each kind."""
    print(f"\nfuzz cases per decoder: {counts}")
    for kind, cases in counts.items():
        if sum(cases.values()):
            assert sum(cases.values()) >= 100_000, kind


# --- Unitree's messages: the decoders of unitree_map (CRC and finiteness checked before anything is used) -----

def _unitree():
    pytest.importorskip("cyclonedds")
    from wbc_push.bridge import unitree_hg as hg
    from wbc_push.bridge import unitree_map as um
    from wbc_push.robot import UnitreeSpec

    return hg, um, UnitreeSpec("unitree_hg", 0, 1, tuple(range(N)), 0.001, 5)


def _message(hg, cls, seed: int, special: bool):
    """Any message from seeded random bytes; its floats finite unless `special` (then some NaN, inf)."""
    rng = np.random.default_rng(seed)
    values = list(hg.unpack_values(cls, rng.bytes(hg.c_layout(cls).size)))
    values = [(float("nan") if special and rng.random() < 0.02 else 0.25) if isinstance(v, float)
              and (not math.isfinite(v) or (special and rng.random() < 0.005)) else v for v in values]
    return hg.from_values(cls, values)


def unitree_case(kind: str, case: str, seed: int) -> None:
    hg, um, spec = _unitree()
    cls = hg.LowState_ if kind == "lowstate" else hg.LowCmd_
    decode = (lambda m: um.state_from_lowstate(m, spec)) if kind == "lowstate" else \
        (lambda m: um.command_from_lowcmd(m, spec, None))
    message = _message(hg, cls, seed, special=case == "sealed")
    if case == "random":                   # a random crc field: rejected (a 2^-32 chance it is right)
        if um.crc_ok(message, cls):
            return
        with pytest.raises(um.UnitreeMessageError, match="crc"):
            decode(message)
        return
    um.seal(message)
    if kind == "lowstate":       # what the decoder reads (a NaN elsewhere, in rpy or ddq, is never used)
        imu = message.imu_state
        used = [*imu.quaternion, *imu.gyroscope, *imu.accelerometer] + [
            getattr(message.motor_state[i], f) for i in spec.motor_index for f in ("q", "dq", "tau_est")]
    else:
        used = [getattr(message.motor_cmd[i], f) for i in spec.motor_index for f in ("q", "dq", "tau", "kp", "kd")]
    used_finite = all(math.isfinite(v) for v in used if isinstance(v, float))
    if case == "sealed" and not used_finite:
        with pytest.raises(um.UnitreeMessageError, match="not finite"):
            decode(message)
        return
    got = decode(message)                  # a sealed message of finite numbers decodes, exactly
    wire = cls.deserialize(message.serialize())
    again = decode(wire)
    if kind == "lowstate":
        assert got.t == message.tick * 0.001
        np.testing.assert_array_equal(got.q, [message.motor_state[i].q for i in range(N)])
        np.testing.assert_array_equal(again.q, got.q)
    else:
        command, answers = got
        assert answers == (-1 if message.reserve[0] == 0xFFFFFFFF else message.reserve[0])
        np.testing.assert_array_equal(command.q, [message.motor_cmd[i].q for i in range(N)])
        np.testing.assert_array_equal(again[0].q, command.q)


unitree_kinds = pytest.mark.parametrize("kind", ["lowstate", "lowcmd"])
UNITREE_CASES = ("random", "valid", "sealed")


@unitree_kinds
@settings(max_examples=60, deadline=None, database=None)
@given(case=st.sampled_from(UNITREE_CASES), seed=st.integers(0, 2**32 - 1))
def test_unitree_decoders(kind, case, seed):
    unitree_case(kind, case, seed)


unitree_counts: dict[str, int] = {"lowstate": 0, "lowcmd": 0}


@pytest.mark.slow
@unitree_kinds
@settings(max_examples=100_000, deadline=None, suppress_health_check=list(HealthCheck))
@given(case=st.sampled_from(UNITREE_CASES), seed=st.integers(0, 2**32 - 1))
def test_slow_unitree_decoders(kind, case, seed):
    unitree_counts[kind] += 1
    unitree_case(kind, case, seed)


@pytest.mark.slow
def test_slow_unitree_counts():
    print(f"\nunitree fuzz cases per decoder: {unitree_counts}")
    for kind, count in unitree_counts.items():
        if count:
            assert count >= 100_000, kind
