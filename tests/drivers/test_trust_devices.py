"""A device fault is said, not swallowed: the CAN bus's error frames (a missing terminator, a
wrong bitrate, a short) used to be dropped while the motor's reply was awaited, and the
timeout then blamed power, wiring or the motor ID only. Now the timeout names them; a reply
that comes after an error frame is still taken (a bus error the controller rode through).
The bus is a stand-in with python-can's ``recv``/``send``: no time is waited on but the
transaction's own timeout.
"""

from __future__ import annotations

import can
import pytest

from longreach.drivers.hardware.cubemars import DEFAULT_MODELS, AKBus, pack_reply
from longreach.errors import HardwareTimeout

MODEL = DEFAULT_MODELS["AK80-9"]
# an error frame as SocketCAN gives it (CAN_ERR_FLAG set; data[1] = 0x04: controller error, rx passive)
ERROR_FRAME = can.Message(arbitration_id=0x20000004, is_error_frame=True, data=bytes([0, 0x04, 0, 0, 0, 0, 0, 0]))


class Bus:
    """Hands out ``frames`` one per ``recv``, then nothing (as a silent bus does)."""

    def __init__(self, frames):
        self.frames, self.sent = list(frames), []

    def send(self, msg, timeout=None):
        self.sent.append(msg)

    def recv(self, timeout=0.0):
        if not self.sent:  # the drain before the request: nothing left over
            return None
        return self.frames.pop(0) if self.frames else None


def test_a_timeout_behind_error_frames_names_them():
    bus = AKBus(Bus([ERROR_FRAME] * 3), timeout_s=0.02)
    with pytest.raises(HardwareTimeout) as info:
        bus.transact(1, 1, False, bytes(8), MODEL, "theta1")
    msg = str(info.value)
    assert "did not answer" in msg and "3 error frame(s)" in msg and "id 0x20000004" in msg, msg
    assert bytes(ERROR_FRAME.data).hex() in msg, msg


def test_a_plain_timeout_says_nothing_of_error_frames():
    with pytest.raises(HardwareTimeout) as info:
        AKBus(Bus([]), timeout_s=0.02).transact(1, 1, False, bytes(8), MODEL, "theta1")
    assert "error frame" not in str(info.value)


def test_a_reply_after_an_error_frame_is_taken():
    reply = can.Message(arbitration_id=0, data=pack_reply(1, 0.5, -1.0, 2.0, 30, 0, MODEL))
    got = AKBus(Bus([ERROR_FRAME, reply]), timeout_s=0.5).transact(1, 1, False, bytes(8), MODEL, "theta1")
    assert got.p == pytest.approx(0.5, abs=1e-3) and got.v == pytest.approx(-1.0, abs=0.03)
