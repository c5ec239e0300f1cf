//! What a fit can say about each parameter: its value, an approximate 95 %
//! interval, and whether the trace pins it down. Nested like the model
//! (`parameters`), and for one more release also keyed by dotted path
//! (`uncertainty`, the form scripts were written against).

use std::collections::BTreeMap;

use identify::fit::ParamEstimate;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// One fitted parameter: its value and approximate 95 % interval, in the
/// parameter's own unit (the model field's: N, m/s, N·s/m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParamUncertaintyDto {
    /// The fitted value.
    pub value: f64,
    /// Lower end of the approximate 95 % interval.
    pub lower: f64,
    /// Upper end of the approximate 95 % interval.
    pub upper: f64,
    /// False where the trace cannot pin the parameter down (`note` says why).
    pub identifiable: bool,
    /// Why the parameter is not identifiable, or another remark.
    pub note: Option<String>,
}

impl From<&ParamEstimate> for ParamUncertaintyDto {
    fn from(p: &ParamEstimate) -> Self {
        ParamUncertaintyDto {
            value: p.value,
            lower: p.lower,
            upper: p.upper,
            identifiable: p.identifiable,
            note: p.note.clone(),
        }
    }
}

/// Deprecated: per parameter, by its field path in the model
/// (`slip_plus.b_nspm`). Use `parameters`; removed in the next release.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(transparent)]
pub struct UncertaintyDto(pub BTreeMap<String, ParamUncertaintyDto>);

impl From<&[ParamEstimate]> for UncertaintyDto {
    fn from(ps: &[ParamEstimate]) -> Self {
        UncertaintyDto(ps.iter().map(|p| (p.name.clone(), p.into())).collect())
    }
}

/// The fitted parameters of one slipping curve; a parameter the family
/// fixes (a coulomb curve's `f0_n` is `Fs`) is absent.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SlipParametersDto {
    /// `F_o` (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f0_n: Option<ParamUncertaintyDto>,
    /// `dF` (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub df_n: Option<ParamUncertaintyDto>,
    /// `v_o` (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v0_mps: Option<ParamUncertaintyDto>,
    /// `b` (N·s/m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b_nspm: Option<ParamUncertaintyDto>,
}

/// The fitted parameters, nested like the model: `slip_plus.f0_n` is the
/// uncertainty of the model's `slip_plus.f0_n`. A parameter that was not
/// fitted (the static levels fixed from the sticking limits) is absent.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct ParametersDto {
    /// `Fs+` (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fs_plus_n: Option<ParamUncertaintyDto>,
    /// `Fs-` (N).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fs_minus_n: Option<ParamUncertaintyDto>,
    /// The artificial zero `alpha` (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alpha_mps: Option<ParamUncertaintyDto>,
    /// The positive direction's curve.
    #[serde(default)]
    pub slip_plus: SlipParametersDto,
    /// The negative direction's curve.
    #[serde(default)]
    pub slip_minus: SlipParametersDto,
}

impl ParametersDto {
    /// The slot of the parameter at a model field path, if it is one.
    fn slot(&mut self, path: &str) -> Option<&mut Option<ParamUncertaintyDto>> {
        let (curve, field) = match path.split_once('.') {
            None => {
                return match path {
                    "fs_plus_n" => Some(&mut self.fs_plus_n),
                    "fs_minus_n" => Some(&mut self.fs_minus_n),
                    "alpha_mps" => Some(&mut self.alpha_mps),
                    _ => None,
                }
            }
            Some(("slip_plus", f)) => (&mut self.slip_plus, f),
            Some(("slip_minus", f)) => (&mut self.slip_minus, f),
            Some(_) => return None,
        };
        match field {
            "f0_n" => Some(&mut curve.f0_n),
            "df_n" => Some(&mut curve.df_n),
            "v0_mps" => Some(&mut curve.v0_mps),
            "b_nspm" => Some(&mut curve.b_nspm),
            _ => None,
        }
    }

    fn from_entries<'a>(entries: impl Iterator<Item = (&'a str, ParamUncertaintyDto)>) -> Self {
        let mut p = ParametersDto::default();
        for (path, u) in entries {
            // Paths are the core's names of model fields; one that is not
            // would be a core change this type has to follow.
            if let Some(slot) = p.slot(path) {
                *slot = Some(u);
            } else {
                debug_assert!(false, "parameter {path} is not a model field");
            }
        }
        p
    }
}

impl From<&[ParamEstimate]> for ParametersDto {
    fn from(ps: &[ParamEstimate]) -> Self {
        ParametersDto::from_entries(ps.iter().map(|p| (p.name.as_str(), p.into())))
    }
}

impl From<&UncertaintyDto> for ParametersDto {
    fn from(u: &UncertaintyDto) -> Self {
        ParametersDto::from_entries(u.0.iter().map(|(k, v)| (k.as_str(), v.clone())))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nested_like_the_model() {
        let p = |v: f64| ParamUncertaintyDto {
            value: v,
            lower: v - 1.0,
            upper: v + 1.0,
            identifiable: true,
            note: None,
        };
        let flat = UncertaintyDto(
            [
                ("fs_plus_n", 1.7),
                ("slip_plus.f0_n", 1.5),
                ("slip_minus.b_nspm", 3.0),
            ]
            .into_iter()
            .map(|(k, v)| (k.to_string(), p(v)))
            .collect(),
        );
        let nested = ParametersDto::from(&flat);
        let json = serde_json::to_value(&nested).unwrap();
        assert_eq!(json["fs_plus_n"]["value"], 1.7);
        assert_eq!(json["slip_plus"]["f0_n"]["value"], 1.5);
        assert_eq!(json["slip_minus"]["b_nspm"]["upper"], 4.0);
        assert!(json["slip_plus"].get("df_n").is_none());
        assert!(json.get("fs_minus_n").is_none());
        let back: ParametersDto = serde_json::from_value(json).unwrap();
        assert_eq!(back, nested);
    }
}
