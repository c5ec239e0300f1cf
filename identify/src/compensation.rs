//! The robust nonlinear compensator of Chapter 5 (SPEC §3, §5.4): design of
//! its levels from the upper bounds of the static friction levels, and its
//! verification by simulation on the identified model (and on models at the
//! edges of the uncertainty).
//!
//! The compensated law (eq. 5.1, 5.4, 5.6-5.8) is PD outside the extended
//! sticking band `[x~_L, x~_H]` and the constant levels `F~s-` (for `x > 0`)
//! and `F~s+` (for `x < 0`) plus damping inside it, zero at the reference.
//! With `x~_H = -F~s-/Kp` and `x~_L = -F~s+/Kp` the law is continuous at the
//! band's edges.
//!
//! ## Design choices
//!
//! - The levels must exceed the *upper bounds* of the static levels, not the
//!   levels themselves (§5.4: "chosen to exceed the upper bounds of the
//!   estimates"; Table 5.5 used ±2.0 N for bounds of about 1.875 / -1.57 N).
//!   The margin above each bound is `max(margin_frac |bound|, min_margin_n)`,
//!   and the level is then rounded away from zero to a multiple of the
//!   output quantum, so the D/A can produce it; a margin of at least two
//!   quanta keeps a truncating D/A (the rig's `IFIX`) from dropping the level
//!   onto or below the bound.
//! - `eps` follows eq. 5.8 with the *nominal* levels:
//!   `eps+ = (F~s+ - Fs+)/Kp`, `eps- = (Fs- - F~s-)/Kp`. They differ in
//!   general; [`Compensation::eps_m`] is the smaller one (the side with the
//!   least force to spare), both are in [`Compensation::basis`].

use rayon::prelude::*;

use crate::controller::{Experiment, InitialState, Law};
use crate::error::{finite, Error, Result};
use crate::friction::FrictionModel;
use crate::simulate::{
    run_until, sticks_of, Event, EventKind, Record, SimOptions, Simulator, Trajectory,
};

/// The compensator's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Compensation {
    /// `F~s+` (N), applied for `x < 0` inside the band.
    pub fs_plus_n: f64,
    /// `F~s-` (N), applied for `x > 0` inside the band.
    pub fs_minus_n: f64,
    /// The smaller of `eps+`, `eps-` (m), eq. 5.8 with the nominal levels.
    pub eps_m: f64,
    /// `x~_L = -F~s+/Kp` (m).
    pub x_low_m: f64,
    /// `x~_H = -F~s-/Kp` (m).
    pub x_high_m: f64,
    pub kp: f64,
    /// The smaller margin of a level above its bound (N).
    pub margin_n: f64,
    /// Which bounds and levels were used, and both eps.
    pub basis: String,
}

impl Compensation {
    /// A compensator with given levels (e.g. Table 5.1's 4.3 / -4.1 N or
    /// Table 5.5's ±2.0 N), with `eps` from the nominal static levels.
    pub fn from_levels(
        fs_plus_tilde_n: f64,
        fs_minus_tilde_n: f64,
        fs_plus_level_n: f64,
        fs_minus_level_n: f64,
        kp: f64,
    ) -> Result<Self> {
        check_levels(fs_plus_level_n, fs_minus_level_n, kp)?;
        finite("fs_plus_tilde_n", fs_plus_tilde_n)?;
        finite("fs_minus_tilde_n", fs_minus_tilde_n)?;
        if fs_plus_tilde_n <= fs_plus_level_n {
            return Err(Error::param(
                "fs_plus_tilde_n",
                "a level above the static level fs_plus_level_n",
                fs_plus_tilde_n,
            ));
        }
        if fs_minus_tilde_n >= fs_minus_level_n {
            return Err(Error::param(
                "fs_minus_tilde_n",
                "a level below (more negative than) the static level fs_minus_level_n",
                fs_minus_tilde_n,
            ));
        }
        Ok(assemble(
            fs_plus_tilde_n,
            fs_minus_tilde_n,
            fs_plus_level_n,
            fs_minus_level_n,
            kp,
            (fs_plus_tilde_n - fs_plus_level_n).min(fs_minus_level_n - fs_minus_tilde_n),
            format!(
                "given levels {fs_plus_tilde_n} / {fs_minus_tilde_n} N over nominal static levels {fs_plus_level_n} / {fs_minus_level_n} N"
            ),
        ))
    }

    /// The law to run on the rig.
    pub fn law(&self) -> Law {
        Law::Compensated {
            fs_plus_tilde_n: self.fs_plus_n,
            fs_minus_tilde_n: self.fs_minus_n,
        }
    }
}

fn check_levels(fs_plus_level_n: f64, fs_minus_level_n: f64, kp: f64) -> Result<()> {
    finite("fs_plus_level_n", fs_plus_level_n)?;
    finite("fs_minus_level_n", fs_minus_level_n)?;
    finite("kp", kp)?;
    if fs_plus_level_n <= 0.0 {
        return Err(Error::param("fs_plus_level_n", "> 0", fs_plus_level_n));
    }
    if fs_minus_level_n >= 0.0 {
        return Err(Error::param("fs_minus_level_n", "< 0", fs_minus_level_n));
    }
    if kp <= 0.0 {
        return Err(Error::param("kp", "> 0", kp));
    }
    Ok(())
}

fn assemble(
    fp: f64,
    fm: f64,
    lp: f64,
    lm: f64,
    kp: f64,
    margin_n: f64,
    what: String,
) -> Compensation {
    let eps_plus = (fp - lp) / kp;
    let eps_minus = (lm - fm) / kp;
    Compensation {
        fs_plus_n: fp,
        fs_minus_n: fm,
        eps_m: eps_plus.min(eps_minus),
        x_low_m: -fp / kp,
        x_high_m: -fm / kp,
        kp,
        margin_n,
        basis: format!(
            "{what}; eps+ = {eps_plus:.6} m, eps- = {eps_minus:.6} m (eq. 5.8; eps_m is the smaller)"
        ),
    }
}

/// Options of [`design`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignOptions {
    /// Margin above each bound as a fraction of the bound's magnitude.
    pub margin_frac: f64,
    /// Smallest margin (N); at least two output quanta are always kept.
    pub min_margin_n: f64,
}

impl Default for DesignOptions {
    fn default() -> Self {
        DesignOptions {
            margin_frac: 0.02,
            min_margin_n: 0.01,
        }
    }
}

/// Designs the compensator's levels from the upper bounds of the static
/// levels (`fs_plus_bound_n >= fs_plus_level_n > 0`,
/// `fs_minus_bound_n <= fs_minus_level_n < 0`), the rig's proportional gain
/// and its output quantum (0 = none). See the module docs.
pub fn design(
    fs_plus_bound_n: f64,
    fs_minus_bound_n: f64,
    fs_plus_level_n: f64,
    fs_minus_level_n: f64,
    kp: f64,
    force_quantum_n: f64,
    options: &DesignOptions,
) -> Result<Compensation> {
    check_levels(fs_plus_level_n, fs_minus_level_n, kp)?;
    finite("fs_plus_bound_n", fs_plus_bound_n)?;
    finite("fs_minus_bound_n", fs_minus_bound_n)?;
    finite("force_quantum_n", force_quantum_n)?;
    finite("margin_frac", options.margin_frac)?;
    finite("min_margin_n", options.min_margin_n)?;
    if fs_plus_bound_n < fs_plus_level_n {
        return Err(Error::param(
            "fs_plus_bound_n",
            "an upper bound at or above fs_plus_level_n",
            fs_plus_bound_n,
        ));
    }
    if fs_minus_bound_n > fs_minus_level_n {
        return Err(Error::param(
            "fs_minus_bound_n",
            "a bound at or below (more negative than) fs_minus_level_n",
            fs_minus_bound_n,
        ));
    }
    if force_quantum_n < 0.0 {
        return Err(Error::param(
            "force_quantum_n",
            ">= 0 (0 = no quantization)",
            force_quantum_n,
        ));
    }
    if !(options.margin_frac >= 0.0 && options.margin_frac < 1.0) {
        return Err(Error::param(
            "margin_frac",
            "a fraction in [0, 1)",
            options.margin_frac,
        ));
    }
    if options.min_margin_n < 0.0 {
        return Err(Error::param("min_margin_n", ">= 0", options.min_margin_n));
    }
    let q = force_quantum_n;
    let min_margin = options.min_margin_n.max(2.0 * q);
    let level = |bound: f64| {
        let target = bound.abs() + (options.margin_frac * bound.abs()).max(min_margin);
        let l = if q > 0.0 {
            q * (target / q - 1e-9).ceil()
        } else {
            target
        };
        l.max(target - 1e-12 * target) // never below the target by more than rounding
    };
    let fp = level(fs_plus_bound_n);
    let fm = -level(fs_minus_bound_n);
    let margin = (fp - fs_plus_bound_n).min(fs_minus_bound_n - fm);
    Ok(assemble(
        fp,
        fm,
        fs_plus_level_n,
        fs_minus_level_n,
        kp,
        margin,
        format!(
            "levels above the upper bounds {fs_plus_bound_n} / {fs_minus_bound_n} N by max({} x |bound|, {min_margin} N), rounded away from zero to the {q} N output quantum; nominal static levels {fs_plus_level_n} / {fs_minus_level_n} N",
            options.margin_frac
        ),
    ))
}

/// Options of [`verify`].
#[derive(Debug, Clone, PartialEq)]
pub struct VerificationOptions {
    /// Starting positions (m), each from rest.
    pub starts_m: Vec<f64>,
    /// Simulated time of each compensated and PD run (s).
    pub duration_s: f64,
    /// Half-width of the band around the reference counted as converged
    /// (m); `None`: two position quanta, or 0.5 mm without quantization.
    pub settle_band_m: Option<f64>,
    /// Simulated time of the PID runs (s): limit cycles need several
    /// periods, and Coulomb dwell times grow as the jumps shrink.
    pub pid_duration_s: f64,
}

impl Default for VerificationOptions {
    fn default() -> Self {
        VerificationOptions {
            starts_m: vec![0.3, -0.3, 0.15, -0.15, 0.05],
            duration_s: 20.0,
            settle_band_m: None,
            pid_duration_s: 300.0,
        }
    }
}

/// One simulated run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunResult {
    pub model_label: String,
    pub x0_m: f64,
    /// Final |x| within the settle band, and at rest.
    pub converged: bool,
    /// The time after which |x| stays within the band (the first sample
    /// after the last one outside it); `None` when not converged.
    pub settling_time_s: Option<f64>,
    /// Final position (m), signed.
    pub final_error_m: f64,
    pub max_abs_force_n: f64,
    /// Sticks held by static friction (runs of controller updates at which
    /// the applied force is within the static levels in the zero band),
    /// including the final rest.
    pub sticks: usize,
}

/// PD alone: the steady-state error band and the simulated rest positions.
#[derive(Debug, Clone, PartialEq)]
pub struct PdBand {
    /// Theoretical band `[x_L, x_H]` (eq. 3.4), the envelope over the
    /// models: most negative `x_L = -Fs+/Kp`, largest `x_H = -Fs-/Kp`.
    pub x_low_m: f64,
    pub x_high_m: f64,
    pub runs: Vec<RunResult>,
    /// Largest |final position| over the runs.
    pub worst_final_error_m: f64,
}

/// PID on one model, from the first start.
#[derive(Debug, Clone, PartialEq)]
pub struct PidRun {
    pub model_label: String,
    pub x0_m: f64,
    /// Sustained cycle: at least three cycles in the run, the last two with
    /// peak-to-peak amplitudes that agree within 15 % (or two position
    /// quanta) and exceed the settle band.
    pub limit_cycle: bool,
    /// Peak-to-peak of the stick positions over the last cycle (m).
    pub peak_to_peak_m: Option<f64>,
    /// Time between the last successive sticks on the x > 0 side (s).
    pub period_s: Option<f64>,
    /// "limit cycle", "converges" or "undetermined", with the numbers.
    pub description: String,
}

/// PID with the experiment's `ki`, on every model.
#[derive(Debug, Clone, PartialEq)]
pub struct PidSummary {
    pub runs: Vec<PidRun>,
    /// Largest peak-to-peak over the models that keep cycling.
    pub worst_peak_to_peak_m: Option<f64>,
}

/// The result of [`verify`].
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    pub compensated: Vec<RunResult>,
    pub all_converged: bool,
    pub worst_final_error_m: f64,
    /// Longest settling time; `None` if any run did not converge.
    pub worst_settling_time_s: Option<f64>,
    pub pd_alone: PdBand,
    /// `None` when the experiment has `ki = 0`.
    pub pid: Option<PidSummary>,
}

fn summarize(label: &str, x0: f64, traj: &Trajectory, band: f64, alpha: f64) -> RunResult {
    let n = traj.len();
    let final_x = traj.x_m.last().copied().unwrap_or(x0);
    let at_rest = n > 0 && traj.stuck[n - 1] && traj.v_mps[n - 1].abs() <= alpha.max(1e-12);
    let converged = at_rest && final_x.abs() <= band;
    let settling_time_s = converged.then(|| match traj.x_m.iter().rposition(|x| x.abs() > band) {
        None => 0.0,
        Some(i) if i + 1 < n => traj.t_s[i + 1],
        Some(i) => traj.t_s[i],
    });
    RunResult {
        model_label: label.to_string(),
        x0_m: x0,
        converged,
        settling_time_s,
        final_error_m: final_x,
        max_abs_force_n: traj.u_n.iter().fold(0.0, |m, u| m.max(u.abs())),
        // Held sticks: maximal runs of controller updates at which static
        // friction holds the applied force. (Trajectory::sticks() also counts
        // passes through a zero band of alpha > 0, where x is held while the
        // velocity crosses it; under the compensator those are not sticks.)
        sticks: traj
            .stuck
            .iter()
            .zip(std::iter::once(&false).chain(traj.stuck.iter()))
            .filter(|(now, before)| **now && !**before)
            .count(),
    }
}

fn simulate_from(
    model: &FrictionModel,
    exp: &Experiment,
    x0: f64,
    duration_s: f64,
) -> Result<Trajectory> {
    simulate_from_until(model, exp, x0, duration_s, &mut |_| false)
}

/// [`simulate_from`], ended early where `done` says so (see
/// [`run_until`]).
fn simulate_from_until(
    model: &FrictionModel,
    exp: &Experiment,
    x0: f64,
    duration_s: f64,
    done: &mut dyn FnMut(&[Event]) -> bool,
) -> Result<Trajectory> {
    let e = exp.with_initial_state(Some(InitialState {
        x_m: x0,
        v_mps: 0.0,
    }))?;
    let mut sim = Simulator::new(model, &e);
    Ok(run_until(
        &mut sim,
        &SimOptions::new(duration_s, Record::EveryPeriod)?,
        done,
    ))
}

/// The dwelling sticks among `events`, `(t_s, x_m)`.
fn dwelling_sticks(events: &[Event]) -> Vec<(f64, f64)> {
    sticks_of(events)
        .iter()
        .filter(|(s, b)| b.is_none_or(|b| b.t_s > s.t_s))
        .map(|(s, _)| (s.t_s, s.x_m))
        .collect()
}

/// Peak to peak of each cycle among `sticks`: a stick at x > 0 and the
/// stick after it.
fn cycles_of(sticks: &[(f64, f64)]) -> Vec<f64> {
    sticks
        .windows(2)
        .filter(|w| w[0].1 > 0.0 && w[1].1 < 0.0)
        .map(|w| w[0].1 - w[1].1)
        .collect()
}

/// The cycles a PID run shows, agreeing, before it may end early.
const STEADY_CYCLES: usize = 6;

/// Whether a PID run's `events` end in a cycle that has settled: the last
/// [`STEADY_CYCLES`] peak-to-peaks within two position quanta (`q`, m) of
/// each other, and the later half of them no smaller than the earlier
/// (beyond a quarter quantum), since a cycle that still decays, as
/// Coulomb's do ever more slowly, is not yet what the run is for. Asked
/// only after a breakaway, when every stick's dwell is known. A run that
/// never settles so runs its whole time; one that does ends with the same
/// verdict, amplitude and period as its whole time gives, to the
/// quantization.
fn steady_cycle(events: &[Event], q: f64) -> bool {
    if !matches!(
        events.last().map(|e| e.kind),
        Some(EventKind::Breakaway { .. })
    ) {
        return false;
    }
    let cycles = cycles_of(&dwelling_sticks(events));
    let Some(last) = cycles
        .len()
        .checked_sub(STEADY_CYCLES)
        .map(|k| &cycles[k..])
    else {
        return false;
    };
    let (lo, hi) = last
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &c| {
            (lo.min(c), hi.max(c))
        });
    let half = STEADY_CYCLES / 2;
    let mean = |c: &[f64]| c.iter().sum::<f64>() / c.len() as f64;
    hi - lo <= 2.0 * q && mean(&last[half..]) >= mean(&last[..half]) - 0.25 * q
}

/// Describes the PID motion from its dwelling sticks.
fn pid_run(label: &str, x0: f64, traj: &Trajectory, band: f64, q: f64) -> PidRun {
    let sticks = dwelling_sticks(&traj.events);
    let plus: Vec<(f64, f64)> = sticks.iter().copied().filter(|s| s.1 > 0.0).collect();
    let cycles = cycles_of(&sticks);
    let period_s = (plus.len() >= 2).then(|| plus[plus.len() - 1].0 - plus[plus.len() - 2].0);
    let peak_to_peak_m = cycles.last().copied();
    let (limit_cycle, description) = match cycles.len() {
        0..=2 if traj.stuck.last() != Some(&true) || sticks.len() > 2 => (
            false,
            format!(
                "undetermined: {} cycles in the run, too few to tell a steady cycle from a decay",
                cycles.len()
            ),
        ),
        0..=2 => {
            let fin = traj.x_m.last().copied().unwrap_or(x0);
            (false, format!("comes to rest at x = {fin:.5} m"))
        }
        k => {
            let (prev, last) = (cycles[k - 2], cycles[k - 1]);
            let steady = (last - prev).abs() <= (0.15 * prev).max(2.0 * q);
            if steady && last > band {
                (
                    true,
                    format!(
                        "limit cycle: {last:.5} m peak to peak, period {:.3} s",
                        period_s.unwrap_or(f64::NAN)
                    ),
                )
            } else if last < prev {
                (
                    false,
                    format!("converges: peak to peak {prev:.5} m then {last:.5} m"),
                )
            } else {
                (
                    false,
                    format!(
                        "undetermined: peak to peak still growing, {prev:.5} m then {last:.5} m"
                    ),
                )
            }
        }
    };
    PidRun {
        model_label: label.to_string(),
        x0_m: x0,
        limit_cycle,
        peak_to_peak_m,
        period_s,
        description,
    }
}

/// Verifies `comp` by simulating the rig's own controller (`exp`'s
/// implementation, rate, quantization, filters and limits, with its law
/// replaced by the compensated one) on every model from every start, in
/// parallel; beside it PD alone and, if `exp` has `ki > 0`, PID.
pub fn verify(
    models: &[(String, FrictionModel)],
    exp: &Experiment,
    comp: &Compensation,
    options: &VerificationOptions,
) -> Result<Verification> {
    if models.is_empty() {
        return Err(Error::InsufficientData("no model to verify on".into()));
    }
    if options.starts_m.is_empty() {
        return Err(Error::param("starts_m", "at least one start", "[]"));
    }
    for &x in &options.starts_m {
        finite("starts_m", x)?;
    }
    if !(options.duration_s.is_finite() && options.duration_s > 0.0) {
        return Err(Error::param("duration_s", "> 0", options.duration_s));
    }
    if !(options.pid_duration_s.is_finite() && options.pid_duration_s > 0.0) {
        return Err(Error::param(
            "pid_duration_s",
            "> 0",
            options.pid_duration_s,
        ));
    }
    let q = exp.quantization.position_m;
    let band = match options.settle_band_m {
        Some(b) => {
            if !(b.is_finite() && b > 0.0) {
                return Err(Error::param("settle_band_m", "> 0", b));
            }
            b
        }
        None if q > 0.0 => 2.0 * q,
        None => 5e-4,
    };
    if (comp.kp - exp.controller.gains.kp).abs() > 1e-9 * comp.kp.abs() {
        return Err(Error::param(
            "compensation.kp",
            "the experiment's proportional gain",
            comp.kp,
        ));
    }
    let comp_exp = exp.with_law(comp.law())?;
    let pd_exp = exp.with_law(Law::Pd)?;
    let pid_exp = (exp.controller.gains.ki > 0.0)
        .then(|| exp.with_law(Law::Pid))
        .transpose()?;

    let jobs: Vec<(usize, f64)> = (0..models.len())
        .flat_map(|m| options.starts_m.iter().map(move |&x| (m, x)))
        .collect();
    let run_all = |e: &Experiment| -> Result<Vec<RunResult>> {
        jobs.par_iter()
            .map(|&(m, x0)| {
                let (label, model) = &models[m];
                let traj = simulate_from(model, e, x0, options.duration_s)?;
                Ok(summarize(label, x0, &traj, band, model.alpha_mps()))
            })
            .collect()
    };
    let compensated = run_all(&comp_exp)?;
    let pd_runs = run_all(&pd_exp)?;

    let all_converged = compensated.iter().all(|r| r.converged);
    let worst_final_error_m = compensated
        .iter()
        .fold(0.0, |m: f64, r| m.max(r.final_error_m.abs()));
    let worst_settling_time_s = if all_converged {
        compensated
            .iter()
            .filter_map(|r| r.settling_time_s)
            .reduce(f64::max)
    } else {
        None
    };
    let kp = exp.controller.gains.kp;
    let pd_alone = PdBand {
        x_low_m: models
            .iter()
            .map(|(_, m)| -m.fs_plus_n() / kp)
            .fold(f64::INFINITY, f64::min),
        x_high_m: models
            .iter()
            .map(|(_, m)| -m.fs_minus_n() / kp)
            .fold(f64::NEG_INFINITY, f64::max),
        worst_final_error_m: pd_runs
            .iter()
            .fold(0.0, |m: f64, r| m.max(r.final_error_m.abs())),
        runs: pd_runs,
    };
    let pid = match pid_exp {
        None => None,
        Some(e) => {
            let x0 = options.starts_m[0];
            let runs: Vec<PidRun> = models
                .par_iter()
                .map(|(label, model)| {
                    // Ended once the cycle has settled: a limit cycle shows
                    // its amplitude in a few periods of the time that a slow
                    // Coulomb decay needs.
                    let traj =
                        simulate_from_until(model, &e, x0, options.pid_duration_s, &mut |ev| {
                            steady_cycle(ev, q)
                        })?;
                    Ok(pid_run(label, x0, &traj, band, q))
                })
                .collect::<Result<_>>()?;
            let worst = runs
                .iter()
                .filter(|r| r.limit_cycle)
                .filter_map(|r| r.peak_to_peak_m)
                .reduce(f64::max);
            Some(PidSummary {
                runs,
                worst_peak_to_peak_m: worst,
            })
        }
    };
    Ok(Verification {
        compensated,
        all_converged,
        worst_final_error_m,
        worst_settling_time_s,
        pd_alone,
        pid,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PID run's events: per cycle, a dwelling stick at `+a`, a
    /// breakaway, a dwelling stick at `-a`, a breakaway (peak to peak `2a`).
    fn cycling(amplitudes_m: &[f64]) -> Vec<Event> {
        use crate::friction::Direction;
        let mut out = Vec::new();
        for (k, &a) in amplitudes_m.iter().enumerate() {
            let t = 4.0 * k as f64;
            for (dt, x, from, to) in [
                (0.0, a, Direction::Positive, Direction::Negative),
                (2.0, -a, Direction::Negative, Direction::Positive),
            ] {
                out.push(Event {
                    t_s: t + dt,
                    x_m: x,
                    kind: EventKind::Stick { from },
                });
                out.push(Event {
                    t_s: t + dt + 1.0,
                    x_m: x,
                    kind: EventKind::Breakaway { to, force_n: 0.0 },
                });
            }
        }
        out
    }

    #[test]
    fn a_pid_run_ends_early_only_on_a_cycle_that_has_settled() {
        let q = 2.5e-4;
        // Steady but for a quantum's jitter: settled once there are
        // STEADY_CYCLES cycles (each cycle is a stick at +a and the
        // next at -a, so the first `a` begins one).
        let steady: Vec<f64> = (0..12).map(|k| 0.01 + 0.4 * q * (k % 2) as f64).collect();
        let events = cycling(&steady);
        // The (k+1)-th cycle's peak to peak is known at its second stick.
        let cycles_known = |n_cycles: usize| &events[..4 * n_cycles];
        assert!(!steady_cycle(cycles_known(STEADY_CYCLES - 1), q));
        assert!(steady_cycle(cycles_known(STEADY_CYCLES), q));
        // Not on a stick, whose dwell is not known yet.
        assert!(!steady_cycle(&events[..4 * STEADY_CYCLES - 1], q));
        // A decay within two quanta over the cycles, but a decay: on.
        let decaying: Vec<f64> = (0..12).map(|k| 0.01 - 0.15 * q * k as f64).collect();
        assert!(!steady_cycle(&cycling(&decaying), q));
        // Wider than two quanta: on.
        let wide: Vec<f64> = (0..12).map(|k| 0.01 + 1.2 * q * (k % 2) as f64).collect();
        assert!(!steady_cycle(&cycling(&wide), q));
        // A growing cycle within two quanta is no decay.
        let growing: Vec<f64> = (0..12).map(|k| 0.01 + 0.05 * q * k as f64).collect();
        assert!(steady_cycle(&cycling(&growing), q));
    }

    #[test]
    fn design_exceeds_bounds_and_rounds_to_quanta() {
        // Table 3.1's bounds (about 1.875 / -1.57 N) on the rig's D/A.
        let c = design(
            1.875,
            -1.57,
            1.744,
            -1.439,
            20.0,
            0.0037,
            &DesignOptions::default(),
        )
        .unwrap();
        assert!(c.fs_plus_n > 1.875 + 0.0074, "{c:?}");
        assert!(c.fs_minus_n < -1.57 - 0.0074, "{c:?}");
        for l in [c.fs_plus_n, c.fs_minus_n] {
            let k = l / 0.0037;
            assert!(
                (k - k.round()).abs() < 1e-6,
                "{l} is not a multiple of the quantum"
            );
        }
        assert!((c.x_high_m + c.fs_minus_n / 20.0).abs() < 1e-15);
        assert!((c.x_low_m + c.fs_plus_n / 20.0).abs() < 1e-15);
        let eps_plus = (c.fs_plus_n - 1.744) / 20.0;
        let eps_minus = (-1.439 - c.fs_minus_n) / 20.0;
        assert!((c.eps_m - eps_plus.min(eps_minus)).abs() < 1e-15);
        assert!(c.margin_n >= 0.0074);
    }

    #[test]
    fn table_5_1_levels() {
        let c = Compensation::from_levels(4.3, -4.1, 4.2, -4.0, 20.0).unwrap();
        assert!((c.eps_m - 0.005).abs() < 1e-12);
        assert!((c.x_high_m - 0.205).abs() < 1e-12);
        assert!((c.x_low_m + 0.215).abs() < 1e-12);
    }

    #[test]
    fn design_rejects_bad_inputs_naming_the_field() {
        let o = DesignOptions::default();
        let field = |r: Result<Compensation>| match r {
            Err(Error::InvalidParameter { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(
            field(design(1.5, -1.6, 1.744, -1.439, 20.0, 0.0, &o)),
            "fs_plus_bound_n"
        );
        assert_eq!(
            field(design(1.9, -1.4, 1.744, -1.439, 20.0, 0.0, &o)),
            "fs_minus_bound_n"
        );
        assert_eq!(
            field(design(1.9, -1.6, -1.0, -1.439, 20.0, 0.0, &o)),
            "fs_plus_level_n"
        );
        assert_eq!(
            field(design(1.9, -1.6, 1.744, 1.0, 20.0, 0.0, &o)),
            "fs_minus_level_n"
        );
        assert_eq!(field(design(1.9, -1.6, 1.744, -1.439, 0.0, 0.0, &o)), "kp");
        assert_eq!(
            field(design(1.9, -1.6, 1.744, -1.439, 20.0, -0.1, &o)),
            "force_quantum_n"
        );
        assert_eq!(
            field(Compensation::from_levels(1.7, -2.0, 1.744, -1.439, 20.0)),
            "fs_plus_tilde_n"
        );
    }
}
