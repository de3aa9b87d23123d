"""`make demo`: the toolkit's story, end to end, in a few minutes on a laptop.

1. Calibration on the authors' real data (simulated data with a planted effect when
   ../shared/data/giraf is absent): the base model, where it fails, the effect found,
   the error before and after; the vibration model.
2. The simulated grid on a robot with a hidden effect, evaluated with task tubes and
   the error map; the effect found from pose measurements; the corrected grid.
3. Cable routing at the paper's four hooks at the speeds the error map allows.

Every step runs the real command line (shown as it runs) and writes into
``out/demo/``; ``out/demo/index.md`` and ``index.html`` tie the figures together.
"""

from __future__ import annotations

import argparse
import html
import json
import os
import shlex
import subprocess
import sys
import threading
import time

from .resources import resource
from pathlib import Path

from longreach.io import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
GIRAF = Path(os.environ.get("LONGREACH_GIRAF", ROOT.parent / "shared" / "data" / "giraf"))


class Story:
    """The demo's sections (for index.md/html) and what it prints: at once, or, for a story
    told while another one runs (``live=False``), kept until ``flush``."""

    def __init__(self, out: Path, live: bool = True):
        self.out = out
        self.sections: list[tuple[str, list[str]]] = []
        self.t0 = time.time()
        self.live, self.kept = live, []
        self.proc, self.stopped = None, False

    def print(self, text: str) -> None:
        if self.live:
            print(text, flush=True)
        else:
            self.kept.append(text)

    def flush(self) -> None:
        for text in self.kept:
            print(text, flush=True)
        self.kept, self.live = [], True

    def section(self, title: str) -> None:
        self.print(f"\n=== {title}")
        self.sections.append((title, []))

    def say(self, text: str) -> None:
        self.print(f"  {text}")
        self.sections[-1][1].append(text)

    def figure(self, path) -> None:
        path = Path(path)
        if path.is_file():
            self.sections[-1][1].append(f"![{path.stem}]({path.relative_to(self.out)})")

    def run(self, *args: str, check: bool = True) -> dict:
        cmd = [sys.executable, "-m", "longreach", *map(str, args)]
        shown = "longreach " + " ".join(shlex.quote(_short(a)) for a in args)
        self.print(f"  $ {shown}")
        self.sections[-1][1].append(f"`$ {shown}`")
        if self.stopped:
            raise SystemExit("demo stopped")
        with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT) as proc:
            self.proc = proc
            stdout, stderr = proc.communicate()
        self.proc = None
        if proc.returncode not in (0,) and check:
            raise SystemExit(f"demo step failed ({proc.returncode}): {shown}\n{stderr.strip()}")
        try:
            return json.loads(stdout) if "--json" in args else {}
        except json.JSONDecodeError:
            return {}

    def stop(self) -> None:
        """End the command this story is running (the demo failed or was interrupted elsewhere)."""
        self.stopped = True
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.terminate()

    def write_index(self) -> None:
        md = ["# longreach demo", "", f"Made by `make demo` in {time.time() - self.t0:.0f} s.", ""]
        for title, items in self.sections:
            md += [f"## {title}", ""] + [f"{i}\n" for i in items]
        atomic_write_text(self.out / "index.md", "\n".join(md))
        body = []
        for title, items in self.sections:
            body.append(f"<h2>{html.escape(title)}</h2>")
            for i in items:
                if i.startswith("!["):
                    src = i[i.index("(") + 1:-1]
                    body.append(f'<p><img src="{html.escape(src)}" style="max-width:720px"></p>')
                elif i.startswith("`$"):
                    body.append(f"<pre>{html.escape(i.strip('`'))}</pre>")
                else:
                    body.append(f"<p>{html.escape(i)}</p>")
        atomic_write_text(self.out / "index.html",
            "<!doctype html><meta charset='utf-8'><title>longreach demo</title>"
            "<body style='font-family:sans-serif;max-width:900px;margin:auto'><h1>longreach demo</h1>"
            + "\n".join(body) + "</body>")


def _short(a) -> str:
    """Paths as a user would type them from the project root."""
    text = str(a)
    for base, name in ((ROOT, ""), (ROOT.parent, "../")):
        prefix = str(base) + os.sep
        if text.startswith(prefix):
            return name + text[len(prefix):]
    return text


def _clear_own(path: Path, kind: str) -> None:
    """Remove the previous demo's ``path`` — only if the toolkit made it (its marker)."""
    import shutil

    from longreach.experiments.trials import is_run_dir
    from longreach.io.files import dir_marker

    if not path.exists():
        return
    marker = dir_marker(path) if path.is_dir() else None
    # an older demo's folder has no marker: its RUN (the loop's before/) tells
    legacy = marker is None and path.is_dir() and is_run_dir(path if kind == "run-grid" else path / "before")
    if not legacy and (marker is None or marker.get("kind") != kind):
        raise SystemExit(f"demo: {path} is in the way and was not made by longreach {kind}; move it away")
    shutil.rmtree(path)


def _again(s: "Story", path: Path) -> list[str]:
    """``--overwrite`` for a file the previous demo wrote (its index.md names it as an ``--out``), so
    make demo runs again; a file of anyone else's there is left for the command to refuse."""
    index = s.out / "index.md"
    named = index.is_file() and f"--out {_short(str(path))}" in index.read_text(errors="replace")
    return ["--overwrite"] if path.is_file() and named else []


def mm(x) -> str:
    return f"{1e3 * float(x):.2f} mm"


def calibration_story(s: Story) -> None:
    out = s.out / "calibration"
    if GIRAF.is_dir():
        s.section("1. Calibration on the authors' cantilever data")
        data = GIRAF / "cantilever_deflection" / "deflection_test_040425.csv"
        extra = ["--tip-mass-kg", "0.025484", "--rho-kg-m", "0.188"]
    else:
        s.section("1. Calibration on simulated cantilever data (the authors' data folder is absent)")
        truth = out / "truth.toml"
        data = out / "deflection.csv"
        out.mkdir(parents=True, exist_ok=True)
        truth.write_text("[static]\nend_mass_kg = 0.025484\n[static.effects.gravity_bending]\nEI = 91.0\n"
                         "[static.effects.precurvature]\nkappa0 = 0.012\n")
        s.run("simulate", "deflection", "--truth", truth, "--noise-mm", "0.5", "--seed", "1", "--out", data, *_again(s, data))
        extra = ["--tip-mass-kg", "0.025484"]
    base = s.run("calibrate-ei", data, *extra, "--plot", out, "--save", out / "base.toml", "--json")
    s.say(f"base model (Euler-Bernoulli): EI = {base['EI_Nm2']:.2f} N·m², RMS {mm(base['rms_m'])}")
    worst = base["by_condition"][:3]
    s.say("where it fails: " + "; ".join(f"{r['variable']} = {r['level']:g}: mean {mm(r['mean'])}, RMS {mm(r['rms'])}"
                                         for r in worst))
    s.figure(out / "calibrate_ei_fit.png")
    s.figure(out / "calibrate_ei_residuals.png")
    diag = s.run("diagnose", data, *extra, "--save", out / "diagnosed.toml", "--plot", out, "--json")
    if diag:
        s.say(f"diagnose selected {', '.join(diag['selected']) or 'nothing'}: RMS {mm(diag['rms_before_m'])} → "
              f"{mm(diag['rms_after_m'])}")
        for w in diag.get("warnings", [])[:3]:
            s.say(f"warning: {w}")
        for f in sorted(out.glob("diagnose*.png")):
            s.figure(f)
    if GIRAF.is_dir():
        s.section("1b. Vibration: frequency vs boom length on the authors' step records")
        recs = sorted((GIRAF / "resonance_step_velocity").glob("*_trial1.csv"))
        vib = s.run("fit-vibration", *recs, "--window", "full", "--length-offset-m", "0.265",
                    "--effects", "joint_compliance", "--out", out / "frequencies.csv", *_again(s, out / "frequencies.csv"),
                    "--plot", out, "--json")
        if vib:
            recs = sorted(vib["records"], key=lambda r: r["length_m"])
            s.say("natural frequencies: " + ", ".join(f"{r['length_m']:.2f} m → {r['f_hz']:.2f} Hz" for r in recs))
            for m in vib.get("comparison", []):
                name = " + ".join([m["base"], *m["effects"]])
                s.say(f"{name}: relative RMS error {100 * m['rms_rel']:.1f}%")
        s.figure(out / "frequency_vs_length.png")
        d = s.run("diagnose", out / "frequencies.csv", "--json")
        if d:
            s.say(f"diagnose on the frequencies selects {', '.join(d['selected']) or 'nothing'}: relative RMS "
                  f"{100 * d['rms_before']:.0f}% → {100 * d['rms_after']:.1f}%")


def grid_story(s: Story) -> None:
    out = s.out / "grid"
    s.section("2. The simulated 375-trial grid")
    s.say("The simulator's default truth is the paper's robot as the authors' data describe it: its boom has "
          "the pre-curvature that the cantilever data revealed, which the controller's nominal model (EI only) lacks.")
    run = out / "run"
    _clear_own(run, "run-grid")
    g = s.run("run-grid", "--out", run, "--json")
    s.say(f"{g['n_ok']} of {g['n_trials']} trials ok, {g['motion_s'] / 60:.0f} min of robot motion in "
          f"{g['wall_s']:.0f} s ({g['real_time_factor']:.0f}× real time)")
    tubes = s.run("tube-report", run, "--metric", "point95", "--plot", out, "--json")
    es = sorted(c["e_m"] for c in tubes["conditions"])
    s.say(f"task error e (point95) from {mm(es[0])} to {mm(es[-1])} over {len(es)} conditions "
          "(the paper: about 3 to 50 mm)")
    for f in sorted(out.glob("fig5b_*.png"))[:2]:
        s.figure(f)
    s.run("build-map", run / "tubes.parquet", "--out", out / "error_map.parquet", *_again(s, out / "error_map.parquet"), "--plot", out,
          "--json")
    for f in sorted(out.glob("fig5c_*.png"))[:1] + sorted(out.glob("fig5e*.png")):
        s.figure(f)


def loop_story(s: Story) -> None:
    out = s.out / "loop"
    s.section("3. A hidden effect in the robot, found from its own measurements")
    truth = resource("experiments/hidden_shoulder.toml")
    s.say("The robot's shoulder is a torsional spring (k = 300 N·m/rad) that the controller's model "
          "does not know. The loop: run the grid with the nominal model → where is the task error large → "
          "measure static poses on the robot → diagnose → run the grid again with the corrected model.")
    _clear_own(out, "loop")
    # one worker: the demo already tells this story beside the others, on the other core
    r = s.run("loop", "--truth", truth, "--out", out, "--workers", "1", "--json")
    d, a = r["diagnosis"], r["acceptance"]
    s.say(f"diagnose on {Path(r['poses']).name}: selected {', '.join(d['selected'])}; tip RMS "
          f"{mm(d['rms_before_m'])} → {mm(d['rms_after_m'])}")
    for key, p in d["params"].items():
        if isinstance(p, dict):
            s.say(f"  {key} = {p['value']:.4g} {p.get('unit', '')} (95% CI {p['ci95'][0]:.4g} … {p['ci95'][1]:.4g})")
    s.say(f"median task error where the effect matters ({a['region']}): {mm(a['median_before_m'])} → "
          f"{mm(a['median_after_m'])}, ×{a['reduction_x']:.2f} (target ≥ {a['min_reduction_x']:g}); whole grid "
          f"{mm(a['median_before_all_m'])} → {mm(a['median_after_all_m'])}; conditions worse than their "
          f"run-to-run spread: {a['n_worse_than_spread']}")
    s.say("acceptance passed" if a["passed"] else "acceptance NOT passed")
    for f in r.get("plots", []):
        s.figure(f)


def routing_story(s: Story) -> None:
    out = s.out / "routing"
    s.section("4. Cable routing at the paper's four hooks (Table I)")
    if not (GIRAF / "cable_routing" / "CLIVE_TRAJ_SMOOTH.csv").is_file():
        s.say("skipped: the authors' demonstrated primitive is not here")
        return
    s.say("speeds from the paper's published error map (all three pitches), threshold ē = 15 mm")
    r = s.run("route", "--max-error-mm", "15", "--plot", out, "--json")
    for h in r["hooks"]:
        meas = "—" if h["measured_e_m"] is None else mm(h["measured_e_m"])
        s.say(f"hook {h['hook']}: θ2 {h['pitch_deg']:.0f}°, d3 {h['length_m']:.2f} m → s* {h['speed_mm_s']:.1f} mm/s, "
              f"predicted e {mm(h['predicted_e_m'])}, measured {meas}, {'routed' if h['success'] else 'FAILED'}")
    s.say("every hook routed" if r["all_success"] else "not every hook was routed")
    if r["measured_below_predicted"]:
        s.say("as in the paper, the measured error stayed below the predicted one at every hook")
    s.figure(out / "route_hooks.png")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo")
    args = ap.parse_args(argv)
    out = (ROOT / args.out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    story = Story(out)
    # the loop (half of the demo's work) is told while the other stories run: each is its own
    # commands in its own folder, so the two cores share the work; what the loop printed comes
    # after the grid, in the demo's order, and the index keeps that order
    loop, routing = Story(out, live=False), Story(out, live=False)
    failed: list = []

    def tell_loop():
        try:
            loop_story(loop)
        except BaseException as exc:  # a failed step: raised again in the main thread
            failed.append(exc)

    lane = threading.Thread(target=tell_loop, name="demo-loop", daemon=True)
    lane.start()
    try:
        calibration_story(story)
        grid_story(story)
        routing_story(routing)
    except BaseException:  # a failed step or Ctrl-C: the loop's command ends too, not left running
        loop.stop()
        lane.join()
        raise
    lane.join()
    loop.flush()
    if failed:
        raise failed[0]
    routing.flush()
    story.sections += loop.sections + routing.sections
    story.write_index()
    print(f"\nwrote {out / 'index.md'} and {out / 'index.html'} ({time.time() - story.t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
