"""The CRC of Unitree's low-level messages (`LowCmd_`, `LowState_`), table-driven, with a bitwise reference.

The CRC runs over the message packed as a C struct (natural alignment, little-endian: `unitree_hg.pack`) read
as little-endian uint32 words, all but the last (the crc field itself). Each word is fed most significant bit
first into CRC-32 with polynomial 0x04C11DB7, initial value 0xFFFFFFFF, no reflection and no final xor: the
same as CRC-32/MPEG-2 over the big-endian bytes of the words. Check value of CRC-32/MPEG-2 over the ASCII
bytes "123456789": 0x0376E6E7.

Table-driven forms: by byte positions (`message_crc`, a table per message length), by words
(`message_crc_words`, see `WORD_TABLES`), and by bytes, crc ← (crc << 8) ⊕ T[(crc >> 24) ⊕ byte] per byte,
T[i] = the register after shifting the byte i (in the top 8 bits) through 8 steps of the bitwise form; the
bitwise form per bit: shift left, xor the
polynomial when the bit shifted out differs from the data bit.
"""

from __future__ import annotations

from functools import cache

import numpy as np

POLY = 0x04C11DB7
INIT = 0xFFFFFFFF
CHECK_MPEG2 = 0x0376E6E7   # CRC-32/MPEG-2("123456789")


def _advance(reg: int, bits: int) -> int:
    """The register shifted `bits` steps with zero data bits."""
    for _ in range(bits):
        reg = ((reg << 1) ^ POLY) if reg & 0x80000000 else (reg << 1)
        reg &= 0xFFFFFFFF
    return reg


TABLE = tuple(_advance(i << 24, 8) for i in range(256))
"""T[i]: the register i << 24 after 8 steps (one byte)."""
WORD_TABLES = tuple(tuple(_advance(i << 24, 8 * k) for i in range(256)) for k in (4, 3, 2, 1))
"""For a whole uint32 word at a time ("slicing by 4"): after crc ⊕= word, the register 32 steps on is
T₄[b₃] ⊕ T₃[b₂] ⊕ T₂[b₁] ⊕ T₁[b₀] (b₃ its top byte), Tₖ[i] = the register i << 24 after 8k steps."""


def crc32_mpeg2(data: bytes, crc: int = INIT) -> int:
    """CRC-32/MPEG-2 of `data` (table-driven)."""
    table = TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFFFFFF) ^ table[(crc >> 24) ^ byte]
    return crc


def crc32_mpeg2_bitwise(data: bytes, crc: int = INIT) -> int:
    """The same, one bit at a time (the reference the table is checked against)."""
    for byte in data:
        for bit in range(7, -1, -1):
            top = (crc >> 31) & 1
            crc = (crc << 1) & 0xFFFFFFFF
            if top ^ ((byte >> bit) & 1):
                crc ^= POLY
    return crc


def word_bytes(packed: bytes) -> bytes:
    """The packed message's uint32 words but the last, each as big-endian bytes (the order the CRC takes)."""
    if len(packed) % 4:
        raise ValueError(f"a packed message is whole uint32 words, got {len(packed)} bytes")
    return np.frombuffer(packed, "<u4")[:-1].astype(">u4").tobytes()


@cache
def _position_table(n_bytes: int) -> tuple[int, np.ndarray]:
    """For messages of `n_bytes` (as the CRC takes them): the register the initial value alone leaves, and
    for each byte position j and value v, the register v at j alone leaves (n_bytes × 256). The CRC is linear
    over GF(2) in the initial value and the data, so a message's CRC is the xor of its bytes' entries and the
    initial value's; bit i of n alone leaves POLY shifted n − 1 − i zero steps on."""
    n_bits = 8 * n_bytes
    per_bit = np.empty(n_bits, dtype=np.uint32)
    reg = POLY
    for i in range(n_bits - 1, -1, -1):
        per_bit[i] = reg
        reg = _advance(reg, 1)
    value_bits = np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1).astype(bool)   # (256, 8), MSB first
    by_bit = per_bit.reshape(n_bytes, 8)
    table = np.zeros((n_bytes, 256), dtype=np.uint32)
    for k in range(8):
        table ^= np.where(value_bits[None, :, k], by_bit[:, k, None], np.uint32(0))
    return _advance(INIT, n_bits), table


def message_crc(packed: bytes) -> int:
    """Unitree's CRC of a packed `LowCmd_` / `LowState_` (see the module): the xor of one table entry per
    byte (`_position_table`, one table per message length; vectorised, far quicker in Python than stepping
    a byte or a word at a time)."""
    data = np.frombuffer(word_bytes(packed), np.uint8)
    start, table = _position_table(data.size)
    return int(start ^ np.bitwise_xor.reduce(table[np.arange(data.size), data], initial=np.uint32(0)))


def message_crc_words(packed: bytes) -> int:
    """The same, a word per step (`WORD_TABLES`)."""
    if len(packed) % 4:
        raise ValueError(f"a packed message is whole uint32 words, got {len(packed)} bytes")
    t4, t3, t2, t1 = WORD_TABLES
    crc = INIT
    for word in np.frombuffer(packed, "<u4")[:-1].tolist():
        crc ^= word
        crc = t4[crc >> 24] ^ t3[(crc >> 16) & 0xFF] ^ t2[(crc >> 8) & 0xFF] ^ t1[crc & 0xFF]
    return crc


def message_crc_bitwise(packed: bytes) -> int:
    """The same through the bitwise form, over each uint32 word most significant bit first."""
    crc = INIT
    for word in np.frombuffer(packed, "<u4")[:-1].tolist():
        for bit in range(31, -1, -1):
            top = (crc >> 31) & 1
            crc = (crc << 1) & 0xFFFFFFFF
            if top ^ ((word >> bit) & 1):
                crc ^= POLY
    return crc
