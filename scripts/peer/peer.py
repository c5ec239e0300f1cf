#!/usr/bin/env python3
"""A benchmark peer for stickslip: the fit a competent Python user would write.

    python peer.py TRACE.csv META.json [--json] [--maxfev 5000]

* Simulator: numba @njit, the rig of SPEC §3 with the sampled PID controller of
  App. B (position filter, filtered derivative, rectangular integral that already
  integrates on the first sample, saturation, force quantization floor/nearest,
  held over the period), the controller's own A/D noise on its position reading
  and the logger's own noise and quantization.  The mass is integrated with RK4
  at a fixed step (`--substeps` per controller period, 10 by default: 2 kHz for a
  200 Hz controller); a slip ends (the mass sticks) on the first step after which
  the velocity has changed sign.  No event location.
* Friction: eq. 2.1 with the general eq. 4.9 slipping curve per direction,
  Fd(w) = F_o - dF (1 - exp(-w / v_o)) + b w, alpha = 0 (the exact limit, SPEC §2).
* Features: summary statistics of the sticks and slips of a logged trace
  (position of the rest before a slip, dwell, force at breakaway, slip amplitude,
  slip duration, peak speed, mean force during the slip, per direction; and the
  cycle period), computed by the same code on the trace and on the simulated log.
  When the meta JSON gives no initial state, the simulation starts from a state
  read off the trace's first samples and a start-up transient is simulated and
  dropped before the simulated log begins.
* Cost: weighted squared differences of the features, each scaled by the
  trace's own value (forces by the breakaway level, positions by the half
  amplitude, times by the period, speeds by the peak speed).
* Search: scipy.optimize.minimize(method="Nelder-Mead", adaptive=True) over the
  10 parameters of the general model (Fs, F_o, dF, log10 v_o, b per direction),
  started from estimates read off the trace's features.

The A/D noise is not in the meta JSON: the peer assumes 0.5 quantum RMS (SPEC §3
gives 0.3-0.8 for the validation traces).  Its seeds are fixed inside each
simulation (common random numbers), so the cost is a deterministic function of
the parameters.  A PD sticking-limits table is not used: Fs is fitted from the
trace like every other parameter.  Nothing here reads the validation truth.
"""
import argparse
import json
import math
import sys
import time

import numpy as np
from numba import njit
from scipy.optimize import minimize

N_FEAT = 15
FEATURE_NAMES = [
    "rest_x_before_plus_m", "rest_x_before_minus_m",
    "dwell_before_plus_s", "dwell_before_minus_s",
    "breakaway_u_plus_n", "breakaway_u_minus_n",
    "slip_amp_plus_m", "slip_amp_minus_m",
    "slip_time_plus_s", "slip_time_minus_s",
    "slip_peak_v_plus_mps", "slip_peak_v_minus_mps",
    "slip_mean_u_plus_n", "slip_mean_u_minus_n",
    "period_s",
]
WEIGHTS = np.array([1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 1.0, 1.0,
                    1.0, 1.0, 1.0, 1.0, 3.0, 3.0, 1.0])


# --------------------------------------------------------------------------- simulator

@njit(cache=False)
def _acc(v, s, u, m, f0, df, v0, b):
    """Acceleration while slipping in direction s (+1/-1); parameters are magnitudes."""
    w = s * v
    if w < 0.0:
        w = 0.0
    fd = f0 - df * (1.0 - math.exp(-w / v0)) + b * w
    return (u - s * fd) / m


@njit(cache=False)
def simulate(p, m, kp, kd, ki, T, a_p, a_d, flim, qf, floor_rounding,
             qx, sig_ctrl, sig_log, x0, v0, e_init, de_init, i_init,
             t_log, substeps, seed):
    """Simulate the rig; return the logged (x, u) at the times t_log (from t = 0).

    p = [Fs+, F_o+, dF+, v_o+, b+, |Fs-|, |F_o-|, |dF-|, |v_o-|, b-] (magnitudes).
    """
    np.random.seed(seed)
    n_log = t_log.shape[0]
    x_out = np.empty(n_log)
    u_out = np.empty(n_log)
    fsp = p[0]
    fsm = p[5]
    h = T / substeps
    x = x0
    v = v0
    stuck = v == 0.0
    s = 1.0 if v > 0.0 else -1.0
    e_prev = e_init
    de_prev = de_init
    integ = i_init
    t = 0.0
    k = 0
    u = 0.0
    while k < n_log:
        # --- one controller sample (App. B): read, filter, differentiate, integrate
        xm = x + sig_ctrl * qx * np.random.standard_normal()
        if qx > 0.0:
            xm = qx * math.floor(xm / qx + 0.5)
        e = a_p * (0.0 - xm) + (1.0 - a_p) * e_prev
        de = a_d * (e - e_prev) / T + (1.0 - a_d) * de_prev
        integ = integ + e * T
        u = kp * e + kd * de + ki * integ
        if u > flim:
            u = flim
        elif u < -flim:
            u = -flim
        if qf > 0.0:
            if floor_rounding:
                u = qf * math.floor(u / qf)
            else:
                u = qf * math.floor(u / qf + 0.5)
        e_prev = e
        de_prev = de
        # --- hold u over the period, integrate the plant with fixed RK4 steps
        for _ in range(substeps):
            while k < n_log and t_log[k] <= t + 1e-12:
                xl = x + sig_log * qx * np.random.standard_normal()
                if qx > 0.0:
                    xl = qx * math.floor(xl / qx + 0.5)
                x_out[k] = xl
                u_out[k] = u
                k += 1
            if stuck:
                if u > fsp:
                    stuck = False
                    s = 1.0
                elif u < -fsm:
                    stuck = False
                    s = -1.0
                else:
                    t += h
                    continue
            j = 0 if s > 0.0 else 5
            f0 = p[j + 1]
            df = p[j + 2]
            vo = p[j + 3]
            b = p[j + 4]
            k1 = _acc(v, s, u, m, f0, df, vo, b)
            v2 = v + 0.5 * h * k1
            k2 = _acc(v2, s, u, m, f0, df, vo, b)
            v3 = v + 0.5 * h * k2
            k3 = _acc(v3, s, u, m, f0, df, vo, b)
            v4 = v + h * k3
            k4 = _acc(v4, s, u, m, f0, df, vo, b)
            x += h * (v + 2.0 * v2 + 2.0 * v3 + v4) / 6.0
            v += h * (k1 + 2.0 * k2 + 2.0 * k3 + k4) / 6.0
            if s * v <= 0.0:  # velocity crossed zero during the step: stick
                v = 0.0
                stuck = True
            t += h
    return x_out, u_out


# --------------------------------------------------------------------------- features

@njit(cache=False)
def features(t, x, u, qx):
    """Summary features of sticks and slips of a logged trace, and the counts behind
    them: [slips +, slips -, dwells +, dwells -, periods]."""
    n = x.shape[0]
    tol = qx if qx > 0.0 else 1e-5
    # plateaus: runs whose spread stays within two quanta (one-quantum flicker)
    ps = np.empty(n, np.int64)
    pe = np.empty(n, np.int64)
    npl = 0
    i = 0
    while i < n:
        j = i
        lo = x[i]
        hi = x[i]
        while j + 1 < n and max(hi, x[j + 1]) - min(lo, x[j + 1]) <= 2.01 * tol:
            j += 1
            lo = min(lo, x[j])
            hi = max(hi, x[j])
        if j > i:
            # merge with the previous plateau across a short flicker gap
            if npl > 0 and i - pe[npl - 1] <= 3 and \
                    abs(x[i] - x[pe[npl - 1]]) <= 3.0 * tol:
                pe[npl - 1] = j
            else:
                ps[npl] = i
                pe[npl] = j
                npl += 1
        i = j + 1
    # keep the rests that last 50 ms or more
    ks = np.empty(npl, np.int64)
    ke = np.empty(npl, np.int64)
    pos = np.empty(npl)
    m = 0
    for q in range(npl):
        if t[pe[q]] - t[ps[q]] >= 0.05:
            ks[m] = ps[q]
            ke[m] = pe[q]
            pos[m] = np.mean(x[ps[q]:pe[q] + 1])
            m += 1
    f = np.zeros(N_FEAT)
    cnt = np.zeros(5)
    last_brk = np.array([-1.0, -1.0])
    per_sum = 0.0
    per_n = 0.0
    for q in range(m - 1):
        d = 0 if pos[q + 1] > pos[q] else 1
        a = ke[q]
        b = ks[q + 1]
        cnt[d] += 1.0
        f[0 + d] += pos[q]
        if q > 0:  # the first rest is cut by the start of the log
            f[2 + d] += t[ke[q]] - t[ks[q]]
            cnt[2 + d] += 1.0
        f[4 + d] += u[a]
        f[6 + d] += abs(pos[q + 1] - pos[q])
        f[8 + d] += t[b] - t[a]
        vp = 0.0
        um = 0.0
        for r in range(a, b):
            vv = abs(x[r + 1] - x[r]) / (t[r + 1] - t[r])
            if vv > vp:
                vp = vv
            um += u[r + 1]
        f[10 + d] += vp
        f[12 + d] += um / (b - a)
        if last_brk[d] >= 0.0:
            per_sum += t[a] - last_brk[d]
            per_n += 1.0
        last_brk[d] = t[a]
    for d in range(2):
        if cnt[d] > 0.0:
            for g in (0, 4, 6, 8, 10, 12):
                f[g + d] /= cnt[d]
        if cnt[2 + d] > 0.0:
            f[2 + d] /= cnt[2 + d]
    if per_n > 0.0:
        f[14] = per_sum / per_n
    cnt[4] = per_n
    return f, cnt


def feature_mask(cnt):
    """Which features a count vector of `features` gives a value for."""
    need = np.array([0, 1, 2, 3, 0, 1, 0, 1, 0, 1, 0, 1, 0, 1, 4])
    return cnt[need] > 0


# --------------------------------------------------------------------------- fit

class Problem:
    def __init__(self, trace_path, meta_path, substeps, noise_quanta, warmup_s):
        d = np.genfromtxt(trace_path, delimiter=",", names=True)
        order = np.argsort(d["t"])
        self.t = np.ascontiguousarray(d["t"][order], dtype=np.float64)
        self.x = np.ascontiguousarray(d["x"][order], dtype=np.float64)
        self.u = np.ascontiguousarray(d["u"][order], dtype=np.float64)
        meta = json.load(open(meta_path))
        c = meta["controller"]
        q = meta.get("quantization", {})
        if c.get("law") != "pid" or c.get("implementation", "sampled") != "sampled":
            raise SystemExit("peer: only a sampled PID trace is supported")
        self.m = float(meta["mass_kg"])
        self.kp, self.kd, self.ki = float(c["kp"]), float(c["kd"]), float(c["ki"])
        self.T = 1.0 / float(c["rate_hz"])
        self.a_p = 1.0 / (1.0 + float(c.get("position_filter_samples", 0)))
        self.a_d = 1.0 / (1.0 + float(c.get("derivative_filter_samples", 0)))
        self.flim = float(c.get("force_limit_n", 1e9)) or 1e9
        self.qx = float(q.get("position_m", 0.0))
        self.qf = float(q.get("force_n", 0.0))
        self.floor = q.get("force_rounding", "nearest") == "floor"
        self.substeps = substeps
        self.noise = noise_quanta
        t0 = self.t[0]
        init = meta.get("initial_state")
        if init is not None:
            # known start: App. B state before the clock, e = -x_meas(0), de = 0, I = 0
            self.x0, self.v0 = float(init["x_m"]), float(init.get("v_mps", 0.0))
            xm0 = self.qx * math.floor(self.x0 / self.qx + 0.5) if self.qx > 0 else self.x0
            self.e0, self.de0, self.i0 = -xm0, 0.0, 0.0
            self.warm = 0.0
        else:
            # on the cycle, state unknown: read it off the first samples of the trace,
            # simulate a start-up transient and drop it
            k = min(3, len(self.t) - 1)
            self.x0 = self.x[0]
            self.v0 = (self.x[k] - self.x[0]) / (self.t[k] - self.t[0])
            if abs(self.v0) < 2 * self.qx / max(self.t[k] - self.t[0], 1e-9):
                self.v0 = 0.0
            self.e0, self.de0 = -self.x0, -self.v0
            self.i0 = (self.u[0] - self.kp * self.e0 - self.kd * self.de0) / self.ki
            self.warm = warmup_s
        self.t_log = self.warm + (self.t - t0)
        self.f_meas, self.c_meas = features(self.t, self.x, self.u, self.qx)
        if self.c_meas[0] < 1 or self.c_meas[1] < 1:
            raise SystemExit("peer: the trace needs at least one slip per direction")
        # a feature the trace does not show (no dwell, no period) is left out of the cost
        self.mask = feature_mask(self.c_meas)
        f = self.f_meas
        fsc = 0.5 * (abs(f[4]) + abs(f[5]))
        xsc = 0.25 * (f[6] + f[7])
        vsc = 0.5 * (f[10] + f[11])
        tsc = f[14] if self.mask[14] else 0.5 * (f[8] + f[9])
        self.scale = np.array([xsc, xsc, tsc, tsc, fsc, fsc, xsc, xsc,
                               tsc, tsc, vsc, vsc, fsc, fsc, tsc])
        self.weights = np.where(self.mask, WEIGHTS, 0.0)
        self.fsc = fsc
        self.nsim = 0

    def run(self, p_mag):
        self.nsim += 1
        return simulate(p_mag, self.m, self.kp, self.kd, self.ki, self.T, self.a_p,
                        self.a_d, self.flim, self.qf, self.floor, self.qx, self.noise,
                        self.noise, self.x0, self.v0, self.e0, self.de0, self.i0,
                        self.t_log, self.substeps, 12345)

    def start(self):
        """Rough estimates read off the trace's features."""
        f = self.f_meas
        out = []
        for d in (0, 1):
            fs = abs(f[4 + d])
            vm = f[6 + d] / max(f[8 + d], 1e-6)
            umean = min(abs(f[12 + d]), 0.98 * fs)
            f0 = 0.8 * umean
            b = 0.2 * umean / vm
            out += [fs, f0, 0.1 * f0, math.log10(vm), b]
        return np.array(out)

    def steps(self, x0):
        st = []
        for d in (0, 5):
            st += [0.05 * x0[d], 0.1 * x0[d + 1], 0.1 * x0[d], 0.3, 0.5 * x0[d + 4] + 0.1]
        return np.array(st)

    def to_magnitudes(self, z):
        """Clip z to the feasible set of eq. 4.9; return magnitudes and a penalty."""
        p = np.empty(10)
        pen = 0.0
        for j in (0, 5):
            fs, f0, df, lv, b = z[j:j + 5]
            fs_c = max(fs, 0.01)
            f0_c = min(max(f0, 0.005), fs_c)
            df_c = min(max(df, 0.0), f0_c)
            lv_c = min(max(lv, -4.0), 1.0)
            b_c = min(max(b, 0.0), 500.0)
            pen += ((fs - fs_c) ** 2 + (f0 - f0_c) ** 2 + (df - df_c) ** 2) / self.fsc ** 2
            pen += (lv - lv_c) ** 2 + ((b - b_c) / 10.0) ** 2
            p[j:j + 5] = [fs_c, f0_c, df_c, 10.0 ** lv_c, b_c]
        return p, 100.0 * pen

    def cost(self, z):
        p, pen = self.to_magnitudes(z)
        xs, us = self.run(p)
        f, c = features(self.t, xs, us, self.qx)
        if np.any(self.mask & ~feature_mask(c)):
            # the simulation lacks sticks or slips the trace has: a large cost graded
            # by the size of the motion
            sx, sm = np.std(xs), np.std(self.x)
            return 1e3 * (1.0 + ((sx - sm) / sm) ** 2) + pen
        r = (f - self.f_meas) / self.scale
        return float(np.sum(self.weights * r * r)) + pen


def model_json(p):
    sp = {"f0_n": p[1], "df_n": p[2], "v0_mps": p[3], "b_nspm": p[4]}
    sm = {"f0_n": -p[6], "df_n": -p[7], "v0_mps": -p[8], "b_nspm": p[9]}
    return {"family": "general", "fs_plus_n": p[0], "fs_minus_n": -p[5],
            "alpha_mps": 0.0, "slip_plus": sp, "slip_minus": sm}


def warm_up_jit():
    """Compile the jitted functions on a tiny input, so the fit's time is the fit's."""
    tl = np.linspace(0.0, 0.05, 6)
    p = np.array([1.0, 0.8, 0.1, 0.1, 1.0, 1.0, 0.8, 0.1, 0.1, 1.0])
    xs, us = simulate(p, 1.0, 20.0, 0.5, 40.0, 0.005, 1.0, 1.0, 7.6, 0.0037, True,
                      0.000245, 0.5, 0.5, 0.1, 0.0, -0.1, 0.0, 0.0, tl, 10, 1)
    features(tl, xs, us, 0.000245)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("trace")
    ap.add_argument("meta")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--maxfev", type=int, default=5000)
    ap.add_argument("--xatol", type=float, default=1e-3,
                    help="Nelder-Mead xatol (N, N s/m and decades of v_o)")
    ap.add_argument("--fatol", type=float, default=1e-5, help="Nelder-Mead fatol")
    ap.add_argument("--substeps", type=int, default=10,
                    help="RK4 steps per controller period (10: 2 kHz at 200 Hz)")
    ap.add_argument("--noise-quanta", type=float, default=0.5,
                    help="RMS A/D noise of the controller's and the logger's reading, "
                         "in position quanta (SPEC §3: 0.3-0.8)")
    ap.add_argument("--warmup-s", type=float, default=10.0,
                    help="start-up transient simulated and dropped (unknown start)")
    args = ap.parse_args()

    t0 = time.perf_counter()
    warm_up_jit()
    t_jit = time.perf_counter() - t0

    t1 = time.perf_counter()
    c1 = time.process_time()
    pr = Problem(args.trace, args.meta, args.substeps, args.noise_quanta, args.warmup_s)
    z0 = pr.start()
    simplex = np.vstack([z0] + [z0 + np.eye(10)[i] * s for i, s in enumerate(pr.steps(z0))])
    res = minimize(pr.cost, z0, method="Nelder-Mead",
                   options={"maxfev": args.maxfev, "xatol": args.xatol, "fatol": args.fatol,
                            "adaptive": True, "initial_simplex": simplex})
    p, _ = pr.to_magnitudes(res.x)
    xs, us = simulate(p, pr.m, pr.kp, pr.kd, pr.ki, pr.T, pr.a_p, pr.a_d, pr.flim,
                      pr.qf, pr.floor, pr.qx, pr.noise, pr.noise, pr.x0, pr.v0, pr.e0,
                      pr.de0, pr.i0, pr.t_log, pr.substeps, 12345)
    f_fit, _ = features(pr.t, xs, us, pr.qx)
    t_fit = time.perf_counter() - t1
    c_fit = time.process_time() - c1

    model = {k: (float(v) if not isinstance(v, (dict, str)) else v)
             for k, v in model_json([float(a) for a in p]).items()}
    out = {
        "model": model,
        "simulations": pr.nsim,
        "nelder_mead": {"iterations": int(res.nit), "cost": float(res.fun),
                        "success": bool(res.success), "message": str(res.message)},
        "jit_compile_s": round(t_jit, 3),
        "fit_wall_s": round(t_fit, 3),
        "fit_cpu_s": round(c_fit, 3),
        "settings": {"integrator": "RK4, fixed step", "substeps": args.substeps,
                     "noise_quanta": args.noise_quanta, "warmup_s": pr.warm,
                     "maxfev": args.maxfev, "xatol": args.xatol, "fatol": args.fatol},
        "features": {n: {"trace": float(a), "fit": float(b), "weight": float(w)}
                     for n, a, b, w in zip(FEATURE_NAMES, pr.f_meas, f_fit, pr.weights)},
    }
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    else:
        print(json.dumps(model, indent=2))
        print(f"simulations: {pr.nsim}  (Nelder-Mead iterations {res.nit}, "
              f"cost {res.fun:.4g}, {res.message})")
        print(f"numba compile: {t_jit:.2f} s   fit: {t_fit:.2f} s wall, {c_fit:.2f} s CPU")
        print("feature                      trace        fit")
        for n, a, b, w in zip(FEATURE_NAMES, pr.f_meas, f_fit, pr.weights):
            note = "" if w > 0 else "   (not in the trace: not in the cost)"
            print(f"  {n:24s} {a:10.4f} {b:10.4f}{note}")


if __name__ == "__main__":
    main()
