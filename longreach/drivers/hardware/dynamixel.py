"""Dynamixel XL430-W250-T servos (wrist, gripper) and the boom encoder wheel, Protocol 2.0.

Talks through the vendor's ``dynamixel_sdk`` (``PortHandler``, ``PacketHandler(2.0)``,
``GroupSyncRead``, ``GroupSyncWrite``). XL430 control table (RAM/EEPROM addresses):
Operating Mode 11 (1 velocity, 3 position, 4 extended position; EEPROM, writable only
with torque off), Torque Enable 64, Goal Velocity 104 (0.229 rpm/LSB), Profile Velocity
112, Goal Position 116, Present Velocity 128, Present Position 132; 4096 ticks/rev.

Every transfer is retried (``retries``) and then raised as a ``HardwareError`` that
names the port and the servo ID, with the SDK's own reason. Every status packet's error
byte is checked (the sync read's too, which the SDK's ``GroupSyncRead`` drops): a
hardware alert (bit 7) is raised at once with the servo's Hardware Error Status.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

from ...errors import ConfigError, HardwareError, HardwareTimeout
from .dxl_protocol import INST_STATUS, split_packets

log = logging.getLogger(__name__)

ADDR_MODEL_NUMBER = 0
ADDR_OPERATING_MODE = 11
ADDR_TORQUE_ENABLE = 64
ADDR_HARDWARE_ERROR = 70
ADDR_GOAL_VELOCITY = 104
ADDR_PROFILE_VELOCITY = 112
ADDR_GOAL_POSITION = 116
ADDR_PRESENT_VELOCITY = 128
ADDR_PRESENT_POSITION = 132

MODE_VELOCITY = 1
MODE_POSITION = 3
MODE_EXTENDED_POSITION = 4

ALERT_BIT = 0x80  # status packet error byte: the device has a hardware error (Protocol 2.0)
# Hardware Error Status (address 70) bits of the XL430 (ROBOTIS e-Manual)
HARDWARE_ERRORS = {0x01: "input voltage error", 0x04: "overheating", 0x08: "motor encoder error",
                   0x10: "electrical shock", 0x20: "overload"}

TICKS_PER_REV = 4096
RPM_PER_LSB = 0.229
XL430_W250_MODEL = 1060


def ticks_to_rad(ticks) -> float:
    return float(ticks) * 2.0 * math.pi / TICKS_PER_REV


def rad_to_ticks(rad) -> int:
    return int(round(float(rad) * TICKS_PER_REV / (2.0 * math.pi)))


def velocity_raw_to_rad_s(raw) -> float:
    return float(raw) * RPM_PER_LSB * 2.0 * math.pi / 60.0


def rad_s_to_velocity_raw(w) -> int:
    return int(round(float(w) * 60.0 / (2.0 * math.pi) / RPM_PER_LSB))


def signed32(u: int) -> int:
    u &= 0xFFFFFFFF
    return u - (1 << 32) if u & 0x80000000 else u


def _le(data) -> int:
    return int.from_bytes(bytes(data), "little")


def le32(value: int) -> list[int]:
    v = int(value) & 0xFFFFFFFF
    return [v & 0xFF, (v >> 8) & 0xFF, (v >> 16) & 0xFF, (v >> 24) & 0xFF]


def _parse_statuses(buf: bytearray, data_length: int):
    """Complete Protocol 2.0 status packets at the front of ``buf`` (consumed from it):
    (id, COMM result, error byte, unstuffed data)."""
    import dynamixel_sdk as sdk

    for dxl_id, body in split_packets(buf, min_length=4):
        if body is None:
            yield dxl_id, sdk.COMM_RX_CORRUPT, 0, []
        elif body[0] == INST_STATUS:  # instruction 0x55, error, parameters
            yield dxl_id, sdk.COMM_SUCCESS, body[1], list(body[2:2 + data_length])


class DynamixelBus:
    """One serial port of Protocol 2.0 servos, with retries that name the servo."""

    def __init__(self, port: str, baudrate: int = 57600, retries: int = 3, read_block_s: float = 0.0005,
                 timeout_ms: float = 0.0):
        self.read_block_s = float(read_block_s)
        self.timeout_ms = float(timeout_ms)  # a reply may take at least this long (0: the SDK's rule)
        self.port_name = str(port)
        self.baudrate = int(baudrate)
        self.retries = max(1, int(retries))
        self.lock = threading.RLock()
        self.port = None
        self.ph = None

    def open(self) -> "DynamixelBus":
        import dynamixel_sdk as sdk

        self.ph = sdk.PacketHandler(2.0)
        self.port = sdk.PortHandler(self.port_name)
        try:
            ok = self.port.openPort()
        except Exception as exc:  # pyserial raises SerialException/OSError for a missing port
            raise HardwareError(f"Dynamixel port {self.port_name}: cannot open: {exc} "
                                f"(is the U2D2 plugged in, and may this user open it? e.g. group dialout)") from None
        if not ok:
            raise HardwareError(f"Dynamixel port {self.port_name}: cannot open")
        if not self.port.setBaudRate(self.baudrate):
            self.close()
            raise ConfigError(f"Dynamixel port {self.port_name}: baud rate {self.baudrate} is not supported")
        # The SDK polls the port with non-blocking reads until its packet timeout; a short
        # blocking read instead lets other threads (camera, emulators) run and saves CPU.
        if getattr(self.port, "ser", None) is not None:
            self.port.ser.timeout = self.read_block_s
        if self.timeout_ms > 0:
            # the SDK sets its packet timeout from a module constant; stretch it where needed
            set_timeout = self.port.setPacketTimeout

            def stretched(packet_length, _set=set_timeout, _port=self.port):
                _set(packet_length)
                _port.packet_timeout = max(_port.packet_timeout, self.timeout_ms)

            self.port.setPacketTimeout = stretched
        return self

    def close(self) -> None:
        if self.port is not None and self.port.is_open:
            try:
                self.port.closePort()
            except Exception as exc:
                log.debug("closing %s: %s", self.port_name, exc)

    # ---- one transfer with retries ----------------------------------------------------
    def _fail(self, dxl_id, what: str, result: int, error: int) -> HardwareError:
        import dynamixel_sdk as sdk

        if result != sdk.COMM_SUCCESS:
            reason = self.ph.getTxRxResult(result)
            cls = HardwareTimeout if result == sdk.COMM_RX_TIMEOUT else HardwareError
        else:
            reason = self.ph.getRxPacketError(error)
            cls = HardwareError
        return cls(f"Dynamixel ID {dxl_id} on {self.port_name}: {what} failed after {self.retries} "
                   f"tries: {reason.strip()}")

    def _call(self, dxl_id, what: str, fn, *args):
        import dynamixel_sdk as sdk

        result, error = sdk.COMM_TX_FAIL, 0
        for attempt in range(self.retries):
            with self.lock:
                out = fn(self.port, *args)
            if isinstance(out, tuple) and len(out) == 3:
                value, result, error = out
            else:
                value = None
                result, error = out
            if result == sdk.COMM_SUCCESS and error == 0:
                return value
            if result == sdk.COMM_SUCCESS and error & ALERT_BIT:
                raise self.alert(dxl_id, what)  # the servo's own report: a retry does not clear it
            log.debug("Dynamixel ID %s %s: attempt %d failed (%s, error %s)", dxl_id, what, attempt + 1,
                      result, error)
        raise self._fail(dxl_id, what, result, error)

    def ping(self, dxl_id: int) -> int:
        return self._call(dxl_id, "ping", self.ph.ping, dxl_id)

    def read1(self, dxl_id: int, addr: int) -> int:
        return self._call(dxl_id, f"read of address {addr}", self.ph.read1ByteTxRx, dxl_id, addr)

    def read4(self, dxl_id: int, addr: int) -> int:
        return self._call(dxl_id, f"read of address {addr}", self.ph.read4ByteTxRx, dxl_id, addr)

    def write1(self, dxl_id: int, addr: int, value: int) -> None:
        self._call(dxl_id, f"write of address {addr}", self.ph.write1ByteTxRx, dxl_id, addr, int(value))

    def write4(self, dxl_id: int, addr: int, value: int) -> None:
        self._call(dxl_id, f"write of address {addr}", self.ph.write4ByteTxRx, dxl_id, addr,
                   int(value) & 0xFFFFFFFF)

    def packet_timeout_s(self, n_bytes: int) -> float:
        """How long a reply of ``n_bytes`` may take: the SDK's own rule (wire time + twice the
        USB latency timer + 2 ms), or ``timeout_ms`` when that is longer."""
        import dynamixel_sdk.port_handler as sdk_port

        sdk_ms = self.port.tx_time_per_byte * n_bytes + sdk_port.LATENCY_TIMER * 2.0 + 2.0
        return max(sdk_ms, self.timeout_ms) / 1e3

    def receive_statuses(self, ids, data_length: int) -> dict[int, tuple[int, int, list]]:
        """The status packets of a sync read, one per servo: {id: (result, error byte, data)};
        a servo missing from the dict did not answer in time.

        All of them are read in as few reads of the port as they arrive in (the SDK reads
        each packet in two or more reads, and every read gives up the GIL: behind busy
        threads each costs a thread switch, ~5 ms, and a sync read of five servos took 100 ms).
        Each packet's CRC is checked and its byte stuffing undone, as the SDK does."""
        ser = getattr(self.port, "ser", None)
        want = set(int(i) for i in ids)
        need = len(want) * (11 + data_length)
        deadline = time.monotonic() + self.packet_timeout_s(need)
        buf = bytearray()
        out: dict[int, tuple[int, int, list]] = {}
        try:
            while want - set(out):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if ser is not None:
                    ser.timeout = left
                    chunk = ser.read(max(1, need - len(buf)))
                else:  # a PortHandler without pyserial underneath: its own non-blocking read
                    chunk = bytes(self.port.readPort(max(1, need - len(buf))))
                    if not chunk:
                        time.sleep(0.0005)
                buf.extend(chunk)
                for dxl_id, result, error, data in _parse_statuses(buf, data_length):
                    if dxl_id in want and dxl_id not in out:
                        out[dxl_id] = (result, error, data)
                need = len(want - set(out)) * (11 + data_length)
        finally:
            self.port.is_using = False  # (the SDK's rxPacket would release the port; ours does)
            if ser is not None:
                ser.timeout = self.read_block_s
        return out

    def alert(self, dxl_id: int, what: str) -> HardwareError:
        """The error for a status packet with the alert bit set, naming the servo's Hardware
        Error Status (address 70) when it can be read."""
        detail = ""
        try:
            with self.lock:
                status, result, _ = self.ph.read1ByteTxRx(self.port, dxl_id, ADDR_HARDWARE_ERROR)
            import dynamixel_sdk as sdk

            if result == sdk.COMM_SUCCESS:
                names = [n for bit, n in HARDWARE_ERRORS.items() if status & bit]
                detail = f" (hardware error status 0x{status:02X}: {', '.join(names) or 'no bit named'})"
        except Exception as exc:  # naming the cause must not hide the alert itself
            log.debug("reading the hardware error status of ID %s: %s", dxl_id, exc)
        return HardwareError(f"Dynamixel ID {dxl_id} on {self.port_name}: hardware alert during {what}{detail}; "
                             f"the servo shuts its torque off until it is rebooted")

    def find_silent(self, ids) -> list[int]:
        """IDs that do not answer a ping (after retries): used to name the culprit of a group failure."""
        silent = []
        for i in ids:
            try:
                self.ping(i)
            except HardwareError:
                silent.append(i)
        return silent


@dataclass
class ServoReading:
    ticks: int  # present position (signed, multi-turn in extended mode)
    velocity_raw: int

    @property
    def rad(self) -> float:
        return ticks_to_rad(self.ticks)

    @property
    def rad_s(self) -> float:
        return velocity_raw_to_rad_s(self.velocity_raw)


class ServoGroup:
    """Several servos read and written together: one sync read (present velocity +
    position, 8 bytes from address 128) and one sync write (goal position) per tick."""

    def __init__(self, bus: DynamixelBus, ids):
        import dynamixel_sdk as sdk

        self.bus = bus
        self.ids = [int(i) for i in ids]
        if len(set(self.ids)) != len(self.ids):
            raise ConfigError(f"Dynamixel IDs must be distinct, got {self.ids}")
        self._reader = sdk.GroupSyncRead(bus.port, bus.ph, ADDR_PRESENT_VELOCITY, 8)
        for i in self.ids:
            self._reader.addParam(i)
        self._writer = sdk.GroupSyncWrite(bus.port, bus.ph, ADDR_GOAL_POSITION, 4)
        self.sent_t = float("-inf")  # when the last good read's request went out (time.monotonic)

    def read(self) -> dict[int, ServoReading]:
        """Present velocity + position of every servo, each status packet checked.

        The SDK's ``GroupSyncRead.rxPacket`` throws every status packet's error byte away, so a
        servo reporting a hardware alert (overload, overheating, voltage …) would be read as
        fine. Here each status is received with ``readRx`` and its error byte kept: an alert
        ends the read at once (it is the servo's own report, a retry does not clear it); an
        instruction error (e.g. the servo saw a bad CRC) or a lost/corrupt packet is retried.
        """
        import dynamixel_sdk as sdk

        if not self.ids:
            return {}
        result, error, culprit, silent = sdk.COMM_TX_FAIL, 0, None, list(self.ids)
        for attempt in range(self.bus.retries):
            with self.bus.lock:
                sent_t = time.monotonic()  # the servos sample as the request reaches them
                result = self._reader.txPacket()
                if result == sdk.COMM_SUCCESS:
                    out = {}
                    statuses = self.bus.receive_statuses(self.ids, 8)
                    silent = [i for i in self.ids if i not in statuses]
                    for i in self.ids:
                        culprit = i
                        if i not in statuses:
                            result = sdk.COMM_RX_TIMEOUT
                            break
                        result, error, data = statuses[i]
                        if result != sdk.COMM_SUCCESS:
                            break
                        if error & ALERT_BIT:
                            raise self.bus.alert(i, "sync read")
                        if error:
                            break
                        if len(data) != 8:
                            result = sdk.COMM_RX_CORRUPT
                            break
                        out[i] = ServoReading(ticks=signed32(_le(data[4:8])), velocity_raw=signed32(_le(data[0:4])))
                    else:
                        self.sent_t = sent_t
                        return out
            log.debug("sync read of %s: attempt %d failed at ID %s (%s, error %s)", self.ids, attempt + 1,
                      culprit, result, error)
        if result == sdk.COMM_SUCCESS and error:  # the servo answered, with an error status
            raise HardwareError(f"Dynamixel ID {culprit} on {self.bus.port_name}: sync read failed after "
                                f"{self.bus.retries} tries: {self.bus.ph.getRxPacketError(error).strip()}")
        # the servos whose status never came in the last try are the silent ones (no extra pings:
        # naming them must not delay the safe stop)
        who = ", ".join(str(i) for i in silent) if silent else "/".join(str(i) for i in self.ids)
        raise HardwareError(
            f"Dynamixel ID {who} on {self.bus.port_name}: sync read failed after {self.bus.retries} tries: "
            f"{self.bus.ph.getTxRxResult(result).strip()}"
        )

    def write_goal_ticks(self, goals: dict[int, int]) -> None:
        """One sync write of goal positions. A sync write is broadcast and answered by no status
        packet (Protocol 2.0): a servo's alert shows in the sync read of the same tick."""
        import dynamixel_sdk as sdk

        self._writer.clearParam()
        for i, ticks in goals.items():
            self._writer.addParam(int(i), le32(ticks))
        result = sdk.COMM_TX_FAIL
        for _ in range(self.bus.retries):
            with self.bus.lock:
                result = self._writer.txPacket()
            if result == sdk.COMM_SUCCESS:
                return
        raise HardwareError(f"Dynamixel IDs {sorted(goals)} on {self.bus.port_name}: sync write failed: "
                            f"{self.bus.ph.getTxRxResult(result).strip()}")

    def setup(self, mode: int = MODE_POSITION, profile_velocity: int = 0, ids=None) -> None:
        """Torque off, operating mode, profile velocity, then torque on (each servo)."""
        for i in self.ids if ids is None else ids:
            self.bus.write1(i, ADDR_TORQUE_ENABLE, 0)
            self.bus.write1(i, ADDR_OPERATING_MODE, mode)
            self.bus.write4(i, ADDR_PROFILE_VELOCITY, profile_velocity)
            self.bus.write1(i, ADDR_TORQUE_ENABLE, 1)

    def torque(self, on: bool, best_effort: bool = False, ids=None) -> None:
        for i in self.ids if ids is None else ids:
            try:
                self.bus.write1(i, ADDR_TORQUE_ENABLE, 1 if on else 0)
            except HardwareError as exc:
                if not best_effort:
                    raise
                log.error("%s", exc)


class EncoderWheel:
    """The torque-off Dynamixel rolling on the boom, in extended-position mode.

    Its count resets on reboot, so ``reference(length_m)`` ties the present count to a
    known boom coordinate at start-up; ``m_per_rev`` is boom travel per wheel turn.
    """

    def __init__(self, bus: DynamixelBus, dxl_id: int = 10, m_per_rev: float = 0.1725, sign: float = 1.0):
        self.bus = bus
        self.id = int(dxl_id)
        self.m_per_rev = float(m_per_rev)
        self.sign = float(sign)
        self.ref_ticks: int | None = None
        self.ref_m = 0.0

    def setup(self) -> None:
        self.bus.write1(self.id, ADDR_TORQUE_ENABLE, 0)
        if self.bus.read1(self.id, ADDR_OPERATING_MODE) != MODE_EXTENDED_POSITION:
            self.bus.write1(self.id, ADDR_OPERATING_MODE, MODE_EXTENDED_POSITION)

    def reference(self, length_m: float, ticks: int | None = None) -> None:
        self.ref_ticks = signed32(self.bus.read4(self.id, ADDR_PRESENT_POSITION)) if ticks is None else int(ticks)
        self.ref_m = float(length_m)

    def length_m(self, ticks: int) -> float:
        if self.ref_ticks is None:
            raise HardwareError(f"encoder wheel (Dynamixel ID {self.id}): not referenced; call reference() first")
        return self.ref_m + self.sign * (ticks - self.ref_ticks) / TICKS_PER_REV * self.m_per_rev

    def velocity_m_s(self, velocity_raw: int) -> float:
        return self.sign * velocity_raw * RPM_PER_LSB / 60.0 * self.m_per_rev
