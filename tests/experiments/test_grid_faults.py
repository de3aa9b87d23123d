"""run-grid with faults and options: --on-fault continue|stop, resume re-runs device-faulted
trials, backend options routed to the backend that knows them."""

from __future__ import annotations

import pandas as pd
import pytest

import longreach.drivers.registry as registry
from longreach.drivers.sim import SimRobot
from longreach.errors import ConfigError
from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, route_options, run_grid

TINY = {"grid": {"pitch_deg": [0], "length_m": [0.6], "speed_mm_s": [80], "repetitions": 4},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}}


class OneRobot(SimRobot):
    """The simulator without lockstep batches: one robot, as the hardware is."""

    backend = "one"
    supports_batch = False


@pytest.fixture
def one_robot(monkeypatch):
    monkeypatch.setitem(registry.BACKENDS, "one", OneRobot)


def spec():
    return GridSpec.from_dict(TINY, "tiny")


def test_options_go_only_to_the_backend_that_knows_them():
    mine, others = route_options("sim", {"camera_latency_s": 0.1, "can_channel": "can1", "truth": "t.toml"})
    assert mine == {"camera_latency_s": 0.1, "truth": "t.toml"} and others == {"can_channel": ["hardware"]}
    mine, others = route_options("hardware", {"camera_latency_s": 0.1, "emulate": True, "watchdog_periods": 5})
    assert mine == {"emulate": True, "watchdog_periods": 5} and others == {"camera_latency_s": ["sim"]}
    with pytest.raises(ConfigError, match="camera_latency_z: no backend knows them"):
        route_options("sim", {"camera_latency_z": 0.1})
    with pytest.raises(ConfigError, match="set by the runner"):
        route_options("sim", {"batch": 3})


def test_on_fault_stop_ends_the_run_at_the_first_failed_trial(tmp_path, one_robot):
    # a camera that never sees the board: every trial fails (the camera lost the tags)
    blind = {"camera_occlusion_p": 1.0, "camera_recovery_p": 0.0}
    res = run_grid(spec(), tmp_path / "stop", backend="one", backend_options=blind, on_fault="stop")
    assert res.n_run == 1 and res.n_failed == 1 and res.stopped["trial_id"] == "p0_L0.6_s80_r0"
    assert "camera lost the tags" in res.stopped["reason"]
    trials, _ = trials_io.read_run(tmp_path / "stop")
    assert list(trials["trial_id"]) == ["p0_L0.6_s80_r0"] and list(trials["status"]) == ["failed"]
    assert list(trials["fault"]) == [""]  # the trial failed on its own: no device reported a fault
    res = run_grid(spec(), tmp_path / "go", backend="one", backend_options=blind)
    assert res.n_run == 4 and res.n_failed == 4 and res.stopped is None


def test_on_fault_stop_on_a_lockstep_backend_keeps_the_whole_chunk(tmp_path):
    blind = {"camera_occlusion_p": 1.0, "camera_recovery_p": 0.0}
    # two chunks of 4 (batch = 4: the trials sorted by duration, one speed each)
    s = GridSpec.from_dict({**TINY, "grid": {**TINY["grid"], "speed_mm_s": [60, 80]}, "run": {"batch": 4}}, "tiny")
    res = run_grid(s, tmp_path / "run", backend_options=blind, on_fault="stop")
    assert res.n_run == 4 and res.stopped is not None  # the first chunk (one speed), not the second
    with pytest.raises(ConfigError, match="on_fault"):
        run_grid(s, tmp_path / "other", on_fault="maybe")


def test_resume_runs_device_faulted_trials_again_and_keeps_other_failures(tmp_path):
    out = tmp_path / "run"
    run_grid(spec(), out, limit=3)
    index = pd.read_parquet(out / trials_io.TRIALS_FILE)
    # as if the devices faulted in r0 and r1 failed on its own
    index.loc[index["trial_id"] == "p0_L0.6_s80_r0", ["status", "reason", "fault"]] = ["failed", "CAN timeout",
                                                                                        "CAN timeout"]
    index.loc[index["trial_id"] == "p0_L0.6_s80_r1", ["status", "reason"]] = ["failed", "tracking diverged"]
    trials_io.write_parquet(index, out / trials_io.TRIALS_FILE)
    res = run_grid(spec(), out, resume=True)
    assert res.n_skipped == 2 and res.n_run == 2  # r0 again, and r3
    by = trials_io.read_run(out)[0].set_index("trial_id")
    assert by.loc["p0_L0.6_s80_r0", "status"] == "ok" and by.loc["p0_L0.6_s80_r0", "fault"] == ""
    assert by.loc["p0_L0.6_s80_r1", "reason"] == "tracking diverged"
    assert len(by) == 4


def test_write_trials_is_all_or_nothing_per_batch_and_recoverable(tmp_path):
    def samples(n):
        return pd.DataFrame({"t_s": range(n), "x_m": 0.0, "y_m": 0.0, "z_m": 0.0})

    rows = [{"trial_id": f"t{i}", "pitch_deg": 0, "length_m": 1, "speed_mm_s": 10, "rep": i} for i in range(3)]
    run = tmp_path / "run"
    trials_io.write_trials(run, rows, [samples(5), samples(6), samples(7)])
    trials, s = trials_io.read_run(run)
    assert list(trials["n_samples"]) == [5, 6, 7] and len(s) == 18
    # bad input anywhere in a batch writes nothing of it
    bad = rows[:1] + [{**rows[1], "trial_id": "x/y"}]
    with pytest.raises(Exception, match="trial_id"):
        trials_io.write_trials(tmp_path / "bad", bad, [samples(1), samples(1)])
    assert not (tmp_path / "bad").exists()
    with pytest.raises(Exception, match="twice"):
        trials_io.write_trials(tmp_path / "bad", rows[:1] * 2, [samples(1), samples(1)])
    # a crash between the samples files and the index loses nothing: read_run recovers the rows
    index = pd.read_parquet(run / trials_io.TRIALS_FILE)
    trials_io.write_trials(run, [{**r, "trial_id": f"u{i}"} for i, r in enumerate(rows)],
                           [samples(2), samples(3), samples(4)])
    trials_io.write_parquet(index, run / trials_io.TRIALS_FILE)  # the batch's index write never happened
    trials, s = trials_io.read_run(run)
    assert sorted(trials["trial_id"]) == ["t0", "t1", "t2", "u0", "u1", "u2"] and len(s) == 27


def test_a_run_that_cannot_start_leaves_no_run_behind(tmp_path, monkeypatch):
    from longreach.errors import HardwareError

    class Unplugged(OneRobot):
        def _enable(self):
            raise HardwareError("CAN: cannot open interface 'socketcan' channel 'can0'")

    monkeypatch.setitem(registry.BACKENDS, "unplugged", Unplugged)
    with pytest.raises(HardwareError, match="can0"):
        run_grid(spec(), tmp_path / "run", backend="unplugged")
    assert not (tmp_path / "run").exists()  # a second try needs no --resume
    with pytest.raises(HardwareError):
        run_grid(spec(), tmp_path / "run", backend="unplugged")
