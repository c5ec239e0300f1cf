//! The exponential slip's Taylor series: the cheap step of
//! [`Plant`](super::Plant)'s integrator where it holds.

use super::Curve;

/// The exponential slip's Taylor series in time about one instant, from
/// `w' = g(w)`: the slip is autonomous, so its derivatives are `g`'s
/// derivatives in `w` (`g_k = d^k g / dw^k`, each a multiple of the one
/// decay `e^(-w/v0)` but for the viscous part of `g_1`) chained by the
/// flow. Where the first term left out is negligible the series is a step
/// as accurate as RK4's at a fraction of its cost: no exponential past the
/// step's first, and no chain of dependent stages.
#[derive(Debug, Clone, Copy)]
pub(super) struct Series {
    /// The first four time derivatives of `w`.
    d: [f64; 4],
    /// The magnitude of the fifth: the first term left out.
    d5: f64,
}

/// A step takes the series where its first left-out term moves `w` by at
/// most this fraction of the step's own change. Summed over a slip, that is
/// at most this fraction of its speed, and of its travel in position: some
/// 20 nm of a 2 mm slip, a ten-thousandth of a 0.245 mm quantum, where the
/// truth's χ² on every validation trace moves by under 10⁻⁴. (RK4's error
/// at its longest step, `h L = 0.15`, is about `(h L)^5 / 120 = 6e-7` of the
/// step's change; 1e-6 here takes the series on 77 % of val_01's steps,
/// this on 93 %.)
pub(super) const SERIES_TOL: f64 = 1e-5;

impl Series {
    /// At a speed whose decay is `decay` and slope `g` (m/s²).
    #[inline]
    pub(super) fn new(c: &Curve, decay: f64, g: f64, inv_m: f64) -> Self {
        let inv_v0 = c.inv_v0;
        let e1 = c.df * decay * inv_v0 * inv_m;
        let g1 = e1 - c.c;
        let g2 = -e1 * inv_v0;
        let g3 = -g2 * inv_v0;
        let g4 = -g3 * inv_v0;
        let gg = g * g;
        let d2 = g1 * g;
        let d3 = g * (g2 * g + g1 * g1);
        let d4 = g * (g3 * gg + 4.0 * g2 * g1 * g + g1 * g1 * g1);
        let d5 = g
            * (g4 * gg * g
                + 7.0 * g3 * g1 * gg
                + 4.0 * g2 * g2 * gg
                + 11.0 * g2 * g1 * g1 * g
                + g1 * g1 * g1 * g1);
        Series {
            d: [g, d2, d3, d4],
            d5: d5.abs(),
        }
    }

    /// Whether the series is a step of `h` within [`SERIES_TOL`].
    #[inline]
    pub(super) fn holds_over(&self, h: f64) -> bool {
        let h2 = h * h;
        self.d5 * h2 * h2 * h * (1.0 / 120.0) <= SERIES_TOL * (self.d[0] * h).abs()
    }

    /// The speed `t` after the series' instant, from `w` there.
    #[inline]
    pub(super) fn w_after(&self, w: f64, t: f64) -> f64 {
        let [d1, d2, d3, d4] = self.d;
        w + t * (d1 + t * (0.5 * d2 + t * ((1.0 / 6.0) * d3 + t * (1.0 / 24.0) * d4)))
    }

    /// The speed's rate `t` after the series' instant.
    #[inline]
    pub(super) fn rate_after(&self, t: f64) -> f64 {
        let [d1, d2, d3, d4] = self.d;
        d1 + t * (d2 + t * (0.5 * d3 + t * (1.0 / 6.0) * d4))
    }

    /// The position's change over `t` (`x' = w + alpha`), to the same order.
    #[inline]
    pub(super) fn dx_after(&self, w: f64, alpha: f64, t: f64) -> f64 {
        let [d1, d2, d3, d4] = self.d;
        t * (w
            + alpha
            + t * (0.5 * d1
                + t * ((1.0 / 6.0) * d2 + t * ((1.0 / 24.0) * d3 + t * (1.0 / 120.0) * d4))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::friction::FrictionModel;
    use crate::plant::Plant;

    /// The series' first left-out term is its error: wherever it says a
    /// step holds, the step agrees with a fine RK4 reference to within
    /// twice that term (and the reference's rounding), in speed and, over
    /// the step, in position.
    #[test]
    fn a_series_step_is_as_good_as_its_estimate_says() {
        let (f0, df, m) = (1.6, 0.8, 0.8);
        let mut held = 0;
        for &v0 in &[1e-3, 1e-2, 0.1] {
            for &b in &[0.0, 0.5, 5.0] {
                let model = FrictionModel::exponential(f0, -f0, df, -df, v0, -v0, b, b, 0.0)
                    .expect("valid");
                let plant = Plant::new(&model, m, 0.005);
                let c = &plant.plus;
                for &(u, w) in &[
                    (1.7, 0.5 * v0),
                    (1.2, 2.0 * v0),
                    (0.9, 5.0 * v0),
                    (1.0, 20.0 * v0),
                ] {
                    let decay = (-w / v0).exp();
                    let g = (u - c.force_decayed(w, decay)) / m;
                    let series = Series::new(c, decay, g, plant.inv_m);
                    for &h in &[1e-4, 1e-3, 5e-3] {
                        if !series.holds_over(h) {
                            continue;
                        }
                        held += 1;
                        let n = 20_000;
                        let (mut wr, mut xr) = (w, 0.0);
                        for _ in 0..n {
                            let (w1, dx) = plant.rk4(c, u, wr, h / n as f64);
                            (wr, xr) = (w1, xr + dx);
                        }
                        // The reference's own rounding: an ulp of w a step.
                        let rounding = n as f64 * f64::EPSILON * w;
                        let bound = 2.0 * series.d5 * h.powi(5) / 120.0 + rounding;
                        let case = format!("v0 {v0} b {b} u {u} w {w} h {h}");
                        let ws = series.w_after(w, h);
                        assert!((ws - wr).abs() <= bound, "{case}: w {ws} against {wr}");
                        let xs = series.dx_after(w, 0.0, h);
                        assert!(
                            (xs - xr).abs() <= bound * h + 1e-18,
                            "{case}: x {xs} against {xr}"
                        );
                    }
                }
            }
        }
        assert!(held >= 20, "only {held} steps held");
    }
}
