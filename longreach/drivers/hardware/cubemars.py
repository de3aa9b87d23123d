"""CubeMars AK-series actuators in MIT (force-control) mode over any python-can bus.

Wire format (CubeMars "AK Series Actuator Driver Manual", MIT power mode):

* special frames: seven ``0xFF`` then ``0xFC`` (enter motor mode), ``0xFD`` (exit),
  ``0xFE`` (set the present position as zero);
* command, 8 bytes, big-endian bit-packed, standard 11-bit ID = motor ID, 1 Mbit/s:
  position 16 bits, velocity 12, kp 12, kd 12, torque 12 (``legacy`` firmware), or
  kp 12, kd 12, position 16, velocity 12, torque 12 with the extended ID
  ``(8 << 8) | motor_id`` (``v3`` firmware, MIT mode = control mode 8);
* reply: driver ID, position 16, velocity 12, current/torque 12, temperature (°C,
  one byte), error code (1 over-temperature … 6 phase-current unbalance).

Floats map to unsigned integers by ``int((x − min)·(2^bits − 1)/(max − min))`` after
clamping to [min, max]; the ranges are per model (``AKModel``). The v3 reply is read
with the same payload layout as the legacy one (driver ID first), whatever its
arbitration ID.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace

from ...errors import ConfigError, HardwareError, HardwareTimeout

log = logging.getLogger(__name__)

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
SPECIAL_FRAMES = {"enter": ENTER_MOTOR_MODE, "exit": EXIT_MOTOR_MODE, "zero": SET_ZERO}

MIT_MODE_V3 = 8
PROTOCOLS = ("legacy", "v3")

ERROR_CODES = {
    0: "no fault",
    1: "over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder fault",
    6: "phase-current unbalance",
}


TEMPERATURE_ENCODINGS = ("uint8", "int8")


@dataclass(frozen=True)
class AKModel:
    """Ranges of the MIT-mode fields (symmetric for p, v, t; from 0 for kp, kd) and how the
    reply's temperature byte is read (``uint8``: 0…255 °C; ``int8``: −128…127 °C)."""

    name: str
    v_max: float  # rad/s
    t_max: float  # N·m
    p_max: float = 12.5  # rad
    kp_max: float = 500.0
    kd_max: float = 5.0
    temperature: str = "uint8"

    #: robot-file keys ([hardware.can.models."NAME"]) → field
    KEYS = {"v_max_rad_s": "v_max", "t_max_nm": "t_max", "p_max_rad": "p_max", "kp_max": "kp_max",
            "kd_max": "kd_max", "temperature": "temperature"}

    @classmethod
    def from_dict(cls, name: str, d: dict, base: "AKModel | None" = None) -> "AKModel":
        """A model from a robot file's table; keys it leaves out come from ``base`` (the
        manufacturer's table for a known model), a new model needs at least v and t."""
        unknown = sorted(set(d) - set(cls.KEYS))
        if unknown:
            raise ConfigError(f"motor model '{name}': unknown key(s) {', '.join(unknown)} "
                              f"(known: {', '.join(cls.KEYS)})")
        if base is None:
            missing = [k for k in ("v_max_rad_s", "t_max_nm") if k not in d]
            if missing:
                raise ConfigError(f"motor model '{name}': missing {', '.join(missing)} (a model not in the "
                                  f"manufacturer's table needs v_max_rad_s, t_max_nm)")
            base = cls(name=name, v_max=1.0, t_max=1.0)
        kw = {}
        for key, fld in cls.KEYS.items():
            if key not in d:
                continue
            if fld == "temperature":
                kw[fld] = str(d[key])
                continue
            try:
                kw[fld] = float(d[key])
            except (TypeError, ValueError):
                raise ConfigError(f"motor model '{name}': {key} must be a number, got {d[key]!r}") from None
            if not (kw[fld] > 0 and kw[fld] < float("inf")):
                raise ConfigError(f"motor model '{name}': {key} must be a positive finite number, got {d[key]!r}")
        if kw.get("temperature", base.temperature) not in TEMPERATURE_ENCODINGS:
            raise ConfigError(f"motor model '{name}': temperature must be one of {', '.join(TEMPERATURE_ENCODINGS)}, "
                              f"got {kw['temperature']!r}")
        return replace(base, name=name, **kw)


# The manufacturer's MIT-mode ranges, in one place. Source: TMotorCANControl
# (neurobionics/TMotorCANControl, src/TMotorCANControl/mit_can.py, ``MIT_Params``: "Thresholds
# are in the datasheet for the motor on cubemars.com"), which agrees with the CubeMars "AK Series
# Actuator Driver Manual" MIT-mode tables: P ±12.5 rad, Kp 0–500, Kd 0–5 for every model, and
#   model     V (rad/s)  T (N·m)
#   AK60-6    ±50        ±15
#   AK70-10   ±50        ±25
#   AK80-9    ±50        ±18
#   AK10-9    ±50        ±65
#   AK80-6    ±76        ±12
#   AK80-64   ±8         ±144
# The reply's temperature byte is read unsigned (``temp = int(data[6])`` there: 0xC8 is 200 °C,
# an overheating motor, never −56 °C). A firmware that sends it signed is set with
# ``temperature = "int8"`` in the robot file's [hardware.can.models."NAME"], which overrides any
# field of this table (or adds a model).
MANUFACTURER_SOURCE = "TMotorCANControl mit_can.py MIT_Params / CubeMars AK Series Actuator Driver Manual (MIT mode)"
DEFAULT_MODELS = {
    "AK60-6": AKModel("AK60-6", v_max=50.0, t_max=15.0),
    "AK70-10": AKModel("AK70-10", v_max=50.0, t_max=25.0),
    "AK80-9": AKModel("AK80-9", v_max=50.0, t_max=18.0),
    "AK10-9": AKModel("AK10-9", v_max=50.0, t_max=65.0),
    "AK80-6": AKModel("AK80-6", v_max=76.0, t_max=12.0),
    "AK80-64": AKModel("AK80-64", v_max=8.0, t_max=144.0),
}


def models_with(overrides: dict | None) -> dict[str, AKModel]:
    """The manufacturer's table with a robot file's ``[hardware.can.models]`` applied."""
    models = dict(DEFAULT_MODELS)
    for name, t in (overrides or {}).items():
        if not isinstance(t, dict):
            raise ConfigError(f"motor model '{name}': must be a table of ranges, got {t!r}")
        models[name] = AKModel.from_dict(name, t, DEFAULT_MODELS.get(name))
    return models


def decode_temperature(byte: int, encoding: str = "uint8") -> int:
    b = int(byte) & 0xFF
    return b - 256 if encoding == "int8" and b > 127 else b


def float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    x = min(max(float(x), x_min), x_max)
    return int((x - x_min) * ((1 << bits) - 1) / (x_max - x_min))


def uint_to_float(u: int, x_min: float, x_max: float, bits: int) -> float:
    return float(u) * (x_max - x_min) / ((1 << bits) - 1) + x_min


def _ints(p, v, kp, kd, t, m: AKModel):
    return (float_to_uint(p, -m.p_max, m.p_max, 16), float_to_uint(v, -m.v_max, m.v_max, 12),
            float_to_uint(kp, 0.0, m.kp_max, 12), float_to_uint(kd, 0.0, m.kd_max, 12),
            float_to_uint(t, -m.t_max, m.t_max, 12))


def pack_command(p: float, v: float, kp: float, kd: float, t: float, model: AKModel,
                 protocol: str = "legacy") -> bytes:
    """The 8 data bytes of one MIT-mode command."""
    pi, vi, kpi, kdi, ti = _ints(p, v, kp, kd, t, model)
    if protocol == "legacy":
        return bytes([pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (kpi >> 8), kpi & 0xFF,
                      kdi >> 4, ((kdi & 0xF) << 4) | (ti >> 8), ti & 0xFF])
    if protocol == "v3":
        return bytes([kpi >> 4, ((kpi & 0xF) << 4) | (kdi >> 8), kdi & 0xFF, pi >> 8, pi & 0xFF,
                      vi >> 4, ((vi & 0xF) << 4) | (ti >> 8), ti & 0xFF])
    raise ConfigError(f"unknown CubeMars protocol '{protocol}' (use one of {PROTOCOLS})")


def unpack_command(data: bytes, model: AKModel, protocol: str = "legacy") -> tuple[float, float, float, float, float]:
    """Inverse of ``pack_command`` (what the motor reads): (p, v, kp, kd, t)."""
    d = bytes(data)
    if len(d) != 8:
        raise HardwareError(f"MIT command must have 8 bytes, got {len(d)}")
    if protocol == "legacy":
        pi = (d[0] << 8) | d[1]
        vi = (d[2] << 4) | (d[3] >> 4)
        kpi = ((d[3] & 0xF) << 8) | d[4]
        kdi = (d[5] << 4) | (d[6] >> 4)
        ti = ((d[6] & 0xF) << 8) | d[7]
    elif protocol == "v3":
        kpi = (d[0] << 4) | (d[1] >> 4)
        kdi = ((d[1] & 0xF) << 8) | d[2]
        pi = (d[3] << 8) | d[4]
        vi = (d[5] << 4) | (d[6] >> 4)
        ti = ((d[6] & 0xF) << 8) | d[7]
    else:
        raise ConfigError(f"unknown CubeMars protocol '{protocol}' (use one of {PROTOCOLS})")
    m = model
    return (uint_to_float(pi, -m.p_max, m.p_max, 16), uint_to_float(vi, -m.v_max, m.v_max, 12),
            uint_to_float(kpi, 0.0, m.kp_max, 12), uint_to_float(kdi, 0.0, m.kd_max, 12),
            uint_to_float(ti, -m.t_max, m.t_max, 12))


@dataclass(frozen=True)
class MotorReply:
    driver_id: int
    p: float  # rad
    v: float  # rad/s
    t: float  # N·m (the current field, scaled by the model's torque range)
    temperature_c: int
    error: int

    @property
    def error_text(self) -> str:
        return ERROR_CODES.get(self.error, f"unknown error code {self.error}")


def pack_reply(driver_id: int, p: float, v: float, t: float, temperature_c: int, error: int,
               model: AKModel) -> bytes:
    m = model
    pi = float_to_uint(p, -m.p_max, m.p_max, 16)
    vi = float_to_uint(v, -m.v_max, m.v_max, 12)
    ti = float_to_uint(t, -m.t_max, m.t_max, 12)
    return bytes([driver_id & 0xFF, pi >> 8, pi & 0xFF, vi >> 4, ((vi & 0xF) << 4) | (ti >> 8), ti & 0xFF,
                  int(temperature_c) & 0xFF, int(error) & 0xFF])


def unpack_reply(data: bytes, model: AKModel) -> MotorReply:
    d = bytes(data)
    if len(d) < 6:
        raise HardwareError(f"AK reply too short ({len(d)} bytes): {d.hex()}")
    m = model
    pi = (d[1] << 8) | d[2]
    vi = (d[3] << 4) | (d[4] >> 4)
    ti = ((d[4] & 0xF) << 8) | d[5]
    temp = decode_temperature(d[6], m.temperature) if len(d) > 6 else 0
    return MotorReply(driver_id=d[0], p=uint_to_float(pi, -m.p_max, m.p_max, 16),
                      v=uint_to_float(vi, -m.v_max, m.v_max, 12), t=uint_to_float(ti, -m.t_max, m.t_max, 12),
                      temperature_c=int(temp), error=d[7] if len(d) > 7 else 0)


def arbitration_id(motor_id: int, protocol: str = "legacy") -> tuple[int, bool]:
    """(CAN ID, is_extended) of the frames addressed to ``motor_id``."""
    if protocol == "legacy":
        if not 0 < motor_id < 0x800:
            raise ConfigError(f"AK motor ID {motor_id} does not fit an 11-bit CAN ID")
        return motor_id, False
    if protocol == "v3":
        if not 0 <= motor_id <= 0xFF:
            raise ConfigError(f"AK motor ID {motor_id} must be 0…255 for the v3 protocol")
        return (MIT_MODE_V3 << 8) | motor_id, True
    raise ConfigError(f"unknown CubeMars protocol '{protocol}' (use one of {PROTOCOLS})")


class AKBus:
    """One python-can bus shared by several AK motors: request/reply, one at a time."""

    def __init__(self, bus, timeout_s: float = 0.05):
        self.bus = bus
        self.timeout_s = float(timeout_s)
        self.lock = threading.RLock()
        self._sent = threading.local()  # per thread: when its last request was sent

    @classmethod
    def open(cls, interface: str, channel, bitrate: int = 1_000_000, timeout_s: float = 0.05, **kw) -> "AKBus":
        import can

        try:
            bus = can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kw)
        except Exception as exc:  # python-can raises many types (CanError, OSError, ImportError …)
            raise HardwareError(
                f"CAN: cannot open interface '{interface}' channel '{channel}': {exc} "
                f"(is the adapter plugged in and the link up? e.g. `ip link set {channel} up type can bitrate {bitrate}`)"
            ) from None
        return cls(bus, timeout_s)

    def transact(self, motor_id: int, arb_id: int, extended: bool, data: bytes, model: AKModel,
                 name: str, expect_reply: bool = True) -> MotorReply | None:
        import can

        msg = can.Message(arbitration_id=arb_id, is_extended_id=extended, data=data)
        with self.lock:
            # replies left over from an earlier timed-out request would be taken for this one
            while self.bus.recv(timeout=0.0) is not None:
                pass
            # the instant the motor samples its state is the request's, give or take its ~1 ms of
            # processing; the reply's arrival is later by however long this thread waited for a
            # core or the GIL after it came in (tens of ms behind a busy CPU: millimetres of tip)
            self._sent.t = time.monotonic()
            try:
                self.bus.send(msg, timeout=self.timeout_s)
            except Exception as exc:
                raise HardwareError(f"CAN motor {name} (id {motor_id}): send failed: {exc}") from None
            if not expect_reply:
                return None
            deadline = time.monotonic() + self.timeout_s
            error_frames = []  # what the bus reported meanwhile: said with the timeout, not dropped
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    said = (f"; the bus reported {len(error_frames)} error frame(s), the last "
                            f"id 0x{error_frames[-1].arbitration_id:x} data {bytes(error_frames[-1].data).hex()} "
                            f"(bus errors: termination, bitrate, a short)" if error_frames else "")
                    raise HardwareTimeout(
                        f"CAN motor {name} (id {motor_id}) did not answer within {self.timeout_s * 1e3:.0f} ms "
                        f"(check power, wiring, termination and the motor ID){said}"
                    )
                rx = self.bus.recv(timeout=left)
                if rx is not None and rx.is_error_frame:
                    error_frames.append(rx)
                    continue
                if rx is None or rx.dlc < 6:
                    continue
                if rx.data[0] == (motor_id & 0xFF):
                    return unpack_reply(rx.data, model)

    def sent_t(self) -> float:
        """When this thread's last request went out (``time.monotonic``): the reading's instant."""
        return getattr(self._sent, "t", time.monotonic())

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        except Exception as exc:
            log.debug("CAN shutdown: %s", exc)


class AKMotor:
    """One AK actuator in MIT mode. Every command returns the motor's reply."""

    def __init__(self, bus: AKBus, motor_id: int, model: AKModel, protocol: str = "legacy", name: str = ""):
        self.bus = bus
        self.motor_id = int(motor_id)
        self.model = model
        self.protocol = protocol
        self.name = name or f"AK{motor_id}"
        self.arb_id, self.extended = arbitration_id(self.motor_id, protocol)
        self.last: MotorReply | None = None
        self.last_t: float = float("-inf")
        self.in_motor_mode = False

    def _check(self, reply: MotorReply | None) -> MotorReply | None:
        if reply is None:
            return None
        sent = getattr(self.bus, "sent_t", None)
        self.last, self.last_t = reply, sent() if sent is not None else time.monotonic()
        if reply.error:
            raise HardwareError(
                f"CAN motor {self.name} (id {self.motor_id}) reports error {reply.error} ({reply.error_text}); "
                f"power-cycle it after fixing the cause"
            )
        return reply

    def _special(self, frame: bytes, expect_reply: bool) -> MotorReply | None:
        return self._check(self.bus.transact(self.motor_id, self.arb_id, self.extended, frame, self.model,
                                             self.name, expect_reply))

    def enter_motor_mode(self) -> MotorReply:
        reply = self._special(ENTER_MOTOR_MODE, True)
        self.in_motor_mode = True
        return reply

    def exit_motor_mode(self) -> None:
        """Best effort (used on the way out of a fault): never raises."""
        try:
            self.bus.transact(self.motor_id, self.arb_id, self.extended, EXIT_MOTOR_MODE, self.model,
                              self.name, expect_reply=False)
        except HardwareError as exc:
            log.error("%s: exit motor mode failed: %s", self.name, exc)
        self.in_motor_mode = False

    def set_zero(self) -> MotorReply:
        return self._special(SET_ZERO, True)

    def command(self, p: float, v: float, kp: float, kd: float, t: float = 0.0) -> MotorReply:
        data = pack_command(p, v, kp, kd, t, self.model, self.protocol)
        return self._check(self.bus.transact(self.motor_id, self.arb_id, self.extended, data, self.model,
                                             self.name))
