"""Camera intrinsics: a synthetic chessboard with known K, the authors' 21 views, and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from longreach.calibration.camera import calibrate_chessboard, load_camera_calibration, parse_board
from longreach.cli import app
from longreach.errors import ConfigError, DataError, FitError

runner = CliRunner()


def chessboard_views(K, n=8, board=(8, 5), square=0.02, seed=0):
    """Render a chessboard (supersampled, through warpPerspective) at n known poses."""
    import cv2

    from longreach.kinematics.rotation import make_pose, rotation_rpy

    rng = np.random.default_rng(seed)
    cols, rows = board
    px = 40
    sheet = np.full(((rows + 3) * px, (cols + 3) * px), 255, np.uint8)
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                sheet[(r + 1) * px:(r + 2) * px, (c + 1) * px:(c + 2) * px] = 0
    k = 4
    Ks = K.copy()
    Ks[:2] *= k
    Ks[0, 2], Ks[1, 2] = k * (K[0, 2] + 0.5) - 0.5, k * (K[1, 2] + 0.5) - 0.5
    # sheet pixel → board metres; the first inner corner is the board origin
    A = np.array([[square / px, 0, -2 * square + 0.5 * square / px], [0, square / px, -2 * square + 0.5 * square / px],
                  [0, 0, 1]])
    out = []
    for _ in range(n):
        R = rotation_rpy(*np.radians(rng.uniform(-25, 25, 3)))
        centre = np.array([(cols - 1) * square / 2, (rows - 1) * square / 2, 0])
        t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.02, 0.02), rng.uniform(0.35, 0.5)]) - R @ centre
        T = make_pose(R, t)
        H = Ks @ np.column_stack([T[:3, 0], T[:3, 1], T[:3, 3]]) @ A
        big = cv2.warpPerspective(sheet, H, (640 * k, 480 * k), flags=cv2.INTER_LINEAR, borderValue=200)
        img = cv2.resize(big, (640, 480), interpolation=cv2.INTER_AREA).astype(float)
        img += rng.normal(0, 1.5, img.shape)
        out.append(np.clip(img, 0, 255).astype(np.uint8))
    return out


def test_synthetic_chessboard_recovers_known_intrinsics():
    K = np.array([[600.0, 0, 322.0], [0, 600.0, 238.0], [0, 0, 1]])
    cal = calibrate_chessboard(chessboard_views(K, n=10), (8, 5), 0.02)
    assert len(cal.used) == 10 and cal.rms_px < 0.2
    assert cal.K[0, 0] == pytest.approx(600, rel=0.01) and cal.K[1, 1] == pytest.approx(600, rel=0.01)
    assert cal.K[0, 2] == pytest.approx(322, abs=3) and cal.K[1, 2] == pytest.approx(238, abs=3)


def test_the_authors_views_calibrate_far_better_than_their_2p5_px(giraf):
    files = sorted((giraf / "camera_calibration").glob("*.png"))
    assert len(files) == 21
    every = calibrate_chessboard(files, (8, 5), 9.56e-3, reject_factor=0)
    assert len(every.used) == 21 and every.rms_px < 0.6  # all 21 views: 0.44 px
    cal = calibrate_chessboard(files, (8, 5), 9.56e-3)
    assert cal.rms_px < 0.25  # blurred views left out: 0.15 px on 16 views
    assert len(cal.used) >= 14
    assert 640 < cal.K[0, 0] < 720 and 300 < cal.K[0, 2] < 360 and 220 < cal.K[1, 2] < 270


def test_bad_inputs(tmp_path):
    with pytest.raises(ConfigError):
        parse_board("8by5")
    with pytest.raises(DataError, match="no such image"):
        calibrate_chessboard([tmp_path / "missing.png"])
    junk = tmp_path / "junk.png"
    junk.write_text("not an image")
    with pytest.raises(DataError, match="not an image"):
        calibrate_chessboard([junk])
    blank = [np.full((480, 640), 128, np.uint8)] * 3
    with pytest.raises(FitError, match="only 0 of 3 images"):
        calibrate_chessboard(blank)


def test_cli_json_and_save(giraf, tmp_path):
    out = tmp_path / "cam.toml"
    files = [str(p) for p in sorted((giraf / "camera_calibration").glob("*.png"))]
    r = runner.invoke(app, ["calibrate-camera", *files, "--board", "8x5", "--square-mm", "9.56", "--save", str(out),
                            "--json"])
    assert r.exit_code == 0, r.output
    payload = json.loads(r.stdout)
    assert payload["rms_px"] < 0.25 and payload["n_views"] >= 14 and len(payload["K"]) == 3
    cal = load_camera_calibration(out)
    assert np.allclose(cal.K, payload["K"]) and cal.rms_px == pytest.approx(payload["rms_px"])


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path):
    out = tmp_path / "cam.toml"
    r = runner.invoke(app, ["calibrate-camera", str(tmp_path / "nope.png"), "--save", str(out)])
    assert r.exit_code == 2 and "no such image" in r.output
    assert not out.exists()
    r = runner.invoke(app, ["calibrate-camera", str(tmp_path / "nope.png"), "--board", "8"])
    assert r.exit_code == 2
