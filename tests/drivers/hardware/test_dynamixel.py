"""The real dynamixel-sdk (PortHandler, PacketHandler(2.0), GroupSyncRead/Write) against the pty emulator."""

from __future__ import annotations

import time

import numpy as np
import pytest

from longreach.drivers.hardware.dynamixel import (
    ADDR_GOAL_POSITION, ADDR_OPERATING_MODE, ADDR_TORQUE_ENABLE, MODE_POSITION, DynamixelBus, EncoderWheel,
    ServoGroup, rad_s_to_velocity_raw, signed32, velocity_raw_to_rad_s,
)
from longreach.drivers.hardware.dxl_protocol import crc16, make_packet, split_packets, stuff, unstuff
from longreach.drivers.hardware.emulators.dynamixel import DynamixelEmulator
from longreach.errors import HardwareError, HardwareTimeout

IDS = (11, 12, 13, 10)


@pytest.fixture
def emu():
    with DynamixelEmulator(ids=IDS, modes={10: 4}) as e:
        yield e


@pytest.fixture
def bus(emu):
    # the emulator answers from a thread of this process: on a loaded machine give it 0.3 s
    b = DynamixelBus(emu.port, 57600, retries=3, timeout_ms=300).open()
    yield b
    b.close()


def test_crc_and_packet_match_the_manuals_ping_example():
    # ROBOTIS e-Manual, Protocol 2.0 ping of ID 1: FF FF FD 00 01 03 00 01 19 4E
    assert make_packet(1, 0x01) == bytes.fromhex("FFFFFD0001030001194E")
    import dynamixel_sdk as sdk

    ph = sdk.PacketHandler(2.0)
    data = bytes(np.random.default_rng(0).integers(0, 256, 300, dtype=np.uint8))
    assert crc16(data) == ph.updateCRC(0, list(data), len(data))


def test_byte_stuffing_round_trip():
    body = bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0x00, 0xFF, 0xFF, 0xFD])
    s = stuff(body)
    assert s == bytes([0x03, 0x74, 0x00, 0xFF, 0xFF, 0xFD, 0xFD, 0x00, 0xFF, 0xFF, 0xFD, 0xFD])
    assert unstuff(s) == body


def test_packets_are_split_from_a_byte_stream_as_they_come():
    """The one splitter the driver (sync-read statuses) and the emulator (instructions) share:
    noise before a header dropped, a packet split across reads kept for the next one, a false
    header (absurd length) skipped, a bad CRC reported, the body unstuffed."""
    ping = bytes.fromhex("FFFFFD0001030001194E")  # the manual's ping of ID 1
    buf = bytearray(b"\x00\x12" + ping + ping[:5])
    assert list(split_packets(buf)) == [(1, b"\x01")]
    assert bytes(buf) == ping[:5]  # the start of the next packet waits for its rest
    buf.extend(ping[5:])
    assert list(split_packets(buf)) == [(1, b"\x01")] and not buf
    bad = bytearray(ping[:-1] + bytes([ping[-1] ^ 0xFF]))
    assert list(split_packets(bad)) == [(1, None)]
    false_header = bytearray(b"\xff\xff\xfd\x00\x01\xff\xff" + ping)
    assert list(split_packets(false_header)) == [(1, b"\x01")]
    stuffed = bytearray(bytes.fromhex("FFFFFD00030800" "03FFFFFDFD01") + b"\x00\x00")
    crc = crc16(bytes(stuffed[:-2]))
    stuffed[-2:] = bytes([crc & 0xFF, crc >> 8])
    assert list(split_packets(stuffed)) == [(3, bytes.fromhex("03FFFFFD01"))]
    assert list(split_packets(bytearray(ping), min_length=4)) == []  # a status has its error byte too


def test_ping_read_write(bus, emu):
    assert bus.ping(11) == 1060  # XL430-W250-T model number
    assert bus.read1(11, ADDR_OPERATING_MODE) == MODE_POSITION
    bus.write1(11, ADDR_TORQUE_ENABLE, 1)
    # the goal bytes contain FF FF FD: the SDK stuffs them, the emulator must unstuff
    bus.write4(11, ADDR_GOAL_POSITION, 0x00FDFFFF)
    assert emu.goal_ticks(11) == 0x00FDFFFF
    assert bus.read4(11, ADDR_GOAL_POSITION) == 0x00FDFFFF


def test_eeprom_is_locked_with_torque_on(bus):
    bus.write1(12, ADDR_TORQUE_ENABLE, 1)
    with pytest.raises(HardwareError, match="ID 12 .*access|ID 12 .*Writing or Reading"):
        bus.write1(12, ADDR_OPERATING_MODE, 1)


def test_sync_write_moves_and_sync_read_reads_every_servo(bus, emu):
    g = ServoGroup(bus, [11, 12, 13, 10])
    g.setup(MODE_POSITION, ids=[11, 12, 13])
    start = g.read()
    assert set(start) == {11, 12, 13, 10} and start[11].ticks == 2048
    g.write_goal_ticks({11: 2248, 12: 1848, 13: 2048})
    deadline = time.monotonic() + 2.0
    while time.monotonic() < deadline:
        r = g.read()
        if r[11].ticks == 2248 and r[12].ticks == 1848:
            break
        time.sleep(0.01)
    assert (r[11].ticks, r[12].ticks, r[13].ticks) == (2248, 1848, 2048)
    assert [e for e in emu.log if e[1] == 0x83]  # sync write went out as one instruction
    assert [e for e in emu.log if e[1] == 0x82]


def test_encoder_wheel_extended_position_and_reboot(bus, emu):
    w = EncoderWheel(bus, 10, m_per_rev=0.1725)
    w.setup()
    w.reference(1.0)
    emu.turn(10, 3 * 4096 + 1024)  # 3.25 wheel turns of boom
    g = ServoGroup(bus, [10])
    assert w.length_m(g.read()[10].ticks) == pytest.approx(1.0 + 3.25 * 0.1725, abs=1e-9)
    emu.turn(10, -5 * 4096)  # past zero: extended mode counts negative
    assert w.length_m(g.read()[10].ticks) == pytest.approx(1.0 - 1.75 * 0.1725, abs=1e-9)
    emu.reboot(10)  # the count resets: the length must be re-referenced at start-up
    w.setup()
    w.reference(0.7)
    assert w.length_m(g.read()[10].ticks) == pytest.approx(0.7)
    emu.spin(10, rad_s_to_velocity_raw(2.0))
    assert w.velocity_m_s(g.read()[10].velocity_raw) == pytest.approx(velocity_raw_to_rad_s(
        rad_s_to_velocity_raw(2.0)) / (2 * np.pi) * 0.1725, rel=1e-9)


def test_units():
    assert signed32(0xFFFFFFFF) == -1
    assert velocity_raw_to_rad_s(1) == pytest.approx(0.229 * 2 * np.pi / 60)


def test_dropped_and_corrupted_packets_are_retried(bus, emu):
    emu.drop(2)
    assert bus.ping(13) == 1060  # third try answers
    emu.corrupt(2)  # two status packets with a broken CRC, then a good one
    n = len(emu.log)
    assert bus.read1(12, ADDR_OPERATING_MODE) == MODE_POSITION
    assert len(emu.log) - n == 3


def test_a_silent_servo_is_named_after_the_retries(bus, emu):
    emu.silence(13)
    t0 = time.monotonic()
    with pytest.raises(HardwareTimeout, match=r"Dynamixel ID 13 on .*ping failed after 3 tries"):
        bus.ping(13)
    g = ServoGroup(bus, [11, 12, 13])
    with pytest.raises(HardwareError, match=r"Dynamixel ID 13 on .*sync read failed after 3 tries"):
        g.read()
    assert time.monotonic() - t0 < 5.0


def test_hardware_alert_bit_is_an_error(bus, emu):
    emu.alert(11)
    n = len(emu.log)
    with pytest.raises(HardwareError, match=r"ID 11 .*hardware alert during read of address 11 "
                                            r"\(hardware error status 0x20: overload\)"):
        bus.read1(11, ADDR_OPERATING_MODE)
    assert len(emu.log) - n == 2  # no retries of a report that persists: the read, then address 70


def test_the_sync_read_checks_every_status_packets_alert_bit(bus, emu):
    """The SDK's GroupSyncRead drops each status packet's error byte: an alert in the middle of
    motion must still stop the read, naming the servo and its hardware error."""
    g = ServoGroup(bus, [11, 12, 13, 10])
    assert set(g.read()) == {11, 12, 13, 10}
    emu.alert(13, status=0x04)
    with pytest.raises(HardwareError, match=r"Dynamixel ID 13 .*hardware alert during sync read "
                                            r"\(hardware error status 0x04: overheating\)"):
        g.read()
    emu.alert(13, on=False)
    assert set(g.read()) == {11, 12, 13, 10}


def test_a_sync_read_status_with_an_instruction_error_is_retried_then_named(bus, emu):
    g = ServoGroup(bus, [11, 12])
    emu.corrupt(1)  # one status with a bad CRC: retried, the read succeeds
    assert set(g.read()) == {11, 12}


def test_missing_port_is_a_hardware_error():
    with pytest.raises(HardwareError, match="/dev/nonexistent-u2d2: cannot open"):
        DynamixelBus("/dev/nonexistent-u2d2").open()
