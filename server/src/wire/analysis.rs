//! The trace analysis document (docs/formats.md): what a trace upload answers and
//! what a fit result carries as `analysis`.

use identify::trace::{Motion, Side, SideStats, TraceAnalysis};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::model::FamilyDto;

/// Where a stick rests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum SideDto {
    /// x > 0 (its breakaways estimate Fs-).
    Plus,
    /// x < 0 (its breakaways estimate Fs+).
    Minus,
    /// At the reference, within the rest tolerance.
    Zero,
}

impl From<Side> for SideDto {
    fn from(s: Side) -> Self {
        match s {
            Side::Plus => SideDto::Plus,
            Side::Minus => SideDto::Minus,
            Side::Zero => SideDto::Zero,
        }
    }
}

/// The character of the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum MotionDto {
    LimitCycle,
    Converging,
    Settled,
    Undetermined,
}

impl From<Motion> for MotionDto {
    fn from(m: Motion) -> Self {
        match m {
            Motion::LimitCycle => MotionDto::LimitCycle,
            Motion::Converging => MotionDto::Converging,
            Motion::Settled => MotionDto::Settled,
            Motion::Undetermined => MotionDto::Undetermined,
        }
    }
}

/// Statistics over the sticks of one side.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize, ToSchema)]
pub struct SideStatsDto {
    pub sticks: usize,
    pub mean_x_m: f64,
    pub std_x_m: f64,
    /// Sticks with both ends inside the trace.
    pub dwells: usize,
    pub mean_dwell_s: f64,
    pub std_dwell_s: f64,
    pub breakaways: usize,
    pub mean_breakaway_n: f64,
    pub std_breakaway_n: f64,
}

impl From<&SideStats> for SideStatsDto {
    fn from(s: &SideStats) -> Self {
        SideStatsDto {
            sticks: s.count,
            mean_x_m: s.mean_x_m,
            std_x_m: s.std_x_m,
            dwells: s.dwell_count,
            mean_dwell_s: s.mean_dwell_s,
            std_dwell_s: s.std_dwell_s,
            breakaways: s.breakaway_count,
            mean_breakaway_n: s.mean_breakaway_n,
            std_breakaway_n: s.std_breakaway_n,
        }
    }
}

/// One stick plateau.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StickDto {
    pub start_s: f64,
    pub end_s: f64,
    pub dwell_s: f64,
    pub x_m: f64,
    pub side: SideDto,
    /// Applied force at breakaway; null if the trace ends stuck.
    pub breakaway_force_n: Option<f64>,
}

/// A slip between two sticks. It starts and ends at rest, so its mean
/// applied force is its mean slipping force (`F_o + b·jump/T` for a linear curve).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SlipDto {
    pub from_side: SideDto,
    pub start_s: f64,
    pub duration_s: f64,
    pub jump_m: f64,
    pub mean_force_n: f64,
}

/// Trace analysis (docs/formats.md): stick intervals, stick positions and breakaway
/// forces per side, dwell times, period, limit cycle or converging, possible
/// slip classes.
// `remote = "Self"`: the derives become inherent functions, and the trait
// impls below wrap them, so that an analysis stored before `breakaway_plus`
// existed reads with it filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(remote = "Self")]
pub struct TraceAnalysisDto {
    pub rows: usize,
    pub duration_s: f64,
    /// Median logging interval.
    pub log_interval_s: f64,
    /// Robust estimate of the position noise (m, one sigma).
    pub noise_m: f64,
    /// Largest change between samples still counted as at rest (m).
    pub rest_tolerance_m: f64,
    pub motion: MotionDto,
    /// Slip families the motion allows (a sustained cycle needs class U).
    pub possible_families: Vec<FamilyDto>,
    /// Mean time between successive stick starts on the same side.
    pub period_s: Option<f64>,
    /// Peak-to-peak of stick positions over the last cycles.
    pub amplitude_pp_m: Option<f64>,
    /// Mean breakaway reading of Fs+ (sticks at x < 0), if any.
    pub fs_plus_breakaway_n: Option<f64>,
    /// Mean breakaway reading of Fs- (sticks at x > 0), if any.
    pub fs_minus_breakaway_n: Option<f64>,
    /// The sticks that break away towards +x (they rest at x < 0): their
    /// `mean_breakaway_n` reads `Fs+` and is positive, as `fs_plus_breakaway_n`.
    #[serde(default)]
    pub breakaway_plus: SideStatsDto,
    /// The sticks that break away towards -x (they rest at x > 0): their
    /// `mean_breakaway_n` reads `Fs-` and is negative.
    #[serde(default)]
    pub breakaway_minus: SideStatsDto,
    /// Deprecated (named by where the sticks rest, not by the direction of
    /// breakaway): the sticks at x > 0, i.e. `breakaway_minus`. Removed in the next release.
    pub stick_plus: SideStatsDto,
    /// Deprecated: the sticks at x < 0, i.e. `breakaway_plus`. Removed in the next release.
    pub stick_minus: SideStatsDto,
    pub sticks: Vec<StickDto>,
    pub slips: Vec<SlipDto>,
    pub notes: Vec<String>,
}

impl From<&TraceAnalysis> for TraceAnalysisDto {
    fn from(a: &TraceAnalysis) -> Self {
        TraceAnalysisDto {
            rows: a.rows,
            duration_s: a.duration_s,
            log_interval_s: a.log_interval_s,
            noise_m: a.noise_m,
            rest_tolerance_m: a.rest_tolerance_m,
            motion: a.motion.into(),
            possible_families: a.possible_families.iter().map(|&f| f.into()).collect(),
            period_s: a.period_s,
            amplitude_pp_m: a.amplitude_pp_m,
            fs_plus_breakaway_n: a.fs_plus_breakaway_n(),
            fs_minus_breakaway_n: a.fs_minus_breakaway_n(),
            breakaway_plus: (&a.minus).into(),
            breakaway_minus: (&a.plus).into(),
            stick_plus: (&a.plus).into(),
            stick_minus: (&a.minus).into(),
            sticks: a
                .sticks
                .iter()
                .map(|s| StickDto {
                    start_s: s.start_s,
                    end_s: s.end_s,
                    dwell_s: s.dwell_s,
                    x_m: s.x_m,
                    side: s.side.into(),
                    breakaway_force_n: s.breakaway_force_n,
                })
                .collect(),
            slips: a
                .slips
                .iter()
                .map(|s| SlipDto {
                    from_side: s.from_side.into(),
                    start_s: s.start_s,
                    duration_s: s.duration_s,
                    jump_m: s.jump_m,
                    mean_force_n: s.mean_force_n,
                })
                .collect(),
            notes: a.notes.clone(),
        }
    }
}

impl Serialize for TraceAnalysisDto {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        TraceAnalysisDto::serialize(self, s)
    }
}

impl<'de> Deserialize<'de> for TraceAnalysisDto {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut a = TraceAnalysisDto::deserialize(d)?;
        // The same sticks under both names, whichever the document had.
        a.breakaway_plus = a.stick_minus.clone();
        a.breakaway_minus = a.stick_plus.clone();
        Ok(a)
    }
}
