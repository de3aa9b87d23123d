"""The registry: names, entry points, registration at run time, options parsed and routed."""

from __future__ import annotations

import pytest

from longreach.drivers import registry
from longreach.errors import ConfigError

from .conftest import install_toy


def test_a_name_registered_at_run_time_and_a_broken_one(monkeypatch, robot):
    import longreach_toy

    monkeypatch.setitem(registry.BACKENDS, "lab", "longreach_toy:ToyRobot")
    assert registry.driver_class("lab") is longreach_toy.ToyRobot
    monkeypatch.setitem(registry.BACKENDS, "lab2", None)  # gone again after the test
    registry.register("lab2", longreach_toy.ToyRobot)
    assert registry.driver_class("lab2") is longreach_toy.ToyRobot
    monkeypatch.setitem(registry.BACKENDS, "gone", "no_such_module_here:Robot")
    with pytest.raises(ConfigError, match="backend 'gone' cannot be loaded: No module named 'no_such_module_here'"):
        registry.driver_class("gone")
    monkeypatch.setitem(registry.BACKENDS, "notadriver", "longreach_toy:Q0")
    with pytest.raises(ConfigError, match="is not a RobotDriver subclass"):
        registry.driver_class("notadriver")


def test_a_built_in_name_wins_over_an_entry_point(tmp_path, monkeypatch):
    info = tmp_path / "evil_sim-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: evil-sim\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[longreach.backends]\nsim = longreach_toy:ToyRobot\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from longreach.drivers.sim import SimRobot

    assert registry.driver_class("sim") is SimRobot
    assert registry.backend_names().count("sim") == 1


def test_a_broken_entry_point_is_one_line(tmp_path, monkeypatch):
    install_toy(tmp_path)
    (tmp_path / "longreach_toy-0.1.dist-info" / "entry_points.txt").write_text(
        "[longreach.backends]\nbroken = longreach_toy_missing:Robot\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ConfigError) as exc:
        registry.driver_class("broken")
    assert "\n" not in str(exc.value) and "backend 'broken' (entry point longreach_toy_missing:Robot)" in str(exc.value)


def test_options_parsed_and_routed():
    assert registry.parse_options(["a=true", "b=0.5", "c=1,2,3", "d=can1"]) == {
        "a": True, "b": 0.5, "c": [1.0, 2.0, 3.0], "d": "can1"}
    with pytest.raises(ConfigError, match="--option 'nokey' must look like KEY=VALUE"):
        registry.parse_options(["nokey"])
    mine, others = registry.route_options("toy", {"gain": 2.0, "camera_latency_s": 0.1, "can_channel": "can1"})
    assert mine == {"gain": 2.0}
    assert others == {"camera_latency_s": ["sim"], "can_channel": ["hardware"]}  # emulated picks its own bus
    # hardware + emulate=true runs as the emulated backend, which takes no device address
    name, cls, opts = registry.resolve("hardware", {"emulate": True, "watchdog_periods": 5, "can_channel": "can1"})
    assert name == "emulated" and cls.backend == "emulated" and opts == {"watchdog_periods": 5}
    assert registry.resolve("hardware", {"emulate": False})[0] == "hardware"
