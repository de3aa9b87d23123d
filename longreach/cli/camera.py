"""calibrate-camera: pinhole intrinsics from chessboard views (OpenCV)."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..errors import ConfigError
from . import checks
from .app import command, console, emit_json
from .options import JsonOpt


@command("calibrate-camera")
def calibrate_camera(
    images: List[Path] = typer.Argument(..., help="chessboard images (PNG/JPEG), one view each"),
    board: str = typer.Option("8x5", "--board", help="inner corners COLSxROWS"),
    square_mm: float = typer.Option(9.56, "--square-mm", help="chessboard square side"),
    save: Optional[Path] = typer.Option(None, "--save", help="write the intrinsics to this calibration TOML"),
    keep_all: bool = typer.Option(False, "--keep-all", help="keep every view (no outlier-view rejection)"),
    json_out: bool = JsonOpt,
) -> None:
    """Camera intrinsics (K, distortion) and the RMS reprojection error from chessboard images."""
    from rich.markup import escape
    from rich.table import Table

    from ..calibration.camera import calibrate_chessboard, parse_board, save_camera_calibration
    from ..io import load_toml

    cols_rows = parse_board(board)
    checks.positive("--square-mm", square_mm, "mm")
    if save is not None and (save.suffix.lower() != ".toml" or save.is_dir()):
        raise ConfigError(f"{save}: --save writes a calibration TOML; give a .toml path")
    if save is not None and save.is_file():
        load_toml(save)  # --save updates its [camera] table: an unreadable file fails before the work
    cal = calibrate_chessboard([str(p) for p in images], cols_rows, square_mm / 1e3,
                               reject_factor=0.0 if keep_all else 3.0)
    if save is not None:
        save_camera_calibration(save, cal, header=f"Camera intrinsics: longreach calibrate-camera, "
                                                  f"{len(cal.used)} views of a {board} board, {square_mm:g} mm squares")
    payload = cal.summary() | {"board": list(cols_rows), "square_mm": square_mm,
                               "saved": None if save is None else str(save)}
    if json_out:
        emit_json(payload)
        return
    t = Table(title=f"calibrate-camera: {len(cal.used)} views, RMS reprojection error {cal.rms_px:.3f} px")
    t.add_column("quantity")
    t.add_column("value", justify="right")
    std = payload.get("K_std_px", {})
    for key, name in (("fx_px", "fx"), ("fy_px", "fy"), ("cx_px", "cx"), ("cy_px", "cy")):
        t.add_row(f"{name} (px)", f"{payload[key]:.2f} ± {std.get(name, float('nan')):.2f}")
    t.add_row("distortion k1 k2 p1 p2 k3", " ".join(f"{v:.4g}" for v in cal.dist))
    console.print(t)
    for f, why in cal.rejected.items():
        console.print(f"left out {escape(f)}: {why}")
    if save is not None:
        console.print(f"saved {escape(str(save))}")
