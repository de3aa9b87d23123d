"""CubeMars AK frames bit for bit, and motors driven through the emulator on python-can's virtual bus."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest

from longreach.drivers.hardware.cubemars import (
    AKBus, AKMotor, DEFAULT_MODELS, ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO, arbitration_id, float_to_uint,
    pack_command, pack_reply, uint_to_float, unpack_command, unpack_reply,
)
from longreach.drivers.hardware.emulators.ak_motor import AKMotorEmulator
from longreach.errors import ConfigError, HardwareError, HardwareTimeout

AK70 = DEFAULT_MODELS["AK70-10"]


def test_special_frames_are_seven_ff_then_the_code():
    assert ENTER_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFC")
    assert EXIT_MOTOR_MODE == bytes.fromhex("FFFFFFFFFFFFFFFD")
    assert SET_ZERO == bytes.fromhex("FFFFFFFFFFFFFFFE")


# The manufacturer's MIT-mode ranges, typed here from TMotorCANControl's ``MIT_Params``
# (neurobionics/TMotorCANControl, src/TMotorCANControl/mit_can.py; "Thresholds are in the
# datasheet for the motor on cubemars.com"): (P_max, V_max, T_max, Kp_max, Kd_max).
VENDOR = {"AK60-6": (12.5, 50.0, 15.0, 500.0, 5.0), "AK70-10": (12.5, 50.0, 25.0, 500.0, 5.0),
          "AK80-9": (12.5, 50.0, 18.0, 500.0, 5.0), "AK10-9": (12.5, 50.0, 65.0, 500.0, 5.0),
          "AK80-6": (12.5, 76.0, 12.0, 500.0, 5.0), "AK80-64": (12.5, 8.0, 144.0, 500.0, 5.0)}


def vendor_decode(data: bytes, model: str):
    """An independent decoder of an MIT reply, from the documented formula: bytes 1–2 position
    (16 bits), 3 and the high nibble of 4 velocity (12), the low nibble of 4 and 5 torque (12),
    x = u·(max − min)/(2^bits − 1) + min; byte 6 temperature as an unsigned byte, 7 error."""
    P, V, T, _, _ = VENDOR[model]
    u16 = data[1] * 256 + data[2]
    v12 = data[3] * 16 + data[4] // 16
    t12 = (data[4] % 16) * 256 + data[5]
    return (u16 * 2 * P / 65535 - P, v12 * 2 * V / 4095 - V, t12 * 2 * T / 4095 - T, data[6], data[7])


def test_model_table_is_the_manufacturers():
    for name, (P, V, T, KP, KD) in VENDOR.items():
        m = DEFAULT_MODELS[name]
        assert (m.p_max, m.v_max, m.t_max, m.kp_max, m.kd_max) == (P, V, T, KP, KD), name
        assert m.temperature == "uint8"


def test_replies_decode_like_the_documented_formula_for_every_model():
    rng = np.random.default_rng(5)
    for name in VENDOR:
        for _ in range(200):
            data = bytes(rng.integers(0, 256, 8, dtype=np.uint8).tolist())
            r = unpack_reply(data, DEFAULT_MODELS[name])
            p, v, t, temp, err = vendor_decode(data, name)
            assert (r.p, r.v, r.t) == pytest.approx((p, v, t), abs=1e-9), (name, data.hex())
            assert (r.temperature_c, r.error) == (temp, err)


def test_an_overheating_motor_reads_hot_not_frozen():
    # 0xC8 = 200 °C unsigned (the manufacturer's reading); a signed reading said −56 °C
    r = unpack_reply(bytes([1, 0x80, 0, 0x80, 0x08, 0, 0xC8, 0]), DEFAULT_MODELS["AK60-6"])
    assert r.temperature_c == 200


def test_the_robot_file_overrides_the_table_field_by_field(robot_file):
    from longreach.drivers.hardware.config import parse_hardware
    from longreach.robot import Robot

    robot = Robot.load(robot_file)
    table = dict(robot.extra["hardware"])
    table["can"] = dict(table.get("can", {}), models={"AK60-6": {"v_max_rad_s": 45.0, "temperature": "int8"},
                                                      "AK99-1": {"v_max_rad_s": 30.0, "t_max_nm": 3.0}})
    cfg = parse_hardware(robot, table=table)
    m = cfg.can.models["AK60-6"]
    assert (m.v_max, m.t_max, m.p_max, m.temperature) == (45.0, 15.0, 12.5, "int8")  # the rest from the table
    assert unpack_reply(bytes([1, 0x80, 0, 0x80, 0x08, 0, 0xC8, 0]), m).temperature_c == -56
    assert (cfg.can.models["AK99-1"].v_max, cfg.can.models["AK99-1"].kp_max) == (30.0, 500.0)
    assert cfg.can.models["AK80-9"] == DEFAULT_MODELS["AK80-9"]
    for bad, match in (({"AK60-6": {"v_max": 45.0}}, "unknown key"), ({"AK60-6": {"temperature": "signed"}}, "int8"),
                       ({"AK99-1": {"v_max_rad_s": 30.0}}, "t_max_nm"), ({"AK60-6": {"t_max_nm": -1}}, "positive")):
        table["can"] = {"models": bad}
        with pytest.raises(ConfigError, match=match):
            parse_hardware(robot, table=table)


def test_the_giraf_robot_file_uses_the_manufacturers_ranges(robot_file):
    from longreach.drivers.hardware.config import parse_hardware
    from longreach.robot import Robot

    cfg = parse_hardware(Robot.load(robot_file))
    for name in ("AK60-6", "AK70-10", "AK80-9"):
        m = cfg.can.models[name]
        assert (m.p_max, m.v_max, m.t_max, m.kp_max, m.kd_max) == VENDOR[name]


def test_float_to_uint_formula_and_clamping():
    # int((x - min)(2^bits - 1)/(max - min)): 0 in ±12.5 on 16 bits = int(32767.5)
    assert float_to_uint(0.0, -12.5, 12.5, 16) == 32767
    assert float_to_uint(12.5, -12.5, 12.5, 16) == 65535
    assert float_to_uint(-12.5, -12.5, 12.5, 16) == 0
    assert float_to_uint(99.0, -12.5, 12.5, 16) == 65535  # clamped
    assert float_to_uint(-99.0, -12.5, 12.5, 16) == 0
    assert float_to_uint(1.0, -50, 50, 12) == int(51 * 4095 / 100)
    assert float_to_uint(250.0, 0, 500, 12) == 2047
    assert uint_to_float(4095, 0.0, 5.0, 12) == pytest.approx(5.0)


def test_legacy_command_bit_packing_known_bytes():
    # p = 0 → 0x7FFF, v = 0 → 0x7FF, kp = 0, kd = 0, t = 0 → 0x7FF
    assert pack_command(0, 0, 0, 0, 0, AK70) == bytes([0x7F, 0xFF, 0x7F, 0xF0, 0x00, 0x00, 0x07, 0xFF])
    assert pack_command(12.5, 50, 500, 5, 25, AK70) == bytes([0xFF] * 8)
    assert pack_command(-12.5, -50, 0, 0, -25, AK70) == bytes(8)
    # kp alone (0xFFF) lands in the low nibble of byte 3 and all of byte 4
    assert pack_command(-12.5, -50, 500, 0, -25, AK70) == bytes([0, 0, 0, 0x0F, 0xFF, 0, 0, 0])
    # kd alone (0xFFF): byte 5 and the high nibble of byte 6
    assert pack_command(-12.5, -50, 0, 5, -25, AK70) == bytes([0, 0, 0, 0, 0, 0xFF, 0xF0, 0])


def test_v3_field_order_kp_kd_p_v_t():
    assert pack_command(0, 0, 500, 0, 0, AK70, "v3") == bytes([0xFF, 0xF0, 0x00, 0x7F, 0xFF, 0x7F, 0xF7, 0xFF])
    assert pack_command(-12.5, -50, 0, 5, -25, AK70, "v3") == bytes([0x00, 0x0F, 0xFF, 0, 0, 0, 0, 0])


def test_arbitration_ids():
    assert arbitration_id(1, "legacy") == (1, False)
    assert arbitration_id(1, "v3") == (0x801, True)  # (MIT mode 8 << 8) | id
    assert arbitration_id(0x68, "v3") == ((8 << 8) | 0x68, True)
    with pytest.raises(ConfigError):
        arbitration_id(1, "v9")


@pytest.mark.parametrize("protocol", ["legacy", "v3"])
def test_command_round_trip_within_one_lsb(protocol):
    rng = np.random.default_rng(3)
    m = AK70
    for _ in range(200):
        p, v, kp, kd, t = rng.uniform([-12.5, -50, 0, 0, -25], [12.5, 50, 500, 5, 25])
        out = unpack_command(pack_command(p, v, kp, kd, t, m, protocol), m, protocol)
        lsb = np.array([25 / 65535, 100 / 4095, 500 / 4095, 5 / 4095, 50 / 4095])
        assert np.all(np.abs(np.array(out) - [p, v, kp, kd, t]) <= lsb + 1e-12)


def test_reply_layout_known_bytes():
    r = unpack_reply(bytes([0x02, 0x80, 0x00, 0x80, 0x08, 0x00, 41, 3]), AK70)
    assert r.driver_id == 2
    assert r.p == pytest.approx(32768 * 25 / 65535 - 12.5)
    assert r.v == pytest.approx(2048 * 100 / 4095 - 50)
    assert r.t == pytest.approx(2048 * 50 / 4095 - 25)
    assert (r.temperature_c, r.error, r.error_text) == (41, 3, "over-voltage")
    d = pack_reply(5, 1.0, -2.0, 3.0, 35, 0, AK70)
    back = unpack_reply(d, AK70)
    assert back.driver_id == 5 and back.error == 0 and back.temperature_c == 35
    assert back.p == pytest.approx(1.0, abs=25 / 65535)
    assert back.v == pytest.approx(-2.0, abs=100 / 4095)


def test_error_codes_are_named():
    from longreach.drivers.hardware.cubemars import ERROR_CODES

    assert [ERROR_CODES[i] for i in range(1, 7)] == [
        "over-temperature", "over-current", "over-voltage", "under-voltage", "encoder fault",
        "phase-current unbalance"]


@pytest.fixture
def channel():
    return f"test-ak-{uuid.uuid4().hex[:8]}"


def _open(channel, timeout_s=0.05):
    return AKBus.open("virtual", channel, timeout_s=timeout_s)


@pytest.mark.parametrize("protocol", ["legacy", "v3"])
def test_position_based_velocity_control_tracks_through_the_emulator(channel, protocol):
    with AKMotorEmulator(channel, 2, AK70, protocol, p0=0.3):
        bus = _open(channel)
        try:
            m = AKMotor(bus, 2, AK70, protocol, "pitch")
            r = m.enter_motor_mode()
            assert r.driver_id == 2 and r.p == pytest.approx(0.3, abs=1e-3)
            target, dt, w = r.p, 0.01, 1.0
            p0 = r.p
            last = t0 = time.monotonic()
            t_end = last + 0.5
            gap = 0.0
            while time.monotonic() < t_end:  # eq. 2: θ_{t+1} = θ_t + Δt·θ̇_ref
                now = time.monotonic()
                gap = now - last
                target += w * gap  # the Δt that really passed (a loaded machine is late)
                last = now
                r = m.command(target, w, 60.0, 2.0)
                time.sleep(dt)
            err = target - r.p
            # first-order lag only, plus the step the last command took after a late wake-up (the
            # emulator answers it at once: a thread starved for 80 ms sends a target 80 ms ahead)
            assert abs(err) < 0.05 + w * gap, (err, gap)
            # the joint turned at the commanded rate (the mean over the run: between two late
            # commands a real MIT motor settles on its last target, so the instant's v says little)
            assert (r.p - p0) / (last - t0) == pytest.approx(w, abs=0.15)
            assert r.t != 0.0
            m.exit_motor_mode()
        finally:
            bus.shutdown()


def test_velocity_mode_and_wrapped_position(channel):
    with AKMotorEmulator(channel, 3, DEFAULT_MODELS["AK60-6"], p0=12.0) as emu:
        bus = _open(channel)
        try:
            m = AKMotor(bus, 3, DEFAULT_MODELS["AK60-6"])
            m.enter_motor_mode()
            for _ in range(40):
                r = m.command(0.0, 10.0, 0.0, 2.0)
                time.sleep(0.01)
            assert emu.p > 12.5  # past the MIT range on the motor …
            assert -12.5 <= r.p < 12.5  # … the reply wraps
            assert r.v == pytest.approx(10.0, abs=0.5)
        finally:
            bus.shutdown()


def test_can_timeout_names_the_motor(channel):
    with AKMotorEmulator(channel, 1, AK70) as emu:
        bus = _open(channel, timeout_s=0.03)
        try:
            m = AKMotor(bus, 1, AK70, name="theta1")
            m.enter_motor_mode()
            emu.silence()
            t0 = time.monotonic()
            with pytest.raises(HardwareTimeout, match=r"theta1 \(id 1\) did not answer within 30 ms"):
                m.command(0, 0, 10, 1)
            assert time.monotonic() - t0 < 1.0
        finally:
            bus.shutdown()


def test_motor_error_code_raises_with_its_meaning(channel):
    with AKMotorEmulator(channel, 1, AK70) as emu:
        bus = _open(channel)
        try:
            m = AKMotor(bus, 1, AK70, name="theta1")
            m.enter_motor_mode()
            emu.inject_error(1)
            with pytest.raises(HardwareError, match="error 1 \\(over-temperature\\)"):
                m.command(0, 0, 10, 1)
        finally:
            bus.shutdown()


def test_two_motors_share_one_bus_and_only_their_frames(channel):
    with AKMotorEmulator(channel, 1, AK70, p0=1.0) as e1, AKMotorEmulator(channel, 2, AK70, p0=-1.0) as e2:
        bus = _open(channel)
        try:
            a, b = AKMotor(bus, 1, AK70), AKMotor(bus, 2, AK70)
            assert a.enter_motor_mode().p == pytest.approx(1.0, abs=1e-3)
            assert b.enter_motor_mode().p == pytest.approx(-1.0, abs=1e-3)
            a.exit_motor_mode()
            time.sleep(0.05)
            assert e1.kinds() == ["enter", "exit"] and e2.kinds() == ["enter"]
        finally:
            bus.shutdown()


@pytest.mark.parametrize("code, text", [(1, "over-temperature"), (2, "over-current"), (3, "over-voltage"),
                                        (4, "under-voltage"), (5, "encoder fault"), (6, "phase-current unbalance"),
                                        (7, "unknown error code 7")])
def test_every_motor_error_code_in_a_reply_is_a_fault(code, text):
    """Every reply's error byte is checked (the manufacturer's codes 1–6; any other non-zero too)."""
    m = AKMotor(AKBus(bus=None), 4, AK70, name="elbow")
    reply = unpack_reply(pack_reply(4, 0.1, 0.0, 0.0, 30, code, AK70), AK70)
    with pytest.raises(HardwareError, match=rf"elbow \(id 4\) reports error {code} \({text}\)"):
        m._check(reply)
    assert m.last == reply  # the reading itself is kept (the stop needs the last position)
    assert m._check(unpack_reply(pack_reply(4, 0.1, 0.0, 0.0, 30, 0, AK70), AK70)).error == 0
