"""A diagnosis kept: the selected model written as a calibration, with its [fit] note and history."""

from __future__ import annotations

from .diagnosis import Diagnosis


def save_calibration(diag: Diagnosis, path, data_path=None, command: str = "diagnose") -> dict:
    """Write the selected model into the calibration TOML ``path`` (its [static]/[vibration]
    table; other tables kept), note the fit in its [fit] table and append a history version.

    User effect files the model needs are stored relative to the calibration's folder, so
    the file works as ``run-grid --model`` / ``compare --model`` from anywhere. Returns
    {"saved", "history", "history_version"}.
    """
    import os
    from pathlib import Path

    from ..io import file_sha256, load_toml
    from ..physics.model import save_model
    from .history import append_history, history_path

    path = Path(path)
    final = diag.model.copy()
    needed = {final.effect(e).source for e in final.params}
    final.effects_files = [os.path.relpath(Path(f).resolve(), path.resolve().parent)
                           for f in final.effects_files if str(Path(f)) in needed or f in needed]
    old = load_toml(path) if path.is_file() else {}
    fit_table = dict(old.get("fit", {}))
    data = diag.data
    entry = {"command": command, f"rms_{data.unit}": diag.rms_after, "n": diag.final.n, "selected": diag.selected}
    if diag.adequacy is not None:  # a calibration that does not explain its data says so where it is kept
        entry["verdict"] = diag.verdict
        entry["adequate"] = bool(diag.adequacy.adequate)
    if data_path is not None:
        entry["data"] = str(data_path)
        if Path(data_path).is_file():
            entry["data_sha256"] = file_sha256(data_path)
    fit_table[data.kind] = entry
    from ..io.files import ctrl_c_held

    with ctrl_c_held():  # the calibration and its history's new version, both or neither
        save_model(path, final, extra={"fit": fit_table})
        hist = append_history(path, diag.final, data_path, command=command)
    return {"saved": str(path), "history": str(history_path(path)), "history_version": int(hist["version"].iloc[-1])}
