//! Friction model JSON (docs/formats.md; the field names are a contract) ⇄
//! [`identify::friction::FrictionModel`].

use identify::friction::{Direction, Family, FrictionModel, SlipCurve};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::experiment::from_json;
use super::WireError;

/// `family`: coulomb (F_o = Fs, no drop), stiction (|F_o| < |Fs|, no drop),
/// exponential (F_o = Fs, a drop dF with velocity constant v_o), general (every
/// parameter of eq. 4.9 free).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FamilyDto {
    Coulomb,
    Stiction,
    Exponential,
    General,
}

impl From<FamilyDto> for Family {
    fn from(f: FamilyDto) -> Self {
        match f {
            FamilyDto::Coulomb => Family::Coulomb,
            FamilyDto::Stiction => Family::Stiction,
            FamilyDto::Exponential => Family::Exponential,
            FamilyDto::General => Family::General,
        }
    }
}

impl From<Family> for FamilyDto {
    fn from(f: Family) -> Self {
        match f {
            Family::Coulomb => FamilyDto::Coulomb,
            Family::Stiction => FamilyDto::Stiction,
            Family::Exponential => FamilyDto::Exponential,
            Family::General => FamilyDto::General,
        }
    }
}

/// `slip_plus` / `slip_minus`: eq. 4.9, `Fd(w) = f0 - df (1 - exp(-w/v0)) + b w`.
/// `df_n` and `v0_mps` may be omitted (0) for coulomb and stiction.
///
/// Read only from a JSON object: serde would also take a positional array
/// (`[f0, df, v0, b]`) for a struct, and an array whose order a client
/// guessed wrong would be a valid, wrong model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, ToSchema)]
pub struct SlipCurveDto {
    /// Slipping level at breakaway, `F_o` (N, signed by direction: > 0 in `slip_plus`, < 0 in `slip_minus`).
    pub f0_n: f64,
    /// Drop `dF` of the slipping force from `F_o` at high speed (N, signed by direction); may be omitted (0).
    #[serde(default)]
    pub df_n: f64,
    /// Velocity constant `v_o` of the drop (m/s, signed by direction); may be omitted (0).
    #[serde(default)]
    pub v0_mps: f64,
    /// Viscous slope `b` (N·s/m, >= 0).
    pub b_nspm: f64,
}

/// The fields of [`SlipCurveDto`], as derived (object or array).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SlipCurveFields {
    f0_n: f64,
    #[serde(default)]
    df_n: f64,
    #[serde(default)]
    v0_mps: f64,
    b_nspm: f64,
}

impl<'de> Deserialize<'de> for SlipCurveDto {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ObjectOnly;
        impl<'de> serde::de::Visitor<'de> for ObjectOnly {
            type Value = SlipCurveDto;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(
                    "an object with fields f0_n, b_nspm and optionally df_n, v0_mps (not a positional array)",
                )
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                map: A,
            ) -> Result<SlipCurveDto, A::Error> {
                let c = SlipCurveFields::deserialize(
                    serde::de::value::MapAccessDeserializer::new(map),
                )?;
                Ok(SlipCurveDto {
                    f0_n: c.f0_n,
                    df_n: c.df_n,
                    v0_mps: c.v0_mps,
                    b_nspm: c.b_nspm,
                })
            }
        }
        d.deserialize_map(ObjectOnly)
    }
}

/// The model document. `alpha_mps` is required: it changes the physics
/// (a wide band delays breakaway), so a model is never read without it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
#[schema(example = json!({"family": "stiction", "fs_plus_n": 1.744, "fs_minus_n": -1.439, "alpha_mps": 0.01,
    "slip_plus": {"f0_n": 1.69, "df_n": 0.0, "v0_mps": 0.1, "b_nspm": 20.0},
    "slip_minus": {"f0_n": -1.39, "df_n": 0.0, "v0_mps": -0.1, "b_nspm": 3.0}}))]
pub struct FrictionModelDto {
    /// The slipping-force family: `coulomb`, `stiction`, `exponential` or `general`.
    pub family: FamilyDto,
    /// Static friction level `Fs+` (N, > 0): the largest force the stuck mass holds against towards +x.
    pub fs_plus_n: f64,
    /// Static friction level `Fs-` (N, < 0).
    pub fs_minus_n: f64,
    /// Artificial zero (m/s, >= 0): a velocity with |v| <= alpha counts as stuck; 0 is the exact limit.
    pub alpha_mps: f64,
    /// Slipping force for v > alpha (eq. 4.9 of w = v - alpha).
    pub slip_plus: SlipCurveDto,
    /// Slipping force for v < -alpha (eq. 4.9 of w = v + alpha), every level negative.
    pub slip_minus: SlipCurveDto,
}

impl TryFrom<&FrictionModelDto> for FrictionModel {
    type Error = WireError;

    fn try_from(d: &FrictionModelDto) -> Result<Self, WireError> {
        let curve = |dir, c: &SlipCurveDto| SlipCurve::new(dir, c.f0_n, c.df_n, c.v0_mps, c.b_nspm);
        Ok(FrictionModel::new(
            d.family.into(),
            d.fs_plus_n,
            d.fs_minus_n,
            d.alpha_mps,
            curve(Direction::Positive, &d.slip_plus)?,
            curve(Direction::Negative, &d.slip_minus)?,
        )?)
    }
}

impl From<&FrictionModel> for FrictionModelDto {
    fn from(m: &FrictionModel) -> Self {
        let curve = |c: &SlipCurve| SlipCurveDto {
            f0_n: c.f0_n,
            df_n: c.df_n,
            v0_mps: c.v0_mps,
            b_nspm: c.b_nspm,
        };
        FrictionModelDto {
            family: m.family().into(),
            fs_plus_n: m.fs_plus_n(),
            fs_minus_n: m.fs_minus_n(),
            alpha_mps: m.alpha_mps(),
            slip_plus: curve(m.slip_plus()),
            slip_minus: curve(m.slip_minus()),
        }
    }
}

/// Parses and validates a friction model; errors name the field
/// (`slip_minus.v0_mps`) and what was expected.
pub fn parse_model_json(text: &str) -> Result<FrictionModel, WireError> {
    let dto: FrictionModelDto = from_json(text)?;
    FrictionModel::try_from(&dto)
}

/// The model as docs/formats.md's JSON, all fields explicit, full precision.
pub fn model_to_json(m: &FrictionModel) -> serde_json::Value {
    serde_json::to_value(FrictionModelDto::from(m)).expect("plain data serializes")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn spec() -> serde_json::Value {
        json!({
          "family": "stiction",
          "fs_plus_n": 1.744, "fs_minus_n": -1.439, "alpha_mps": 0.01,
          "slip_plus":  { "f0_n": 1.69,  "df_n": 0.0, "v0_mps": 0.1,  "b_nspm": 20.0 },
          "slip_minus": { "f0_n": -1.39, "df_n": 0.0, "v0_mps": -0.1, "b_nspm": 3.0 }
        })
    }

    fn err(v: serde_json::Value) -> WireError {
        parse_model_json(&v.to_string()).unwrap_err()
    }

    /// The fuzzer's finds (`fuzz/regressions/model_json`): a number written
    /// with very many digits must parse to the correctly rounded `f64`, or
    /// the model written back (shortest round-trip digits) parses to another
    /// model, 1 ulp away (serde_json's `float_roundtrip`).
    #[test]
    fn long_numbers_parse_correctly_rounded_and_round_trip() {
        for text in [
            include_str!("../../../fuzz/regressions/model_json/float-roundtrip-1ulp.json"),
            include_str!("../../../fuzz/regressions/model_json/float-roundtrip-98-digits.json"),
        ] {
            let m = parse_model_json(text).unwrap();
            let back = model_to_json(&m).to_string();
            assert_eq!(parse_model_json(&back).unwrap(), m, "{back}");
        }
    }

    #[test]
    fn spec_example_parses_and_round_trips() {
        let m = parse_model_json(&spec().to_string()).unwrap();
        assert_eq!(m.family(), Family::Stiction);
        assert_eq!(
            (m.fs_plus_n(), m.fs_minus_n(), m.alpha_mps()),
            (1.744, -1.439, 0.01)
        );
        assert_eq!(m.slip_minus().b_nspm, 3.0);
        let v = model_to_json(&m);
        assert_eq!(v, spec());
        assert_eq!(parse_model_json(&v.to_string()).unwrap(), m);
        let e = FrictionModel::exponential(1.744, -1.439, 0.872, -0.719, 0.1, -0.1, 0.5, 0.5, 0.0)
            .unwrap();
        assert_eq!(parse_model_json(&model_to_json(&e).to_string()).unwrap(), e);
    }

    #[test]
    fn coulomb_may_omit_the_drop() {
        let m = parse_model_json(
            r#"{"family": "coulomb", "fs_plus_n": 1.744, "fs_minus_n": -1.439, "alpha_mps": 0,
                "slip_plus": {"f0_n": 1.744, "b_nspm": 0.5}, "slip_minus": {"f0_n": -1.439, "b_nspm": 0.5}}"#,
        )
        .unwrap();
        assert_eq!(m.family(), Family::Coulomb);
    }

    #[test]
    fn wrong_family_unknown_and_missing_fields() {
        let mut v = spec();
        v["family"] = json!("viscous");
        let e = err(v);
        assert_eq!(e.column(), Some("family"));
        assert!(e.to_string().contains("unknown variant `viscous`"), "{e}");
        let mut v = spec();
        v["slip_plus"]["fk_n"] = json!(1.0);
        assert!(err(v).to_string().contains("unknown field `fk_n`"));
        let mut v = spec();
        v.as_object_mut().unwrap().remove("alpha_mps");
        assert!(err(v).to_string().contains("missing field `alpha_mps`"));
    }

    #[test]
    fn a_curve_as_a_positional_array_is_refused_by_name() {
        for side in ["slip_plus", "slip_minus"] {
            let mut v = spec();
            let c = v[side].clone();
            v[side] = json!([c["f0_n"], c["df_n"], c["v0_mps"], c["b_nspm"]]);
            let e = err(v);
            assert_eq!(e.column(), Some(side), "{e}");
            assert!(e.to_string().contains("not a positional array"), "{e}");
        }
    }

    #[test]
    fn general_parses_and_round_trips() {
        let g = json!({
          "family": "general",
          "fs_plus_n": 1.744, "fs_minus_n": -1.439, "alpha_mps": 0.0,
          "slip_plus":  { "f0_n": 1.6,  "df_n": 0.3, "v0_mps": 0.02,  "b_nspm": 4.0 },
          "slip_minus": { "f0_n": -1.3, "df_n": -0.2, "v0_mps": -0.03, "b_nspm": 3.0 }
        });
        let m = parse_model_json(&g.to_string()).unwrap();
        assert_eq!(m.family(), Family::General);
        assert!(m.in_class_u());
        assert_eq!(model_to_json(&m), g);
        // |f0| above |Fs| is refused for general too, by name.
        let mut v = g.clone();
        v["slip_minus"]["f0_n"] = json!(-1.5);
        assert_eq!(err(v).column(), Some("slip_minus.f0_n"));
    }

    #[test]
    fn wrong_signs_name_the_field() {
        let mut v = spec();
        v["slip_minus"]["f0_n"] = json!(1.39);
        let e = err(v);
        assert_eq!(e.column(), Some("slip_minus.f0_n"), "{e}");
        assert!(e.to_string().contains("expected < 0"), "{e}");
        let mut v = spec();
        v["fs_minus_n"] = json!(1.439);
        assert_eq!(err(v).column(), Some("fs_minus_n"));
        let mut v = spec();
        v["slip_plus"]["v0_mps"] = json!(-0.1);
        assert_eq!(err(v).column(), Some("slip_plus.v0_mps"));
        let mut v = spec();
        v["slip_plus"]["b_nspm"] = json!(-1.0);
        assert_eq!(err(v).column(), Some("slip_plus.b_nspm"));
        let mut v = spec();
        v["alpha_mps"] = json!(-0.01);
        assert_eq!(err(v).column(), Some("alpha_mps"));
        // A stiction level above the static level.
        let mut v = spec();
        v["slip_plus"]["f0_n"] = json!(1.8);
        assert_eq!(err(v).column(), Some("slip_plus.f0_n"));
    }
}
