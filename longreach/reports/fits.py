"""The text of calibrate-ei and fit-vibration (``cli.calibrate.print_fit``, ``cli.vibration._print_summary``)."""

from __future__ import annotations

from pathlib import Path

from . import Printer, table


def calibration_text(summary: dict, title: str) -> str:
    """calibrate-ei's summary: parameters with 95% CIs, RMS, residuals by condition, warnings, adequacy."""
    out = Printer()
    t = table(title, ("parameter", "value", "95% CI", "unit"))
    for key, p in summary["params"].items():
        t.add_row(key, f"{p['value']:.6g}", f"[{p['ci95'][0]:.4g}, {p['ci95'][1]:.4g}]", p["unit"])
    out.print(t)
    out.print(f"RMS residual {summary['rms_m'] * 1e3:.3f} mm over {summary['n']} measurements")
    rows = summary["by_condition"]
    if rows:
        t = table("where the model fails (RMS by condition, worst first)",
                  ("variable", "level", "n", "mean [mm]", "RMS [mm]"))
        for r in rows[:12]:
            t.add_row(r["variable"], f"{r['level']:.4g}", str(r["n"]), f"{r['mean'] * 1e3:+.2f}", f"{r['rms'] * 1e3:.2f}")
        out.print(t)
    for w in summary["warnings"]:
        out.print(f"warning: {w}", markup=False)
    if "adequacy" in summary:
        out.print("adequacy: ", end="")
        out.print(summary["adequacy"]["summary"], markup=False)
    return out.text()


def _fmt_ci(ci) -> str:
    return f"[{ci[0]:.4g}, {ci[1]:.4g}]"


def _records_table(out: Printer, payload: dict) -> None:
    t = table("fit-vibration: damped-sinusoid fit per record (95% CIs)", ("record", "L (m)", "f_n (Hz)", "ζ",
                                                                          "window (s)", "R²"))
    for r in sorted(payload["records"], key=lambda r: r["length_m"]):
        fh = (r["f_ci95_hz"][1] - r["f_ci95_hz"][0]) / 2
        zh = (r["zeta_ci95"][1] - r["zeta_ci95"][0]) / 2
        t.add_row(Path(r["file"]).stem, f"{r['length_m']:.4g}", f"{r['f_hz']:.4f} ±{fh:.1g}",
                  f"{r['zeta']:.3f} ±{zh:.1g}", f"{r['t0_s']:.2f}–{r['t1_s']:.2f}", f"{r['r2']:.2f}")
    out.print(t)
    for r in payload["records"]:
        out.print(f"{r['file']}: L from {r['length_source']}, signal {r['axis']}; window {r['window_reason']}",
                  markup=False)
        for n in r["notes"]:
            out.print(f"  note: {n}", markup=False)


def vibration_text(payload: dict) -> str:
    """fit-vibration's summary: per record f_n, ζ, window; the f_n(L) models; notes and warnings."""
    from ..calibration.vibration import adequacy_summary

    out = Printer()
    _records_table(out, payload)
    if payload["model"] is None:
        out.print(f"no f(L) model: {payload.get('model_note', '')}", markup=False)
        return out.text()
    t = table(f"f_n(L) models, tip mass {payload['tip_mass_kg']:g} kg ({payload['tip_mass_source']})",
              ("model", "rms rel.", "max rel.", "BIC"))
    for m in payload["comparison"]:
        t.add_row(" + ".join([m["base"], *m["effects"]]), f"{100 * m['rms_rel']:.1f}%", f"{100 * m['max_rel']:.1f}%",
                  f"{m['bic']:.1f}")
    out.print(t)
    for m in payload["comparison"]:
        for e, ps in m["params"].items():
            for p, v in ps.items():
                value = (f"∞ {v['unit']} (pinned at its bound)" if v.get("pinned")
                         else f"{v['value']:.4g} {v['unit']} 95% CI {_fmt_ci(v['ci95'])}")
                out.print(f"  {' + '.join([m['base'], *m['effects']])}: {e}.{p} = {value}", markup=False)
    if payload.get("improvement") is not None:
        out.print(f"the chosen effects cut the cantilever's relative RMS error {payload['improvement']:.1f}×")
    if payload["model"].get("noise_source") is not None:
        out.print(f"{' + '.join([payload['model']['base'], *payload['model']['effects']])}: "
                  f"{adequacy_summary(payload['model'])}", markup=False)
    for m in payload["comparison"]:
        for w in m["warnings"]:
            out.print(f"warning ({' + '.join([m['base'], *m['effects']])}): {w}", markup=False)
    for n in payload["notes"]:
        out.print(f"note: {n}", markup=False)
    return out.text()
