"""doctor: is everything a hardware run needs there and answering? measure-poses: static poses on any backend."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Literal, Optional

import typer

from .app import app, command, console, emit_json  # noqa: F401
from .options import JsonOpt, OverwriteOpt, RobotOpt

if TYPE_CHECKING:
    from ..robot import Robot

EXIT_MISSING = 1  # something the run needs is missing (bad input stays 2)


@command("doctor")
def doctor(
    robot_file: Optional[Path] = RobotOpt,
    can_interface: Optional[str] = typer.Option(None, "--can-interface", help="python-can interface (socketcan, pcan, slcan, …)"),
    can_channel: Optional[str] = typer.Option(None, "--can-channel", help="CAN channel (can0, PCAN_USBBUS1, /dev/ttyACM0 …)"),
    serial_port: Optional[str] = typer.Option(None, "--serial-port", help="Dynamixel serial port (U2D2)"),
    camera: Optional[str] = typer.Option(None, "--camera", help="camera index, device, image folder, or 'none'"),
    probe_motors: bool = typer.Option(False, "--probe-motors", help="also enter and leave motor mode on each AK motor"),
    emulate: bool = typer.Option(False, "--emulate", help="run the same checks against the built-in device emulators"),
    json_out: bool = JsonOpt,
) -> None:
    """Check the CAN interface, the Dynamixel port and servo IDs, the camera and the mocap; exit 1 if any is missing."""
    from rich.markup import escape
    from rich.table import Table

    from ..drivers.hardware.doctor import run_checks
    from ..robot import Robot

    robot = Robot.load(robot_file)
    checks = run_checks(robot, emulate=emulate, probe_motors=probe_motors, can_interface=can_interface,
                        can_channel=can_channel, serial_port=serial_port,
                        camera="config" if camera is None else camera)
    failed = [c for c in checks if c.status == "fail"]
    ok = not failed
    needed = [c for c in checks if c.status != "skipped"]
    none_found = bool(needed) and len(failed) == len(needed)
    if none_found and not emulate:
        summary = ("no robot hardware found: " + "; ".join(f"{c.device}: {c.detail}" for c in failed)
                   + ". To check the software alone: longreach doctor --emulate")
    elif failed:
        summary = "missing: " + ", ".join(c.device for c in failed)
    else:
        summary = "everything a hardware run needs answers" + (" (emulated devices)" if emulate else "")
    if json_out:
        emit_json({"ok": ok, "emulated": emulate, "summary": summary, "missing": [c.device for c in failed],
                   "checks": [c.to_dict() for c in checks]})
    else:
        t = Table(title="longreach doctor" + (" (emulated devices)" if emulate else ""))
        for col in ("device", "status", "found", "what to do"):
            t.add_column(col, overflow="fold")
        style = {"ok": "green", "fail": "bold red", "skipped": "dim"}
        for c in checks:
            t.add_row(c.device, f"[{style[c.status]}]{c.status}[/]", escape(c.detail), escape(c.fix))
        console.print(t)
        console.print(escape(summary), style="bold red" if failed else "green", soft_wrap=True)
    if failed:
        raise typer.Exit(EXIT_MISSING)


def _backend_options(backend: str, option: list[str], truth: Optional[Path], seed: int) -> tuple[dict, dict]:
    """The backend's options from --option KEY=VALUE, --truth and --seed; a note for each one it ignores."""
    from ..drivers.registry import option_names, parse_options, route_options
    from .app import err_console

    opts = parse_options(option)
    if truth is not None:
        opts["truth"] = str(truth)
    known = option_names(backend)
    if "seed" not in opts and (known is None or "seed" in known):
        opts["seed"] = seed
    opts["mocap_frame"] = "base"
    opts, ignored = route_options(backend, opts)
    for key, owners in ignored.items():
        err_console.print(f"longreach measure-poses: note: option '{key}' is for backend {'/'.join(owners)}, "
                          f"not {backend}: ignored", markup=False, highlight=False)
    return opts, ignored


def _poses_to_measure(plan: Optional[Path], design: Optional[Path], robot: "Robot"):
    """(the poses, the file they came from): a checked plan (--plan) or a design (--design, default)."""
    if plan is not None:
        from ..analysis.design_poses import read_pose_plan

        return read_pose_plan(plan, robot), plan
    from ..experiments.poses import load_design

    return load_design(design, robot), design


MAX_RECORD_S = 600.0  # a pose is a static reading: minutes of mocap at most
MAX_SETTLE_S = 3600.0


@command("measure-poses")
def measure_poses_cmd(
    out: Path = typer.Option(..., "--out", help="where to write the poses (.csv or .parquet; the pose schema)"),
    backend: str = typer.Option("sim", "--backend", help="robot backend: sim (default) or hardware"),
    design: Optional[Path] = typer.Option(None, "--design", help="design TOML ([poses]: pitches_deg, lengths_m, "
                                          "loads_n, wrists) or a table of joint values (+ load_n); default: "
                                          "7 pitches × 6 lengths × 2 loads × 3 wrists"),
    plan: Optional[Path] = typer.Option(None, "--plan", help="a pose plan (longreach design --out on pose data): "
                                        "exactly its poses, checked (no pose twice, within the joint limits)"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="sim: truth file (what the plant really is)"),
    robot_file: Optional[Path] = RobotOpt,
    seed: int = typer.Option(0, "--seed", min=0, help="sim: noise seed"),
    option: list[str] = typer.Option([], "--option", help="backend option KEY=VALUE, repeatable (as for run-grid: "
                                     "sim [plant] fields; hardware emulate=true …)"),
    record_s: float = typer.Option(3.0, "--record-s", help="motion capture averaged this long at each pose"),
    settle_timeout_s: float = typer.Option(30.0, "--settle-timeout-s", help="give a pose up if the boom has not "
                                           "settled by then"),
    on_fault: Literal["continue", "stop"] = typer.Option("continue", "--on-fault", help="after a pose that failed: continue or stop"),
    overwrite: bool = OverwriteOpt,
    json_out: bool = JsonOpt,
) -> None:
    """Park the robot at static poses and record the joints and the mocap tip (robot base frame)."""
    from rich.markup import escape
    import sys

    from ..drivers import open_robot
    from ..errors import ConfigError
    from ..experiments.measure import MeasureInterrupted, MeasureSettings, measure_poses
    from ..experiments.poses import write_poses
    from ..io import provenance
    from ..robot import Robot
    from .app import err_console
    from . import checks

    if out.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise ConfigError(f"{out}: unknown output format '{out.suffix}' (use .csv or .parquet)")
    if on_fault not in ("continue", "stop"):
        raise ConfigError(f"--on-fault must be 'continue' or 'stop', not '{on_fault}'")
    checks.output_file("--out", out, overwrite)
    # finite and bounded here (1e300 s recorded for ever); MeasureSettings wants > 0
    checks.number("--record-s", record_s, le=MAX_RECORD_S, unit="s", why="of mocap averaged at each pose")
    checks.number("--settle-timeout-s", settle_timeout_s, le=MAX_SETTLE_S, unit="s", why="waited at each pose")
    checks.input_file("--design", design, "pose design")
    checks.input_file("--plan", plan, "pose plan")
    if plan is not None and design is not None:
        raise ConfigError("--plan and --design both given; give one")
    checks.input_file("--truth", truth, "truth file")
    settings = MeasureSettings().updated(record_s=record_s, settle_timeout_s=settle_timeout_s)
    robot = Robot.load(robot_file)
    poses, design = _poses_to_measure(plan, design, robot)
    opts, ignored = _backend_options(backend, option, truth, seed)

    def ask_payload(load_n: float) -> None:
        err_console.print(f"hang {load_n:g} N at the tip (0 = none), then press Enter", markup=False)
        sys.stdin.readline()

    interactive = sys.stdin is not None and sys.stdin.isatty()
    def write(res) -> None:
        write_poses(res.poses, out, robot, provenance([p for p in (design, truth) if p], command="measure-poses",
                                                      backend=backend, seed=seed, record_s=record_s))

    try:
        with open_robot(backend, robot, **opts) as driver:
            res = measure_poses(driver, poses, settings, on_fault=on_fault,
                                change_payload=ask_payload if interactive else None)
    except MeasureInterrupted as exc:  # Ctrl-C: the poses measured are kept, exit 130
        from ..io.files import ctrl_c_held

        n = exc.result.n_ok
        if n:
            with ctrl_c_held():
                write(exc.result)
        from ..io.stops import outcome

        said = f"the {n} of {exc.result.n_design} poses measured are kept in {out}" if n else "no pose was measured"
        word, code = outcome()  # interrupted (Ctrl-C, 130) or terminated (SIGTERM, 143)
        err_console.print(f"longreach measure-poses: {word}: {said}", markup=False, highlight=False,
                          soft_wrap=True)
        raise typer.Exit(code) from None
    files = []
    if res.n_ok:
        write(res)
        files.append(str(out))
    payload = {"out": files[0] if files else None, "backend": backend, "n_design": res.n_design, "n_ok": res.n_ok,
               "n_failed": len(res.failed), "failed": res.failed, "stopped": res.stopped,
               "max_tip_std_m": float(res.poses["tip_std_m"].max()) if res.n_ok else None,
               "ignored_options": ignored}
    if json_out:
        emit_json(payload)
    else:
        console.print(f"measure-poses on {backend}: {res.n_ok} of {res.n_design} poses measured"
                      + (f", {len(res.failed)} failed" if res.failed else "")
                      + (f" → {out}" if files else " (nothing written)"), soft_wrap=True)
        for f in res.failed[:10]:
            console.print(f"  pose {f['pose_id']}: {escape(f['reason'])}", soft_wrap=True)
    if res.stopped or not res.n_ok:
        raise typer.Exit(EXIT_MISSING)
