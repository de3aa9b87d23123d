"""Workspace and deflection limits before every command; the watchdog."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from longreach.drivers.hardware.safety import SafetyLimits, Watchdog
from longreach.errors import ConfigError, HardwareError
from longreach.kinematics import fk
from longreach.robot import Robot


@pytest.fixture(scope="module")
def robot(robot_file):
    return Robot.load(robot_file)


def test_workspace_box_refuses_leaving_but_allows_coming_back(robot):
    q = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    tip = fk(robot, q)[:3, 3]
    lim = SafetyLimits.from_robot(robot, {"workspace_min_m": [-5, -5, -5], "workspace_max_m": list(tip + 0.001)})
    out = np.array([0, 0, 0.4, 0, 0, 0])  # extending the boom pushes the tip out
    with pytest.raises(HardwareError, match="workspace"):
        lim.check(q, out, 0.01)
    lim.check(q, -out, 0.01)  # retracting is fine
    beyond = SafetyLimits.from_robot(robot, {"workspace_max_m": list(tip - 0.01), "workspace_min_m": [-5, -5, -5]})
    beyond.check(q, -out, 0.01)  # already outside: moving back in is allowed


def test_deflection_limit(robot):
    lim = SafetyLimits.from_robot(robot, {"max_deflection_m": 0.05})
    q = np.array([0.0, 0.0, 1.6, 0.0, 0.0, 0.0])  # L = 1.345 m horizontal
    d = lim.deflection_m(q)
    L, F, w = 1.345, 0.5 * 9.81, 0.188 * 9.81
    assert d == pytest.approx((F * L ** 3 / 3 + w * L ** 4 / 8) / 91.246)
    assert lim.deflection_m(np.array([0, np.pi / 2, 1.6, 0, 0, 0])) == pytest.approx(0, abs=1e-12)
    with pytest.raises(HardwareError, match="deflection"):
        lim.check(q, np.array([0, 0, 0.4, 0, 0, 0]), 0.01)
    lim.check(q, np.array([0, 1.0, 0, 0, 0, 0]), 0.01)  # raising the boom reduces the sag


def test_deflection_limit_uses_the_boom_model_with_its_effects(robot):
    """The limit is judged by the physics (``BoomModel``), not a re-typed formula: a model with a
    compliant shoulder sags more, and the limit sees exactly the model's deflection."""
    from longreach.physics.model import BoomModel

    stiff = BoomModel(kind="static", params={"gravity_bending": {"EI": robot.EI_Nm2}}, rho=robot.rho_kg_m,
                      end_mass=robot.end_mass_kg, g=robot.g)
    soft = stiff.with_effect("shoulder_compliance", {"k": 50.0})
    q = np.array([0.0, 0.3, 1.6, 0.0, 0.0, 0.0])
    L = robot.cantilever_length(q[2])
    for model in (stiff, soft):
        lim = SafetyLimits.from_robot(robot, {"max_deflection_m": 0.05}, model=model)
        assert lim.deflection_m(q) == pytest.approx(abs(float(model.deflection(L, 0.0, q[1])[0])), rel=1e-12)
    d_stiff = SafetyLimits.from_robot(robot, {}, model=stiff).deflection_m(q)
    d_soft = SafetyLimits.from_robot(robot, {}, model=soft).deflection_m(q)
    assert d_soft > 1.5 * d_stiff
    # the default is the robot description's boom
    assert SafetyLimits.from_robot(robot, {}).deflection_m(q) == pytest.approx(d_stiff, rel=1e-12)
    # a limit between the two: only the compliant model refuses to extend the boom further
    mid = 0.5 * (d_stiff + d_soft)
    out = np.array([0, 0, 0.4, 0, 0, 0])
    SafetyLimits.from_robot(robot, {"max_deflection_m": mid}, model=stiff).check(q, out, 0.01)
    with pytest.raises(HardwareError, match="deflection"):
        SafetyLimits.from_robot(robot, {"max_deflection_m": mid}, model=soft).check(q, out, 0.01)


def test_bad_safety_table(robot):
    with pytest.raises(ConfigError, match="workspace"):
        SafetyLimits.from_robot(robot, {"workspace_min_m": [1, 1, 1], "workspace_max_m": [0, 0, 0]})


def test_watchdog_trips_once_after_missed_periods_and_not_while_kicked():
    trips = []
    done = threading.Event()
    wd = Watchdog(0.05, 2, lambda why: (trips.append(why), done.set()))
    try:
        kicks = []
        for _ in range(20):  # kicked well within every period: silent
            wd.kick()
            kicks.append(time.monotonic())
            time.sleep(0.005)
        # (a loaded machine may oversleep: the watchdog must trip exactly when a gap was too long)
        assert bool(trips) == bool(np.max(np.diff(kicks)) > wd.limit_s), (trips, np.max(np.diff(kicks)))
        trips.clear()
        done.clear()
        wd._armed, wd.tripped = True, False
        wd.kick()
        assert done.wait(2.0)
        time.sleep(0.1)
        assert len(trips) == 1 and "missed 2 periods" in trips[0]
        wd.kick()
        wd.disarm()  # a deliberate stop: no trip
        time.sleep(0.3)
        assert len(trips) == 1
    finally:
        wd.stop()
