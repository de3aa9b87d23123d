"""route: cable routing at hooks at the speed the error map allows (paper §VII, Table I)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer

from ..errors import ConfigError
from ..resources import resource
from .app import DEFAULT_ROBOT, command, console, emit_json
from .options import EffectsFileOpt, TrustEffectsOpt, use_effects

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_HOOKS = resource("experiments/hooks_paper.toml")  # shipped with the package
DEFAULT_MAP_TABLE = resource("experiments/giraf_published_errors.csv")
DEFAULT_PRIMITIVE = Path(os.environ.get("LONGREACH_GIRAF", ROOT.parent / "shared" / "data" / "giraf")) \
    / "cable_routing" / "CLIVE_TRAJ_SMOOTH.csv"


@command("route")
def route_cmd(
    hooks: Path = typer.Option(DEFAULT_HOOKS, "--hooks", show_default="shipped hooks_paper.toml", help="hook tag poses (TOML [[hook]] or CSV); "
                               "default: the paper's four hooks"),
    primitive: Path = typer.Option(DEFAULT_PRIMITIVE, "--primitive", help="demonstrated motion, x,y,z in the "
                                   "hook-tag frame (default: the authors' CLIVE_TRAJ_SMOOTH.csv)"),
    error_map: Optional[Path] = typer.Option(None, "--map", help="error map from build-map (default: the "
                                             "paper's published table)"),
    max_error_mm: float = typer.Option(15.0, "--max-error-mm", help="error threshold ē for the speed pick"),
    backend: str = typer.Option("sim", "--backend", help="robot backend: sim (default) or hardware"),
    truth: Optional[Path] = typer.Option(None, "--truth", help="sim: truth file (default: the paper's robot)"),
    model: Optional[Path] = typer.Option(None, "--model", help="calibration the controller believes"),
    robot_file: Path = typer.Option(DEFAULT_ROBOT, "--robot", show_default="shipped giraf.toml", help="robot description TOML"),
    seed: int = typer.Option(0, "--seed", min=0, help="seed of the simulated run"),
    extrapolate: bool = typer.Option(False, "--extrapolate", help="allow hooks outside the map's grid"),
    out: Optional[Path] = typer.Option(None, "--out", help="write the executed trajectories as a RUN dataset"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing --out RUN that route (or "
                                   "another longreach command) wrote; a folder of yours is never replaced"),
    plot: Optional[Path] = typer.Option(None, "--plot", help="write one figure per hook here"),
    effects_file: Optional[list[Path]] = EffectsFileOpt,
    trust_effects: bool = TrustEffectsOpt,
    json_out: bool = typer.Option(False, "--json", help="print one JSON object"),
):
    """Route a cable through hooks: pick s* per hook from the error map, replay the primitive there."""
    use_effects(effects_file, trust_effects)
    _check_inputs(hooks, primitive, error_map, max_error_mm, truth, model, robot_file, out, overwrite, plot)
    from ..experiments.routing import RouteInterrupted

    try:
        results, trials, prim = _route(hooks, primitive, error_map, max_error_mm, backend, truth, model,
                                       robot_file, seed, extrapolate)
    except RouteInterrupted as exc:  # the hooks that ended are kept (a RUN with --out), exit 130
        _interrupted(exc, out, overwrite, primitive, backend, seed, hooks)
    payload = {"hooks": [r.as_dict() for r in results], "max_error_m": max_error_mm / 1e3, "backend": backend,
               "all_success": all(r.success for r in results),
               "measured_below_predicted": all(r.measured_e_m is not None and r.predicted_e_m is not None
                                               and r.measured_e_m <= r.predicted_e_m for r in results)}
    if out:
        payload["run_dir"] = str(_write_run(out, overwrite, results, trials, prim, backend, seed, hooks, primitive))
    if plot:
        from ..experiments.routing_plots import plot_route

        payload["plots"] = [str(p) for p in plot_route(results, trials, prim, plot)]
    if json_out:
        emit_json(payload)
        return
    _print_table(results, payload, backend, max_error_mm)


def _interrupted(exc, out, overwrite, primitive, backend, seed, hooks):
    """Ctrl-C during the routing: write the hooks that ended (with --out), say what was kept."""
    from ..experiments.routing import load_primitive
    from ..io.files import ctrl_c_held
    from .app import err_console

    n = exc.n_ended
    if out is not None and n:
        with ctrl_c_held():  # a second Ctrl-C does not cut the RUN short
            _write_run(out, overwrite, exc.results, exc.trials, load_primitive(primitive), backend, seed, hooks,
                       primitive)
        said = f"the {n} hook trial(s) that ended are kept in {out} (the one running then: failed, interrupted)"
    else:
        said = "no hook trial had ended" if not n else f"{n} hook trial(s) had ended (no --out: not written)"
    from ..io.stops import outcome

    word, code = outcome()  # interrupted (Ctrl-C, 130) or terminated (SIGTERM, 143)
    err_console.print(f"longreach route: {word}: {said}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(code)


def _check_inputs(hooks, primitive, error_map, max_error_mm, truth, model, robot_file, out, overwrite, plot) -> None:
    """Every input readable and every output writable before anything runs."""
    if not primitive.is_file():
        if primitive == DEFAULT_PRIMITIVE and not DEFAULT_PRIMITIVE.parents[1].is_dir():
            raise ConfigError(f"{primitive}: no such primitive file: the default one is the authors' data, and their "
                              f"folder {DEFAULT_PRIMITIVE.parents[1]} is absent (set LONGREACH_GIRAF to it, or give "
                              "--primitive x,y,z CSV in the hook-tag frame)")
        raise ConfigError(f"{primitive}: no such primitive file (give --primitive x,y,z CSV in the hook-tag frame)")
    from ..io.files import claim_output
    from . import checks

    checks.positive("--max-error-mm", max_error_mm, "mm")
    checks.input_file("--hooks", hooks, "hooks file")
    checks.input_file("--map", error_map, "error map")
    checks.input_file("--truth", truth, "truth file")
    checks.input_file("--model", model, "calibration file")
    checks.input_file("--robot", robot_file, "robot description")
    checks.output_dir("--out", out)
    checks.output_dir("--plot", plot)
    if out is not None:
        # a RUN of the toolkit's is replaced only with --overwrite; anything else never
        claim_output(out, overwrite=overwrite, option="--out", directory=True)
        if overwrite and out.is_dir() and any(out.iterdir()):
            from ..experiments.trials import check_replaceable

            check_replaceable(out)  # nor anything of the user's inside it


def _route(hooks, primitive, error_map, max_error_mm, backend, truth, model, robot_file, seed, extrapolate):
    """Load the robot, hooks, primitive and map; run the routing: (results, trials, primitive)."""
    import pandas as pd

    from ..experiments.error_map import ErrorMap
    from ..experiments.grid import backend_option_names, controller_model, route_options
    from ..experiments.routing import load_hooks, load_primitive, primitive_tag_layout, route
    from ..physics.arm import Arm
    from ..physics.fastarm import FastArm
    from ..robot import Robot

    robot = Robot.load(robot_file)
    hook_list = load_hooks(hooks)
    prim = load_primitive(primitive)
    emap = ErrorMap.load(error_map) if error_map else ErrorMap.from_table(pd.read_csv(DEFAULT_MAP_TABLE),
                                                                        source=str(DEFAULT_MAP_TABLE))
    arm = FastArm(Arm(robot, controller_model(robot, str(model) if model else None)))
    # a simulated camera needs the hook board's tags (a real board is wherever it is): the
    # options go only to a backend that takes them (asked by capability, not by name)
    known = backend_option_names(backend)
    wanted = {"tag_layout_m": primitive_tag_layout(prim)}
    options = {k: v for k, v in wanted.items() if known is None or k in known}
    if truth:
        options.update(route_options(backend, {"truth": str(truth)})[0])
    results, trials = route(hook_list, prim, emap, max_error_mm / 1e3, arm, backend=backend, robot=robot,
                            backend_options=options, seed=seed, extrapolate=extrapolate)
    return results, trials, prim


def _write_run(out: Path, overwrite: bool, results, trials, prim, backend: str, seed: int, hooks: Path,
               primitive: Path) -> Path:
    """The executed trajectories as one RUN, written whole (a temporary folder renamed into
    place) and marked as the toolkit's: a later ``--overwrite`` may replace it, nothing else."""
    import pandas as pd

    from ..experiments.trials import write_run
    from ..io import provenance

    rows, samples = [], []
    for r, tr in zip([r for r in results if r.status != "skipped"], trials):
        rows.append({"trial_id": tr.trial_id, "pitch_deg": r.pitch_deg, "length_m": r.length_m,
                     "speed_mm_s": r.speed_mm_s, "rep": 0, "seed": seed, "backend": backend, "status": tr.status,
                     "reason": tr.reason, "reference_id": "primitive"})
        if tr.samples is not None and len(tr.samples):
            samples.append(tr.samples.assign(trial_id=tr.trial_id))
    frame = pd.concat(samples, ignore_index=True) if samples else pd.DataFrame({"trial_id": []})
    return write_run(out, pd.DataFrame(rows), frame, {"primitive": prim},
                     provenance=provenance([hooks, primitive], command="route"), overwrite=overwrite, kind="route")


def _print_table(results, payload: dict, backend: str, max_error_mm: float) -> None:
    from rich.table import Table

    t = Table(title=f"cable routing on {backend}: ē = {max_error_mm:g} mm (paper Table I)")
    for col in ("hook", "θ2 (°)", "d3 (m)", "s* (mm/s)", "e (mm)", "e_meas (mm)", "success"):
        t.add_column(col, justify="right")
    for r in results:
        t.add_row(r.hook, f"{r.pitch_deg:.0f}", f"{r.length_m:.2f}",
                  "—" if r.speed_mm_s is None else f"{r.speed_mm_s:.1f}",
                  "—" if r.predicted_e_m is None else f"{r.predicted_e_m * 1e3:.1f}",
                  "—" if r.measured_e_m is None else f"{r.measured_e_m * 1e3:.1f}",
                  "yes" if r.success else f"no: {r.reason or r.status}")
    console.print(t)
    console.print(("every hook routed" if payload["all_success"] else "not every hook was routed")
                  + ("; the measured error stayed below the predicted one at every hook"
                     if payload["measured_below_predicted"] else ""))
