//! The search's parameters: which ones a family has, their bounds, and the
//! transforms that hold the bounds (logistic, on a log scale where the
//! parameter spans decades), so that Nelder-Mead works unconstrained in `z`.

use crate::error::Result;
use crate::friction::{Direction, Family, FrictionModel, SlipCurve};

/// What a parameter is, in the search's own units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Kind {
    /// A static level (N, signed).
    Fs(Direction),
    /// Slipping level at breakaway as a fraction of the static level.
    F0Frac(Direction),
    /// Drop as a fraction of the slipping level at breakaway.
    DropFrac(Direction),
    /// Velocity scale of the drop (m/s, magnitude).
    V0(Direction),
    /// Viscous slope (N·s/m).
    B(Direction),
}

impl Kind {
    /// The direction of motion whose slips the parameter shapes.
    pub(crate) fn direction(self) -> Direction {
        match self {
            Kind::Fs(d) | Kind::F0Frac(d) | Kind::DropFrac(d) | Kind::V0(d) | Kind::B(d) => d,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Param {
    pub kind: Kind,
    /// Field path in the model, e.g. `slip_plus.b_nspm`.
    pub name: &'static str,
    pub lo: f64,
    pub hi: f64,
    pub log: bool,
}

/// `|z|` beyond which the logistic is within 0.03 % of a bound: a parameter
/// pushed there is at its bound, not estimated.
pub(crate) const Z_SATURATED: f64 = 8.0;

/// `|z|` at which [`Spec::nesting`] holds a parameter that the nested
/// family has on a bound: the logistic's value is within 0.1 % of the
/// bound there, and its slope not yet flat enough to trap a descent.
pub(crate) const NESTED_Z: f64 = 7.0;

impl Param {
    /// Unconstrained `z` → bounded value: bounds are held by the transform,
    /// never by clipping.
    pub(crate) fn value(&self, z: f64) -> f64 {
        let s = 1.0 / (1.0 + (-z).exp());
        if self.log {
            (self.lo.ln() + (self.hi.ln() - self.lo.ln()) * s).exp()
        } else {
            self.lo + (self.hi - self.lo) * s
        }
    }

    /// `z` of `value` (clamped just inside the bounds).
    pub(crate) fn z(&self, value: f64) -> f64 {
        let s = if self.log {
            (value.max(f64::MIN_POSITIVE).ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())
        } else {
            (value - self.lo) / (self.hi - self.lo)
        };
        let s = s.clamp(1e-6, 1.0 - 1e-6);
        (s / (1.0 - s)).ln()
    }

    /// `z` of `value` pulled 2 % of the range inside the bounds: a start on
    /// a bound sits where the transform is flat.
    pub(crate) fn z_inside(&self, value: f64) -> f64 {
        self.z(value).clamp(-3.9, 3.9)
    }
}

/// The parameters of one family, and the static levels they refer to when
/// the levels are not fitted.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Spec {
    pub family: Family,
    pub params: Vec<Param>,
    pub fs_plus: f64,
    pub fs_minus: f64,
    /// The standard uncertainty of the fixed levels (N, `[Fs+, Fs-]`).
    pub level_sd_n: [f64; 2],
    pub alpha: f64,
}

const fn name(kind: Kind) -> &'static str {
    use Direction::{Negative as N, Positive as P};
    match kind {
        Kind::Fs(P) => "fs_plus_n",
        Kind::Fs(N) => "fs_minus_n",
        Kind::F0Frac(P) => "slip_plus.f0_n",
        Kind::F0Frac(N) => "slip_minus.f0_n",
        Kind::DropFrac(P) => "slip_plus.df_n",
        Kind::DropFrac(N) => "slip_minus.df_n",
        Kind::V0(P) => "slip_plus.v0_mps",
        Kind::V0(N) => "slip_minus.v0_mps",
        Kind::B(P) => "slip_plus.b_nspm",
        Kind::B(N) => "slip_minus.b_nspm",
    }
}

impl Spec {
    /// `fitted_levels`: `Some((fs_plus, fs_minus))` readings to fit the
    /// static levels around (±15 %), `None` to hold `fs` fixed.
    pub(crate) fn new(
        family: Family,
        fs: (f64, f64),
        fit_levels: bool,
        b_max: f64,
        alpha: f64,
    ) -> Spec {
        let mut params = Vec::new();
        let p = |kind: Kind, lo: f64, hi: f64, log: bool| Param {
            kind,
            name: name(kind),
            lo,
            hi,
            log,
        };
        for d in [Direction::Positive, Direction::Negative] {
            if fit_levels {
                let l = if d == Direction::Positive { fs.0 } else { fs.1 };
                params.push(p(Kind::Fs(d), 0.85 * l, 1.15 * l, false));
            }
            if matches!(family, Family::Stiction | Family::General) {
                params.push(p(Kind::F0Frac(d), 0.05, 0.9995, false));
            }
            if matches!(family, Family::Exponential | Family::General) {
                params.push(p(Kind::DropFrac(d), 5e-4, 0.95, false));
                params.push(p(Kind::V0(d), 1e-4, 2.0, true));
            }
            params.push(p(Kind::B(d), 1e-3, b_max.max(1.0), true));
        }
        Spec {
            family,
            params,
            fs_plus: fs.0,
            fs_minus: fs.1,
            level_sd_n: [0.0; 2],
            alpha,
        }
    }

    /// The same, its fixed levels known to `sd_n` (N, `[Fs+, Fs-]`).
    pub(crate) fn with_level_uncertainty(self, sd_n: [f64; 2]) -> Spec {
        Spec {
            level_sd_n: sd_n,
            ..self
        }
    }

    /// The same, its fixed level towards `d` moved out by `by_n` (N).
    pub(crate) fn with_level_moved(&self, d: Direction, by_n: f64) -> Spec {
        let mut s = self.clone();
        match d {
            Direction::Positive => s.fs_plus += by_n,
            Direction::Negative => s.fs_minus -= by_n,
        }
        s
    }

    /// Whether the static levels are among the parameters.
    pub(crate) fn fits_levels(&self) -> bool {
        self.params.iter().any(|p| matches!(p.kind, Kind::Fs(_)))
    }

    pub(crate) fn len(&self) -> usize {
        self.params.len()
    }

    pub(crate) fn values(&self, z: &[f64]) -> Vec<f64> {
        self.params
            .iter()
            .zip(z)
            .map(|(p, &z)| p.value(z))
            .collect()
    }

    /// The model at unconstrained point `z`.
    pub(crate) fn model(&self, z: &[f64]) -> Result<FrictionModel> {
        self.model_from_values(&self.values(z))
    }

    /// The model from the parameters' own values (fractions resolved).
    pub(crate) fn model_from_values(&self, vals: &[f64]) -> Result<FrictionModel> {
        let (mut fsp, mut fsm) = (self.fs_plus, self.fs_minus);
        for (p, &v) in self.params.iter().zip(vals) {
            match p.kind {
                Kind::Fs(Direction::Positive) => fsp = v,
                Kind::Fs(Direction::Negative) => fsm = v,
                _ => {}
            }
        }
        // [f0 fraction, drop fraction, v0, b] per direction.
        let mut c = [[1.0, 0.0, 0.0, 0.0]; 2];
        let ix = |d: Direction| usize::from(d == Direction::Negative);
        for (p, &v) in self.params.iter().zip(vals) {
            match p.kind {
                Kind::F0Frac(d) => c[ix(d)][0] = v,
                Kind::DropFrac(d) => c[ix(d)][1] = v,
                Kind::V0(d) => c[ix(d)][2] = v,
                Kind::B(d) => c[ix(d)][3] = v,
                Kind::Fs(_) => {}
            }
        }
        let curve = |d: Direction, fs: f64| {
            let [f0f, dropf, v0, b] = c[ix(d)];
            let f0 = f0f * fs;
            SlipCurve::new(d, f0, dropf * f0, v0 * d.sign(), b)
        };
        FrictionModel::new(
            self.family,
            fsp,
            fsm,
            self.alpha,
            curve(Direction::Positive, fsp)?,
            curve(Direction::Negative, fsm)?,
        )
    }

    /// The parameters' own values of `model` (the inverse of
    /// [`Spec::model_from_values`] for a model of this family).
    pub(crate) fn values_of(&self, model: &FrictionModel) -> Vec<f64> {
        self.params
            .iter()
            .map(|p| {
                let d = p.kind.direction();
                let c = model.slip(d);
                match p.kind {
                    Kind::Fs(_) => model.static_level_n(d),
                    Kind::F0Frac(_) => c.f0_n / model.static_level_n(d),
                    Kind::DropFrac(_) => c.df_n / c.f0_n,
                    Kind::V0(_) => c.v0_mps.abs(),
                    Kind::B(_) => c.b_nspm,
                }
            })
            .collect()
    }

    /// The point of this family nearest `model`, a fit of a family this
    /// one nests (stiction or exponential in `general`): each parameter's
    /// `z` of its value in `model`, held within [`NESTED_Z`] of the
    /// transform's centre, where a value on a bound (the exponential's
    /// slipping level at breakaway, stiction's drop) would put it at
    /// infinity. The model there differs from `model` by a tenth of a per
    /// cent of the parameter's range.
    pub(crate) fn nesting(&self, model: &FrictionModel) -> Vec<f64> {
        self.params
            .iter()
            .zip(self.values_of(model))
            .map(|(p, v)| p.z(v).clamp(-NESTED_Z, NESTED_Z))
            .collect()
    }

    /// A parameter as the model reports it (N for levels and drops, signed
    /// m/s for velocity scales), from its own value in `model`'s context.
    pub(crate) fn reported(&self, p: &Param, v: f64, model: &FrictionModel) -> f64 {
        let d = p.kind.direction();
        match p.kind {
            Kind::Fs(_) | Kind::B(_) => v,
            Kind::F0Frac(_) => v * model.static_level_n(d),
            Kind::DropFrac(_) => v * model.slip(d).f0_n,
            Kind::V0(_) => v * d.sign(),
        }
    }

    /// The same parameter's own value from a reported one.
    pub(crate) fn internal(&self, p: &Param, reported: f64, model: &FrictionModel) -> f64 {
        let d = p.kind.direction();
        match p.kind {
            Kind::Fs(_) | Kind::B(_) => reported,
            Kind::F0Frac(_) => reported / model.static_level_n(d),
            Kind::DropFrac(_) => reported / model.slip(d).f0_n,
            Kind::V0(_) => reported * d.sign(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn transforms_round_trip_and_hold_the_bounds() {
        let p = Param {
            kind: Kind::V0(Direction::Positive),
            name: "v",
            lo: 1e-4,
            hi: 2.0,
            log: true,
        };
        for v in [2e-4, 0.01, 0.1, 1.5] {
            assert!((p.value(p.z(v)) / v - 1.0).abs() < 1e-9);
        }
        assert!(p.value(-50.0) >= 1e-4 && p.value(50.0) <= 2.0);
        let q = Param {
            log: false,
            lo: -2.0,
            hi: -1.0,
            ..p
        };
        assert!((q.value(q.z(-1.3)) + 1.3).abs() < 1e-12);
    }

    #[test]
    fn a_nested_fit_embeds_in_general_within_a_fifth_of_a_per_cent() {
        let spec = Spec::new(Family::General, (1.744, -1.439), true, 100.0, 0.0);
        let nested = [
            FrictionModel::exponential(1.744, -1.439, 0.35, -0.3, 0.02, -0.03, 4.0, 3.0, 0.0),
            FrictionModel::stiction(1.744, -1.439, 1.45, -1.2, 4.0, 3.0, 0.0),
        ];
        for model in nested.map(|m| m.unwrap()) {
            let z = spec.nesting(&model);
            assert!(z.iter().all(|z| z.abs() <= NESTED_Z), "{z:?}");
            let embedded = spec.model(&z).unwrap();
            assert_eq!(embedded.family(), Family::General);
            // The slipping force over the speeds a slip reaches, and the
            // static levels, within 0.2 % of the static level.
            for v in [1e-6, 1e-3, 0.01, 0.05, 0.2] {
                for v in [v, -v] {
                    let (a, b) = (model.slipping_force(v), embedded.slipping_force(v));
                    assert!(
                        (a - b).abs() <= 2e-3 * 1.744,
                        "{:?} at {v}: {a} vs {b}",
                        model.family()
                    );
                }
            }
            assert_eq!(embedded.fs_plus_n(), model.fs_plus_n());
            assert_eq!(embedded.fs_minus_n(), model.fs_minus_n());
        }
    }

    #[test]
    fn every_family_round_trips_through_its_values() {
        let truth =
            FrictionModel::general(1.6, -1.4, 1.2, -1.0, 0.3, -0.2, 0.05, -0.04, 2.0, 3.0, 0.0)
                .unwrap();
        let spec = Spec::new(Family::General, (1.6, -1.4), true, 100.0, 0.0);
        assert_eq!(spec.len(), 10);
        let back = spec.model_from_values(&spec.values_of(&truth)).unwrap();
        for name in [
            "fs_plus_n",
            "slip_plus.f0_n",
            "slip_minus.df_n",
            "slip_minus.v0_mps",
            "slip_plus.b_nspm",
        ] {
            let (a, b) = (
                truth.parameter(name).unwrap(),
                back.parameter(name).unwrap(),
            );
            assert!(
                (a - b).abs() < 1e-12 * a.abs().max(1.0),
                "{name}: {a} vs {b}"
            );
        }
        for (family, n) in [
            (Family::Coulomb, 2),
            (Family::Stiction, 4),
            (Family::Exponential, 6),
        ] {
            assert_eq!(Spec::new(family, (1.0, -1.0), false, 100.0, 0.0).len(), n);
        }
    }
}
