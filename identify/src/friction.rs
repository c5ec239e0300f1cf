//! The stick-slip friction model of §2.2-2.4: static levels, the artificial
//! zero `alpha`, and one slipping curve (eq. 4.9) per direction.
//!
//! Signs follow the dissertation: every level of the negative direction is
//! negative. The negative curve is evaluated at `w = v + alpha <= 0`, the
//! positive one at `w = v - alpha >= 0` (eq. 2.3 as shifted in Appendix A).

use crate::error::{finite, Error, Result};

/// Direction of slip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    Positive,
    Negative,
}

impl Direction {
    /// +1 for positive, -1 for negative.
    pub fn sign(self) -> f64 {
        match self {
            Direction::Positive => 1.0,
            Direction::Negative => -1.0,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Direction::Positive => "plus",
            Direction::Negative => "minus",
        }
    }
}

/// The three classes of slipping force of §2.4 (all with viscous damping),
/// and the general form of eq. 4.9 that combines the last two.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// eq. 2.12: `F_o = Fs`, no drop.
    Coulomb,
    /// eq. 2.13: a kinetic level `|Fk| < |Fs|`, a discontinuous drop.
    Stiction,
    /// eq. 2.14: `F_o = Fs`, a continuous drop `dF` over the velocity scale `v_o`.
    Exponential,
    /// eq. 4.9 with every parameter free: `|F_o| <= |Fs|` and a drop `dF`
    /// together (a jump at breakaway followed by a Stribeck-like fall).
    /// Class U whenever either drop is there (SPEC §2).
    General,
}

impl Family {
    pub const ALL: [Family; 4] = [
        Family::Coulomb,
        Family::Stiction,
        Family::Exponential,
        Family::General,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Family::Coulomb => "coulomb",
            Family::Stiction => "stiction",
            Family::Exponential => "exponential",
            Family::General => "general",
        }
    }

    /// Parses `coulomb`, `stiction`, `exponential` or `general`.
    pub fn parse(s: &str) -> Result<Family> {
        match s {
            "coulomb" => Ok(Family::Coulomb),
            "stiction" => Ok(Family::Stiction),
            "exponential" => Ok(Family::Exponential),
            "general" => Ok(Family::General),
            other => Err(Error::param(
                "family",
                "one of coulomb, stiction, exponential, general",
                other,
            )),
        }
    }

    /// Whether the family is in class U (eq. 4.10) as a family: stiction,
    /// exponential and general are, coulomb is not (SPEC §2). A single model
    /// is tested by its curves, [`FrictionModel::class_u`] (a general model
    /// without either drop is Coulomb's curve and is not in U).
    pub fn in_class_u(self) -> bool {
        !matches!(self, Family::Coulomb)
    }

    /// Whether every model of the family moves between events in closed
    /// form (piecewise-linear slipping force). A general model may have no
    /// drop, but need not: the plant decides per curve
    /// ([`SlipCurve::is_linear`]), never by the family.
    pub fn is_linear(self) -> bool {
        matches!(self, Family::Coulomb | Family::Stiction)
    }
}

/// Generic slipping function of one direction, eq. 4.9:
/// `Fd(w) = f0 - df * (1 - exp(-w / v0)) + b * w`.
///
/// Units: `f0_n`, `df_n` in N, `v0_mps` in m/s, `b_nspm` in N·s/m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipCurve {
    pub f0_n: f64,
    pub df_n: f64,
    pub v0_mps: f64,
    pub b_nspm: f64,
}

impl SlipCurve {
    /// Validates the signs of eq. 4.9 for `direction`:
    /// positive `f0 > 0, df >= 0, v0 >= 0, b >= 0`; negative `f0 < 0, df <= 0,
    /// v0 <= 0, b >= 0`; and `v0 != 0` whenever `df != 0`.
    pub fn new(
        direction: Direction,
        f0_n: f64,
        df_n: f64,
        v0_mps: f64,
        b_nspm: f64,
    ) -> Result<Self> {
        let (f0f, dff, v0f, bf) = match direction {
            Direction::Positive => (
                "slip_plus.f0_n",
                "slip_plus.df_n",
                "slip_plus.v0_mps",
                "slip_plus.b_nspm",
            ),
            Direction::Negative => (
                "slip_minus.f0_n",
                "slip_minus.df_n",
                "slip_minus.v0_mps",
                "slip_minus.b_nspm",
            ),
        };
        finite(f0f, f0_n)?;
        finite(dff, df_n)?;
        finite(v0f, v0_mps)?;
        finite(bf, b_nspm)?;
        let s = direction.sign();
        if !(f0_n * s > 0.0) {
            return Err(Error::param(f0f, if s > 0.0 { "> 0" } else { "< 0" }, f0_n));
        }
        if df_n * s < 0.0 {
            return Err(Error::param(
                dff,
                if s > 0.0 { ">= 0" } else { "<= 0" },
                df_n,
            ));
        }
        if v0_mps * s < 0.0 {
            return Err(Error::param(
                v0f,
                if s > 0.0 { "> 0" } else { "< 0" },
                v0_mps,
            ));
        }
        if b_nspm < 0.0 {
            return Err(Error::param(bf, ">= 0", b_nspm));
        }
        if df_n != 0.0 && v0_mps == 0.0 {
            return Err(Error::param(
                v0f,
                "non-zero when the drop df_n is non-zero",
                v0_mps,
            ));
        }
        if df_n.abs() > f0_n.abs() {
            return Err(Error::param(
                dff,
                "a drop no larger than |f0_n| (the kinetic level f0_n - df_n keeps the sign of the direction)",
                df_n,
            ));
        }
        Ok(SlipCurve {
            f0_n,
            df_n,
            v0_mps,
            b_nspm,
        })
    }

    /// Slipping force at shifted velocity `w` (m/s): `w >= 0` for the positive
    /// curve, `w <= 0` for the negative one.
    #[inline]
    pub fn force(&self, w: f64) -> f64 {
        if self.df_n == 0.0 {
            self.f0_n + self.b_nspm * w
        } else {
            // -expm1(-w/v0) = 1 - exp(-w/v0), accurate for small w.
            self.f0_n + self.df_n * (-w / self.v0_mps).exp_m1() + self.b_nspm * w
        }
    }

    /// d Fd / d w.
    #[inline]
    pub fn slope(&self, w: f64) -> f64 {
        if self.df_n == 0.0 {
            self.b_nspm
        } else {
            self.b_nspm - self.df_n / self.v0_mps * (-w / self.v0_mps).exp()
        }
    }

    /// The kinetic level `f0 - df`, reached at high speed before viscous
    /// damping dominates.
    pub fn kinetic_level_n(&self) -> f64 {
        self.f0_n - self.df_n
    }

    /// Whether the curve has a drop that needs numerical integration.
    pub fn is_linear(&self) -> bool {
        self.df_n == 0.0
    }
}

/// The complete stick-slip friction model (eq. 2.1-2.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionModel {
    family: Family,
    fs_plus_n: f64,
    fs_minus_n: f64,
    alpha_mps: f64,
    slip_plus: SlipCurve,
    slip_minus: SlipCurve,
}

/// Relative tolerance used where a family pins `f0` to the static level.
const LEVEL_RTOL: f64 = 1e-9;

impl FrictionModel {
    /// Validates a complete model against its family:
    /// - `fs_plus_n > 0 > fs_minus_n`, `alpha_mps >= 0`;
    /// - `|f0| <= |Fs|` per direction (§2.2: the slipping force near zero
    ///   velocity does not exceed the static level);
    /// - coulomb: `f0 = Fs`, `df = 0`; stiction: `|f0| < |Fs|`, `df = 0`;
    ///   exponential: `f0 = Fs`, `df != 0`; general: `|f0| <= |Fs|` and any
    ///   drop the curve's own checks allow (`df` may be 0; eq. 4.9 free).
    pub fn new(
        family: Family,
        fs_plus_n: f64,
        fs_minus_n: f64,
        alpha_mps: f64,
        slip_plus: SlipCurve,
        slip_minus: SlipCurve,
    ) -> Result<Self> {
        check_static(fs_plus_n, fs_minus_n, alpha_mps)?;
        // Re-validate the curves' signs: they may have been built by hand.
        let slip_plus = SlipCurve::new(
            Direction::Positive,
            slip_plus.f0_n,
            slip_plus.df_n,
            slip_plus.v0_mps,
            slip_plus.b_nspm,
        )?;
        let slip_minus = SlipCurve::new(
            Direction::Negative,
            slip_minus.f0_n,
            slip_minus.df_n,
            slip_minus.v0_mps,
            slip_minus.b_nspm,
        )?;
        for (curve, fs, f0f, dff) in [
            (&slip_plus, fs_plus_n, "slip_plus.f0_n", "slip_plus.df_n"),
            (
                &slip_minus,
                fs_minus_n,
                "slip_minus.f0_n",
                "slip_minus.df_n",
            ),
        ] {
            let tol = LEVEL_RTOL * fs.abs();
            let at_fs = (curve.f0_n - fs).abs() <= tol;
            if curve.f0_n.abs() > fs.abs() + tol {
                return Err(Error::param(
                    f0f,
                    "a slipping level no larger in magnitude than the static level",
                    curve.f0_n,
                ));
            }
            match family {
                Family::Coulomb => {
                    if !at_fs {
                        return Err(Error::param(
                            f0f,
                            "equal to the static level (coulomb)",
                            curve.f0_n,
                        ));
                    }
                    if curve.df_n != 0.0 {
                        return Err(Error::param(dff, "0 (coulomb has no drop)", curve.df_n));
                    }
                }
                Family::Stiction => {
                    if at_fs {
                        return Err(Error::param(
                            f0f,
                            "a kinetic level strictly below the static level in magnitude (stiction)",
                            curve.f0_n,
                        ));
                    }
                    if curve.df_n != 0.0 {
                        return Err(Error::param(
                            dff,
                            "0 (stiction drops discontinuously: use f0_n)",
                            curve.df_n,
                        ));
                    }
                }
                Family::Exponential => {
                    if !at_fs {
                        return Err(Error::param(
                            f0f,
                            "equal to the static level (exponential)",
                            curve.f0_n,
                        ));
                    }
                }
                // Everything is free: |f0| <= |Fs| is checked above, the
                // signs and |df| <= |f0| by the curve.
                Family::General => {}
            }
        }
        // Pin f0 exactly to Fs where the family says so, so that rounding in
        // a JSON round trip cannot create a spurious drop.
        let mut slip_plus = slip_plus;
        let mut slip_minus = slip_minus;
        if matches!(family, Family::Coulomb | Family::Exponential) {
            slip_plus.f0_n = fs_plus_n;
            slip_minus.f0_n = fs_minus_n;
        }
        // A general level within the tolerance above Fs is Fs: `|f0| <= |Fs|`
        // holds exactly, so the curve never starts above the static level.
        if family == Family::General {
            if slip_plus.f0_n > fs_plus_n {
                slip_plus.f0_n = fs_plus_n;
            }
            if slip_minus.f0_n < fs_minus_n {
                slip_minus.f0_n = fs_minus_n;
            }
        }
        Ok(FrictionModel {
            family,
            fs_plus_n,
            fs_minus_n,
            alpha_mps,
            slip_plus,
            slip_minus,
        })
    }

    /// Coulomb + viscous (eq. 2.12).
    pub fn coulomb(
        fs_plus_n: f64,
        fs_minus_n: f64,
        b_plus: f64,
        b_minus: f64,
        alpha_mps: f64,
    ) -> Result<Self> {
        check_static(fs_plus_n, fs_minus_n, alpha_mps)?;
        Self::new(
            Family::Coulomb,
            fs_plus_n,
            fs_minus_n,
            alpha_mps,
            SlipCurve::new(Direction::Positive, fs_plus_n, 0.0, 0.0, b_plus)?,
            SlipCurve::new(Direction::Negative, fs_minus_n, 0.0, 0.0, b_minus)?,
        )
    }

    /// Stiction + viscous (eq. 2.13): kinetic levels `fk_plus`, `fk_minus`.
    pub fn stiction(
        fs_plus_n: f64,
        fs_minus_n: f64,
        fk_plus_n: f64,
        fk_minus_n: f64,
        b_plus: f64,
        b_minus: f64,
        alpha_mps: f64,
    ) -> Result<Self> {
        check_static(fs_plus_n, fs_minus_n, alpha_mps)?;
        Self::new(
            Family::Stiction,
            fs_plus_n,
            fs_minus_n,
            alpha_mps,
            SlipCurve::new(Direction::Positive, fk_plus_n, 0.0, 0.0, b_plus)?,
            SlipCurve::new(Direction::Negative, fk_minus_n, 0.0, 0.0, b_minus)?,
        )
    }

    /// General (eq. 4.9, every parameter free): slipping levels `f0` with
    /// `|f0| <= |Fs|`, drops `df`, velocity constants `v0` (all signed per
    /// direction) and viscous slopes `b`.
    #[allow(clippy::too_many_arguments)]
    pub fn general(
        fs_plus_n: f64,
        fs_minus_n: f64,
        f0_plus_n: f64,
        f0_minus_n: f64,
        df_plus_n: f64,
        df_minus_n: f64,
        v0_plus_mps: f64,
        v0_minus_mps: f64,
        b_plus: f64,
        b_minus: f64,
        alpha_mps: f64,
    ) -> Result<Self> {
        check_static(fs_plus_n, fs_minus_n, alpha_mps)?;
        Self::new(
            Family::General,
            fs_plus_n,
            fs_minus_n,
            alpha_mps,
            SlipCurve::new(
                Direction::Positive,
                f0_plus_n,
                df_plus_n,
                v0_plus_mps,
                b_plus,
            )?,
            SlipCurve::new(
                Direction::Negative,
                f0_minus_n,
                df_minus_n,
                v0_minus_mps,
                b_minus,
            )?,
        )
    }

    /// Exponential + viscous (eq. 2.14): drops `df` (signed per direction),
    /// velocity constants `v0` (signed per direction).
    #[allow(clippy::too_many_arguments)]
    pub fn exponential(
        fs_plus_n: f64,
        fs_minus_n: f64,
        df_plus_n: f64,
        df_minus_n: f64,
        v0_plus_mps: f64,
        v0_minus_mps: f64,
        b_plus: f64,
        b_minus: f64,
        alpha_mps: f64,
    ) -> Result<Self> {
        check_static(fs_plus_n, fs_minus_n, alpha_mps)?;
        Self::new(
            Family::Exponential,
            fs_plus_n,
            fs_minus_n,
            alpha_mps,
            SlipCurve::new(
                Direction::Positive,
                fs_plus_n,
                df_plus_n,
                v0_plus_mps,
                b_plus,
            )?,
            SlipCurve::new(
                Direction::Negative,
                fs_minus_n,
                df_minus_n,
                v0_minus_mps,
                b_minus,
            )?,
        )
    }

    pub fn family(&self) -> Family {
        self.family
    }
    pub fn fs_plus_n(&self) -> f64 {
        self.fs_plus_n
    }
    pub fn fs_minus_n(&self) -> f64 {
        self.fs_minus_n
    }
    pub fn alpha_mps(&self) -> f64 {
        self.alpha_mps
    }
    pub fn slip_plus(&self) -> &SlipCurve {
        &self.slip_plus
    }
    pub fn slip_minus(&self) -> &SlipCurve {
        &self.slip_minus
    }
    pub fn slip(&self, d: Direction) -> &SlipCurve {
        match d {
            Direction::Positive => &self.slip_plus,
            Direction::Negative => &self.slip_minus,
        }
    }
    pub fn static_level_n(&self, d: Direction) -> f64 {
        match d {
            Direction::Positive => self.fs_plus_n,
            Direction::Negative => self.fs_minus_n,
        }
    }

    /// A parameter by the name a fit reports it under: `fs_plus_n`,
    /// `fs_minus_n`, or `slip_plus.` / `slip_minus.` followed by `f0_n`,
    /// `df_n`, `v0_mps` or `b_nspm`.
    pub fn parameter(&self, name: &str) -> Option<f64> {
        match name {
            "fs_plus_n" => return Some(self.fs_plus_n),
            "fs_minus_n" => return Some(self.fs_minus_n),
            _ => {}
        }
        let (side, field) = name.split_once('.')?;
        let c = match side {
            "slip_plus" => &self.slip_plus,
            "slip_minus" => &self.slip_minus,
            _ => return None,
        };
        match field {
            "f0_n" => Some(c.f0_n),
            "df_n" => Some(c.df_n),
            "v0_mps" => Some(c.v0_mps),
            "b_nspm" => Some(c.b_nspm),
            _ => None,
        }
    }

    /// The RMS difference between this model's slipping force and
    /// `other`'s over the speeds from 0 to `v_max_mps` (in direction `d`'s
    /// sense, 201 points), in N: how far apart two fits are where a trace
    /// can tell them apart.
    pub fn slipping_rms_difference_n(
        &self,
        other: &FrictionModel,
        d: Direction,
        v_max_mps: f64,
    ) -> f64 {
        const N: usize = 200;
        let ms = (0..=N)
            .map(|i| {
                let v = d.sign() * (1e-6 + v_max_mps.abs() * i as f64 / N as f64);
                (self.slipping_force(v) - other.slipping_force(v)).powi(2)
            })
            .sum::<f64>()
            / (N + 1) as f64;
        ms.sqrt()
    }

    /// The same model with another artificial zero.
    pub fn with_alpha(&self, alpha_mps: f64) -> Result<Self> {
        Self::new(
            self.family,
            self.fs_plus_n,
            self.fs_minus_n,
            alpha_mps,
            self.slip_plus,
            self.slip_minus,
        )
    }

    /// Sticking force, eq. 2.2: the reaction force clamped to the static levels.
    #[inline]
    pub fn sticking_force(&self, reaction_n: f64) -> f64 {
        reaction_n.clamp(self.fs_minus_n, self.fs_plus_n)
    }

    /// Slipping force, eq. 2.3, at a velocity outside the zero band.
    /// Inside the band (`|v| <= alpha`) it returns the limit from the side of
    /// the sign of `v` (positive for `v = 0`).
    #[inline]
    pub fn slipping_force(&self, v_mps: f64) -> f64 {
        if v_mps >= 0.0 {
            self.slip_plus.force((v_mps - self.alpha_mps).max(0.0))
        } else {
            self.slip_minus.force((v_mps + self.alpha_mps).min(0.0))
        }
    }

    /// Total friction, eq. 2.1: slipping force outside the zero band, sticking
    /// force inside it.
    #[inline]
    pub fn friction_force(&self, v_mps: f64, reaction_n: f64) -> f64 {
        if v_mps.abs() > self.alpha_mps {
            self.slipping_force(v_mps)
        } else {
            self.sticking_force(reaction_n)
        }
    }

    /// Class U of eq. 4.10, per direction: the slipping force dips below the
    /// static level just outside the zero band.
    pub fn class_u(&self) -> ClassU {
        let dips = |c: &SlipCurve, fs: f64, s: f64| {
            let gap = s * (fs - c.f0_n);
            if gap > LEVEL_RTOL * fs.abs() {
                return true;
            }
            // f0 at the static level: the curve dips iff it first decreases
            // (slope, then curvature, towards the direction of motion).
            let slope = s * c.slope(0.0) * s; // d|F|/d|w|
            slope < 0.0 || (slope == 0.0 && c.df_n != 0.0)
        };
        ClassU {
            plus: dips(&self.slip_plus, self.fs_plus_n, 1.0),
            minus: dips(&self.slip_minus, self.fs_minus_n, -1.0),
        }
    }

    /// The model is in U when its slipping force dips in either direction.
    pub fn in_class_u(&self) -> bool {
        let u = self.class_u();
        u.plus || u.minus
    }
}

/// Static levels and the zero band, checked before the curves built from
/// them so that the error names the level, not a curve.
fn check_static(fs_plus_n: f64, fs_minus_n: f64, alpha_mps: f64) -> Result<()> {
    finite("fs_plus_n", fs_plus_n)?;
    finite("fs_minus_n", fs_minus_n)?;
    finite("alpha_mps", alpha_mps)?;
    if !(fs_plus_n > 0.0) {
        return Err(Error::param("fs_plus_n", "> 0", fs_plus_n));
    }
    if !(fs_minus_n < 0.0) {
        return Err(Error::param("fs_minus_n", "< 0", fs_minus_n));
    }
    if !(alpha_mps >= 0.0) {
        return Err(Error::param("alpha_mps", ">= 0", alpha_mps));
    }
    Ok(())
}

/// Result of the class-U test of eq. 4.10, per direction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassU {
    pub plus: bool,
    pub minus: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_of_table_4_5() {
        let c = FrictionModel::coulomb(1.744, -1.439, 0.5, 0.5, 0.01).unwrap();
        let s = FrictionModel::stiction(1.744, -1.439, 0.872, -0.719, 0.5, 0.5, 0.01).unwrap();
        let e = FrictionModel::exponential(1.744, -1.439, 0.872, -0.719, 0.1, -0.1, 0.5, 0.5, 0.01)
            .unwrap();
        assert!(!c.in_class_u());
        assert!(s.in_class_u());
        assert!(e.in_class_u());
        // An exponential drop that viscous damping outweighs at zero speed is not in U.
        let flat =
            FrictionModel::exponential(4.0, -4.0, 0.01, -0.01, 1.0, -1.0, 1.0, 1.0, 0.0).unwrap();
        assert!(!flat.in_class_u());
    }

    #[test]
    fn the_general_family() {
        assert_eq!(Family::ALL.len(), 4);
        for f in Family::ALL {
            assert_eq!(Family::parse(f.name()).unwrap(), f);
        }
        assert!(!Family::General.is_linear() && Family::General.in_class_u());
        assert!(!Family::Coulomb.in_class_u());
        // A jump at breakaway and a drop together.
        let g = FrictionModel::general(
            1.744, -1.439, 1.3, -1.07, 0.43, -0.35, 0.1, -0.1, 0.5, 0.5, 0.01,
        )
        .unwrap();
        assert_eq!(g.family(), Family::General);
        assert!(g.class_u().plus && g.class_u().minus);
        assert!((g.slip_plus().kinetic_level_n() - 0.87).abs() < 1e-12);
        // Either part alone is allowed, and none: then it is Coulomb's curve
        // and not in U.
        let jump = FrictionModel::general(1.7, -1.4, 1.5, -1.2, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0);
        assert!(jump.unwrap().in_class_u());
        let drop =
            FrictionModel::general(1.7, -1.4, 1.7, -1.4, 0.3, -0.2, 0.02, -0.03, 1.0, 1.0, 0.0);
        assert!(drop.unwrap().in_class_u());
        let flat = FrictionModel::general(1.7, -1.4, 1.7, -1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0);
        assert!(!flat.unwrap().in_class_u());
        // |f0| <= |Fs|, named; a level a rounding above Fs is Fs.
        let e = FrictionModel::general(1.7, -1.4, 1.8, -1.2, 0.1, 0.0, 0.1, 0.0, 1.0, 1.0, 0.0)
            .unwrap_err();
        assert!(e.to_string().contains("slip_plus.f0_n"), "{e}");
        let e = FrictionModel::general(1.7, -1.4, 1.5, -1.2, 0.1, -0.1, 0.1, 0.0, 1.0, 1.0, 0.0)
            .unwrap_err();
        assert!(e.to_string().contains("slip_minus.v0_mps"), "{e}");
        let near = FrictionModel::general(
            1.7,
            -1.4,
            1.7 * (1.0 + 1e-12),
            -1.4 * (1.0 + 1e-12),
            0.1,
            -0.1,
            0.1,
            -0.1,
            1.0,
            1.0,
            0.0,
        )
        .unwrap();
        assert_eq!((near.slip_plus().f0_n, near.slip_minus().f0_n), (1.7, -1.4));
        assert!(Family::parse("viscous")
            .unwrap_err()
            .to_string()
            .contains("general"));
    }

    #[test]
    fn friction_force_regions() {
        let s = FrictionModel::stiction(1.744, -1.439, 0.872, -0.719, 0.5, 0.5, 0.01).unwrap();
        assert_eq!(s.friction_force(0.0, 1.0), 1.0);
        assert_eq!(s.friction_force(0.005, 5.0), 1.744);
        assert_eq!(s.friction_force(0.0, -5.0), -1.439);
        assert!((s.friction_force(0.11, 0.0) - (0.872 + 0.05)).abs() < 1e-12);
        assert!((s.friction_force(-0.11, 0.0) - (-0.719 - 0.05)).abs() < 1e-12);
    }

    #[test]
    fn bad_parameters_name_the_field() {
        let e = SlipCurve::new(Direction::Positive, -1.0, 0.0, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("slip_plus.f0_n"), "{e}");
        let e = SlipCurve::new(Direction::Negative, -1.0, -0.5, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("slip_minus.v0_mps"), "{e}");
        let e = FrictionModel::stiction(1.0, -1.0, 1.2, -0.5, 0.0, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("slip_plus.f0_n"), "{e}");
        let e = FrictionModel::coulomb(-1.0, -1.0, 0.0, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("fs_plus_n"), "{e}");
        let e = FrictionModel::coulomb(1.0, -1.0, f64::NAN, 0.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("b_nspm"), "{e}");
        let e = FrictionModel::coulomb(1.0, -1.0, 0.0, 0.0, -0.1).unwrap_err();
        assert!(e.to_string().contains("alpha_mps"), "{e}");
    }

    #[test]
    fn parameters_by_their_reported_names() {
        let m =
            FrictionModel::exponential(1.7, -1.4, 0.3, -0.2, 0.02, -0.03, 4.0, 3.0, 0.0).unwrap();
        let got: Vec<Option<f64>> = [
            "fs_plus_n",
            "fs_minus_n",
            "slip_plus.df_n",
            "slip_minus.v0_mps",
            "slip_plus.b_nspm",
            "slip_minus.f0_n",
            "slip_sideways.b_nspm",
            "slip_plus.mass",
        ]
        .iter()
        .map(|n| m.parameter(n))
        .collect();
        assert_eq!(
            got,
            [
                Some(1.7),
                Some(-1.4),
                Some(0.3),
                Some(-0.03),
                Some(4.0),
                Some(m.slip_minus().f0_n),
                None,
                None
            ]
        );
    }

    #[test]
    fn slipping_rms_difference_of_a_shifted_level_is_the_shift() {
        let a = FrictionModel::stiction(1.7, -1.4, 1.4, -1.2, 4.0, 3.0, 0.0).unwrap();
        let b = FrictionModel::stiction(1.7, -1.4, 1.45, -1.2, 4.0, 3.0, 0.0).unwrap();
        assert_eq!(
            a.slipping_rms_difference_n(&a, Direction::Positive, 0.1),
            0.0
        );
        let d = a.slipping_rms_difference_n(&b, Direction::Positive, 0.1);
        assert!((d - 0.05).abs() < 1e-12, "{d}");
        assert_eq!(
            a.slipping_rms_difference_n(&b, Direction::Negative, 0.1),
            0.0
        );
    }
}
