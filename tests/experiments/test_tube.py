"""Task tube and task error: known answers by construction, a brute-force check, alignment."""

import numpy as np
import pandas as pd
import pytest

from longreach.errors import DataError
from longreach.experiments.tube import (check_reference, evaluate_run, fit_offset, group_tubes, load_reference,
                                        merge_tubes, nearest_reference, point95, square_path, task_error, task_tube,
                                        tube95)


def outward_normals(ref, center):
    """Unit in-plane outward normals of a square's side points (zero at the corners)."""
    rel = ref - center
    n = np.zeros_like(ref)
    ax = np.abs(rel[:, :2])
    side_x = ax[:, 0] > ax[:, 1] + 1e-12
    side_y = ax[:, 1] > ax[:, 0] + 1e-12
    n[side_x, 0] = np.sign(rel[side_x, 0])
    n[side_y, 1] = np.sign(rel[side_y, 1])
    return n


def test_square_path_layout():
    c = np.array([0.1, -0.2, 0.3])
    sq = square_path(0.1, c, "xy", 200)
    assert sq.shape == (200, 3)
    steps = np.linalg.norm(np.diff(np.vstack([sq, sq[:1]]), axis=0), axis=1)
    assert np.allclose(steps, 0.002)                  # 400 mm perimeter in 200 equal steps
    assert np.allclose(sq[0], c + [-0.05, -0.05, 0])  # starts at the (−,−) corner, runs +x first
    assert sq[1, 0] > sq[0, 0]
    assert np.allclose(sq[:, 2], c[2])


def test_square_path_is_the_authors_goal_file(giraf):
    for name in ("0722_OPTIMAL_SQUARE.csv", "0723_VERT_OPTIMAL_SQUARE.csv"):
        goal = load_reference(giraf / "grid" / "goals" / name)
        sq = square_path(0.1, goal.mean(axis=0), "xy", 200)
        assert np.abs(sq - goal).max() < 1e-12


def test_known_distances_give_known_metrics():
    """Each side point gets samples at exactly chosen outward distances: point95 and
    tube95 are then the percentiles of those distances, computed independently."""
    c = np.zeros(3)
    ref = square_path(0.1, c, "xy", 200)
    n = outward_normals(ref, c)
    side = np.flatnonzero(np.linalg.norm(n, axis=1) > 0)
    rng = np.random.default_rng(1)
    dists, pts, radius = [], [], np.zeros(len(ref))
    for i in side:
        d = rng.uniform(0.0001, 0.0009, size=3)     # < half the 2 mm spacing: nearest is g_i itself
        pts.append(ref[i] + d[:, None] * n[i])
        dists.append(d)
        radius[i] = d.max()
    pts, dists = np.vstack(pts), np.concatenate(dists)
    assert task_error(pts, ref, "point95") == pytest.approx(np.percentile(dists, 95), abs=1e-12)
    radii = task_tube(pts, ref)
    assert np.allclose(radii[side], radius[side], atol=1e-12)
    # corner points chose no sample: their radius is the distance to the nearest sample
    corners = np.setdiff1d(np.arange(len(ref)), side)
    for i in corners:
        assert radii[i] == pytest.approx(np.linalg.norm(pts - ref[i], axis=1).min())
    assert task_error(pts, ref, "tube95") == pytest.approx(np.percentile(radii, 95))
    assert task_error(pts, ref, "tube95") >= task_error(pts, ref, "point95")


def naive_tube(points, ref):
    """The authors' local_max_errors, written as plainly as possible."""
    out = np.zeros(len(ref))
    for i, g in enumerate(ref):
        d_all = np.linalg.norm(ref[None, :, :] - points[:, None, :], axis=2)
        owner = d_all.argmin(axis=1)
        mine = points[owner == i]
        out[i] = np.linalg.norm(mine - g, axis=1).max() if len(mine) else np.linalg.norm(points - g, axis=1).min()
    return out


def test_batched_tubes_match_brute_force_and_merge_is_the_union():
    rng = np.random.default_rng(0)
    ref = square_path(0.1, [0, 0, 0], "xy", 40)
    groups = np.repeat(np.arange(3), [150, 80, 5])
    pts = ref[rng.integers(0, len(ref), groups.size)] + rng.normal(0, 0.004, (groups.size, 3))
    d, i = nearest_reference(pts, ref)
    brute = np.sqrt(((pts[:, None] - ref[None]) ** 2).sum(-1)).min(axis=1)
    assert np.allclose(d, brute)
    radii, counts, fallback = group_tubes(pts, d, i, groups, 3, ref)
    for g in range(3):
        assert np.allclose(radii[g], naive_tube(pts[groups == g], ref))
    assert counts.sum() == len(pts)
    assert np.allclose(merge_tubes(radii, counts, fallback), naive_tube(pts, ref))


def test_unchosen_goal_points_get_the_exact_nearest_point_in_any_order_and_size():
    """Goal points no point chose get the distance to their group's nearest point: the same
    number, to the last bit, as the distance matrix (small groups) and a KD-tree (large ones),
    whether the points come group by group or shuffled."""
    rng = np.random.default_rng(4)
    ref = square_path(0.1, [0, 0, 0], "xy", 200)
    sizes = [3, 40, 900, 2500]  # 3 × 200 pairs (matrix) … 2500 × ~150 (KD-tree)
    groups = np.repeat(np.arange(len(sizes)), sizes)
    side = ref[:50]  # every point near one side: the other goal points are unchosen
    pts = side[rng.integers(0, 50, groups.size)] + rng.normal(0, 0.003, (groups.size, 3))
    for order in (np.arange(groups.size), rng.permutation(groups.size)):
        g, p = groups[order], pts[order]
        d, i = nearest_reference(p, ref)
        radii, counts, fallback = group_tubes(p, d, i, g, len(sizes), ref)
        for k in range(len(sizes)):
            mine = p[g == k]
            empty = counts[k] == 0
            assert empty.sum() > 100
            exact = np.sqrt(((ref[empty, None, :] - mine[None, :, :]) ** 2).sum(-1)).min(axis=1)
            assert np.array_equal(fallback[k, empty], exact) and np.array_equal(radii[k, empty], exact)
            assert np.isnan(fallback[k, ~empty]).all()


def test_percentile_helpers():
    assert point95(np.arange(101.0)) == pytest.approx(95.0)
    assert tube95(np.array([np.nan, 1.0, 2.0, 3.0])) == pytest.approx(np.percentile([1, 2, 3], 95))
    assert np.isnan(point95(np.array([])))


def test_segment_percentiles_are_numpys_to_the_bit():
    """The per-trial/per-condition point95 and max come from one partition per segment: each is
    numpy's np.percentile(segment, 95) and segment.max(), the same float (sizes 0-299 and large,
    ties and repeated values included), so every published e reproduces as before."""
    from longreach.experiments.tube import _segment_p95

    rng = np.random.default_rng(3)
    sizes = np.r_[np.arange(300), rng.integers(300, 30_000, 40)]
    segs = [(rng.random(n), rng.integers(0, 4, n) * 1e-3, rng.exponential(0.01, n))[n % 3] for n in sizes]
    p95, top = _segment_p95(np.concatenate(segs), np.r_[0, np.cumsum(sizes)])
    want = np.array([np.percentile(v, 95) if len(v) else np.nan for v in segs])
    assert np.array_equal(p95, want, equal_nan=True)
    assert np.array_equal(top, [v.max() if len(v) else np.nan for v in segs], equal_nan=True)
    assert np.isnan(p95[0]) and p95[1] == segs[1][0]


def test_the_path_helpers_import_no_kd_tree():
    """importers, figures and the mapping import tube.py for its path helpers: scipy.spatial
    (0.45 s) is imported only when a KD-tree is queried."""
    import subprocess
    import sys

    code = ("import sys; import longreach.experiments.tube as t; a = 'scipy.spatial' in sys.modules; "
            "import numpy as np; t.task_error(np.zeros((5, 3)), t.square_path(0.1, [0, 0, 0], 'xy', 8)); "
            "print(a, 'scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "True"]


def test_reference_shape_is_checked(tmp_path):
    with pytest.raises(DataError, match="N×3"):
        check_reference(np.zeros((10, 2)))
    with pytest.raises(DataError, match="at least 3"):
        check_reference(np.zeros((2, 3)))
    bad = tmp_path / "goal.csv"
    bad.write_text("0.1,0.2\n0.3,0.4\n0.5,0.6\n")
    with pytest.raises(DataError, match="goal.csv.*N×3"):
        load_reference(bad)


def test_fit_offset_recovers_a_known_in_plane_shift():
    rng = np.random.default_rng(3)
    ref = square_path(0.1, [0.2, 0.1, -0.3], "xy", 200)
    true = np.array([0.003, -0.002, 0.0])
    pts = np.repeat(ref, 5, axis=0) + true + rng.normal(0, 0.0005, (1000, 3))
    off = fit_offset(pts, ref, "point95")
    assert np.allclose(off, true, atol=3e-4)
    assert abs(off[2]) < 1e-12                       # in the reference's plane only
    assert task_error(pts - off, ref) < 0.5 * task_error(pts, ref)


def _run(trials_spec, rng):
    ref = square_path(0.1, [0, 0, 0], "xy", 200)
    rows, parts = [], []
    for k, (tid, cond, n, sigma) in enumerate(trials_spec):
        rows.append({"trial_id": tid, "pitch_deg": cond[0], "length_m": cond[1], "speed_mm_s": cond[2], "rep": k,
                     "status": "ok", "reason": "", "reference_id": "sq"})
        p = ref[rng.integers(0, 200, n)] + rng.normal(0, sigma, (n, 3))
        parts.append(pd.DataFrame({"trial_id": tid, "t_s": np.arange(n) / 100.0, "x_m": p[:, 0], "y_m": p[:, 1], "z_m": p[:, 2]}))
    return pd.DataFrame(rows), pd.concat(parts, ignore_index=True), {"sq": ref}


def test_evaluate_run_conditions_use_every_point_and_flag_short_trials():
    rng = np.random.default_rng(5)
    trials, samples, refs = _run([("a", (0, 0.6, 17), 500, 0.002), ("b", (0, 0.6, 17), 400, 0.004),
                                  ("c", (0, 0.6, 17), 7, 0.002), ("d", (0, 1.2, 17), 300, 0.01)], rng)
    samples.loc[[3, 10, 600], "x_m"] = np.nan            # occlusion
    rep = evaluate_run(trials, samples, refs, metric="point95")
    cond = rep.conditions.set_index("length_m")
    finite = samples[np.isfinite(samples["x_m"])]
    ref = refs["sq"]
    for L, ids in ((0.6, ["a", "b", "c"]), (1.2, ["d"])):
        pts = finite[finite["trial_id"].isin(ids)][["x_m", "y_m", "z_m"]].to_numpy()
        assert cond.loc[L, "e_m"] == pytest.approx(task_error(pts, ref, "point95"))
        assert cond.loc[L, "n_points"] == len(pts)
    assert cond.loc[0.6, "n_nan_dropped"] == 3
    assert cond.loc[0.6, "n_trials"] == 3
    short = rep.trials.set_index("trial_id").loc["c"]
    assert np.isnan(short["e_m"]) and "too few points" in short["reason"]
    assert any("NaN" in w for w in rep.warnings) and any("fewer than" in w for w in rep.warnings)
    # tube95 on the same run: the paper's metric is the larger one
    rep95 = evaluate_run(trials, samples, refs, metric="tube95")
    assert (rep95.conditions["e_m"].to_numpy() >= rep.conditions["e_m"].to_numpy()).all()
    table = rep.table()
    assert set(table["level"]) == {"condition", "trial"}
    assert len(table.iloc[0]["radii_m"]) == 200


def test_evaluate_run_bad_input():
    rng = np.random.default_rng(6)
    trials, samples, refs = _run([("a", (0, 0.6, 17), 50, 0.002)], rng)
    with pytest.raises(DataError, match="no such reference"):
        evaluate_run(trials.assign(reference_id="other"), samples, refs)
    with pytest.raises(DataError, match="metric"):
        evaluate_run(trials, samples, refs, metric="rms")
    with pytest.raises(DataError, match="no usable trials"):
        evaluate_run(trials.assign(status="failed"), samples, refs)
    with pytest.raises(DataError, match="no condition has at least"):
        evaluate_run(trials, samples.iloc[:5], refs)
