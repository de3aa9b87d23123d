"""Dynamixel Protocol 2.0 servos on a pseudo-terminal (``os.openpty``).

The host opens ``emulator.port`` (a ``/dev/pts/N`` path) with the real dynamixel-sdk.
Implemented: ping, read, write, sync read, sync write; the packets (CRC-16 and byte
stuffing, both ways) are ``dxl_protocol``'s, written from the ROBOTIS manual (the tests check
its CRC against the SDK's); the XL430 control-table addresses the driver uses; the EEPROM
area (addresses < 64) refuses writes while torque is on, as the real servo does.

Motion: with torque on, position mode moves present position towards the goal at
``max_speed_rad_s``; velocity mode integrates the goal velocity. With torque off the
shaft is free: ``turn(id, ticks)`` / ``spin(id, raw_velocity)`` move it from outside
(the boom pushing the encoder wheel). ``reboot(id)`` zeroes the multi-turn count.

Faults: ``drop(n)`` answers nothing to the next n instructions, ``corrupt(n)`` sends
n status packets with a bad CRC, ``silence(id)`` makes one servo mute for good,
``alert(id)`` sets the hardware-error bit of its status packets.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty

from ..dxl_protocol import split_packets, status_packet
from .device import DeviceThread

BROADCAST = 0xFE
INST_PING, INST_READ, INST_WRITE, INST_SYNC_READ, INST_SYNC_WRITE = 0x01, 0x02, 0x03, 0x82, 0x83
ERR_INSTRUCTION, ERR_CRC, ERR_DATA_LENGTH, ERR_ACCESS = 0x02, 0x03, 0x05, 0x07
ALERT = 0x80


class Servo:
    TABLE_SIZE = 147

    def __init__(self, dxl_id: int, model_number: int = 1060, firmware: int = 52, mode: int = 3,
                 position: int = 2048):
        self.id = dxl_id
        self.table = bytearray(self.TABLE_SIZE)
        self._put(0, 2, model_number)
        self.table[6] = firmware
        self.table[7] = dxl_id
        self.table[8] = 1  # baud rate index: 57600
        self.table[11] = mode
        self.pos = float(position)  # ticks, multi-turn
        self.vel = 0.0  # ticks/s
        self.external_vel = 0.0  # raw velocity units imposed from outside when torque is off
        self.silent = False
        self.alert = False

    def _put(self, addr: int, n: int, value: int) -> None:
        self.table[addr:addr + n] = (int(value) & ((1 << (8 * n)) - 1)).to_bytes(n, "little")

    def _get(self, addr: int, n: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[addr:addr + n], "little", signed=signed)

    @property
    def torque_on(self) -> bool:
        return self.table[64] == 1

    def advance(self, dt: float, max_speed_ticks_s: float) -> None:
        mode = self.table[11]
        if not self.torque_on:
            self.vel = self.external_vel * 0.229 * 4096.0 / 60.0
        elif mode == 1:
            self.vel = self._get(104, 4, signed=True) * 0.229 * 4096.0 / 60.0
        else:
            goal = float(self._get(116, 4, signed=True))
            err = goal - self.pos
            step = max_speed_ticks_s * dt
            self.vel = 0.0 if dt <= 0 else max(-step, min(step, err)) / dt
        self.pos += self.vel * dt
        self._show()

    def place(self, pos: float, velocity_raw: float) -> None:
        """The shaft turned from outside to ``pos`` (ticks), turning at ``velocity_raw`` now."""
        self.pos = float(pos)
        self.vel = velocity_raw * 0.229 * 4096.0 / 60.0
        self._show()

    def _show(self) -> None:
        shown = int(round(self.pos)) % 4096 if self.table[11] == 3 else int(round(self.pos))  # position mode: one turn
        self._put(132, 4, shown)
        self._put(128, 4, int(round(self.vel * 60.0 / 4096.0 / 0.229)))

    def read(self, addr: int, n: int) -> bytes | None:
        if addr + n > self.TABLE_SIZE or n <= 0:
            return None
        return bytes(self.table[addr:addr + n])

    def write(self, addr: int, data: bytes) -> int:
        if addr + len(data) > self.TABLE_SIZE:
            return ERR_ACCESS
        if addr < 64 and self.torque_on:
            return ERR_ACCESS  # EEPROM is locked while torque is enabled
        was_on = self.torque_on
        self.table[addr:addr + len(data)] = data
        if self.torque_on and not was_on:
            # like the real servo: enabling torque makes the present position the goal
            self._put(116, 4, self._get(132, 4, signed=True))
        return 0


class DynamixelEmulator(DeviceThread):
    """Servos answering on a pty; use as a context manager. ``port`` is the device path."""

    thread_name = "dynamixel-emulator"

    def __init__(self, ids=(11, 12, 13, 10), model_number: int = 1060, max_speed_rad_s: float = 6.0,
                 modes: dict | None = None):
        super().__init__()
        self.servos = {int(i): Servo(int(i), model_number, mode=(modes or {}).get(int(i), 3)) for i in ids}
        self.max_speed_ticks_s = max_speed_rad_s * 4096.0 / (2 * math.pi)
        self.port = ""
        self.log: list[tuple[int, int]] = []  # (id, instruction) of every valid instruction packet
        self.crc_errors = 0
        self._drop = 0
        self._corrupt = 0
        self._master = self._slave = -1
        self._buf = bytearray()
        self._lock = threading.Lock()
        self._last_t: float | None = None
        self._followers: dict = {}

    def follow(self, dxl_id: int, shaft_fn) -> None:
        """Drive a torque-off servo's shaft from outside: ``shaft_fn() -> (ticks, velocity_raw)``,
        how far the shaft has turned since ``follow`` and how fast it turns (0.229 rpm units) at
        this instant (the boom rolling the encoder wheel). The shaft is put where it is, never
        integrated from speeds sampled when this thread got round to it: on a loaded machine
        that drifted the wheel off the boom by a millimetre a move."""
        with self._lock:
            self._followers[int(dxl_id)] = (self.servos[int(dxl_id)].pos, shaft_fn)

    # ---- fault injection --------------------------------------------------------------
    def drop(self, n: int = 1) -> None:
        with self._lock:
            self._drop += int(n)

    def corrupt(self, n: int = 1) -> None:
        with self._lock:
            self._corrupt += int(n)

    def silence(self, dxl_id: int, on: bool = True) -> None:
        self.servos[dxl_id].silent = on

    def alert(self, dxl_id: int, on: bool = True, status: int = 0x20) -> None:
        """A hardware error in servo ``dxl_id`` (``status``: its Hardware Error Status bits, default
        overload): every status packet carries the alert bit and, as the real servo does, its
        torque goes off."""
        with self._lock:
            s = self.servos[dxl_id]
            s.alert = on
            s.table[70] = status if on else 0
            if on:
                s.table[64] = 0

    # ---- the outside world --------------------------------------------------------------
    def turn(self, dxl_id: int, ticks: float) -> None:
        with self._lock:
            s = self.servos[dxl_id]
            s.pos += ticks
            s.advance(0.0, self.max_speed_ticks_s)

    def spin(self, dxl_id: int, velocity_raw: float) -> None:
        with self._lock:
            self._tick()
            self.servos[dxl_id].external_vel = float(velocity_raw)

    def reboot(self, dxl_id: int) -> None:
        with self._lock:
            s = self.servos[dxl_id]
            s.pos = float(int(round(s.pos)) % 4096)
            s.table[64] = 0
            s.advance(0.0, self.max_speed_ticks_s)

    def present_ticks(self, dxl_id: int) -> float:
        with self._lock:
            self._tick()
            return self.servos[dxl_id].pos

    def goal_ticks(self, dxl_id: int) -> int:
        return self.servos[dxl_id]._get(116, 4, signed=True)

    # ---- life cycle (DeviceThread) ------------------------------------------------------
    def _open(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        tty.setraw(self._master)
        self.port = os.ttyname(self._slave)

    def _close(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = -1

    # ---- protocol -----------------------------------------------------------------------
    def _tick(self) -> None:
        now = time.monotonic()
        # the whole gap: a servo moves on while a loaded machine's host is late (steps towards
        # the goal are bounded by the speed, so a long one cannot overshoot)
        dt = 0.0 if self._last_t is None else min(now - self._last_t, 5.0)
        self._last_t = now
        for i, s in self.servos.items():
            if i in self._followers:
                base, fn = self._followers[i]
                ticks, velocity_raw = fn()
                s.place(base + float(ticks), float(velocity_raw))
            else:
                s.advance(dt, self.max_speed_ticks_s)

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                r, _, _ = select.select([self._master], [], [], 0.02)
            except (OSError, ValueError):
                return
            if not r:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            self._buf.extend(chunk)
            out = b"".join(reply for packet in self._packets() for reply in self._handle(packet))
            if out:
                # one write for every status of the request (a sync read's too), as the servos
                # answer back to back on the bus: the host reads them in one go
                try:
                    os.write(self._master, out)
                except OSError:
                    return

    def _packets(self):
        """Complete, CRC-checked, unstuffed packets from the input buffer: (id, instruction, params)."""
        for dxl_id, body in split_packets(self._buf, min_length=3):
            if body is None:
                self.crc_errors += 1
                yield dxl_id, None, b""
            else:
                yield dxl_id, body[0], body[1:]

    def _status(self, servo: Servo, error: int, params: bytes = b"") -> bytes:
        pkt = status_packet(servo.id, error | (ALERT if servo.alert else 0), params)
        if self._corrupt > 0:
            self._corrupt -= 1
            pkt = pkt[:-1] + bytes([pkt[-1] ^ 0xFF])
        return pkt

    def _handle(self, packet) -> list[bytes]:
        dxl_id, inst, params = packet
        with self._lock:
            self._tick()
            if inst is not None:
                self.log.append((dxl_id, inst))
            if self._drop > 0:
                self._drop -= 1
                return []
            if inst is None:  # bad CRC: the addressed servo answers with a CRC error
                s = self.servos.get(dxl_id)
                return [self._status(s, ERR_CRC)] if s is not None and not s.silent else []
            if inst == INST_SYNC_WRITE:
                addr, n = params[0] | (params[1] << 8), params[2] | (params[3] << 8)
                rec = params[4:]
                for k in range(0, len(rec) - n + 1, n + 1):
                    s = self.servos.get(rec[k])
                    if s is not None and not s.silent:
                        s.write(addr, rec[k + 1:k + 1 + n])
                return []
            if inst == INST_SYNC_READ:
                addr, n = params[0] | (params[1] << 8), params[2] | (params[3] << 8)
                out = []
                for i in params[4:]:
                    s = self.servos.get(i)
                    if s is None or s.silent:
                        continue
                    data = s.read(addr, n)
                    out.append(self._status(s, 0, data) if data is not None else self._status(s, ERR_ACCESS))
                return out
            if dxl_id == BROADCAST:
                targets = [s for s in self.servos.values() if not s.silent]
            else:
                s = self.servos.get(dxl_id)
                targets = [s] if s is not None and not s.silent else []
            out = []
            for s in targets:
                if inst == INST_PING:
                    out.append(self._status(s, 0, bytes([s.table[0], s.table[1], s.table[6]])))
                elif inst == INST_READ:
                    if len(params) != 4:
                        out.append(self._status(s, ERR_DATA_LENGTH))
                        continue
                    addr, n = params[0] | (params[1] << 8), params[2] | (params[3] << 8)
                    data = s.read(addr, n)
                    out.append(self._status(s, 0, data) if data is not None else self._status(s, ERR_ACCESS))
                elif inst == INST_WRITE:
                    addr = params[0] | (params[1] << 8)
                    err = s.write(addr, params[2:])
                    s.advance(0.0, self.max_speed_ticks_s)
                    if dxl_id != BROADCAST:
                        out.append(self._status(s, err))
                else:
                    out.append(self._status(s, ERR_INSTRUCTION))
            return out
