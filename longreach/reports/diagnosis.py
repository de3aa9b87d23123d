"""The text of diagnose (``cli.explain._print_diagnosis``): candidates, steps, selection, verdict."""

from __future__ import annotations

import math

from . import Printer, mm, table


def params_text(params: dict, skip_base: bool = True) -> str:
    """``name value [lo, hi] unit; …`` of a candidate's effect parameters (the base left out)."""
    from ..physics.model import BASES

    parts = []
    for eff, ps in params.items():
        if skip_base and eff in BASES.values():
            continue
        for name, p in ps.items():
            lo, hi = p["ci95"]
            parts.append(f"{name} {p['value']:.3g} [{lo:.3g}, {hi:.3g}] {p['unit']}")
    return "; ".join(parts)


def _header(out: Printer, diag, label: str) -> None:
    unit = diag.data.unit
    start = ', '.join(diag.start.model.effects) or 'base only'
    if diag.data.kind == "poses":
        out.print(f"diagnose {label}: {len(diag.data)} poses ({diag.final.n} tip coordinates; RMS = per "
                  f"coordinate, tip error RMS = √3 × RMS); start: {start} (RMS {mm(diag.rms_before, unit)}, "
                  f"tip error RMS {mm(diag.rms_before * math.sqrt(3), unit)})", markup=False)
    else:
        out.print(f"diagnose {label}: {diag.final.n} measurements; start: {start} (RMS {mm(diag.rms_before, unit)})",
                  markup=False)


def _candidates(out: Printer, diag) -> None:
    unit = diag.data.unit
    t = table(f"candidates on the start model (ΔBIC = BIC before − after; ≥ {diag.threshold:g} to be added)",
              ("effect", "ΔBIC", "RMS", "CV RMS", "parameters (95% CI)"))
    notes = []
    for c in diag.ranking:
        d = c.to_dict(unit)
        flag = "" if c.status == "fitted" else f" ({c.status})"
        t.add_row(c.effect + flag, "–" if d["delta_bic"] is None else f"{d['delta_bic']:+.1f}", mm(c.rms, unit),
                  mm(c.cv_rms, unit), params_text(d["params"]))
        if c.note:
            notes.append(f"  {c.effect}: {c.note}")
    out.print(t)
    for n in notes:
        out.print(n, markup=False)


def _steps(out: Printer, diag) -> None:
    unit = diag.data.unit
    for s in diag.steps:
        if s.index > 0 and s.candidates:
            row = "; ".join(f"{c.effect} {c.delta_bic:+.1f}" + (f" ({c.status})" if c.status != "fitted" else "")
                            for c in s.candidates if math.isfinite(c.delta_bic))
            out.print(f"  on {' + '.join(s.effects)}: ΔBIC {row}", markup=False)
        if s.added:
            nxt = diag.steps[s.index + 1] if s.index + 1 < len(diag.steps) else None
            what = s.added + (f" + {s.together_with}" if s.together_with else "")
            gain = s.result.bic - nxt.result.bic if nxt else math.nan
            out.print(f"step {s.index + 1}: + {what} (ΔBIC {gain:+.1f}): RMS {mm(s.result.rms, unit)} → "
                      f"{mm(nxt.result.rms, unit) if nxt else '–'}, CV {mm(s.cv_rms, unit)} → "
                      f"{mm(nxt.cv_rms, unit) if nxt else '–'}", markup=False)


def _selected(out: Printer, diag, payload: dict) -> None:
    unit = diag.data.unit
    chosen = ', '.join(diag.selected) or 'nothing (the start model is enough)'
    t = table(f"selected: {chosen}" if diag.verdict == "explained" else
              f"best in the library, NOT the answer ({diag.verdict}): {chosen}", ("parameter", "value", "95% CI", "unit"))
    for key, p in payload["params"].items():
        if p.get("pinned"):
            t.add_row(key, f"{p['value']:.6g}", "pinned at its physical bound", p["unit"])
        else:
            t.add_row(key, f"{p['value']:.6g}", f"[{p['ci95'][0]:.4g}, {p['ci95'][1]:.4g}]", p["unit"])
    out.print(t)
    out.print(f"RMS {mm(diag.rms_before, unit)} → {mm(diag.rms_after, unit)} (cross-validated, lengths held out: "
              f"{mm(diag.steps[0].cv_rms, unit)} → {mm(diag.final_cv_rms, unit)})", markup=False)
    for w in diag.warnings:
        out.print(f"warning: {w}", markup=False)
    out.print("verdict: ", end="")
    out.print(diag.verdict_text(), markup=False)


def _form(out: Printer, diag) -> None:
    unit = diag.data.unit
    if diag.form is None or not diag.form.found:
        return
    for s in diag.form.ranking[:4]:
        out.print(f"  residual ∝ {s.term.scaling}: ΔBIC {s.delta_bic:+.1f}, held-out RMS {mm(s.cv_rms, unit)}, "
                  f"coefficient {s.coef:.3g} {s.term.coef_unit()}", markup=False)
    for n in diag.form.notes:
        out.print(f"  note: {n}", markup=False)
    if diag.form.adequacy_after is not None:
        out.print(f"  with that term: {diag.form.adequacy_after.summary()}", markup=False)


def diagnosis_text(diag, label: str, payload: dict, frequency_adequacy: dict | None = None) -> str:
    """diagnose's summary, as the command prints it (plain text)."""
    out = Printer()
    _header(out, diag, label)
    _candidates(out, diag)
    _steps(out, diag)
    _selected(out, diag, payload)
    _form(out, diag)
    if frequency_adequacy:
        from ..calibration.vibration import adequacy_summary

        out.print(adequacy_summary(frequency_adequacy), markup=False)
    return out.text()
