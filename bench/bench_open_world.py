"""diagnose in the open world: rates on hidden effects in and out of its library (`make bench`).

    .venv/bin/python bench/bench_open_world.py [SEEDS [EFFECT,…]]   (default 10 seeds, every effect:
                                                                    about an hour on 2 loaded cores;
                                                                    make bench runs OPEN_WORLD_SEEDS,
                                                                    default 3)

EFFECT names one hidden effect, one in-library effect, or ``library`` for all in-library ones
(to split the run).

Every dataset is generated from the physics, independently of longreach.physics
(examples/open_world.py, examples/open_world_more.py: solve_ivp curvature integration,
a shooting elastica, closed forms), seeds 0…SEEDS−1 at noise 0.2–2 mm (log-spaced), on
three designs: the authors' cantilever file once ("authors×1"), measured twice
("authors×2", the repeats give the noise) and a richer one (12 lengths × 6 loads,
"rich×1"). Per hidden effect and design it measures

(a) in-library effects planted alone: the planted effect selected AND judged adequate;
(b) out-of-library effects: flagged (verdict ≠ explained), and confidently wrong (judged
    explained with a library effect standing in and no rival named: "caveat" counts the
    explained ones where diagnose says the design cannot tell the selection from a rival
    outside the library, ``confounded_with``);
(c) the missing form reported right (the family/exponents of the mechanism, or for a shape
    no term fits, the shape statement naming it);
(d) the written effect (--write-effect) taking the error to the noise (verdict explained).

`camera_scale` is reported apart: a camera scale error is exactly a change of EI on these
data, so "explained, EI biased by the scale" is the only right answer. Prints one table and
returns the rows for bench/run.py; nothing else is written.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples"))

import open_world as ow  # noqa: E402
import open_world_more as owm  # noqa: E402

from longreach.analysis.diagnose import diagnose  # noqa: E402
from longreach.analysis.form import write_effect  # noqa: E402
from longreach.analysis.measurements import measurements_from_frame  # noqa: E402
from longreach.physics import BoomModel, make_registry  # noqa: E402

DESIGNS = [("authors", 1), ("authors", 2), ("rich", 1)]
G = 9.81

# in-library effects, closed forms of SPEC §3 written here (parameter: low, high, signed)
IN_LIBRARY = {
    "shoulder_compliance": ("k", 400.0, 800.0, False),
    "shear": ("GA", 1000.0, 4000.0, False),
    "precurvature": ("kappa0", 0.002, 0.008, True),
    "zero_offset": ("c0", 0.001, 0.004, True),
    "length_offset": ("L0", 0.02, 0.06, False),
    # within the plausibility module's range (|dm| ≤ 2× the declared end mass, 25 g here): a larger
    # planted dm is refused as implausible, rightly, and would measure that prior instead
    "tip_mass_offset": ("dm", 0.3 * ow.END_MASS, 1.5 * ow.END_MASS, True),
}


def base(reg=None, EI: float = ow.EI0) -> BoomModel:
    """The start model; ``EI`` is the user's prior (the soft elastica boom's own, else the authors')."""
    kw = {"registry": reg} if reg is not None else {}
    return BoomModel("static", end_mass=ow.END_MASS, rho=ow.RHO, params={"gravity_bending": {"EI": EI}}, **kw)


def noises(seeds: int) -> np.ndarray:
    return np.exp(np.linspace(math.log(0.2e-3), math.log(2e-3), seeds))


def _frame(design: str, repeats: int, seed: int):
    d0 = ow.DESIGN.assign(pitch_deg=0.0) if design == "authors" else owm.rich_design()
    import pandas as pd

    return pd.concat([d0] * repeats, ignore_index=True).sample(frac=1.0, random_state=seed).reset_index(drop=True)


def in_library_dataset(effect: str, seed: int, noise: float, design: str, repeats: int):
    p, lo, hi, signed = IN_LIBRARY[effect]
    rng = np.random.default_rng(1000 + seed)
    v = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    v = -v if signed and rng.random() < 0.5 else v
    fr = _frame(design, repeats, seed)
    L0 = fr["length_m"].to_numpy(float)
    F = fr["load_n"].to_numpy(float) + ow.CAP_N
    w = ow.W
    L = L0 - v if effect == "length_offset" else L0
    F = F + v * G if effect == "tip_mass_offset" else F
    d = (F * L**3 / 3 + w * L**4 / 8) / ow.EI0
    T = F * L + w * L**2 / 2
    d = d + {"shoulder_compliance": lambda: L * T / v, "shear": lambda: T / v,
             "precurvature": lambda: v * L**2 / 2, "zero_offset": lambda: v + 0 * L}.get(effect, lambda: 0 * L)()
    fr["deflection_m"] = d + np.random.default_rng(seed).normal(0.0, noise, d.size)
    return fr


def out_of_library_dataset(kind: str, seed: int, noise: float, design: str, repeats: int):
    if kind in ow.GENERATORS:  # the first three (EI falling with length, Brazier, root play)
        p = ow.parameters(kind, seed)
        fr = _frame(design, repeats, seed)
        F = fr["load_n"].to_numpy(float) + ow.CAP_N
        d = np.array([ow.GENERATORS[kind](L, f, **p) for L, f in zip(fr["length_m"], F)])
        fr["deflection_m"] = d + np.random.default_rng(seed).normal(0.0, noise, d.size)
        return fr, ow.EI0
    fr, p = owm.dataset(kind, seed, noise, design, repeats)
    return fr, p.get("EI", ow.EI0)


def form_right(kind: str, d, repeats: int, design: str) -> bool:
    """Whether diagnose names the missing form of ``kind`` (what a physicist would accept)."""
    f = d.form
    t = f.chosen[0] if f is not None and f.found else None
    fam = t.term.family if t is not None else None
    shape = (f.shape.get("text", "") if f is not None else "")
    if kind == "ei_length":
        return t is not None and t.term.exponents == (1, 4)
    if kind == "brazier":
        return t is not None and t.term.exponents == (3, 5)
    if kind == "play":
        return fam == "root_tanh"
    if kind in ("elastica", "twist"):  # a cubic softening/stiffening in the moment, of the right sign
        return t is not None and t.term.exponents is not None and t.term.exponents[0] == 3 and t.coef < 0
    if kind == "camera_tilt":
        return fam == "tilt"
    if kind in ("drift", "drift_sorted"):
        return fam == "drift" or "reading order" in shape
    if kind == "seams":
        return "one length to the next" in shape or "unloaded shape" in shape
    return t is not None or bool(shape)  # cable: some statement of the form


def run(seeds: int | None = None, only: list[str] | None = None) -> list[dict]:
    seeds = seeds or int(os.environ.get("OPEN_WORLD_SEEDS", "3"))  # make bench: the rates of docs/open_world.md are 10
    sig = noises(seeds)
    rows = []
    print(f"{'effect':22s} {'design':10s} {'flagged':>8s} {'conf.wrong':>10s} {'caveat':>8s} {'form right':>10s} "
          f"{'written→noise':>13s}", flush=True)
    tmp = Path(tempfile.mkdtemp(prefix="open_world_bench_"))
    for kind in [k for k in list(ow.GENERATORS) + owm.KINDS if not only or k in only]:
        for design, rep in DESIGNS:
            flagged = wrong = caveat = right = fixed = found = 0
            for s in range(seeds):
                df, prior = out_of_library_dataset(kind, s, float(sig[s]), design, rep)
                data = measurements_from_frame(df)
                d = diagnose(data, base(EI=prior), cv="none")
                flagged += d.verdict != "explained"
                wrong += d.verdict == "explained" and bool(d.selected) and not d.confounded
                caveat += d.verdict == "explained" and bool(d.selected) and bool(d.confounded)
                right += form_right(kind, d, rep, design)
                if d.form is not None and d.form.found and d.form.chosen[0].term.family != "drift":
                    found += 1
                    try:
                        path = write_effect(d.form, tmp / f"{kind}_{design}{rep}_{s}.py")
                    except Exception:  # a drift term cannot be written as a boom effect
                        continue
                    d2 = diagnose(data, base(make_registry([str(path)]), EI=prior), cv="none")
                    fixed += d2.verdict == "explained"
            tag = f"{design}×{rep}"
            print(f"{kind:22s} {tag:10s} {flagged:4d}/{seeds:<3d} {wrong:6d}/{seeds:<3d} {caveat:4d}/{seeds:<3d} "
                  f"{right:6d}/{seeds:<3d} {fixed:6d}/{found:<6d}", flush=True)
            for name, v, n in (("flagged", flagged, seeds), ("confidently wrong", wrong, seeds),
                               ("explained with a rival named", caveat, seeds),
                               ("form right", right, seeds), ("written effect → noise", fixed, max(found, 1))):
                rows.append({"name": f"open world {kind} {tag}: {name}", "value": v / n, "unit": "share"})
    for effect in [e for e in IN_LIBRARY if not only or "library" in only or e in only]:
        for design, rep in DESIGNS:
            ok = noted = 0
            rivals: set = set()
            for s in range(seeds):
                data = measurements_from_frame(in_library_dataset(effect, s, float(sig[s]), design, rep))
                d = diagnose(data, base(), cv="none")
                ok += set(d.selected) == {effect} and d.verdict == "explained"
                if set(d.selected) == {effect} and d.verdict == "explained" and d.confounded:
                    noted += 1
                    rivals |= {c["rival"] for c in d.confounded}
            tag = f"{design}×{rep}"
            print(f"{effect:22s} {tag:10s} selected and adequate {ok}/{seeds}, of which with a rival named "
                  f"{noted} ({'; '.join(sorted(rivals))})", flush=True)
            rows.append({"name": f"in library {effect} {tag}: selected and adequate", "value": ok / seeds,
                         "unit": "share"})
            rows.append({"name": f"in library {effect} {tag}: selected, adequate, a rival named", "value":
                         noted / seeds, "unit": "share"})
    return rows


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else 10, sys.argv[2].split(",") if len(sys.argv) > 2 else None)
