"""fit-plant --scheduler: the same parameters on a Dask LocalCluster as in the local fit."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from longreach.cli import app

pytest.importorskip("distributed")


def test_local_cluster_fit_equals_the_local_fit(giraf, tmp_path):
    proc = giraf / "grid" / "processed"
    run = tmp_path / "RUN"
    files = [str(proc / f"0722_length_24in_speed_{s}X_CONVERTED.csv") for s in (2, 10)]  # two speeds: two chunks
    r = CliRunner().invoke(app, ["import-trials", *files, "--mapping", "experiments/giraf_grid.toml", "--out", str(run)])
    assert r.exit_code == 0, r.output
    fits = {}
    for name, extra in (("here", []), ("dask", ["--scheduler", "local:2"])):
        out = tmp_path / f"{name}.toml"
        r = CliRunner().invoke(app, ["fit-plant", str(run), "--out", str(out), "--params",
                                     "blossoming.beta", "--max-iter", "1", "--scan", "0",
                                     "--json", *extra])
        assert r.exit_code == 0, r.output
        fits[name] = json.loads(r.stdout)
    here, dask = ({k: v["value"] for k, v in fits[n]["params"].items()} for n in ("here", "dask"))
    assert dask == here  # bit for bit: a trial's numbers are its seed's, wherever it ran
    assert fits["dask"]["n_simulations"] == fits["here"]["n_simulations"] > 1
    assert fits["dask"]["rss"] == fits["here"]["rss"]
    assert here["blossoming.beta"] != 0.5  # the fit moved (the test is not of a no-op)


@pytest.mark.parametrize("address, words", [("local:0", "local"), ("somewhere", "tcp://")])
def test_bad_scheduler(tmp_path, address, words):
    from longreach.analysis.simcluster import cluster
    from longreach.errors import ConfigError

    with pytest.raises(ConfigError, match=words):
        with cluster(address):
            pass
