//! Levenberg-Marquardt descent on the residuals, with a geodesic
//! correction for the narrow, curved valleys of the slipping curve's
//! parameters.
//!
//! The slipping level, the drop, its velocity and the viscous slope trade
//! along valleys that bend: a Gauss-Newton step long enough to follow one
//! leaves it at the far side of the bend and is refused, and the damping
//! then shortens every step to a few hundredths in `z`. Plain
//! Levenberg-Marquardt crawls such a valley at a per cent of the cost an
//! iteration (on val_01's positive exponential curve, four starts of five
//! ended 15 iterations 600-22 000 above the bottom the fifth reached).
//! Where a step is refused, the residuals at the refused point already tell
//! how the valley bends along it: `r(z + v) - r(z) - J v` is half the
//! residuals' second derivative along `v`. The step bent by it (the
//! geodesic acceleration of Transtrum and Sethna, "Improvements to the
//! Levenberg-Marquardt algorithm for nonlinear least-squares
//! minimization", 2012) is tried before the damping rises, at the cost of
//! one evaluation; all five starts then reach the bottom.
//!
//! A [`Descent`] runs in stages ([`Descent::run`]) so that a search can
//! race its starts: a few iterations each, then on from the best.

use nalgebra::{DMatrix, DVector};

use super::batch::Residuals;
use super::objective::sum_sq;
use super::params::Z_SATURATED;
use super::uncertainty::{forward_jacobian, jacobian};

/// The largest share of the step that the bend may make: the
/// acceleration's norm against the velocity's, `‖a‖ / ‖v‖ ≤ α / 2`.
/// Past it the second-order model of the valley is not to be trusted
/// (Transtrum and Sethna's `α = 0.75`).
const MAX_BEND: f64 = 1.5;

/// One Levenberg-Marquardt descent: where it stands, what it has spent.
#[derive(Debug, Clone)]
pub(crate) struct Descent {
    pub z: Vec<f64>,
    r: Vec<f64>,
    /// The cost at `z` (the sum of squares of `r`).
    pub cost: f64,
    lambda: f64,
    /// Evaluations of the residuals so far.
    pub evaluations: u64,
    /// Whether it has stopped: an iteration that gained too little, a
    /// Jacobian that could not be taken, or no point to start from.
    pub done: bool,
    /// How its Jacobians are taken.
    pub differences: Differences,
}

/// How a [`Descent`] takes its Jacobians.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Differences {
    /// One evaluation a parameter, from the residuals at hand: what
    /// Levenberg-Marquardt needs to find its way down a valley (MINPACK's
    /// `lmdif` takes no other), at half the cost.
    Forward,
    /// Two a parameter, to second order: where the bottom is to be found
    /// to the last few tenths of chi-square.
    Central,
}

impl Descent {
    /// A descent from `z0`, its residuals evaluated once.
    pub(crate) fn start(res: &Residuals, z0: &[f64]) -> Descent {
        let r = res.at(z0);
        Descent {
            z: z0.to_vec(),
            cost: r.as_deref().map_or(f64::INFINITY, sum_sq),
            done: r.is_none(),
            r: r.unwrap_or_default(),
            lambda: 1e-3,
            evaluations: 1,
            differences: Differences::Central,
        }
    }

    /// Up to `iterations` more iterations, fewer where it stops first.
    pub(crate) fn run(&mut self, res: &Residuals, iterations: usize) {
        for _ in 0..iterations {
            if self.done {
                return;
            }
            self.iterate(res);
        }
    }

    /// One iteration: a Jacobian, then steps of rising damping until one
    /// lowers the cost.
    fn iterate(&mut self, res: &Residuals) {
        let k = self.z.len();
        let (j, spent) = match self.differences {
            Differences::Forward => (forward_jacobian(res, &self.z, &self.r), k),
            Differences::Central => (jacobian(res, &self.z, self.r.len()), 2 * k),
        };
        let Some(j) = j else {
            self.done = true;
            return;
        };
        self.evaluations += spent as u64;
        self.step_with(res, &j);
    }

    /// Up to `iterations` iterations on the Jacobian `j`, taken once
    /// elsewhere (a chord method): where the residuals' slopes hardly
    /// change over the way to go, as when a static level moves by a
    /// quantum and the curve follows, what each iteration costs is its
    /// steps alone.
    pub(crate) fn run_on(&mut self, res: &Residuals, j: &DMatrix<f64>, iterations: usize) {
        for _ in 0..iterations {
            if self.done || j.nrows() != self.r.len() {
                return;
            }
            self.step_with(res, j);
        }
    }

    /// Steps on `j` of rising damping until one lowers the cost.
    fn step_with(&mut self, res: &Residuals, j: &DMatrix<f64>) {
        let k = self.z.len();
        let jt = j.transpose();
        let jtj = &jt * j;
        let g = &jt * DVector::from_column_slice(&self.r);
        for _ in 0..6 {
            let mut a = jtj.clone();
            for i in 0..k {
                a[(i, i)] += self.lambda * jtj[(i, i)].max(1e-12);
            }
            let lu = a.lu();
            let Some(step) = lu.solve(&(-&g)) else {
                self.lambda *= 10.0;
                continue;
            };
            let zn: Vec<f64> = self
                .z
                .iter()
                .zip(step.iter())
                .map(|(a, b)| (a + b.clamp(-2.0, 2.0)).clamp(-Z_SATURATED, Z_SATURATED))
                .collect();
            self.evaluations += 1;
            let Some(rn) = res.at(&zn) else {
                self.lambda *= 10.0;
                continue;
            };
            let cn = sum_sq(&rn);
            if cn < self.cost {
                self.move_to(zn, rn, cn);
                return;
            }
            if let Some(zc) = self.bent(j, &jt, &lu, &zn, &rn) {
                self.evaluations += 1;
                if let Some(rc) = res.at(&zc) {
                    let cc = sum_sq(&rc);
                    if cc < self.cost {
                        self.move_to(zc, rc, cc);
                        return;
                    }
                }
            }
            self.lambda *= 10.0;
        }
        self.done = true;
    }

    /// Moves to `zn` (residuals `rn`, cost `cn`, lower than the cost here);
    /// stops the descent where the gain was too small to go on for.
    fn move_to(&mut self, zn: Vec<f64>, rn: Vec<f64>, cn: f64) {
        let gain = self.cost - cn;
        (self.z, self.r, self.cost) = (zn, rn, cn);
        self.lambda = (self.lambda * 0.3).max(1e-7);
        self.done = gain <= 1e-4 * self.cost.max(1.0);
    }

    /// The refused step `zn - z` bent by the valley's curvature along it,
    /// measured at the refused point; `None` where the bend is too large a
    /// share of the step to trust.
    fn bent(
        &self,
        j: &DMatrix<f64>,
        jt: &DMatrix<f64>,
        lu: &nalgebra::LU<f64, nalgebra::Dyn, nalgebra::Dyn>,
        zn: &[f64],
        rn: &[f64],
    ) -> Option<Vec<f64>> {
        let v = DVector::from_iterator(self.z.len(), zn.iter().zip(&self.z).map(|(a, b)| a - b));
        let jv = j * &v;
        // r(z + v) = r + J v + r_vv / 2 to second order.
        let rvv = DVector::from_iterator(
            rn.len(),
            (0..rn.len()).map(|i| 2.0 * (rn[i] - self.r[i] - jv[i])),
        );
        let acc = lu.solve(&(-(jt * rvv)))?;
        if !(acc.norm() <= MAX_BEND * v.norm()) {
            return None;
        }
        Some(
            self.z
                .iter()
                .zip(v.iter().zip(acc.iter()))
                .map(|(z, (v, a))| (z + v + 0.5 * a).clamp(-Z_SATURATED, Z_SATURATED))
                .collect(),
        )
    }
}

/// Levenberg-Marquardt steps from `z0` on the residuals: the search's
/// simplex stops where its costs agree to a tolerance; this finds the
/// bottom of the valley it was in. Returns the point, its cost, and the
/// evaluations spent.
pub(crate) fn polish(res: &Residuals, z0: &[f64], iterations: usize) -> (Vec<f64>, f64, u64) {
    let mut d = Descent::start(res, z0);
    d.run(res, iterations);
    (d.z, d.cost, d.evaluations)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polish_solves_a_linear_least_squares_problem() {
        // r = A z - y, minimum at z = (1, -2).
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, z[1] + 2.0, z[0] + z[1] + 1.0]);
        let (z, c, _) = polish(&Residuals::free(&res), &[0.0, 0.0], 20);
        assert!(
            (z[0] - 1.0).abs() < 1e-4 && (z[1] + 2.0).abs() < 1e-4,
            "{z:?}"
        );
        assert!(c < 1e-8);
    }

    /// Rosenbrock's valley as residuals, `(1 - z0, 100 (z1 - z0²))`
    /// (ten times narrower than his): narrow and bent, the shape that makes
    /// plain Levenberg-Marquardt crawl.
    fn banana_at(z: &[f64]) -> Option<Vec<f64>> {
        Some(vec![1.0 - z[0], 100.0 * (z[1] - z[0] * z[0])])
    }

    fn banana() -> Residuals<'static> {
        Residuals::free(&banana_at)
    }

    #[test]
    fn the_bent_step_follows_a_curved_valley_faster() {
        let from = [-1.2, 1.0];
        let mut bent = Descent::start(&banana(), &from);
        bent.run(&banana(), 30);
        assert!(bent.cost < 1e-6, "{bent:?}");
        // The same descent without the bend, for comparison: the damping
        // alone gets nowhere as close in as many iterations.
        let mut plain = Descent::start(&banana(), &from);
        for _ in 0..30 {
            if plain.done {
                break;
            }
            plain.iterate_plain(&banana());
        }
        assert!(plain.cost > 0.1, "{plain:?} vs {bent:?}");
    }

    #[test]
    fn a_descent_run_in_stages_is_the_descent_run_at_once() {
        let from = [-1.2, 1.0];
        let mut staged = Descent::start(&banana(), &from);
        staged.run(&banana(), 3);
        staged.run(&banana(), 5);
        let mut once = Descent::start(&banana(), &from);
        once.run(&banana(), 8);
        assert_eq!(staged.z, once.z);
        assert_eq!(staged.evaluations, once.evaluations);
    }

    #[test]
    fn a_forward_descent_spends_one_evaluation_a_parameter_on_its_jacobian() {
        // Linear residuals: forward differences are exact, and one
        // Gauss-Newton step (the damping all but nil) lands on the
        // minimum at z = (1, -2).
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, z[1] + 2.0, z[0] + z[1] + 1.0]);
        let res = Residuals::free(&res);
        let mut forward = Descent::start(&res, &[0.0, 0.0]);
        forward.differences = Differences::Forward;
        forward.run(&res, 1);
        let mut central = Descent::start(&res, &[0.0, 0.0]);
        central.run(&res, 1);
        // The start, the Jacobian, the step.
        assert_eq!(forward.evaluations, 1 + 2 + 1);
        assert_eq!(central.evaluations, 1 + 4 + 1);
        for d in [&forward, &central] {
            assert!(
                (d.z[0] - 1.0).abs() < 1e-2 && (d.z[1] + 2.0).abs() < 1e-2,
                "{d:?}"
            );
        }
    }

    #[test]
    fn a_chord_descent_steps_on_a_jacobian_taken_elsewhere() {
        // Linear residuals, the Jacobian taken at another point: exact, so
        // one step lands on the minimum at z = (1, -2), and the descent
        // spends its start and its step, no Jacobian.
        let res = |z: &[f64]| Some(vec![z[0] - 1.0, z[1] + 2.0, z[0] + z[1] + 1.0]);
        let res = Residuals::free(&res);
        let j = jacobian(&res, &[5.0, 5.0], 3).unwrap();
        let mut d = Descent::start(&res, &[0.0, 0.0]);
        d.run_on(&res, &j, 1);
        assert_eq!(d.evaluations, 1 + 1);
        assert!(
            (d.z[0] - 1.0).abs() < 1e-2 && (d.z[1] + 2.0).abs() < 1e-2,
            "{d:?}"
        );
        // A Jacobian of other residuals is no use: nothing is spent.
        let other = DMatrix::zeros(2, 2);
        let mut e = Descent::start(&res, &[0.0, 0.0]);
        e.run_on(&res, &other, 3);
        assert_eq!((e.evaluations, e.z.clone()), (1, vec![0.0, 0.0]));
    }

    #[test]
    fn no_start_point_is_a_finished_descent() {
        let none = |_: &[f64]| None;
        let d = Descent::start(&Residuals::free(&none), &[0.0]);
        assert!(d.done && d.cost.is_infinite());
    }

    impl Descent {
        /// An iteration without the bent step.
        pub(super) fn iterate_plain(&mut self, res: &Residuals) {
            let Some(j) = jacobian(res, &self.z, self.r.len()) else {
                self.done = true;
                return;
            };
            let jt = j.transpose();
            let jtj = &jt * &j;
            let g = &jt * DVector::from_column_slice(&self.r);
            for _ in 0..6 {
                let mut a = jtj.clone();
                for i in 0..self.z.len() {
                    a[(i, i)] += self.lambda * jtj[(i, i)].max(1e-12);
                }
                let step = a.lu().solve(&(-&g)).expect("regular");
                let zn: Vec<f64> = self.z.iter().zip(step.iter()).map(|(a, b)| a + b).collect();
                let rn = res.at(&zn).expect("defined everywhere");
                let cn = sum_sq(&rn);
                if cn < self.cost {
                    self.move_to(zn, rn, cn);
                    return;
                }
                self.lambda *= 10.0;
            }
            self.done = true;
        }
    }
}
