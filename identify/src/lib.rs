//! # identify: the numerical core of stickslip
//!
//! Pure, synchronous, deterministic: no I/O, no async, no wire formats.
//!
//! Key types and how data flows between them:
//!
//! - [`static_friction::StickingLimit`] rows → [`static_friction::estimate`]
//!   → [`static_friction::StaticFrictionEstimate`] (Fs+, Fs- with bounds).
//! - [`trace::Trace`] + [`controller::Experiment`] → [`trace::analyze`] →
//!   [`trace::TraceAnalysis`] (stick events, breakaway forces, dwell, period).
//! - [`friction::FrictionModel`] + [`controller::Experiment`] →
//!   [`simulate::simulate`] → [`simulate::Trajectory`] (the event-driven rig
//!   simulator that never misses a stick).
//! - Trace + experiment + static estimate → [`fit::fit`] (simulator inside an
//!   argmin Nelder-Mead search) → [`fit::FitReport`] with the model.
//! - Model + bounds → [`compensation::design`] and [`compensation::verify`]
//!   (Chapter 5); model + PID gains → [`limit_cycle::predict`] (§4.3).

// `!(x > 0.0)` is how this crate rejects NaN together with the out-of-range
// values: the "partial_cmp" spelling clippy suggests would hide that.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod compensation;
pub mod controller;
pub mod error;
pub mod fit;
pub mod friction;
pub mod limit_cycle;
pub mod plant;
pub mod simulate;
pub mod static_friction;
pub mod stats;
pub mod synthetic;
pub mod trace;

pub use error::{Error, Result};
