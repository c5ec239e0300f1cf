//! The 1-DOF plant of eq. 2.15 with the stick-slip friction of eq. 2.1, moved
//! exactly (or, for the exponential family, by RK4 or the slip's Taylor
//! series, with located events) over an interval of constant applied force.
//!
//! Why event-driven: with a fixed step the velocity can jump across the zero
//! band `[-alpha, alpha]` in one step and a stick is missed. Here every entry
//! into and exit from the band is located in time, so a stick is never missed
//! and results converge as the controller's step shrinks.
//!
//! Inside the band the mass is held (`dx/dt = 0`) and the velocity moves only
//! under the force the static levels cannot hold,
//! `m dv/dt = F - clamp(F, Fs-, Fs+)` (Appendix A's Karnopp-style model). With
//! `alpha > 0` a breakaway towards the far side has to cross the band first,
//! which delays it: that is the physics `alpha` carries, so it is kept.
//!
//! Outside the band both directions are handled as the positive one, by
//! mirroring: `w = s (v - s alpha) >= 0`, `u' = s u`, and the curve with its
//! signs flipped.

mod series;

use crate::friction::{Direction, FrictionModel, SlipCurve};
use series::Series;

/// Whether the mass is inside the zero band or slipping in a direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Band,
    Slip(Direction),
}

/// The plant's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    pub x_m: f64,
    pub v_mps: f64,
    pub mode: Mode,
}

/// What happened inside an interval, with its time offset from the
/// interval's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Transition {
    /// The velocity entered the zero band coming from `from`.
    EnterBand {
        dt_s: f64,
        x_m: f64,
        from: Direction,
    },
    /// The velocity left the band towards `to` under applied force `u_n`.
    LeaveBand {
        dt_s: f64,
        x_m: f64,
        to: Direction,
        u_n: f64,
    },
}

/// A slipping curve mirrored into the positive direction, with what the
/// integrator needs precomputed.
#[derive(Debug, Clone, Copy)]
struct Curve {
    f0: f64,
    df: f64,
    v0: f64,
    /// `1 / v0` (0 for a linear curve): the integrator multiplies where it
    /// would divide, a division costing it as much as a stage.
    inv_v0: f64,
    b: f64,
    /// `b / m`.
    c: f64,
    linear: bool,
    /// Interval for which `g_h` and `h_h` were precomputed.
    h: f64,
    g_h: f64,
    h_h: f64,
}

/// `G(t) = (1 - exp(-ct)) / c` (→ t as c → 0).
#[inline]
fn g_of(c: f64, t: f64) -> f64 {
    let ct = c * t;
    if ct.abs() < 1e-8 {
        t * (1.0 - 0.5 * ct)
    } else {
        -(-ct).exp_m1() / c
    }
}

/// `H(t) = ∫0^t G = (t - G(t)) / c` (→ t²/2 as c → 0).
#[inline]
fn h_of(c: f64, t: f64) -> f64 {
    let ct = c * t;
    if ct.abs() < 1e-3 {
        t * t * (0.5 - ct / 6.0 + ct * ct / 24.0)
    } else {
        (t - g_of(c, t)) / c
    }
}

/// `e^z`: for `|z| <= 1/8` by its Taylor series to `z^7` (within 2e-12 of
/// it there, Estrin's scheme keeping the dependency chain short), beyond
/// that by libm. A stage of the simulator's RK4 step is mostly that close
/// to the step's start, and `exp` is its hottest call.
#[inline]
fn exp_small(z: f64) -> f64 {
    if z.abs() > 0.125 {
        return z.exp();
    }
    let z2 = z * z;
    let z4 = z2 * z2;
    let a = 1.0 + z;
    let b = 0.5 + z * (1.0 / 6.0);
    let c = 1.0 / 24.0 + z * (1.0 / 120.0);
    let d = 1.0 / 720.0 + z * (1.0 / 5040.0);
    (a + z2 * b) + z4 * (c + z2 * d)
}

impl Curve {
    fn new(curve: &SlipCurve, d: Direction, mass: f64, h: f64) -> Self {
        let s = d.sign();
        let (f0, df, v0, b) = (
            s * curve.f0_n,
            s * curve.df_n,
            s * curve.v0_mps,
            curve.b_nspm,
        );
        let c = b / mass;
        let linear = df == 0.0;
        Curve {
            f0,
            df,
            v0,
            inv_v0: if linear { 0.0 } else { 1.0 / v0 },
            b,
            c,
            linear,
            h,
            g_h: g_of(c, h),
            h_h: h_of(c, h),
        }
    }

    #[inline]
    fn force(&self, w: f64) -> f64 {
        if self.linear {
            self.f0 + self.b * w
        } else {
            self.force_decayed(w, (-w * self.inv_v0).exp())
        }
    }

    /// The exponential curve's force at `w` given its decay `e^(-w/v0)`:
    /// `(f0 - dF) + dF e^(-w/v0)` rather than `f0 + dF expm1(-w/v0)`, the
    /// same to a rounding of f0, and `exp` is about half the cost of
    /// `expm1` in the simulator's hottest loop.
    #[inline]
    fn force_decayed(&self, w: f64, decay: f64) -> f64 {
        (self.f0 - self.df) + self.df * decay + self.b * w
    }
}

/// The plant with one friction model and one nominal interval.
#[derive(Debug, Clone)]
pub struct Plant {
    mass_kg: f64,
    inv_m: f64,
    alpha: f64,
    fs_plus: f64,
    fs_minus: f64,
    plus: Curve,
    minus: Curve,
}

/// Guard against a transition loop inside one interval (never reached by a
/// consistent model; a stick and a breakaway take at most four).
const MAX_TRANSITIONS: usize = 16;
/// `h L` of the exponential slip's longest step.
const MAX_HL: f64 = 0.15;
/// The most a decelerating step of the exponential slip may slow the mass,
/// in units of `v0`: the decay then changes by at most `e^0.5` a step.
const MAX_SLOWING: f64 = 0.5;
/// Cap on the RK4 steps of one interval (the stiffest curve the fit allows
/// needs a few hundred).
const MAX_RK4_STEPS: usize = 10_000;

impl Plant {
    /// `nominal_dt_s` is the interval the controller holds its force for;
    /// intervals of that length take the fast precomputed path.
    pub fn new(model: &FrictionModel, mass_kg: f64, nominal_dt_s: f64) -> Self {
        Plant {
            mass_kg,
            inv_m: 1.0 / mass_kg,
            alpha: model.alpha_mps(),
            fs_plus: model.fs_plus_n(),
            fs_minus: model.fs_minus_n(),
            plus: Curve::new(
                model.slip_plus(),
                Direction::Positive,
                mass_kg,
                nominal_dt_s,
            ),
            minus: Curve::new(
                model.slip_minus(),
                Direction::Negative,
                mass_kg,
                nominal_dt_s,
            ),
        }
    }

    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    /// The state at rest at `x_m` (inside the band, at its edge on the side
    /// `entered_from`, as a mass that just stuck is).
    pub fn at_rest(&self, x_m: f64, entered_from: Option<Direction>) -> PlantState {
        let v = entered_from.map_or(0.0, |d| d.sign() * self.alpha);
        PlantState {
            x_m,
            v_mps: v,
            mode: Mode::Band,
        }
    }

    /// The state for a position and velocity.
    pub fn state(&self, x_m: f64, v_mps: f64) -> PlantState {
        let mode = if v_mps > self.alpha {
            Mode::Slip(Direction::Positive)
        } else if v_mps < -self.alpha {
            Mode::Slip(Direction::Negative)
        } else {
            Mode::Band
        };
        PlantState { x_m, v_mps, mode }
    }

    /// `(Fs-, Fs+)`: the band of applied forces that holds the mass.
    #[inline]
    pub fn static_levels_n(&self) -> (f64, f64) {
        (self.fs_minus, self.fs_plus)
    }

    /// Friction force (eq. 2.1) in state `s` under applied force `u_n`.
    // Not `#[inline]`: forced into the simulator's step, it costs the
    // skipped-stick loop 15-18 % of its throughput (`cargo bench -p
    // identify --bench simulator`).
    pub fn friction_n(&self, s: &PlantState, u_n: f64) -> f64 {
        match s.mode {
            Mode::Band => u_n.clamp(self.fs_minus, self.fs_plus),
            Mode::Slip(Direction::Positive) => self.plus.force(s.v_mps - self.alpha),
            Mode::Slip(Direction::Negative) => -self.minus.force(-(s.v_mps + self.alpha)),
        }
    }

    /// Moves `s` over `dt_s` under constant applied force `u_n`, reporting
    /// every band entry and exit to `on`.
    #[inline]
    pub fn advance(
        &self,
        s: &mut PlantState,
        u_n: f64,
        dt_s: f64,
        on: &mut impl FnMut(Transition),
    ) {
        let mut done = 0.0;
        for _ in 0..MAX_TRANSITIONS {
            let rem = dt_s - done;
            if rem <= 0.0 {
                return;
            }
            match s.mode {
                Mode::Band => {
                    let net = u_n - u_n.clamp(self.fs_minus, self.fs_plus);
                    if net == 0.0 {
                        return; // stuck: x held, v held
                    }
                    let a = net * self.inv_m;
                    let (edge, to) = if a > 0.0 {
                        (self.alpha, Direction::Positive)
                    } else {
                        (-self.alpha, Direction::Negative)
                    };
                    let t_exit = (edge - s.v_mps) / a;
                    if t_exit > rem {
                        s.v_mps += a * rem;
                        return;
                    }
                    let t_exit = t_exit.max(0.0);
                    done += t_exit;
                    s.v_mps = edge;
                    s.mode = Mode::Slip(to);
                    on(Transition::LeaveBand {
                        dt_s: done,
                        x_m: s.x_m,
                        to,
                        u_n,
                    });
                }
                Mode::Slip(d) => {
                    let sgn = d.sign();
                    let curve = match d {
                        Direction::Positive => &self.plus,
                        Direction::Negative => &self.minus,
                    };
                    let w0 = (sgn * s.v_mps - self.alpha).max(0.0);
                    let up = sgn * u_n;
                    let xs = sgn * s.x_m;
                    let (w1, x1, t_used, entered) = if curve.linear {
                        self.slip_linear(curve, curve.f0, w0, xs, up, rem)
                    } else {
                        self.slip_rk4(curve, w0, xs, up, rem)
                    };
                    s.x_m = sgn * x1;
                    done += t_used;
                    if entered {
                        s.v_mps = sgn * self.alpha;
                        s.mode = Mode::Band;
                        on(Transition::EnterBand {
                            dt_s: done,
                            x_m: s.x_m,
                            from: d,
                        });
                    } else {
                        s.v_mps = sgn * (w1 + self.alpha);
                        return;
                    }
                }
            }
        }
    }

    /// Closed-form motion for a linear curve: `m dw/dt = (u' - f0) - b w`.
    /// Returns (w, x, time used, entered band).
    #[inline]
    fn slip_linear(
        &self,
        c: &Curve,
        level: f64,
        w0: f64,
        x0: f64,
        up: f64,
        rem: f64,
    ) -> (f64, f64, f64, bool) {
        let a = (up - level) * self.inv_m;
        let (g, hh) = if rem == c.h {
            (c.g_h, c.h_h)
        } else {
            (g_of(c.c, rem), h_of(c.c, rem))
        };
        let w1 = w0 * (1.0 - c.c * g) + a * g;
        if w1 > 0.0 || a >= 0.0 {
            let x1 = x0 + self.alpha * rem + w0 * g + a * hh;
            return (w1.max(0.0), x1, rem, false);
        }
        // Decelerating through w = 0 within the interval: G(t*) = w0 / (c w0 - a).
        let gs = w0 / (c.c * w0 - a);
        let ts = if c.c == 0.0 {
            gs
        } else {
            -(-c.c * gs).ln_1p() / c.c
        };
        let ts = ts.clamp(0.0, rem);
        let x1 = x0 + self.alpha * ts + w0 * gs + a * h_of(c.c, ts);
        (0.0, x1, ts, true)
    }

    #[inline]
    fn rhs(&self, c: &Curve, up: f64, w: f64) -> f64 {
        (up - c.force(w)) * self.inv_m
    }

    /// One RK4 step of (w, x) over `h`.
    #[inline]
    fn rk4(&self, c: &Curve, up: f64, w: f64, h: f64) -> (f64, f64) {
        let decay = (-w * c.inv_v0).exp();
        let k1 = (up - c.force_decayed(w, decay)) * self.inv_m;
        self.rk4_decayed(c, up, w, decay, k1, h)
    }

    /// [`Plant::rk4`] given the decay `e^(-w/v0)` at `w` and the first stage
    /// `k1`, the slope there. A stage's decay is `decay e^(-dw/v0)` with its
    /// offset `dw` from `w`, so the one exponential at `w` serves the four
    /// stages wherever a stage lies within an eighth of `v0` of it.
    #[inline]
    fn rk4_decayed(&self, c: &Curve, up: f64, w: f64, decay: f64, k1: f64, h: f64) -> (f64, f64) {
        let stage = |dw: f64| {
            let d = decay * exp_small(-dw * c.inv_v0);
            (up - c.force_decayed(w + dw, d)) * self.inv_m
        };
        let k2 = stage(0.5 * h * k1);
        let k3 = stage(0.5 * h * k2);
        let k4 = stage(h * k3);
        let dw = h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        // x' = w + alpha; w at the RK stages gives x by the same weights.
        let dx = h / 6.0 * (w + 2.0 * (w + 0.5 * h * k1) + 2.0 * (w + 0.5 * h * k2) + (w + h * k3))
            + self.alpha * h;
        (w + dw, dx)
    }

    /// RK4 with located zero crossing for the exponential family.
    ///
    /// The curve is stiff only near w = 0, and only when `v0` is small: its
    /// Lipschitz constant is `(b + dF e^(-w/v0)/v0)/m`. So each step is sized
    /// to the local constant (`h·L <=` [`MAX_HL`]), and once `w > 36 v0`
    /// (where `dF e^(-w/v0)` is below the rounding of the force) the rest of
    /// the interval is the linear curve's closed form, used only if it stays
    /// out there. A fit that wanders to `v0 = 1e-4` would otherwise pay
    /// hundreds of steps per controller period. A step whose Taylor
    /// [`Series`] holds to [`series::SERIES_TOL`] takes the series instead
    /// of RK4's four stages: most steps of a slow slip on a wide drop do.
    // Inlined into the step, whose state a call every period would spill.
    #[inline(always)]
    fn slip_rk4(&self, c: &Curve, w0: f64, x0: f64, up: f64, rem: f64) -> (f64, f64, f64, bool) {
        const FLAT: f64 = 36.0;
        // The flow of a 1-D autonomous ODE is monotone, so w can only reach 0
        // when the force at w = 0 decelerates.
        let can_stop = up < c.f0;
        let (mut w, mut x, mut used) = (w0, x0, 0.0);
        let linear_level = c.f0 - c.df;
        for _ in 0..MAX_RK4_STEPS {
            let left = rem - used;
            if left <= 0.0 {
                break;
            }
            if w > FLAT * c.v0 {
                let (w1, x1, _, entered) = self.slip_linear(c, linear_level, w, x, up, left);
                if !entered && w1 > FLAT * c.v0 {
                    return (w1, x1, rem, false);
                }
            }
            // One exponential for the step's size and its first stage.
            let decay = (-w * c.inv_v0).exp();
            let lip = (c.b + c.df * c.inv_v0 * decay) * self.inv_m;
            let k1 = (up - c.force_decayed(w, decay)) * self.inv_m;
            // A decelerating step also may not slow the mass by more than
            // a share of v0: the curve changes over speeds of that order,
            // and a stage carried further reads the decay far from where
            // the step began, past w = 0 where `e^(-w/v0)` is unbounded (a
            // stop within one period from ten v0, at v0 = 1e-4, left the
            // state infinite).
            let slowing = -k1 * left * c.inv_v0;
            // Equal steps over what is left rather than one short last step;
            // mostly one is enough, and that needs no division to say so.
            let hs = if lip * left <= MAX_HL && slowing <= MAX_SLOWING {
                left
            } else {
                left / (left * lip / MAX_HL).max(slowing / MAX_SLOWING).ceil()
            };
            let series = Series::new(c, decay, k1, self.inv_m);
            let by_series = series.holds_over(hs);
            let (w1, dx) = if by_series {
                (series.w_after(w, hs), series.dx_after(w, self.alpha, hs))
            } else {
                self.rk4_decayed(c, up, w, decay, k1, hs)
            };
            if can_stop && w1 <= 0.0 {
                // Newton on the step's length, by the step's own method (the
                // series' zero is a polynomial's).
                let (tau, dx) = if by_series {
                    let tau = crossing(hs, w, w1, |tau| {
                        (series.w_after(w, tau), series.rate_after(tau))
                    });
                    (tau, series.dx_after(w, self.alpha, tau))
                } else {
                    let tau = crossing(hs, w, w1, |tau| {
                        let (wt, _) = self.rk4(c, up, w, tau);
                        (wt, self.rhs(c, up, wt))
                    });
                    (tau, self.rk4(c, up, w, tau).1)
                };
                return (0.0, x + dx, used + tau, true);
            }
            w = if can_stop { w1 } else { w1.max(0.0) };
            x += dx;
            used = if hs >= left { rem } else { used + hs };
        }
        (w, x, rem, false)
    }
}

/// Where within a step of length `h` a decreasing speed, `w0 > 0` at its
/// start and `w1 <= 0` at its end, reaches zero: Newton on the step's
/// length, `at(tau)` giving the speed after `tau` and its rate there.
#[inline]
fn crossing(h: f64, w0: f64, w1: f64, at: impl Fn(f64) -> (f64, f64)) -> f64 {
    let mut tau = h * w0 / (w0 - w1);
    for _ in 0..8 {
        let (w, g) = at(tau);
        if g >= 0.0 {
            break;
        }
        let next = (tau - w / g).clamp(0.0, h);
        if (next - tau).abs() <= 1e-15 * h.max(1e-300) + 1e-18 {
            tau = next;
            break;
        }
        tau = next;
    }
    tau
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Without viscosity the exponential slip has a closed form: with
    /// `y = e^(w/v0)`, `m dw/dt = B - dF e^(-w/v0)` (`B = u - (f0 - dF)`)
    /// is `v0 m dy/dt = B y - dF`, linear in `y`.
    #[test]
    fn a_stiff_exponential_slip_follows_its_closed_form() {
        let (f0, df, v0, m, u) = (1.6, 0.8, 1e-3, 0.8, 1.7);
        let model =
            FrictionModel::exponential(f0, -f0, df, -df, v0, -v0, 0.0, 0.0, 0.0).expect("valid");
        let period = 0.005;
        let plant = Plant::new(&model, m, period);
        let b = u - (f0 - df);
        let lambda = b / (v0 * m);
        let w_exact = |t: f64| v0 * (df / b + (1.0 - df / b) * (lambda * t).exp()).ln();
        // Its position by Simpson's rule on the exact speed.
        let x_exact = |t: f64| {
            let n = 20_000;
            let h = t / n as f64;
            let sum: f64 = (0..=n)
                .map(|i| {
                    let c = if i == 0 || i == n {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    c * w_exact(i as f64 * h)
                })
                .sum();
            sum * h / 3.0
        };
        let mut s = PlantState {
            x_m: 0.0,
            v_mps: 0.0,
            mode: Mode::Slip(Direction::Positive),
        };
        for k in 1..=4 {
            plant.advance(&mut s, u, period, &mut |_| {});
            let t = k as f64 * period;
            // The drop is crossed in the first two periods, where the
            // curve's Lipschitz constant is near dF/(v0 m) = 1000/s: some 70
            // RK4 steps of h L <= 0.15, each off by about (h L)^5 / 120 =
            // 6e-7 of the speed. After it the steps lengthen to the period
            // and the error stops growing. It must stay far below what the
            // rig can see: a thousandth of v0 in speed, a ten-thousandth of
            // a 0.25 mm position quantum.
            let (w, x) = (w_exact(t), x_exact(t));
            assert!(
                (s.v_mps - w).abs() <= 1e-3 * v0,
                "t {t}: v {} against {w}",
                s.v_mps
            );
            assert!(
                (s.x_m - x).abs() <= 2.5e-8,
                "t {t}: x {} against {x}",
                s.x_m
            );
        }
    }

    /// Within its Taylor range `exp_small` is libm's `exp` to the bound its
    /// doc gives, the first term left out (`z^8 / 8!`, 1.5e-12 at `z = 1/8`),
    /// and beyond it libm's own.
    #[test]
    fn the_short_exponential_is_the_exponential() {
        for k in -1000..=1000 {
            let z = k as f64 * 0.125e-3;
            let (got, want) = (exp_small(z), z.exp());
            assert!(
                (got - want).abs() <= 2e-12 * want,
                "z {z}: {got} against {want}"
            );
        }
        for z in [0.125 + 1e-12, -0.2, 3.0, -40.0] {
            assert_eq!(exp_small(z), z.exp());
        }
    }

    /// With viscosity the slip has no closed form, so it is held against
    /// RK4 on a grid of 0.2 µs (some 10⁻⁴ of `1/L` at the stiffest curve
    /// here, and of `v0 / w'` in the fastest transit): a breakaway escaping
    /// the edge of sticking, transits of the drop accelerating and
    /// decelerating into a stick, and slips on the flat, with viscosity
    /// from light to heavier than any validation rig's. The bounds are what
    /// the rig can see, with val_01's quanta: the position within a
    /// thousandth of its 0.245 mm quantum, the slipping force that the
    /// velocity implies within half of its 3.7 mN force quantum, and the
    /// instant of a stick within a five-thousandth of the period. The
    /// narrowest drop the fit allows (`v0 = 1e-4`) stops within a period
    /// from speeds of many `v0`: a stage of a step sized to the curve's
    /// slope alone read the drop past `w = 0`, where it is unbounded, and
    /// the state went infinite.
    #[test]
    fn a_viscous_exponential_slip_follows_a_fine_reference() {
        let (f0, df, m, period) = (1.6, 0.8, 0.8, 0.005);
        for &v0 in &[1e-4, 1e-3, 1e-2] {
            for &b in &[0.5, 5.0, 20.0] {
                for &(u, w_start) in &[
                    (1.6005, 0.0),
                    (1.9, 3.0 * v0),
                    (0.5, 10.0 * v0),
                    (0.5, 3.0 * v0),
                    (1.3, 0.3 * v0),
                    (1.0, 40.0 * v0),
                ] {
                    let model = FrictionModel::exponential(f0, -f0, df, -df, v0, -v0, b, b, 0.0)
                        .expect("valid");
                    let plant = Plant::new(&model, m, period);
                    let force = |w: f64| (f0 - df) + df * (-w / v0).exp() + b * w;
                    let (mut w, mut x, mut t, mut stuck_at) = (w_start, 0.0, 0.0, None);
                    let h: f64 = 2e-7;
                    let mut s = PlantState {
                        x_m: 0.0,
                        v_mps: w_start,
                        mode: Mode::Slip(Direction::Positive),
                    };
                    let mut entered = None;
                    for k in 1..=4 {
                        let t_end = k as f64 * period;
                        while stuck_at.is_none() && t < t_end - 1e-12 {
                            let hh = h.min(t_end - t);
                            let g = |w: f64| (u - force(w)) / m;
                            let k1 = g(w);
                            let k2 = g(w + 0.5 * hh * k1);
                            let k3 = g(w + 0.5 * hh * k2);
                            let k4 = g(w + hh * k3);
                            let w1 = w + hh / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
                            let dx = hh / 6.0
                                * (w + 2.0 * (w + 0.5 * hh * k1)
                                    + 2.0 * (w + 0.5 * hh * k2)
                                    + (w + hh * k3));
                            if w1 <= 0.0 {
                                let f = w / (w - w1);
                                x += f * dx;
                                t += f * hh;
                                stuck_at = Some(t);
                                w = 0.0;
                            } else {
                                w = w1;
                                x += dx;
                                t += hh;
                            }
                        }
                        let before = k as f64 * period - period;
                        plant.advance(&mut s, u, period, &mut |e| {
                            if let Transition::EnterBand { dt_s, .. } = e {
                                entered = Some(before + dt_s);
                            }
                        });
                        let case = format!("v0 {v0} b {b} u {u} w0 {w_start} t {t_end}");
                        let df_n = (force(s.v_mps) - force(w)).abs();
                        assert!(
                            df_n <= 0.5 * 3.7e-3,
                            "{case}: v {} against {w}: force off by {df_n} N",
                            s.v_mps
                        );
                        assert!(
                            (s.x_m - x).abs() <= 1e-3 * 2.45e-4,
                            "{case}: x {} against {x}",
                            s.x_m
                        );
                        match (entered, stuck_at) {
                            (Some(a), Some(r)) => {
                                assert!((a - r).abs() <= 1e-6, "{case}: stuck at {a} against {r}")
                            }
                            (None, None) => {}
                            other => panic!("{case}: sticking {other:?}"),
                        }
                        if entered.is_some() {
                            break;
                        }
                    }
                }
            }
        }
    }
}
