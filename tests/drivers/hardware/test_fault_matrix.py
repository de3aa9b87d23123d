"""Every fault the emulators can inject, during the approach and during the lap, on a real run.

For each fault a two-trial ``run_grid`` on the emulated robot: the fault is injected into the
first trial (at its first tick — the approach — or 0.4 s into its lap, both on the controller's
clock), healed before the robot is enabled again; the second trial must then run normally.
Checked for the faulty trial: it is ``failed`` with the fault's reason; every healthy motor got a
zero-velocity command and then left motor mode; and the stop came within 0.25 s of control time
of the fault's onset — counted in the 100 Hz commands a healthy motor's emulator logged between
the onset (the injection, plus the detection limit the fault has by design: a timeout, the mocap
dropout limit, the tag-loss limit, the watchdog) and the stop, not in wall-clock seconds (a loaded
2-core machine runs the loop late, not the stop). Each case is short (a 3 cm square, 0.3 s hold).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from longreach.control.trial import TrialTiming
from longreach.drivers.hardware import HardwareRobot
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid

SPEC = """
[grid]
pitch_deg = [0]
length_m = [0.6]
speed_mm_s = [80]
repetitions = 2
[path]
size_m = 0.03
[trial]
hold_s = 0.3
"""
HOLD_S = 0.3
STOP_TICKS = 25  # 0.25 s at 100 Hz
WATCHDOG_STALL_PERIODS = 20


def _dxl_limit(drv):
    return drv.cfg.dynamixel.timeout_ms / 1e3 * drv.cfg.dynamixel.retries


def _stall(drv):
    # a stalled control loop: the watchdog (armed for this trial at 20 periods) must stop the robot
    drv.safety.watchdog_periods = WATCHDOG_STALL_PERIODS
    if drv.watchdog is not None:
        drv.watchdog.periods = WATCHDOG_STALL_PERIODS
        drv.watchdog.limit_s = (WATCHDOG_STALL_PERIODS + 1) * drv.period_s
    time.sleep(1.0)


def _unstall(drv):
    drv.safety.watchdog_periods = 1000


# name: (inject(drv), heal(drv), reason pattern, healthy motor to count on, detection limit (s) by design)
FAULTS = {
    "can_silence": (lambda d: d.emulators["ak"]["theta2"].silence(), lambda d: d.emulators["ak"]["theta2"].silence(False),
                    r"CAN motor theta2 \(id 2\) did not answer", "theta1", lambda d: d.cfg.can.timeout_s),
    "motor_error": (None, lambda d: d.emulators["ak"]["theta1"].inject_error(0),
                    r"CAN motor theta1 \(id 1\) reports error", "theta2", lambda d: 0.0),
    "dxl_silence": (lambda d: d.emulators["dynamixel"].silence(12), lambda d: d.emulators["dynamixel"].silence(12, False),
                    r"Dynamixel ID 12 on .*sync read failed after 3 tries", "theta1", _dxl_limit),
    "dxl_drop": (lambda d: d.emulators["dynamixel"].drop(10 ** 6), lambda d: setattr(d.emulators["dynamixel"], "_drop", 0),
                 r"Dynamixel ID .* failed after 3 tries", "theta1", _dxl_limit),
    "dxl_corrupt": (lambda d: d.emulators["dynamixel"].corrupt(10 ** 6),
                    lambda d: setattr(d.emulators["dynamixel"], "_corrupt", 0),
                    r"Dynamixel ID .* failed after 3 tries", "theta1", lambda d: 0.0),
    "dxl_alert": (lambda d: d.emulators["dynamixel"].alert(13), lambda d: d.emulators["dynamixel"].alert(13, False),
                  r"Dynamixel ID 13 .*hardware alert .*overload", "theta1", lambda d: 0.0),
    "tag_occlusion": (lambda d: setattr(d.emulators["camera"], "occluded", True),
                      lambda d: setattr(d.emulators["camera"], "occluded", False),
                      r"camera lost the tags", "theta1", lambda d: TrialTiming().track_timeout_s),
    "mocap_dropout": (lambda d: d.emulators["mocap"].pause(), lambda d: d.emulators["mocap"].pause(False),
                      r"mocap dropout", "theta1", lambda d: d._mocap.cfg.dropout_s),
    "loop_stall": (_stall, _unstall, r"watchdog", "theta1", lambda d: (WATCHDOG_STALL_PERIODS + 1) * d.period_s),
}
ERROR_CODE = {"approach": 2, "lap": 5}  # over-current / encoder fault (each code's text: test_cubemars)


@pytest.fixture
def harness(monkeypatch):
    """Hooks on every emulated HardwareRobot: the trial index, when the trial began to need the
    camera (the hold), a per-tick hook on the controller's clock, and a heal before re-enabling."""
    st = {"k": -1, "t_needed": None, "t_needed_mono": None, "tick": None, "heal": None, "drivers": [], "ak": None}
    orig_prepare, orig_sensors = HardwareRobot._prepare_trial, HardwareRobot._read_sensors
    orig_need, orig_enable = HardwareRobot._need_camera, HardwareRobot._enable

    def prepare(self, **setup):
        orig_prepare(self, **setup)
        st["k"] += 1
        st["t_needed"] = None
        st["drivers"].append(self)
        if st["k"] == 0:
            st["ak"] = dict(self.emulators["ak"])

    def sensors(self):
        if st["tick"] is not None:
            st["tick"](self)
        return orig_sensors(self)

    def need(self, needed):
        if needed and st["t_needed"] is None:
            st["t_needed"] = self.clock()
            if st["k"] == 0:
                st["t_needed_mono"] = time.monotonic()
        orig_need(self, needed)

    def enable(self):
        if st["heal"] is not None:
            st["heal"](self)
            st["heal"] = None
        orig_enable(self)

    monkeypatch.setattr(HardwareRobot, "_prepare_trial", prepare)
    monkeypatch.setattr(HardwareRobot, "_read_sensors", sensors)
    monkeypatch.setattr(HardwareRobot, "_need_camera", need)
    monkeypatch.setattr(HardwareRobot, "_enable", enable)
    return st


@pytest.fixture(autouse=True)
def no_device_left_running():
    yield
    deadline = time.monotonic() + 3.0
    names = ("ak-emulator", "dynamixel-emulator", "longreach-camera", "fake-natnet", "longreach-watchdog")
    while time.monotonic() < deadline:
        if not [t.name for t in threading.enumerate() if t.name.startswith(names)]:
            return
        time.sleep(0.05)
    raise AssertionError("device threads still running after the run")


@pytest.mark.parametrize("phase", ["approach", "lap"])
@pytest.mark.parametrize("fault", list(FAULTS))
def test_fault_fails_the_trial_stops_safely_and_the_next_trial_runs(fault, phase, harness, tmp_path):
    inject, heal, reason, ref, limit = FAULTS[fault]
    if fault == "motor_error":
        inject = lambda d, code=ERROR_CODE[phase]: d.emulators["ak"]["theta1"].inject_error(code)  # noqa: E731
    shot = {}

    ticks_seen = []

    def tick(drv):
        if harness["k"] != 0 or shot:
            return
        ticks_seen.append(1)
        t = drv.clock()
        if phase == "approach" and len(ticks_seen) < 5:  # a few ticks into the approach: the robot moves
            return
        if phase == "lap" and (harness["t_needed"] is None or t < harness["t_needed"] + HOLD_S + 0.4):
            return
        shot.update(t=time.monotonic(), limit=float(limit(drv)), drv=drv)
        harness["heal"] = heal
        inject(drv)

    harness["tick"] = tick
    spec = tmp_path / "spec.toml"
    spec.write_text(SPEC)
    out = tmp_path / "run"
    res = run_grid(GridSpec.load(spec), out, backend="hardware",
                   backend_options={"emulate": True, "watchdog_periods": 1000})
    trials, samples = trials_io.read_run(out)
    assert shot, ("the fault was never injected", trials[["trial_id", "status", "reason"]].to_dict("records"))
    by = trials.set_index("trial_id")
    bad, good = by.index[0], by.index[1]
    # the faulty trial failed, saying why
    assert by.loc[bad, "status"] == "failed", by.loc[bad].to_dict()
    import re

    assert re.search(reason, by.loc[bad, "reason"]), by.loc[bad, "reason"]
    n_bad = int((samples["trial_id"] == bad).sum())
    if phase == "approach":
        assert n_bad == 0  # it never reached its lap
    else:
        lap_s = 4 * 0.03 / 0.08
        s = samples[samples["trial_id"] == bad]
        assert n_bad > 0 and s["t_s"].max() < lap_s, (n_bad, s["t_s"].max())  # stopped during the lap
    # every sample evaluated is ground truth
    assert set(samples["source"]) == {"mocap"} and set(trials["sample_source"]) == {"mocap"}
    # the next trial ran normally
    assert by.loc[good, "status"] == "ok", by.loc[good].to_dict()
    lap = samples.loc[samples["trial_id"] == good, "t_s"]
    assert len(lap) > 10 and lap.min() < 0.2 and lap.max() > 4 * 0.03 / 0.08 - 0.2, lap.describe()  # its whole lap
    assert res.n_failed == 1 and res.n_ok == 1
    # the safe stop, read from the emulated motors' own logs
    t_inj, onset = shot["t"], shot["t"] + shot["limit"]
    if fault == "tag_occlusion" and harness["t_needed_mono"] is not None:
        onset = max(onset, harness["t_needed_mono"])  # the tags are looked for from the hold on
    for name, emu in harness["ak"].items():
        log = emu.log
        exits = [i for i, r in enumerate(log) if r.kind == "exit" and r.t >= t_inj]
        assert exits, (fault, phase, name, "never left motor mode")
        cmds = [r for r in log[:exits[0]] if r.kind == "command" and r.t >= t_inj]
        if name == ref:
            hold = cmds[-1]
            assert abs(hold.v) < 0.05, (name, hold)  # zero velocity before motor mode was left
            ticks = sum(1 for r in cmds if r.t > onset)
            late_s = hold.t - onset
            assert ticks <= STOP_TICKS, (f"{fault}/{phase}: {ticks} commands after the onset before the stop "
                                         f"({late_s:.3f} s of wall clock)")
        if name not in ("theta2",) or fault != "can_silence":
            # every motor that answers saw the stop: the last command it got was zero velocity
            assert cmds and abs(cmds[-1].v) < 0.05, (name, cmds[-1] if cmds else None)
    # the devices' faults are recorded as such (a trial-loop failure has none)
    if fault != "tag_occlusion":
        assert by.loc[bad, "fault"], by.loc[bad].to_dict()
    assert np.all(by["backend"] == "hardware")
