"""Dynamixel Protocol 2.0 packets, as the ROBOTIS e-Manual defines them: one module for both ends.

A packet is ``FF FF FD 00 | id | length (2, little-endian) | instruction | parameters | CRC (2)``,
``length`` counting the instruction, the parameters and the CRC; the CRC-16 (polynomial 0x8005,
init 0, no reflection) covers everything before it; inside the instruction and parameters every
``FF FF FD`` is followed by a stuffed ``FD``. The driver (``dynamixel.py``) reads the status packets
of a sync read here (the SDK's ``GroupSyncRead`` drops their error byte); the pty emulator
(``emulators/dynamixel.py``) reads the host's instructions and writes its statuses here.
"""

from __future__ import annotations

HEADER = bytes([0xFF, 0xFF, 0xFD, 0x00])
INST_STATUS = 0x55
MAX_LENGTH = 1024  # longer than any packet of an XL430's control table: a false header

_CRC_TABLE: list[int] = []


def _make_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, init 0, no reflection): the Protocol 2.0 checksum."""
    global _CRC_TABLE
    if not _CRC_TABLE:
        _CRC_TABLE = _make_table()
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Insert 0xFD after every FF FF FD inside instruction/parameters (header excluded)."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Undo the byte stuffing of a packet body (FF FF FD FD → FF FF FD)."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF \
                and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # skip the stuffed byte
        i += 1
    return bytes(out)


def make_packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete Protocol 2.0 packet (stuffed, with CRC)."""
    body = stuff(bytes([instruction]) + bytes(params))
    length = len(body) + 2
    head = HEADER + bytes([dxl_id, length & 0xFF, length >> 8])
    pkt = head + body
    crc = crc16(pkt)
    return pkt + bytes([crc & 0xFF, crc >> 8])


def status_packet(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    return make_packet(dxl_id, INST_STATUS, bytes([error & 0xFF]) + bytes(params))


def split_packets(buf: bytearray, min_length: int = 3):
    """The complete packets at the front of ``buf``, consumed from it: ``(id, body)`` with the
    unstuffed instruction and parameters as ``body``, or ``None`` for a packet whose CRC is
    wrong. Bytes before a header are dropped, a length below ``min_length`` (3 for an
    instruction, 4 for a status: its error byte) or above ``MAX_LENGTH`` is a false header;
    an incomplete packet stays in ``buf`` for the next read."""
    while True:
        start = buf.find(HEADER)
        if start < 0:
            del buf[:max(0, len(buf) - 3)]  # keep what may be the start of a header
            return
        del buf[:start]
        if len(buf) < 7:
            return
        length = buf[5] | (buf[6] << 8)
        if length < min_length or length > MAX_LENGTH:
            del buf[:1]
            continue
        if len(buf) < 7 + length:
            return
        raw = bytes(buf[:7 + length])
        del buf[:7 + length]
        if crc16(raw[:-2]) != raw[-2] | (raw[-1] << 8):
            yield raw[4], None
            continue
        yield raw[4], unstuff(raw[7:-2])
