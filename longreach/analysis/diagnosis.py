"""What ``diagnose`` found: the candidates tried at each step, the steps, the diagnosis and its JSON."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..calibration.fit import FitResult
from ..physics.model import BoomModel
from .measurements import Measurements

if TYPE_CHECKING:  # pragma: no cover
    from .adequacy import Adequacy
    from .form import MissingForm

from .defaults import DELTA_BIC  # noqa: E402,F401  (beside the CLI, which shows it)


def pinned_keys(result: FitResult) -> list[str]:
    """Model parameters held fixed in ``result`` (at a physical bound), not fitted."""
    free = {p.key for p in result.params}
    return [f"{e}.{p}" for e, p in result.model.free_parameters() if f"{e}.{p}" not in free]



def _params_dict(result: FitResult) -> dict:
    """{effect: {param: {value, ci95, stderr, unit}}}, pinned parameters included (``pinned``: true)."""
    out = result.effect_params()
    for key in pinned_keys(result):
        eff, par = key.split(".")
        v = result.model.get(eff, par)
        out.setdefault(eff, {})[par] = {"value": v, "ci95": [v, v], "stderr": 0.0,
                                        "unit": result.model.effect(eff).param(par).unit, "pinned": True}
    return out


@dataclass
class Candidate:
    """One candidate effect fitted on top of a step's model."""

    effect: str
    result: FitResult | None = None
    delta_bic: float = -math.inf
    cv_rms: float | None = None
    status: str = "fitted"  # fitted | implausible | untestable | failed
    note: str = ""
    replaces: list[str] = field(default_factory=list)  # earlier effects this one is swapped in for
    pinned: list[str] = field(default_factory=list)  # parameters held at a physical bound in this fit

    @property
    def rms(self) -> float:
        return self.result.rms if self.result is not None else math.nan

    @property
    def eligible(self) -> bool:
        return self.status == "fitted" and math.isfinite(self.delta_bic)

    def to_dict(self, unit: str) -> dict:
        return {
            "effect": self.effect, "delta_bic": self.delta_bic if math.isfinite(self.delta_bic) else None,
            f"rms_{unit}": self.rms if math.isfinite(self.rms) else None, f"cv_rms_{unit}": self.cv_rms,
            "params": _params_dict(self.result) if self.result is not None else {},
            "status": self.status, "note": self.note, "replaces": list(self.replaces),
            "pinned": list(self.pinned),
            "warnings": list(self.result.warnings) if self.result is not None else [],
        }


@dataclass
class Step:
    """The model at one step, every candidate tried on it, and what was added."""

    index: int
    result: FitResult
    cv_rms: float | None
    candidates: list[Candidate]
    added: str | None = None
    together_with: str | None = None  # added as a pair (neither alone reached the threshold)
    pairs: list[Candidate] = field(default_factory=list)  # pairs tried when no single effect passed

    @property
    def effects(self) -> list[str]:
        return self.result.model.effects

    def to_dict(self, unit: str) -> dict:
        return {"step": self.index, "effects": self.effects, f"rms_{unit}": self.result.rms,
                "bic": self.result.bic, f"cv_rms_{unit}": self.cv_rms, "added": self.added,
                "together_with": self.together_with,
                "pairs": [p.to_dict(unit) for p in self.pairs[:5]],
                "params": _params_dict(self.result),
                "candidates": [c.to_dict(unit) for c in self.candidates]}


@dataclass
class Diagnosis:
    """What ``diagnose`` found: the steps, the selected effects, the final fit, warnings."""

    data: Measurements
    steps: list[Step]
    final: FitResult
    final_cv_rms: float | None
    selected: list[str]
    removed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    threshold: float = DELTA_BIC
    adequacy: "Adequacy | None" = None  # does the final model explain the data to the noise?
    implausible: dict[str, str] = field(default_factory=dict)  # selected effects outside their physical range
    form: "MissingForm | None" = None  # the missing term's scaling law, when the model is inadequate
    # a term outside the library that explains the data better than the selection (BIC lower by
    # rival_delta_bic ≥ threshold, with the start model alone): the selection stands in for it
    rival_delta_bic: float | None = None
    outliers: list[dict] = field(default_factory=list)  # {row, residual, studentised}
    robust: bool = False
    # explanations outside the library this design cannot tell from the selection (screening.design_rivals):
    # {effect, rival, what, corr, delta_bic, discriminating_design}
    confounded: list[dict] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        """'explained' (adequate, plausible), 'inadequate' (still missing something) or 'implausible'."""
        if self.adequacy is not None and not self.adequacy.adequate:
            return "inadequate"
        if self.rival_delta_bic is not None:
            return "inadequate"
        return "implausible" if self.implausible else "explained"

    def verdict_text(self) -> str:
        """The verdict in one plain sentence."""
        chosen = ", ".join(self.selected) or "the start model"
        if self.verdict == "explained":
            text = f"explained: {chosen} {self.adequacy.summary() if self.adequacy else ''}".strip()
            if self.confounded:
                from .screening import rival_text

                text += ("; but not the only answer on this design: "
                         + "; ".join(rival_text(d) for d in self.confounded))
            return text
        if self.verdict == "implausible":
            why = "; ".join(self.implausible.values())
            return (f"implausible: {chosen} fits, but {why}: it stands in for something else, not the answer")
        if self.adequacy is not None and self.adequacy.adequate and self.rival_delta_bic is not None:
            return (f"inadequate — {chosen} fits to the noise, but one term outside the library explains the data "
                    f"better with fewer parameters (BIC lower by {self.rival_delta_bic:.0f}): {chosen} stands in "
                    f"for it, not the answer. The residual's form: {self.form.summary()}")
        text = (f"inadequate — {self.adequacy.summary()}; {chosen} is the best the library offers, not the answer")
        if self.form is not None:
            text += f". The residual's form: {self.form.summary()}"
        return text

    @property
    def start(self) -> FitResult:
        return self.steps[0].result

    @property
    def rms_before(self) -> float:
        return self.start.rms

    @property
    def rms_after(self) -> float:
        return self.final.rms

    @property
    def ranking(self) -> list[Candidate]:
        """How much each candidate alone explains the start model's residuals (step 0), best first."""
        return self.steps[0].candidates

    @property
    def model(self) -> BoomModel:
        return self.final.model

    def frequency_adequacy(self) -> dict:
        """Frequency data: does the selected f(L) model explain them to their noise? ({} otherwise;
        the keys of ``calibration.frequency_model.frequency_adequacy``)"""
        if self.data.kind != "vibration":
            return {}
        from ..calibration.frequency_model import frequency_adequacy

        fr = self.data.frame
        ci = [fr[c].to_numpy(float) if c in fr else None for c in ("f_ci95_lo_hz", "f_ci95_hi_hz")]
        return frequency_adequacy(self.data.length_m, self.data.measured, self.final.predicted, self.final.k, *ci)

    def to_dict(self) -> dict:
        u = self.data.unit
        out = {
            "data": self.data.source, "kind": self.data.kind, "unit": u, "n": self.final.n,
            "start_effects": self.start.model.effects,
            "rms_before": self.rms_before, "rms_after": self.rms_after,
            f"rms_before_{u}": self.rms_before, f"rms_after_{u}": self.rms_after,
            f"cv_rms_before_{u}": self.steps[0].cv_rms, f"cv_rms_after_{u}": self.final_cv_rms,
            "selected": list(self.selected), "removed": list(self.removed),
            "ranking": [c.to_dict(u) for c in self.ranking],
            "steps": [s.to_dict(u) for s in self.steps],
            "model": self.final.model.describe(),
            "params": {f"{e}.{k}": v for e, ps in _params_dict(self.final).items() for k, v in ps.items()},
            "bic_before": self.start.bic, "bic_after": self.final.bic,
            "threshold_delta_bic": self.threshold,
            "warnings": list(self.warnings),
            "verdict": self.verdict, "verdict_text": self.verdict_text(),
            "implausible": dict(self.implausible), "outliers": list(self.outliers), "robust": self.robust,
            "missing_term": self.form.to_dict() if self.form is not None else None,
            "rival_delta_bic": self.rival_delta_bic,
            "confounded_with": [dict(d) for d in self.confounded],
            "discriminating_design": list(dict.fromkeys(d["discriminating_design"] for d in self.confounded)),
        }
        if self.adequacy is not None:
            a = self.adequacy.to_dict()
            # adequate: to the noise AND with no simpler rival outside the library (the "adequacy"
            # entry keeps the noise test's own answer)
            out.update({"adequate": a["adequate"] and self.rival_delta_bic is None, self.adequacy.noise_key: a[self.adequacy.noise_key],
                        "noise_source": a["noise_source"], "lack_of_fit": a["lack_of_fit"], "adequacy": a})
        if self.data.kind == "poses":  # the fit's RMS is over x, y, z: the 3-D tip error RMS is √3 of it
            out["tip_rms_before_m"] = self.rms_before * math.sqrt(3)
            out["tip_rms_after_m"] = self.rms_after * math.sqrt(3)
        return out

