//! Experiment metadata JSON (docs/formats.md): what the rig ran with, ⇄
//! [`identify::controller::Experiment`].
//!
//! Strict on purpose: unknown fields are errors (a misspelt
//! `force_limit_n` must not silently mean "no limit"), and so are settings
//! that the chosen law or implementation would ignore (a `rate_hz` on a
//! continuous controller, a `ki` on a PD law): a fit that simulates a
//! different controller from the rig's is worthless.

use identify::controller::{
    ControllerConfig, Experiment, Gains, Implementation, InitialState, Law, Quantization, Rounding,
};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::WireError;

/// `controller.law`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum LawDto {
    Pd,
    Pid,
    Compensated,
}

/// `controller.implementation`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ImplementationDto {
    Sampled,
    Continuous,
}

/// `quantization.force_rounding`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RoundingDto {
    #[default]
    Nearest,
    Floor,
}

/// `controller` (gains in N/m, N·s/m, N/(m·s)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerDto {
    /// `pd`, `pid`, or `compensated` (PD + the nonlinear compensation of ch. 5).
    pub law: LawDto,
    /// `sampled` (the rig's digital controller) or `continuous` (the dissertation's simulations).
    pub implementation: ImplementationDto,
    /// Proportional gain Kp (N/m).
    pub kp: f64,
    /// Derivative gain Kd (N·s/m).
    pub kd: f64,
    /// Integral gain Ki (N/(m·s)). Required for `pid`; 0 or omitted otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ki: Option<f64>,
    /// Controller sample rate (Hz). Required for `sampled`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Low-pass filter of the position error, in samples per time constant
    /// (`a = 1/(1+N)`). `sampled` only; default 0 (no filter).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_filter_samples: Option<f64>,
    /// Low-pass filter of the error's finite difference, in samples per time
    /// constant. `sampled` only; default 0 (no filter).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub derivative_filter_samples: Option<f64>,
    /// Saturation of the output force, ± this (N). Omitted: no saturation.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_limit_n: Option<f64>,
    /// Compensator level `F~s+` (N, > 0). `compensated` only, required there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fs_plus_tilde_n: Option<f64>,
    /// Compensator level `F~s-` (N, < 0). `compensated` only, required there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fs_minus_tilde_n: Option<f64>,
    /// Integration step (s). `continuous` only; default 1e-4 s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_s: Option<f64>,
}

/// `quantization`: resolutions (0 or omitted = none).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct QuantizationDto {
    /// Position resolution (m); 0 = none.
    #[serde(default)]
    pub position_m: f64,
    /// Velocity resolution (m/s); 0 = none. `continuous` only.
    #[serde(default)]
    pub velocity_mps: f64,
    /// Force (D/A) resolution (N); 0 = none.
    #[serde(default)]
    pub force_n: f64,
    /// How the output force is put on its grid: `nearest` or `floor` (a D/A that truncates).
    #[serde(default)]
    pub force_rounding: RoundingDto,
}

/// `initial_state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct InitialStateDto {
    /// Position at t = 0 (m).
    pub x_m: f64,
    /// Velocity at t = 0 (m/s); default 0.
    #[serde(default)]
    pub v_mps: f64,
}

/// The whole document.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ExperimentDto {
    /// Moving mass (kg).
    pub mass_kg: f64,
    /// The controller the rig ran.
    pub controller: ControllerDto,
    /// Omitted: no quantization.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub quantization: Option<QuantizationDto>,
    /// Omitted: the trace starts on the cycle, from an unknown state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_state: Option<InitialStateDto>,
}

fn field_error(field: &str, message: impl Into<String>) -> WireError {
    WireError::Json {
        line: None,
        column: Some(field.to_owned()),
        message: message.into(),
    }
}

/// Deserializes `text` as `T`, reporting the JSON path of the failing field
/// and the line of the problem.
pub(crate) fn from_json<T: for<'de> Deserialize<'de>>(text: &str) -> Result<T, WireError> {
    // Editors on Windows save JSON with a byte-order mark; RFC 8259 lets a
    // reader ignore it, and the CSV reader already does.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut de = serde_json::Deserializer::from_str(text);
    let value: T = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.inner();
        json_error(inner, (path != ".").then_some(path))
    })?;
    de.end().map_err(|e| json_error(&e, None))?;
    Ok(value)
}

fn json_error(e: &serde_json::Error, path: Option<String>) -> WireError {
    let full = e.to_string();
    // serde_json appends " at line L column C"; the line goes in its own field.
    let message = match full.rfind(" at line ") {
        Some(i) if e.line() > 0 => full[..i].to_owned(),
        _ => full,
    };
    let message = if e.is_eof() && message.is_empty() {
        "empty document: expected a JSON object".to_owned()
    } else {
        message
    };
    WireError::Json {
        line: (e.line() > 0).then_some(e.line()),
        column: path,
        message,
    }
}

impl TryFrom<&ExperimentDto> for Experiment {
    type Error = WireError;

    fn try_from(d: &ExperimentDto) -> Result<Self, WireError> {
        let c = &d.controller;
        let law_name = match c.law {
            LawDto::Pd => "pd",
            LawDto::Pid => "pid",
            LawDto::Compensated => "compensated",
        };
        let ki = match (c.law, c.ki) {
            (LawDto::Pid, None) => {
                return Err(field_error("controller.ki", "required for a pid law: the integral gain in N/(m·s)"))
            }
            (LawDto::Pid, Some(ki)) => ki,
            (_, Some(ki)) if ki != 0.0 => {
                return Err(field_error(
                    "controller.ki",
                    format!("expected 0 or omitted for a {law_name} law (it has no integral action), got {ki}"),
                ))
            }
            _ => 0.0,
        };
        let law = match c.law {
            LawDto::Pd => Law::Pd,
            LawDto::Pid => Law::Pid,
            LawDto::Compensated => {
                let need = |v: Option<f64>, f: &str| {
                    v.ok_or_else(|| {
                        field_error(
                            f,
                            "required for a compensated law: the compensator's force level in N",
                        )
                    })
                };
                Law::Compensated {
                    fs_plus_tilde_n: need(c.fs_plus_tilde_n, "controller.fs_plus_tilde_n")?,
                    fs_minus_tilde_n: need(c.fs_minus_tilde_n, "controller.fs_minus_tilde_n")?,
                }
            }
        };
        if c.law != LawDto::Compensated {
            for (f, v) in [
                ("controller.fs_plus_tilde_n", c.fs_plus_tilde_n),
                ("controller.fs_minus_tilde_n", c.fs_minus_tilde_n),
            ] {
                if v.is_some() {
                    return Err(field_error(
                        f,
                        format!("applies to a compensated law only, not {law_name}"),
                    ));
                }
            }
        }
        let implementation = match c.implementation {
            ImplementationDto::Sampled => {
                if c.step_s.is_some() {
                    return Err(field_error(
                        "controller.step_s",
                        "applies to the continuous implementation only (a sampled controller updates at rate_hz)",
                    ));
                }
                Implementation::Sampled {
                    rate_hz: c.rate_hz.ok_or_else(|| {
                        field_error(
                            "controller.rate_hz",
                            "required for a sampled controller: its sampling rate in Hz",
                        )
                    })?,
                    position_filter_samples: c.position_filter_samples.unwrap_or(0.0),
                    derivative_filter_samples: c.derivative_filter_samples.unwrap_or(0.0),
                }
            }
            ImplementationDto::Continuous => {
                if c.rate_hz.is_some() {
                    return Err(field_error(
                        "controller.rate_hz",
                        "applies to the sampled implementation only (use step_s for a continuous one)",
                    ));
                }
                for (f, v) in [
                    (
                        "controller.position_filter_samples",
                        c.position_filter_samples,
                    ),
                    (
                        "controller.derivative_filter_samples",
                        c.derivative_filter_samples,
                    ),
                ] {
                    if v.is_some_and(|n| n != 0.0) {
                        return Err(field_error(f, "applies to the sampled implementation only"));
                    }
                }
                Implementation::Continuous {
                    step_s: c
                        .step_s
                        .unwrap_or(Implementation::DEFAULT_CONTINUOUS_STEP_S),
                }
            }
        };
        let controller = ControllerConfig::new(
            law,
            Gains {
                kp: c.kp,
                kd: c.kd,
                ki,
            },
            implementation,
            c.force_limit_n,
        )?;
        let quantization = match &d.quantization {
            None => Quantization::NONE,
            Some(q) => {
                if c.implementation == ImplementationDto::Sampled && q.velocity_mps != 0.0 {
                    return Err(field_error(
                        "quantization.velocity_mps",
                        "applies to the continuous implementation only (the sampled rig differentiates the \
                         quantized position): expected 0 or omitted",
                    ));
                }
                let rounding = match q.force_rounding {
                    RoundingDto::Nearest => Rounding::Nearest,
                    RoundingDto::Floor => Rounding::Floor,
                };
                Quantization::new(q.position_m, q.velocity_mps, q.force_n, rounding)?
            }
        };
        let initial_state = d.initial_state.as_ref().map(|s| InitialState {
            x_m: s.x_m,
            v_mps: s.v_mps,
        });
        Ok(Experiment::new(
            d.mass_kg,
            controller,
            quantization,
            initial_state,
        )?)
    }
}

impl From<&Experiment> for ExperimentDto {
    fn from(e: &Experiment) -> Self {
        let c = &e.controller;
        let (law, fs_plus_tilde_n, fs_minus_tilde_n) = match c.law {
            Law::Pd => (LawDto::Pd, None, None),
            Law::Pid => (LawDto::Pid, None, None),
            Law::Compensated {
                fs_plus_tilde_n,
                fs_minus_tilde_n,
            } => (
                LawDto::Compensated,
                Some(fs_plus_tilde_n),
                Some(fs_minus_tilde_n),
            ),
        };
        let (implementation, rate_hz, pf, df, step_s) = match c.implementation {
            Implementation::Sampled {
                rate_hz,
                position_filter_samples,
                derivative_filter_samples,
            } => (
                ImplementationDto::Sampled,
                Some(rate_hz),
                Some(position_filter_samples),
                Some(derivative_filter_samples),
                None,
            ),
            Implementation::Continuous { step_s } => (
                ImplementationDto::Continuous,
                None,
                None,
                None,
                Some(step_s),
            ),
        };
        let q = &e.quantization;
        ExperimentDto {
            mass_kg: e.mass_kg,
            controller: ControllerDto {
                law,
                implementation,
                kp: c.gains.kp,
                kd: c.gains.kd,
                // Only a PID law takes an integral gain.
                ki: (c.law == Law::Pid).then_some(c.gains.ki),
                rate_hz,
                position_filter_samples: pf,
                derivative_filter_samples: df,
                force_limit_n: c.force_limit_n,
                fs_plus_tilde_n,
                fs_minus_tilde_n,
                step_s,
            },
            quantization: Some(QuantizationDto {
                position_m: q.position_m,
                velocity_mps: q.velocity_mps,
                force_n: q.force_n,
                force_rounding: match q.force_rounding {
                    Rounding::Nearest => RoundingDto::Nearest,
                    Rounding::Floor => RoundingDto::Floor,
                },
            }),
            initial_state: e.initial_state.map(|s| InitialStateDto {
                x_m: s.x_m,
                v_mps: s.v_mps,
            }),
        }
    }
}

/// Parses and validates experiment metadata. Errors name the JSON field
/// (`controller.kp`) and, for syntax and type errors, the line.
pub fn parse_experiment_json(text: &str) -> Result<Experiment, WireError> {
    let dto: ExperimentDto = from_json(text)?;
    Experiment::try_from(&dto)
}

/// An experiment document that has been validated: the core type and its
/// canonical form (docs/formats.md) (what is stored and shown: every setting its law
/// and implementation take explicit, resolutions of 0 meaning none; it
/// parses back to the same experiment).
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedExperiment {
    pub experiment: Experiment,
    pub document: ExperimentDto,
}

impl ResolvedExperiment {
    pub fn new(experiment: Experiment) -> Self {
        let document = ExperimentDto::from(&experiment);
        ResolvedExperiment {
            experiment,
            document,
        }
    }

    /// Validates a document (errors name the field).
    pub fn from_document(d: &ExperimentDto) -> Result<Self, WireError> {
        Experiment::try_from(d).map(Self::new)
    }
}

/// Why an `Experiment-Metadata` patch could not be applied.
#[derive(Debug, Clone, PartialEq)]
pub enum MetadataError {
    /// The header itself is not a JSON object.
    Patch(String),
    /// The merged document is not valid experiment metadata.
    Merged(WireError),
}

/// RFC 7396 JSON merge patch.
pub fn merge_patch(target: &mut serde_json::Value, patch: &serde_json::Value) {
    match patch {
        serde_json::Value::Object(p) => {
            if !target.is_object() {
                *target = serde_json::Value::Object(Default::default());
            }
            let t = target.as_object_mut().expect("object");
            for (k, v) in p {
                if v.is_null() {
                    t.remove(k);
                } else {
                    merge_patch(t.entry(k.clone()).or_insert(serde_json::Value::Null), v);
                }
            }
        }
        other => *target = other.clone(),
    }
}

/// A document whose controller names its `law` or `implementation` stands
/// for itself: the defaults fill only what it omits, and only with settings
/// its controller takes (a rig's sampled PID lends no `rate_hz` to a
/// continuous controller, no `ki` to a compensated one). Clears from the
/// defaults those the patch's controller would not take.
fn drop_defaults_of_other_controllers(defaults: &mut ExperimentDto, patch: &serde_json::Value) {
    let Some(pc) = patch.get("controller").and_then(|c| c.as_object()) else {
        return;
    };
    if !pc.contains_key("law") && !pc.contains_key("implementation") {
        return;
    }
    let given = |k: &str| pc.get(k).and_then(|v| v.as_str());
    let c = &mut defaults.controller;
    let law = match given("law") {
        Some("pd") => LawDto::Pd,
        Some("pid") => LawDto::Pid,
        Some("compensated") => LawDto::Compensated,
        // An unknown law: the merged document's error names it.
        Some(_) => return,
        None => c.law,
    };
    let imp = match given("implementation") {
        Some("sampled") => ImplementationDto::Sampled,
        Some("continuous") => ImplementationDto::Continuous,
        Some(_) => return,
        None => c.implementation,
    };
    let keep = |key: &str, takes: bool, v: &mut Option<f64>| {
        if !takes && !pc.contains_key(key) {
            *v = None;
        }
    };
    let sampled = imp == ImplementationDto::Sampled;
    keep("ki", law == LawDto::Pid, &mut c.ki);
    let comp = law == LawDto::Compensated;
    keep("fs_plus_tilde_n", comp, &mut c.fs_plus_tilde_n);
    keep("fs_minus_tilde_n", comp, &mut c.fs_minus_tilde_n);
    keep("rate_hz", sampled, &mut c.rate_hz);
    keep(
        "position_filter_samples",
        sampled,
        &mut c.position_filter_samples,
    );
    keep(
        "derivative_filter_samples",
        sampled,
        &mut c.derivative_filter_samples,
    );
    keep("step_s", !sampled, &mut c.step_s);
    // `quantization.velocity_mps` is for a continuous controller only.
    let patch_gives_velocity = patch
        .get("quantization")
        .and_then(|q| q.get("velocity_mps"))
        .is_some();
    if sampled && !patch_gives_velocity {
        if let Some(q) = defaults.quantization.as_mut() {
            q.velocity_mps = 0.0;
        }
    }
}

/// The experiment of an upload: `header` (one-line JSON, when sent) read
/// as a JSON merge patch (RFC 7396) over `defaults`, validated once.
pub fn resolve_experiment(
    mut defaults: ExperimentDto,
    header: Option<&str>,
) -> Result<ResolvedExperiment, MetadataError> {
    let Some(h) = header else {
        return ResolvedExperiment::from_document(&defaults).map_err(MetadataError::Merged);
    };
    let patch: serde_json::Value = serde_json::from_str(h)
        .map_err(|e| MetadataError::Patch(format!("not valid JSON: {e}")))?;
    if !patch.is_object() {
        return Err(MetadataError::Patch("expected a JSON object".into()));
    }
    drop_defaults_of_other_controllers(&mut defaults, &patch);
    let mut doc = serde_json::to_value(&defaults).expect("plain data serializes");
    merge_patch(&mut doc, &patch);
    let dto: ExperimentDto = serde_path_to_error::deserialize(doc).map_err(|e| {
        let path = e.path().to_string();
        MetadataError::Merged(WireError::Json {
            line: None,
            column: (path != ".").then_some(path),
            message: e.into_inner().to_string(),
        })
    })?;
    ResolvedExperiment::from_document(&dto).map_err(MetadataError::Merged)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    const TABLE_4_10: &str = r#"{
      "mass_kg": 1.375,
      "controller": { "law": "pid", "implementation": "sampled",
                      "kp": 20.0, "kd": 0.5, "ki": 40.0,
                      "rate_hz": 200.0, "position_filter_samples": 0,
                      "derivative_filter_samples": 0, "force_limit_n": 7.6 },
      "quantization": { "position_m": 0.000245, "force_n": 0.0037, "force_rounding": "floor" },
      "initial_state": { "x_m": 0.3, "v_mps": 0.0 }
    }"#;

    fn err(v: serde_json::Value) -> WireError {
        parse_experiment_json(&v.to_string()).unwrap_err()
    }

    fn base() -> serde_json::Value {
        serde_json::from_str(TABLE_4_10).unwrap()
    }

    #[test]
    fn spec_example_parses_and_round_trips() {
        let e = parse_experiment_json(TABLE_4_10).unwrap();
        assert_eq!(e.mass_kg, 1.375);
        assert_eq!(e.controller.law, Law::Pid);
        assert_eq!(
            e.controller.gains,
            Gains {
                kp: 20.0,
                kd: 0.5,
                ki: 40.0
            }
        );
        assert_eq!(
            e.controller.implementation,
            Implementation::Sampled {
                rate_hz: 200.0,
                position_filter_samples: 0.0,
                derivative_filter_samples: 0.0
            }
        );
        assert_eq!(e.controller.force_limit_n, Some(7.6));
        assert_eq!(e.quantization, Quantization::RIG);
        assert_eq!(
            e.initial_state,
            Some(InitialState {
                x_m: 0.3,
                v_mps: 0.0
            })
        );
        let back = parse_experiment_json(&serde_json::to_string(&ExperimentDto::from(&e)).unwrap())
            .unwrap();
        assert_eq!(back, e);
    }

    #[test]
    fn defaults() {
        let e = parse_experiment_json(
            r#"{"mass_kg": 1.0, "controller": {"law": "pd", "implementation": "continuous", "kp": 20, "kd": 0.5}}"#,
        )
        .unwrap();
        assert_eq!(e.controller.gains.ki, 0.0);
        assert_eq!(
            e.controller.implementation,
            Implementation::Continuous {
                step_s: Implementation::DEFAULT_CONTINUOUS_STEP_S
            }
        );
        assert_eq!(e.controller.force_limit_n, None);
        assert_eq!(e.quantization, Quantization::NONE);
        assert_eq!(e.initial_state, None);
        let e = parse_experiment_json(
            r#"{"mass_kg": 1.0, "controller": {"law": "compensated", "implementation": "sampled", "kp": 20, "kd": 0.5,
                "rate_hz": 200, "fs_plus_tilde_n": 2.0, "fs_minus_tilde_n": -2.0},
                "quantization": {"position_m": 0.00025, "velocity_mps": 0}, "initial_state": {"x_m": 0.3}}"#,
        )
        .unwrap();
        assert_eq!(
            e.controller.law,
            Law::Compensated {
                fs_plus_tilde_n: 2.0,
                fs_minus_tilde_n: -2.0
            }
        );
        assert_eq!(e.quantization.force_rounding, Rounding::Nearest);
        assert_eq!(e.initial_state.unwrap().v_mps, 0.0);
        let back = parse_experiment_json(&serde_json::to_string(&ExperimentDto::from(&e)).unwrap())
            .unwrap();
        assert_eq!(back, e);
    }

    #[test]
    fn unknown_fields_name_their_path() {
        let mut v = base();
        v["controller"]["force_limit"] = json!(7.6);
        let e = err(v);
        assert!(e.to_string().contains("unknown field `force_limit`"), "{e}");
        assert!(e.column().unwrap().starts_with("controller"), "{e}");
        let mut v = base();
        v["colour"] = json!("red");
        assert!(err(v).to_string().contains("unknown field `colour`"));
    }

    #[test]
    fn wrong_law_and_types() {
        let mut v = base();
        v["controller"]["law"] = json!("pi");
        let e = err(v);
        assert_eq!(e.column(), Some("controller.law"), "{e}");
        assert!(e.to_string().contains("unknown variant `pi`"), "{e}");
        let mut v = base();
        v["controller"]["kp"] = json!("20");
        let e = err(v);
        assert_eq!(e.column(), Some("controller.kp"), "{e}");
        let mut v = base();
        v["quantization"]["force_rounding"] = json!("up");
        assert_eq!(err(v).column(), Some("quantization.force_rounding"));
        let e = parse_experiment_json("{\n  \"mass_kg\": 1.0,\n  \"controller\": }").unwrap_err();
        assert_eq!(e.line(), Some(3), "{e}");
        assert!(parse_experiment_json("").is_err());
        assert!(parse_experiment_json(&format!("{TABLE_4_10} {{}}"))
            .unwrap_err()
            .to_string()
            .contains("trailing"));
    }

    #[test]
    fn settings_the_controller_would_ignore_are_errors() {
        let mut v = base();
        v["controller"].as_object_mut().unwrap().remove("ki");
        assert_eq!(err(v).column(), Some("controller.ki"));
        let mut v = base();
        v["controller"]["law"] = json!("pd");
        let e = err(v);
        assert_eq!(e.column(), Some("controller.ki"));
        assert!(e.to_string().contains("no integral action"), "{e}");
        let mut v = base();
        v["controller"].as_object_mut().unwrap().remove("rate_hz");
        assert_eq!(err(v).column(), Some("controller.rate_hz"));
        let mut v = base();
        v["controller"]["implementation"] = json!("continuous");
        assert_eq!(err(v).column(), Some("controller.rate_hz"));
        let mut v = base();
        v["controller"]["step_s"] = json!(1e-4);
        assert_eq!(err(v).column(), Some("controller.step_s"));
        let mut v = base();
        v["quantization"]["velocity_mps"] = json!(0.01);
        assert_eq!(err(v).column(), Some("quantization.velocity_mps"));
        let mut v = base();
        v["controller"]["law"] = json!("compensated");
        v["controller"]["ki"] = json!(0);
        v["controller"]["fs_plus_tilde_n"] = json!(2.0);
        assert_eq!(err(v).column(), Some("controller.fs_minus_tilde_n"));
        let mut v = base();
        v["controller"]["fs_plus_tilde_n"] = json!(2.0);
        assert_eq!(err(v).column(), Some("controller.fs_plus_tilde_n"));
    }

    #[test]
    fn physics_errors_name_the_field() {
        let mut v = base();
        v["controller"]["kp"] = json!(1e9);
        let e = err(v);
        assert_eq!(e.column(), Some("controller.kp"));
        assert!(e.to_string().contains("(0, 1e6]"), "{e}");
        let mut v = base();
        v["mass_kg"] = json!(-1.0);
        assert_eq!(err(v).column(), Some("mass_kg"));
        let mut v = base();
        v["controller"]["ki"] = json!(0.0);
        assert_eq!(err(v).column(), Some("controller.ki"));
        let mut v = base();
        v["quantization"]["position_m"] = json!(-0.1);
        assert_eq!(err(v).column(), Some("quantization.position_m"));
        let mut v = base();
        v["controller"]["force_limit_n"] = json!(0.0);
        assert_eq!(err(v).column(), Some("controller.force_limit_n"));
        let mut v = base();
        v["initial_state"]["x_m"] = json!(1e6);
        assert_eq!(err(v).column(), Some("initial_state.x_m"));
    }
}
