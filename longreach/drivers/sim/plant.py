"""The simulated plant: B robots stepped together, each exactly as it would be alone.

Per trial the state is the joint servos (position and velocity of each motor), the
spool's blossoming slack and the real boom coordinate behind it, and the boom's first
bending mode (total transverse tip deflection z and its rate, in the bending plane).
One control period is ``substeps`` plant steps (600 Hz by default, the least common
multiple of the 100 Hz controller, 120 Hz mocap and 30 Hz camera) of one compiled
kernel; motion capture and camera samples are taken at their own instants inside it.

Physics (truth = ``Truth``):

* servos: first-order velocity lag per joint, τ = ``servo_tau_s``;
* blossoming: spool increments ds go partly into slack σ (Duhem hysteresis,
  dσ = β·ds·(1 − sign(ds)·σ/σ_h), or sharper, 2β·q^n ds with q the slack left to take
  up; σ_h may grow with the boom's length, ``slack_length``); the boom follows the rest,
  u += (ds − dσ)·g, less a share κ of each extension that slips for good (the creep),
  through a first-order lag τ_b (defaults β = 0.5, σ_h = 0.11 m, n = 1, g = 1, κ = 0:
  the hand-tuned law; ``fit-blossoming`` fits them);
* quasi-static deflection δ_s, φ_s of the truth's static model at the real boom length
  and pitch; the bending mode z̈ = −2ζω ż − ω_e²(z − δ_s) + Γ·d3·θ̈2 + w(t) about it,
  ω from the truth's vibration model, ζ(L) from the plant table, toward vertical
  ω_e² = ω² − k_g·g·sinθ2/d3 (gravity no longer restoring) and ζ·(1 − c·sinθ2);
  w is the base disturbance (torque ripple), growing toward vertical; the dynamic
  part tilts the tip by 3/(2L)·(z − δ_s) (the tip-load mode shape).

Random numbers: every trial owns independent streams (one per noise source) from its
seed, drawn in fixed blocks of sample counts, so a trial's numbers never depend on
which other trials share its batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...kinematics.camera import camera_frame
from ...kinematics.fast import _jit, fk_batch, fk_batch_pre, robot_arrays
from ...kinematics.rotation import inv_pose as inv_h, rot_exp as _rot_exp  # one rotation module
from ...physics.table import DeflectionTable
from ...robot import Robot
from .truth import Truth

BLOCK_S = 10.0  # noise is drawn per trial in blocks of this much plant time


@_jit
def _slack_step(ds, sig, r, beta, bexp, slack, shape, sexp):
    """Blossoming: the part of the spool's increment ds that goes into (or out of) slack; its
    share scales with the deployed length as (L/0.9 m)^bexp (0.9 m: the logs' boom).

    The share is 2β·q^n with q = (1 − sign(ds)·σ/σ_h)/2 the slack still to take up in this
    direction (1 just after a reversal, 0 when the coil is through): n = 1 is the Duhem law
    β·(1 − sign(ds)σ/σ_h); n < 1 a sharper play (the loose coil is taken up almost freely
    until it is nearly tight). With ``sexp`` ≠ 0 the slack's half-width grows with the tape paid
    out, σ_h·(L/1.3 m)^sexp (the coil shrinks and has more room to loosen; 1.3 m: the logs'
    cycles), and q is held in [0, 1] (a narrowing slack never runs the boom against the spool)."""
    be = beta
    if bexp != 0.0:
        be = beta * ((r if r > 0.05 else 0.05) / 0.9) ** bexp
        if be > 0.95:
            be = 0.95
    if sexp != 0.0:
        sl = slack * ((r if r > 0.05 else 0.05) / 1.3) ** sexp
        q = 0.5 * (1.0 - sig / sl) if ds > 0.0 else 0.5 * (1.0 + sig / sl)
        q = 0.0 if q < 0.0 else (1.0 if q > 1.0 else q)
        return 2.0 * be * ds * q ** shape
    if shape != 1.0:
        q = 0.5 * (1.0 - sig / slack) if ds > 0.0 else 0.5 * (1.0 + sig / slack)
        return 2.0 * be * ds * (q if q > 0.0 else 0.0) ** shape
    if ds > 0.0:
        return be * ds * (1.0 - sig / slack)
    return be * ds * (1.0 + sig / slack)


@_jit
def _spool_feed(ds, dsig, gain, slip):
    """What the spool feeds the boom beyond the slack: (ds − dσ)·g, less the share ``slip`` of an
    extension (the tape pushed out slides on the coil; pulled in, under tension, it does not)."""
    m = (ds - dsig) * gain
    if ds > 0.0:
        m *= 1.0 - slip
    return m


@_jit
def _shoulder_step(eps, epsd, r, acc_p, s_p, comp, zeta_s, rho, mass, g, h):
    """Compliant shoulder: the boom (inertia about the pitch axis) on a torsional spring, driven
    by the motor's acceleration; toward vertical gravity's torque about the pitch axis turns
    against the spring (an inverted pendulum: g·(ρL²/2 + ML)·sinθ2 per radian). Semi-implicit
    Euler while ω h ≪ 1, the quasi-static deflection when the spring is too stiff to ring."""
    Ls = r if r > 0.05 else 0.05
    inertia = rho * Ls * Ls * Ls / 3.0 + mass * Ls * Ls
    kg = g * (0.5 * rho * Ls * Ls + mass * Ls) * s_p
    ws2 = (1.0 / comp - kg) / inertia
    if ws2 < 1e-6:
        ws2 = 1e-6  # past the buckling point the spring barely holds: the slowest mode kept
    if ws2 * h * h > 0.04:
        return -acc_p / ws2, 0.0
    epsd = epsd + h * (-ws2 * eps - 2.0 * zeta_s * math.sqrt(ws2) * epsd - acc_p)
    return eps + h * epsd, epsd


@_jit
def _yaw_step(eps, epsd, r, acc_y, c_p, comp, zeta_y, rho, mass, h):
    """Compliant yaw axis: the boom turns about the vertical axis on a torsional spring (no
    gravity torque about that axis), inertia (ρL³/3 + ML²)·cos²θ2, driven by the yaw motor's
    acceleration. Semi-implicit Euler while ω h ≪ 1, else the quasi-static deflection."""
    Ls = r if r > 0.05 else 0.05
    inertia = (rho * Ls * Ls * Ls / 3.0 + mass * Ls * Ls) * c_p * c_p
    if inertia < 1e-9:
        inertia = 1e-9  # a vertical boom: yaw turns it about its own axis, nothing to ring
    wy2 = 1.0 / (comp * inertia)
    if wy2 * h * h > 0.04:
        return -acc_y / wy2, 0.0
    epsd = epsd + h * (-wy2 * eps - 2.0 * zeta_y * math.sqrt(wy2) * epsd - acc_y)
    return eps + h * epsd, epsd


@_jit
def _lateral_w2(r, s_p, comp, rho, mass, g):
    """ω² of the boom's root across the pitch plane: a rigid rotation on a torsional spring (no servo
    holds that direction), inertia ρL³/3 + ML², gravity's torque turning against the spring toward
    vertical (an inverted pendulum on it, as on the shoulder spring)."""
    Ls = r if r > 0.05 else 0.05
    inertia = rho * Ls * Ls * Ls / 3.0 + mass * Ls * Ls
    wl2 = (1.0 / comp - g * (0.5 * rho * Ls * Ls + mass * Ls) * s_p) / inertia
    return wl2 if wl2 > 1e-6 else 1e-6  # past the buckling point the spring barely holds: the slowest mode kept


@_jit
def _lateral_step(eps, epsd, wl2, drive, zeta_l, h):
    """One step of the root's rotation ε across the pitch plane under the angular ``drive``
    (the yaw motor's acceleration ×cosθ2 and the cross stiffness's pull): semi-implicit Euler
    while ω h ≪ 1, else the quasi-static deflection."""
    if wl2 * h * h > 0.04:
        return -drive / wl2, 0.0
    epsd = epsd + h * (-wl2 * eps - 2.0 * zeta_l * math.sqrt(wl2) * epsd - drive)
    return eps + h * epsd, epsd


@_jit
def _mode_step(z, zd, delta_s, w2e, sig_d, f, h):
    """One step h of the bending mode e'' + 2σe' + ω_e²e = f about the static deflection:
    exact while under-damped (stiff or soft, no numerical damping), else semi-implicit Euler
    (over-damped or unstable past vertical)."""
    wd2 = w2e - sig_d * sig_d
    if wd2 > 1e-9:
        wd = math.sqrt(wd2)
        ep = f / w2e
        e0 = z - delta_s - ep
        v0 = zd
        ex = math.exp(-sig_d * h)
        c, sn = math.cos(wd * h), math.sin(wd * h)
        bcoef = (v0 + sig_d * e0) / wd
        e1 = ex * (e0 * c + bcoef * sn)
        zd_new = ex * ((-sig_d) * (e0 * c + bcoef * sn) + (-e0 * wd * sn + bcoef * wd * c))
        return delta_s + ep + e1, zd_new
    zdd = -2.0 * sig_d * zd - w2e * (z - delta_s) + f
    zd_new = zd + h * zdd
    return z + h * zd_new, zd_new


@_jit
def plant_tick(nsub, h, pitch_j, boom_j, loff, tau, beta, slack, tau_b,
               w2_L0, w2_dL, w2_tab, zeta_L, zeta_v, particip, destab_k, destab_z, g,
               play, preload, comp, zeta_s, rho, mass, zexp, bexp, bshape, bgain, bslip, bsexp,
               yaw_j, comp_y, zeta_y, play_y, comp_l, zeta_l, coup_l,
               vcmd, dist, delta_s, phi_s, qm, vm, sig, u, r, z, zd, po, eps, epsd, poy, epsy, epsyd, epsl, epsld,
               sample_slot, live, out):
    """Advance every trial by ``nsub`` plant steps of ``h`` s under the velocity command ``vcmd``.

    ``sample_slot[k]`` ≥ 0 stores the state after substep k in ``out[b, slot]``:
    (true joint vector with the real boom d3, the real pitch behind the shoulder's play
    and spring and the real yaw behind the yaw axis's play and spring, total δ, total φ,
    and the root's rotation across the pitch plane when ``comp_l`` > 0).
    A trial not ``live[b]`` (retired: its trial has ended) is not stepped; its slots are NaN.
    """
    B, n = qm.shape
    nw = w2_tab.shape[0]
    lag = np.empty(n)  # each servo's first-order lag per step, and the boom's (constants of the tick)
    for j in range(n):
        lag[j] = 1.0 - math.exp(-h / tau[j]) if tau[j] > 0.0 else 1.0
    lag_b = 1.0 - math.exp(-h / tau_b)
    for b in range(B):
        if not live[b]:
            for k in range(nsub):
                if sample_slot[k] >= 0:
                    out[b, sample_slot[k], :] = np.nan
            continue
        s_p = math.sin(qm[b, pitch_j])
        c_p = math.cos(qm[b, pitch_j])
        # gravity holds a horizontal boom on one flank of the gear: the play left open
        gap = 0.5 * play * (1.0 - preload * abs(math.cos(qm[b, pitch_j])))
        gap_y = 0.5 * play_y  # no gravity torque about the vertical axis closes the yaw gear's play
        for k in range(nsub):
            acc_p = 0.0
            acc_y = 0.0
            ds = 0.0
            for j in range(n):
                v_new = vm[b, j] + lag[j] * (vcmd[b, j] - vm[b, j])
                if j == pitch_j:
                    acc_p = (v_new - vm[b, j]) / h
                elif j == yaw_j:
                    acc_y = (v_new - vm[b, j]) / h
                step = 0.5 * (vm[b, j] + v_new) * h
                if j == boom_j:
                    ds = step
                if j == pitch_j and play > 0.0:
                    # backlash: the motor crosses the gap before the boom follows
                    o = po[b] + step
                    po[b] = gap if o > gap else (-gap if o < -gap else o)
                if j == yaw_j and play_y > 0.0:
                    o = poy[b] + step
                    poy[b] = gap_y if o > gap_y else (-gap_y if o < -gap_y else o)
                qm[b, j] += step
                vm[b, j] = v_new
            dsig = _slack_step(ds, sig[b], r[b], beta, bexp, slack, bshape, bsexp)
            sig[b] += dsig
            if bgain != 1.0 or bslip != 0.0:
                u[b] += _spool_feed(ds, dsig, bgain, bslip)
            else:
                u[b] += ds - dsig
            r[b] += lag_b * (u[b] - r[b])
            # first bending mode about the quasi-static deflection
            L = r[b] - loff
            if L < 1e-3:
                L = 1e-3
            fi = (L - w2_L0) / w2_dL
            i0 = int(math.floor(fi))
            if i0 < 0:
                i0 = 0
            if i0 > nw - 2:
                i0 = nw - 2
            t = fi - i0
            w2 = w2_tab[i0] * (1.0 - t) + w2_tab[i0 + 1] * t
            zeta = np.interp(L, zeta_L, zeta_v)
            if zexp != 0.0:
                zeta *= (L if L > 0.05 else 0.05) ** (-zexp)
            if comp > 0.0:
                eps[b], epsd[b] = _shoulder_step(eps[b], epsd[b], r[b], acc_p, s_p, comp, zeta_s, rho, mass, g, h)
            if comp_y > 0.0:
                epsy[b], epsyd[b] = _yaw_step(epsy[b], epsyd[b], r[b], acc_y, c_p, comp_y, zeta_y, rho, mass, h)
            sp = s_p if s_p > 0.0 else 0.0
            arm = r[b] if r[b] > 0.05 else 0.05
            w2e = w2 - destab_k * g * s_p / arm
            ze = zeta * (1.0 - destab_z * sp)
            sig_d = ze * math.sqrt(w2)
            f = particip * r[b] * acc_p + dist[b]
            if comp_l > 0.0:
                # across the pitch plane; coupled to the bending mode by a cross stiffness
                # κ·ω_e·ω_l (the root's stiff and soft axes skewed from the pitch plane), in tip
                # displacements: z'' += −k_c·(arm·ε), (arm·ε)'' += −k_c·(z − δ_s)
                wl2 = _lateral_w2(r[b], s_p, comp_l, rho, mass, g)
                kc = coup_l * math.sqrt((w2e if w2e > 0.0 else 0.0) * wl2)
                drive = c_p * acc_y + kc * (z[b] - delta_s[b]) / arm
                f -= kc * arm * epsl[b]
                epsl[b], epsld[b] = _lateral_step(epsl[b], epsld[b], wl2, drive, zeta_l, h)
            z[b], zd[b] = _mode_step(z[b], zd[b], delta_s[b], w2e, sig_d, f, h)
            slot = sample_slot[k]
            if slot >= 0:
                for j in range(n):
                    out[b, slot, j] = qm[b, j]
                out[b, slot, boom_j] = r[b]
                if play > 0.0 or comp > 0.0:
                    out[b, slot, pitch_j] = qm[b, pitch_j] - po[b] + eps[b]
                if comp_y > 0.0 or play_y > 0.0:
                    out[b, slot, yaw_j] = qm[b, yaw_j] - poy[b] + epsy[b]
                out[b, slot, n] = z[b]
                out[b, slot, n + 1] = phi_s[b] + 1.5 * (z[b] - delta_s[b]) / L
                if comp_l > 0.0:
                    out[b, slot, n + 2] = epsl[b]


@dataclass(frozen=True)
class _State:
    """What a user's plant effect sees each control tick (arrays over the batch, SI)."""

    t_s: float
    pitch_rad: np.ndarray
    length_m: np.ndarray
    z_m: np.ndarray
    zd_m_s: np.ndarray
    g: float


class BatchStreams:
    """Independent noise streams per trial (one per noise source), drawn in fixed blocks.

    Each trial's generator draws its own block of each stream when the (common) sample
    counter enters it, so a trial's numbers are the same in any batch.
    """

    def __init__(self, seeds, sizes: dict[str, tuple]):
        self.sizes = sizes
        self.rngs = []
        self.setup = []
        for seed in seeds:
            children = np.random.SeedSequence(int(seed)).spawn(len(sizes) + 1)
            self.rngs.append({name: np.random.Generator(np.random.PCG64(c)) for name, c in zip(sizes, children)})
            self.setup.append(np.random.Generator(np.random.PCG64(children[-1])))
        self.blocks = {name: None for name in sizes}
        self.index = {name: -1 for name in sizes}

    def take(self, name: str, i: int) -> np.ndarray:
        """Sample number ``i`` of stream ``name`` for every trial: (B, …)."""
        size, kind = self.sizes[name]
        blk = i // size[0]
        if blk != self.index[name]:
            if blk < self.index[name]:
                raise RuntimeError("noise streams only move forward")
            while self.index[name] < blk:  # draw (and skip) whole blocks: streams stay aligned
                draw = [(r[name].standard_normal(size) if kind == "normal" else r[name].random(size))
                        for r in self.rngs]
                self.index[name] += 1
            self.blocks[name] = np.stack(draw)
        return self.blocks[name][:, i - blk * size[0]]


class Plant:
    """B robots of one robot description and one truth, stepped in lockstep."""

    def __init__(self, robot: Robot, truth: Truth, batch: int = 1, period_s: float = 0.01):
        self.robot = robot
        self.truth = truth
        self.p = p = truth.plant
        self.B = int(batch)
        self.n = robot.n_joints
        self.period_s = float(period_s)
        self.nsub = max(1, int(round(p.substep_hz * period_s)))
        self.h = self.period_s / self.nsub
        self.boom = robot.boom_joint
        self.pitch = int(robot.extra.get("pitch_joint", self.boom - 1))
        self.yaw = int(robot.extra.get("yaw_joint", self.pitch - 1))
        self._arr = robot_arrays(robot)
        self._tables: dict[float, DeflectionTable] = {}
        self.load_n = 0.0
        self.set_load(0.0)
        r = robot
        Lg = np.linspace(1e-3, r.cantilever_length(r.upper[self.boom]) + 0.6, 800)
        f = truth.vibration.frequency(Lg)
        self._w2 = (np.ascontiguousarray((2 * np.pi * f) ** 2), float(Lg[0]), float(Lg[1] - Lg[0]))
        # a ζ table measured at a pitch: toward vertical the mode loses destab_damping·sinθ2 of it, so
        # at that pitch the plant's damping is the table's (the step records: 0.45 rad)
        ref = 1.0 - p.destab_damping * max(math.sin(p.zeta_ref_pitch_rad), 0.0)
        self._zeta = (np.asarray(p.zeta_length_m, float), np.asarray(p.zeta, float) / ref)
        self._tau = np.asarray(p.servo_tau_s, float)
        if self._tau.size != self.n:
            self._tau = np.resize(self._tau, self.n)
        self.tags = np.asarray(p.tag_layout_m, float)
        self.n_tags = len(self.tags)
        self.mocap_every = max(1, int(round(p.substep_hz / p.mocap_rate_hz)))
        self.camera_every = max(1, int(round(p.substep_hz / p.camera_rate_hz)))
        self.sizes = {
            "disturbance": ((int(BLOCK_S / self.period_s),), "normal"),
            "mocap": ((int(BLOCK_S * p.mocap_rate_hz), 3), "normal"),
            "cam_rot": ((int(BLOCK_S * p.camera_rate_hz), self.n_tags, 3), "normal"),
            "cam_pos": ((int(BLOCK_S * p.camera_rate_hz), self.n_tags, 3), "normal"),
            "cam_occ": ((int(BLOCK_S * p.camera_rate_hz), self.n_tags), "uniform"),
        }
        self.t = 0.0
        from .dynamics import get as _effect

        self._user = [(_effect(name).fn, dict(params)) for name, params in getattr(truth, "user_effects", ())]

    def set_load(self, load_n: float) -> None:
        """Static tip load (N) from now on: the quasi-static deflection the boom settles to."""
        load_n = float(load_n)
        if load_n not in self._tables:
            r = self.robot
            self._tables[load_n] = DeflectionTable(
                self.truth.static, pitch_range=(min(r.lower[self.pitch], -0.1) - 0.3, max(r.upper[self.pitch], 0.1) + 0.3),
                length_range=(1e-3, r.cantilever_length(r.upper[self.boom]) + 0.6), n_pitch=121, n_length=200,
                load_n=load_n)
        self.table = self._tables[load_n]
        self.load_n = load_n

    # ---- reset ----------------------------------------------------------------------
    def reset(self, q_start, T_base_task, seeds) -> None:
        """All trials at rest at ``q_start`` (B, n), boom settled, board at ``T_base_task`` (B, 4, 4)."""
        B, n = self.B, self.n
        q = np.broadcast_to(np.asarray(q_start, float), (B, n)).copy()
        self.T_bt = np.broadcast_to(np.asarray(T_base_task, float), (B, 4, 4)).copy()
        self.T_tb = inv_h(self.T_bt)
        self.qm = q
        self.vm = np.zeros((B, n))
        self.vcmd = np.zeros((B, n))
        d3 = q[:, self.boom].copy()
        self.r = d3.copy()
        self.u = d3.copy()
        self.sig = np.full(B, self.p.blossom_slack0 * self.p.blossom_slack_m)
        if self.p.blossom_slack_exp != 0.0:  # the slack's width at the boom's length (slack_length)
            self.sig = self.sig * (np.maximum(d3, 0.05) / 1.3) ** self.p.blossom_slack_exp
        ds, ps = self._static(q[:, self.pitch], d3)
        self.z = ds.copy()
        self.zd = np.zeros(B)
        self.po = np.zeros(B)  # backlash: motor minus boom pitch, inside ±gap
        self.eps = np.zeros(B)  # shoulder spring: boom pitch minus gear output, and its rate
        self.epsd = np.zeros(B)
        self.poy = np.zeros(B)  # yaw backlash: motor minus boom yaw, inside ±gap
        self.epsy = np.zeros(B)  # yaw spring: boom yaw minus gear output, and its rate
        self.epsyd = np.zeros(B)
        self.epsl = np.zeros(B)  # the root's rotation across the pitch plane, and its rate
        self.epsld = np.zeros(B)
        self.t = 0.0
        self.step_count = 0  # plant substeps since reset
        self.tick_count = 0
        self.streams = BatchStreams(np.broadcast_to(np.asarray(seeds), (B,)), self.sizes)
        # per trial, per tag: placement error on the board (static) and occlusion state
        self.tag_err = np.stack([g.standard_normal((self.n_tags, 2)) for g in self.streams.setup]) * self.p.tag_placement_m
        self.occluded = np.zeros((B, self.n_tags), dtype=bool)
        self._tag_xy = np.ascontiguousarray(self.tags[None, :, :2] + self.tag_err)  # (B, nt, 2) true, on the board
        self._nom_xy = np.ascontiguousarray(self.tags[:, :2], dtype=float)  # what the detector believes
        self.mocap_i = 0
        self.cam_i = 0
        self.wheel_offset = 0.0
        self.wheel = self._wheel_reading()
        self.wheel_v = np.zeros(B)
        self.frames: list[tuple[float, float, np.ndarray]] = []  # (arrival, capture, poses)
        self.new_mocap: list[tuple[float, np.ndarray]] = []
        self.live = np.ones(B, dtype=bool)  # trials still stepped (``retire``)

    def retire(self, ended) -> None:
        """Stop stepping the trials ``ended`` (B,) marks until the next reset: their joints and
        boom hold where they are, their motion capture and camera see nothing (NaN). The other
        trials' numbers are the same (each trial is stepped on its own and has its own noise)."""
        self.live &= ~np.broadcast_to(np.asarray(ended, bool), (self.B,))

    def _static(self, pitch, d3):
        out = self.table.evaluate(pitch, self.robot.cantilever_length(d3))
        return out[:, 0, 0].copy(), out[:, 1, 0].copy()

    def _wheel_reading(self):
        res = self.p.wheel_resolution_m
        return np.round(self.r / res) * res if res > 0 else self.r.copy()

    # ---- one control period ---------------------------------------------------------------
    def step(self, vcmd) -> None:
        p, B, n = self.p, self.B, self.n
        self.vcmd = np.broadcast_to(np.asarray(vcmd, float), (B, n)).copy()
        delta_s, phi_s = self._static(self.qm[:, self.pitch], self.r)
        dist = self.streams.take("disturbance", self.tick_count).copy()
        dist *= p.disturbance_m_s2 * (1.0 + p.disturbance_vertical_gain * np.clip(np.sin(self.qm[:, self.pitch]), 0, None))
        if p.disturbance_speed_gain != 0.0:
            # tracking-induced excitation: the drives' ripple grows with how fast they turn
            # (tip speed from the pitch and spool motors, m/s)
            v_tip = np.abs(self.vm[:, self.pitch]) * np.abs(self.r) + np.abs(self.vm[:, self.boom])
            dist *= 1.0 + p.disturbance_speed_gain * v_tip
        if self._user:
            c = _State(self.t, self.qm[:, self.pitch].copy(), self.r.copy(), self.z.copy(), self.zd.copy(),
                       self.truth.static.g)
            for fn, params in self._user:
                dist = dist + np.broadcast_to(np.asarray(fn(c, **params), float), (B,))
        slots = np.full(self.nsub, -1, dtype=np.int64)
        kinds = []
        for k in range(self.nsub):
            c = self.step_count + k + 1
            m, cam = c % self.mocap_every == 0, c % self.camera_every == 0
            if m or cam:
                slots[k] = len(kinds)
                kinds.append((c * self.h, m, cam))
        out = np.empty((B, max(1, len(kinds)), n + 3))
        plant_tick(self.nsub, self.h, self.pitch, self.boom, self.robot.boom_length_offset_m, self._tau,
                   p.blossom_beta, p.blossom_slack_m, p.blossom_tau_s, self._w2[1], self._w2[2], self._w2[0],
                   self._zeta[0], self._zeta[1], p.participation, p.destab_stiffness, p.destab_damping,
                   self.truth.static.g, p.pitch_play_rad, p.play_preload, p.shoulder_compliance_rad_Nm,
                   p.shoulder_zeta, self.truth.static.rho, self.truth.static.end_mass, p.zeta_length_exp,
                   p.blossom_length_exp, p.blossom_shape, p.blossom_gain, p.blossom_slip, p.blossom_slack_exp,
                   self.yaw, p.yaw_compliance_rad_Nm, p.yaw_zeta, p.yaw_play_rad,
                   p.lateral_compliance_rad_Nm, p.lateral_zeta, p.lateral_coupling,
                   self.vcmd, dist, delta_s, phi_s, self.qm, self.vm, self.sig, self.u,
                   self.r, self.z, self.zd, self.po, self.eps, self.epsd, self.poy, self.epsy, self.epsyd,
                   self.epsl, self.epsld, slots, self.live, out)
        self.step_count += self.nsub
        self.tick_count += 1
        self.t = self.tick_count * self.period_s
        if kinds:
            T = self._tip_poses(out[:, : len(kinds)])  # (B, k, 4, 4) in the task frame
            for i, (tc, m, cam) in enumerate(kinds):
                if m:
                    self._mocap(tc, T[:, i])
                if cam:
                    self._camera(tc, T[:, i])
        w_old = self.wheel
        self.wheel = self._wheel_reading()
        a = 1.0 - math.exp(-self.period_s / p.wheel_velocity_tau_s)
        self.wheel_v = self.wheel_v + a * ((self.wheel - w_old) / self.period_s - self.wheel_v)

    def _tip_poses(self, states):
        B, k, m = states.shape
        q = np.ascontiguousarray(states[..., : self.n].reshape(B * k, self.n))
        delta = np.ascontiguousarray(states[..., self.n].reshape(-1))
        phi = np.ascontiguousarray(states[..., self.n + 1].reshape(-1))
        T = np.empty((B * k, 4, 4))  # the pose alone (no Jacobian), times T_tb, in one kernel
        if self.p.lateral_compliance_rad_Nm > 0.0:
            pre = np.ascontiguousarray(np.repeat(self.T_tb, k, axis=0) @ self._lateral_motion(q, states[..., self.n + 2]))
            fk_batch_pre(*self._arr, q, delta, phi, pre, 1, np.repeat(self.live, k), T)
        else:
            fk_batch_pre(*self._arr, q, delta, phi, np.ascontiguousarray(self.T_tb), k, self.live, T)
        return T.reshape(B, k, 4, 4)

    def _lateral_motion(self, q, eps):
        """(N, 4, 4) base-frame rigid motions: the boom turned by ``eps`` about its root across the
        pitch plane (the axis ŷ3, the in-plane bending direction, through the shoulder at the boom
        frame's origin − d3·ẑ3), so the tip moves d3·sin ε along x̂3, the pitch axis."""
        a, alpha, d0, th0, offs, pris, boom = self._arr
        nb = boom + 1
        T3 = np.empty((len(q), 4, 4))
        fk_batch(a[:nb].copy(), alpha[:nb].copy(), d0[:nb].copy(), th0[:nb].copy(), offs[:nb].copy(),
                 pris[:nb].copy(), boom, np.ascontiguousarray(q[:, :nb]), np.zeros(len(q)), np.zeros(len(q)), T3)
        e = np.asarray(eps, float).reshape(-1)
        axis = T3[:, :3, 1]
        pivot = T3[:, :3, 3] - (q[:, boom] + offs[boom])[:, None] * T3[:, :3, 2]
        R = _rot_exp(axis * e[:, None])
        M = np.zeros((len(q), 4, 4))
        M[:, :3, :3] = R
        M[:, :3, 3] = pivot - np.einsum("nij,nj->ni", R, pivot)
        M[:, 3, 3] = 1.0
        return M

    def _mocap(self, tc, T_task_ee):
        noise = self.streams.take("mocap", self.mocap_i) * self.p.mocap_noise_m
        self.mocap_i += 1
        self.new_mocap.append((tc, T_task_ee[:, :3, 3] + noise))

    def _camera(self, tc, T_task_cam):
        """One camera frame: per tag, the end-effector pose in the task frame it implies (NaN = not seen)."""
        p, B, nt = self.p, self.B, self.n_tags
        i = self.cam_i
        self.cam_i += 1
        rot = self.streams.take("cam_rot", i) * p.camera_rotation_noise_rad
        pos = self.streams.take("cam_pos", i) * np.asarray(p.camera_position_noise_m)
        occ_u = self.streams.take("cam_occ", i)
        # the in-view test needs no occlusion state: update it first, then one compiled kernel
        # (kinematics/camera.py: the true tag poses in the camera, field of view, the
        # detector's noisy estimate, the pose it implies with the nominal layout)
        self.occluded = np.where(self.occluded, occ_u >= p.camera_recovery_p, occ_u < p.camera_occlusion_p)
        poses = np.empty((B, nt, 4, 4))
        camera_frame(np.ascontiguousarray(T_task_cam), self._tag_xy, self._nom_xy, np.ascontiguousarray(rot),
                     np.ascontiguousarray(pos), self.occluded, math.cos(math.radians(p.camera_fov_deg / 2)), poses)
        self.frames.append((tc + p.camera_latency_s, tc, poses))

    # ---- what the sensors have now --------------------------------------------------------
    def take_mocap(self):
        """All mocap samples since the last call: (times (k,), positions (B, k, 3))."""
        if not self.new_mocap:
            return np.zeros(0), np.zeros((self.B, 0, 3))
        t = np.array([m[0] for m in self.new_mocap])
        x = np.stack([m[1] for m in self.new_mocap], axis=1)
        self.new_mocap = []
        return t, x

    def take_frame(self):
        """The newest camera frame that has arrived by now (once), else None."""
        ready = [f for f in self.frames if f[0] <= self.t + 1e-9]
        if not ready:
            return None
        self.frames = [f for f in self.frames if f[0] > self.t + 1e-9]
        return ready[-1][1], ready[-1][2]

    def joint_state(self):
        return self.qm.copy(), self.vm.copy()
