"""Remote Dask workers run the trials the run asked for: they get the run's --effects-file and
--trust-effects (a LocalCluster's worker processes were started before the choice was made,
as a remote cluster's are), and worker runs report progress between finished trials."""

from __future__ import annotations

import pytest

from longreach.experiments import trials as trials_io
from longreach.experiments.grid import GridSpec, run_grid
from longreach.physics.model import use_effects_files

distributed = pytest.importorskip("distributed")

SAG = '''
from longreach import effect


@effect(params={"c1": ("m", 0.0)})
def remote_sag(b, c1):
    """A constant sag of the boom tip (known: c1)."""
    return c1 + 0.0 * b.L
'''

TRUTH = '''
[static]
base = "gravity_bending"
rho_kg_m = 0.188
end_mass_kg = 0.5
{files}
[static.effects.gravity_bending]
EI = 91.246
[static.effects.remote_sag]
c1 = 0.004
'''

TINY = {"grid": {"pitch_deg": [0], "length_m": [0.6, 0.9], "speed_mm_s": [80]},
        "path": {"size_m": 0.04}, "trial": {"hold_s": 0.5}}


@pytest.fixture(scope="module")
def cluster():
    # worker processes, started before any effects choice: they inherit nothing of it
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as c:
        yield c


@pytest.fixture
def world(tmp_path):
    (tmp_path / "sag.py").write_text(SAG)
    (tmp_path / "named.toml").write_text(TRUTH.format(files='effects_files = ["sag.py"]'))
    (tmp_path / "plain.toml").write_text(TRUTH.format(files=""))
    yield tmp_path
    use_effects_files()  # back to the safe default for the tests after this one


def samples(run):
    return trials_io.read_run(run)[1].sort_values(["trial_id", "t_s"]).reset_index(drop=True)


@pytest.mark.parametrize("how", ["effects-file", "trust-effects"])
def test_remote_workers_see_the_runs_effects(world, cluster, how):
    spec = GridSpec.from_dict(TINY, "tiny")
    if how == "effects-file":  # --effects-file sag.py, the truth names the effect only
        use_effects_files([world / "sag.py"])
        truth = world / "plain.toml"
    else:  # --trust-effects: the truth names its own effects file
        use_effects_files([], trust_named=True)
        truth = world / "named.toml"
    local = run_grid(spec, world / "local", seed=1, truth=truth)
    remote = run_grid(spec, world / "remote", seed=1, truth=truth, scheduler=cluster.scheduler_address)
    assert local.n_ok == remote.n_ok == 2
    assert samples(world / "local").equals(samples(world / "remote"))  # not silently another robot
    # and the effect is in play: the default truth (no sag) gives other numbers
    run_grid(spec, world / "nosag", seed=1)
    assert not samples(world / "local").equals(samples(world / "nosag"))


def test_worker_runs_report_motion_between_finished_trials(tmp_path, cluster):
    # one chunk per speed: each finishes at once, so only the motion ticks move the bar before
    spec = GridSpec.from_dict({**TINY, "grid": {**TINY["grid"], "speed_mm_s": [40, 50]}}, "tiny")
    for name, kw in {"procs": {"workers": 2}, "dask": {"scheduler": cluster.scheduler_address}}.items():
        calls = []
        run_grid(spec, tmp_path / name, seed=1, progress=lambda *a: calls.append(a), **kw)
        between = [c for c in calls if c[0] == 0 and c[2] > 0]  # motion seen before any trial was written
        assert between, (name, calls[:5])
        motions = [c[2] for c in calls]
        assert calls[-1][0] == 4 and motions[-1] == pytest.approx(calls[-1][3])
        assert all(b >= a - 1e-9 for a, b in zip(motions, motions[1:])), (name, motions)  # never steps back
