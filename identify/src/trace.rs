//! Analysis of a measured PID limit-cycle trace (§4.4, SPEC §5.2).
//!
//! A trace is `t, x, u` at any logging rate (the dissertation logged at
//! 8 Hz and 1000-2000 Hz), quantized and a little noisy. The analysis finds
//! the stick plateaus, and from them what a control engineer reads off the
//! plot: stick positions per side, the breakaway force per side (a second
//! estimate of Fs±), dwell times, the period, and whether the motion is a
//! sustained limit cycle or converging, hence which slip classes remain.
//!
//! The same analysis runs on simulated traces inside the fit, sampled at the
//! measured logging times, so that what logging does to the features (an
//! 8 Hz log blurs stick starts by up to 125 ms) affects both sides alike.

use crate::error::{Error, Result};
use crate::friction::{Direction, Family};

/// A measured trace, validated: at least 3 rows, finite values, time
/// strictly increasing.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    t_s: Vec<f64>,
    x_m: Vec<f64>,
    u_n: Vec<f64>,
}

impl Trace {
    pub fn new(t_s: Vec<f64>, x_m: Vec<f64>, u_n: Vec<f64>) -> Result<Self> {
        if t_s.len() != x_m.len() || t_s.len() != u_n.len() {
            return Err(Error::InsufficientData(format!(
                "columns of unequal length: t {}, x {}, u {}",
                t_s.len(),
                x_m.len(),
                u_n.len()
            )));
        }
        if t_s.len() < 3 {
            return Err(Error::InsufficientData(format!(
                "a trace needs at least 3 rows, got {}",
                t_s.len()
            )));
        }
        for (row, ((&t, &x), &u)) in t_s.iter().zip(&x_m).zip(&u_n).enumerate() {
            for (field, v) in [("t", t), ("x", x), ("u", u)] {
                if !v.is_finite() {
                    return Err(Error::InvalidRow {
                        row,
                        field,
                        message: format!("expected a finite number, got {v}"),
                    });
                }
            }
            if row > 0 && t <= t_s[row - 1] {
                return Err(Error::InvalidRow {
                    row,
                    field: "t",
                    message: format!("time must increase strictly: {t} after {}", t_s[row - 1]),
                });
            }
        }
        Ok(Trace { t_s, x_m, u_n })
    }

    pub fn t_s(&self) -> &[f64] {
        &self.t_s
    }
    pub fn x_m(&self) -> &[f64] {
        &self.x_m
    }
    pub fn u_n(&self) -> &[f64] {
        &self.u_n
    }
    pub fn len(&self) -> usize {
        self.t_s.len()
    }
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }
    pub fn duration_s(&self) -> f64 {
        self.t_s[self.t_s.len() - 1] - self.t_s[0]
    }
}

/// Which side of the reference a stick is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// x > 0: breakaway is towards negative x, under a force near Fs-.
    Plus,
    /// x < 0: breakaway towards positive x, under a force near Fs+.
    Minus,
    /// At the reference, within the rest tolerance.
    Zero,
}

/// One stick plateau.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stick {
    /// First and last logged sample at rest.
    pub start_index: usize,
    pub end_index: usize,
    /// Estimated start and end of the stick (midpoints to the neighbouring
    /// moving samples; the trace's ends where the plateau touches them).
    pub start_s: f64,
    pub end_s: f64,
    pub dwell_s: f64,
    pub x_m: f64,
    pub side: Side,
    /// Direction of the motion that ended in this stick, if seen.
    pub entered_from: Option<Direction>,
    /// Applied force at the first sample at rest.
    pub u_start_n: f64,
    /// Applied force at breakaway, extrapolated along the plateau's force
    /// ramp to the estimated breakaway time; `None` if the trace ends stuck.
    pub breakaway_force_n: Option<f64>,
}

/// Statistics over the sticks of one side.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SideStats {
    pub count: usize,
    pub mean_x_m: f64,
    pub std_x_m: f64,
    /// Over sticks with both ends inside the trace.
    pub dwell_count: usize,
    pub mean_dwell_s: f64,
    pub std_dwell_s: f64,
    pub breakaway_count: usize,
    pub mean_breakaway_n: f64,
    pub std_breakaway_n: f64,
}

/// A slip between two sticks, with the times (from breakaway) at which the
/// position crosses fixed fractions of the jump: the slip's shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slip {
    pub from_side: Side,
    pub start_s: f64,
    pub duration_s: f64,
    /// Mean applied force over the slip (N). The mass starts and ends at
    /// rest, so by the momentum balance this is also the mean slipping
    /// force over the slip: for a linear curve exactly `F_o + b·jump/T`.
    pub mean_force_n: f64,
    pub jump_m: f64,
    /// From the breakaway, per fraction of [`SLIP_FRACTIONS`]; 0 where it
    /// is not read (a slip too small to have a shape, or a fraction never
    /// crossed).
    pub fraction_times_s: [f64; SLIP_FRACTIONS.len()],
}

/// Smallest jump, in rest tolerances, whose shape (fraction crossing times)
/// is read.
pub const SHAPE_MIN_JUMP_TOLS: f64 = 10.0;

/// The fractions of the jump whose crossing times describe a slip's shape.
pub const SLIP_FRACTIONS: [f64; 6] = [0.03, 0.1, 0.3, 0.5, 0.7, 0.9];

/// The character of the motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// Sticks on alternate sides with steady amplitude and dwell.
    LimitCycle,
    /// Jumps across the origin shrink (Coulomb-like, §4.2).
    Converging,
    /// Comes to rest and stays (PD, or a PID trace that ends stuck).
    Settled,
    /// Too few sticks to tell.
    Undetermined,
}

impl Motion {
    pub fn name(self) -> &'static str {
        match self {
            Motion::LimitCycle => "limit_cycle",
            Motion::Converging => "converging",
            Motion::Settled => "settled",
            Motion::Undetermined => "undetermined",
        }
    }
}

/// The result of [`analyze`].
#[derive(Debug, Clone, PartialEq)]
pub struct TraceAnalysis {
    pub rows: usize,
    pub duration_s: f64,
    /// Median logging interval.
    pub log_interval_s: f64,
    /// Robust estimate of the position noise (m, one sigma).
    pub noise_m: f64,
    /// Largest change between samples still counted as at rest.
    pub rest_tolerance_m: f64,
    pub sticks: Vec<Stick>,
    pub slips: Vec<Slip>,
    /// Sticks at x > 0 (their breakaways estimate Fs-).
    pub plus: SideStats,
    /// Sticks at x < 0 (their breakaways estimate Fs+).
    pub minus: SideStats,
    /// Mean time between successive stick starts on the same side.
    pub period_s: Option<f64>,
    /// Peak-to-peak of stick positions over the last cycles.
    pub amplitude_pp_m: Option<f64>,
    pub motion: Motion,
    /// Slip families the motion allows (§4.3: a sustained cycle needs class U).
    pub possible_families: Vec<Family>,
    pub notes: Vec<String>,
}

impl TraceAnalysis {
    /// Breakaway estimate of Fs+ (from sticks at x < 0).
    pub fn fs_plus_breakaway_n(&self) -> Option<f64> {
        (self.minus.breakaway_count > 0).then_some(self.minus.mean_breakaway_n)
    }
    /// Breakaway estimate of Fs- (from sticks at x > 0).
    pub fn fs_minus_breakaway_n(&self) -> Option<f64> {
        (self.plus.breakaway_count > 0).then_some(self.plus.mean_breakaway_n)
    }
    pub fn side(&self, side: Side) -> &SideStats {
        match side {
            Side::Plus => &self.plus,
            _ => &self.minus,
        }
    }
}

/// Options of the analysis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AnalysisOptions {
    /// Position resolution of the log (m); 0 if unknown.
    pub position_quantum_m: f64,
    /// Minimum samples at rest that make a stick.
    pub min_stick_samples: usize,
    /// A known noise level (m); `None` estimates it from the data.
    pub noise_m: Option<f64>,
}

impl AnalysisOptions {
    pub fn for_quantum(position_quantum_m: f64) -> Self {
        AnalysisOptions {
            position_quantum_m,
            min_stick_samples: 3,
            noise_m: None,
        }
    }
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

fn mean_std(v: impl Iterator<Item = f64> + Clone) -> (usize, f64, f64) {
    let n = v.clone().count();
    if n == 0 {
        return (0, 0.0, 0.0);
    }
    let mean = v.clone().sum::<f64>() / n as f64;
    let var = if n > 1 {
        v.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64
    } else {
        0.0
    };
    (n, mean, var.sqrt())
}

/// Analyzes a trace. `options.position_quantum_m` is the rig's position
/// resolution (the rest tolerance is never below it).
pub fn analyze(trace: &Trace, options: &AnalysisOptions) -> TraceAnalysis {
    let (t, x, u) = (&trace.t_s, &trace.x_m, &trace.u_n);
    let n = t.len();
    let mut dts: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let log_interval_s = median(&mut dts);

    // Noise: at rest, successive differences are pure noise + quantization;
    // most of a stick-slip trace is at rest, so their median is a robust
    // scale. For white noise of sigma s, |dx| has median 0.954 s.
    let q = options.position_quantum_m;
    let min_samples = options.min_stick_samples.max(2);
    let tolerance = |sigma: f64| {
        // At rest, successive samples differ by noise and at most one
        // quantum; 4.5 sigma of a difference (sqrt 2 sigma) keeps false
        // motion rare.
        (1.01 * q)
            .max(4.5 * std::f64::consts::SQRT_2 * sigma)
            .max(1e-12)
    };
    let (noise_m, rest_tol, sticks) = match options.noise_m {
        Some(sigma) => {
            let tol = tolerance(sigma);
            (
                sigma,
                tol,
                find_sticks(t, x, u, tol, min_samples, log_interval_s),
            )
        }
        None => {
            let mut d: Vec<f64> = x.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
            let from_median = median(&mut d) / 0.954;
            let sigma = if q > 0.0 {
                // Quantized noise below a quantum makes most differences
                // exactly 0: the median says nothing. The rms of the small
                // differences (at rest: noise flipping between levels) does.
                let small: Vec<f64> = d.iter().copied().filter(|&v| v <= 3.0 * q).collect();
                let rms =
                    (small.iter().map(|v| v * v).sum::<f64>() / small.len().max(1) as f64).sqrt();
                from_median.max(rms / std::f64::consts::SQRT_2)
            } else {
                from_median
            };
            let tol = tolerance(sigma);
            (
                sigma,
                tol,
                find_sticks(t, x, u, tol, min_samples, log_interval_s),
            )
        }
    };

    // Slips between consecutive sticks.
    let mut slips = Vec::new();
    for w in sticks.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let jump = b.x_m - a.x_m;
        if jump.abs() <= rest_tol {
            continue;
        }
        let start = a.end_s;
        let mut ft = [0.0; SLIP_FRACTIONS.len()];
        // A slip of a few rest tolerances has no shape to read: its
        // fraction crossings are quantization steps (and a creeping end of
        // a converging motion is not even one slip).
        let shaped = jump.abs() >= SHAPE_MIN_JUMP_TOLS * rest_tol;
        for (k, f) in SLIP_FRACTIONS.iter().enumerate().filter(|_| shaped) {
            let target = a.x_m + f * jump;
            ft[k] = crossing_time(t, x, a.end_index, b.start_index, target, jump > 0.0)
                .map_or(0.0, |tc| tc - start);
        }
        let end = b.start_s;
        let (mut su, mut nu) = (0.0, 0usize);
        for k in a.end_index..=b.start_index.min(n - 1) {
            if t[k] >= start && t[k] <= end {
                su += u[k];
                nu += 1;
            }
        }
        let mean_force_n = if nu > 0 {
            su / nu as f64
        } else {
            0.5 * (u[a.end_index] + u[b.start_index.min(n - 1)])
        };
        slips.push(Slip {
            from_side: a.side,
            start_s: start,
            duration_s: b.start_s - start,
            mean_force_n,
            jump_m: jump,
            fraction_times_s: ft,
        });
    }

    let side_stats = |side: Side| {
        let s = sticks.iter().filter(|s| s.side == side);
        let (count, mean_x_m, std_x_m) = mean_std(s.clone().map(|s| s.x_m));
        let closed = s
            .clone()
            .filter(|s| s.start_index > 0 && s.breakaway_force_n.is_some());
        let (dwell_count, mean_dwell_s, std_dwell_s) = mean_std(closed.map(|s| s.dwell_s));
        let (breakaway_count, mean_breakaway_n, std_breakaway_n) =
            mean_std(s.filter_map(|s| s.breakaway_force_n));
        SideStats {
            count,
            mean_x_m,
            std_x_m,
            dwell_count,
            mean_dwell_s,
            std_dwell_s,
            breakaway_count,
            mean_breakaway_n,
            std_breakaway_n,
        }
    };
    let plus = side_stats(Side::Plus);
    let minus = side_stats(Side::Minus);

    let mut notes = Vec::new();
    let period_s = {
        let mut periods = Vec::new();
        for side in [Side::Plus, Side::Minus] {
            let starts: Vec<f64> = sticks
                .iter()
                .filter(|s| s.side == side && s.start_index > 0)
                .map(|s| s.start_s)
                .collect();
            periods.extend(starts.windows(2).map(|w| w[1] - w[0]));
        }
        (!periods.is_empty()).then(|| periods.iter().sum::<f64>() / periods.len() as f64)
    };

    let (motion, amplitude_pp_m) = classify(&sticks, rest_tol, &mut notes);
    let possible_families = match motion {
        Motion::LimitCycle => Family::ALL.into_iter().filter(|f| f.in_class_u()).collect(),
        Motion::Converging => {
            notes.push(
                "converging jumps are what Coulomb friction gives under PID (§4.2); a class-U model still approaching a smaller cycle is not excluded"
                    .into(),
            );
            Family::ALL.to_vec()
        }
        Motion::Settled | Motion::Undetermined => Family::ALL.to_vec(),
    };
    if motion == Motion::LimitCycle {
        notes.push("a sustained limit cycle under PID needs a slipping force in class U (eq. 4.10): not Coulomb".into());
    }
    if log_interval_s > 0.05 {
        notes.push(format!(
            "logged at {:.1} Hz: stick times and breakaway forces are interpolated between samples",
            1.0 / log_interval_s
        ));
    }
    TraceAnalysis {
        rows: n,
        duration_s: trace.duration_s(),
        log_interval_s,
        noise_m,
        rest_tolerance_m: rest_tol,
        sticks,
        slips,
        plus,
        minus,
        period_s,
        amplitude_pp_m,
        motion,
        possible_families,
        notes,
    }
}

/// Stick plateaus: maximal runs whose spread stays within `rest_tol`.
fn find_sticks(
    t: &[f64],
    x: &[f64],
    u: &[f64],
    rest_tol: f64,
    min_samples: usize,
    log_interval_s: f64,
) -> Vec<Stick> {
    let n = t.len();
    let mut sticks = Vec::new();
    // How long the motion took to cross one more band of `rest_tol` beyond
    // the plateau at `level`, just before sample `a` (`dir` the direction it
    // came in) or just after sample `b`: the local pace of the motion.
    // Only the motion adjoining the plateau counts: the search gives up
    // where the samples leave the band on the other side.
    let pace = |a: usize, b: usize, level: f64, dir: f64| {
        let cross = |d: f64| {
            if d >= 1.5 * rest_tol {
                Some(true)
            } else if d < -rest_tol {
                Some(false)
            } else {
                None
            }
        };
        let before = (0..a)
            .rev()
            .find_map(|k| cross(dir * (level - x[k])).map(|c| (c, k)))
            .and_then(|(c, k)| c.then(|| t[a] - t[k]));
        let after = (b + 1..n)
            .find_map(|k| cross(dir * (x[k] - level)).map(|c| (c, k)))
            .and_then(|(c, k)| c.then(|| t[k] - t[b]));
        before.unwrap_or(0.0).max(after.unwrap_or(0.0))
    };
    // A slow passage (the start or end of a slip, or the creeping tail of a
    // converging transient, where the mass moves less than the tolerance
    // for a while) goes in and out in the same direction; a stick that ends
    // one motion and starts the next usually reverses. A plateau entered
    // and left in one direction is a passage unless it lasts well beyond
    // the time the motion either side of it takes to cross a band, and
    // beyond what slow slipping can (a fixed floor, for the fast slips of
    // a limit cycle whose pace a slow log cannot resolve).
    let passage = |a: usize, b: usize, level: f64| {
        let dir_in = (a > 0).then(|| (level - x[a - 1]).signum());
        let dir_out = (b + 1 < n).then(|| (x[b + 1] - level).signum());
        match (dir_in, dir_out) {
            (Some(d), Some(o)) if d == o => {
                let floor = (0.2f64).max(3.0 * log_interval_s);
                t[b] - t[a] < floor.max(3.0 * pace(a, b, level, d))
            }
            _ => false,
        }
    };
    let mut i = 0;
    while i < n {
        let (mut lo, mut hi) = (x[i], x[i]);
        let mut j = i + 1;
        while j < n {
            let (l2, h2) = (lo.min(x[j]), hi.max(x[j]));
            if h2 - l2 > rest_tol {
                break;
            }
            lo = l2;
            hi = h2;
            j += 1;
        }
        let end = j - 1;
        if end + 1 - i >= min_samples {
            let level = 0.5 * (lo + hi);
            let is_passage = passage(i, end, level);
            // A noise spike splits a stick in two: rejoin pieces at one
            // level, unless the second is a passage (the creep that leaves
            // the stick).
            let rejoin = sticks
                .last()
                .filter(|s: &&Stick| {
                    s.end_index + 3 >= i && (s.x_m - level).abs() <= rest_tol && !is_passage
                })
                .map(|s| s.start_index);
            if let Some(first) = rejoin {
                sticks.pop();
                sticks.push(make_stick(t, x, u, first, end, rest_tol, log_interval_s));
            } else if !is_passage {
                sticks.push(make_stick(t, x, u, i, end, rest_tol, log_interval_s));
            }
            i = end + 1;
        } else {
            i += 1;
        }
    }

    sticks
}

fn make_stick(
    t: &[f64],
    x: &[f64],
    u: &[f64],
    i: usize,
    end: usize,
    tol: f64,
    log_interval_s: f64,
) -> Stick {
    let n = t.len();
    let mut xs: Vec<f64> = x[i..=end].to_vec();
    let xm = median(&mut xs);
    let mut start_s = if i > 0 { 0.5 * (t[i - 1] + t[i]) } else { t[0] };
    let departure = rest_edge(t, x, i, end, xm, tol, true);
    let mut end_s = match (&departure, end + 1 < n) {
        (Some(d), _) => d.at_s,
        (None, true) => 0.5 * (t[end] + t[end + 1]),
        (None, false) => t[end],
    };
    let side = if xm > tol {
        Side::Plus
    } else if xm < -tol {
        Side::Minus
    } else {
        Side::Zero
    };
    let entered_from = (i > 0).then(|| {
        if x[i] > x[i - 1] {
            Direction::Positive
        } else {
            Direction::Negative
        }
    });
    // A stop of a sample or two is a reversal: the force already exceeded
    // the far static level when the mass stopped, so the force as it leaves
    // says nothing about that level.
    //
    // So is a plateau whose arrival and departure, each timed from its
    // parabola, meet: the mass decelerated into the noise band and came
    // back out without resting, however long the band makes it look. Told
    // by its apparent dwell alone, a turn's reading would come and go as a
    // parameter moves that dwell across the bound.
    let met = match (rest_edge(t, x, i, end, xm, tol, false), &departure) {
        (Some(a), Some(d)) => d.at_s - a.at_s < 0.5 * (a.band_s + d.band_s),
        _ => false,
    };
    let reversal = end_s - start_s < 3.0 * log_interval_s || met;
    if reversal && i > 0 && end + 1 < n {
        // No rest to leave: the motion's turning point, from a parabola
        // through the samples on both sides, times it without the noise
        // that one-sided timing picks up.
        if let Some(ta) = apex_time(t, x, i.saturating_sub(4), (end + 4).min(n - 1)) {
            let ta = ta.clamp(t[i - 1], t[end + 1]);
            start_s = ta;
            end_s = ta;
        }
    }
    let breakaway_force_n = (end + 1 < n && !reversal).then(|| {
        // The force ramps while stuck (integral action, exactly linear once
        // the controller has settled): fit the ramp over the plateau up to
        // the departure and read it there.
        let last = (i..=end).rev().find(|&k| t[k] < end_s).unwrap_or(end);
        let k0 = last.saturating_sub(40).max(i + 1).min(last);
        let mut ramp = LineFit::default();
        for k in k0..=last {
            ramp.push(t[k] - t[last], u[k]);
        }
        ramp.fit()
            .map_or(u[last], |(slope, icpt)| icpt + slope * (end_s - t[last]))
    });
    Stick {
        start_index: i,
        end_index: end,
        start_s,
        end_s,
        dwell_s: end_s - start_s,
        x_m: xm,
        side,
        entered_from,
        u_start_n: u[i],
        breakaway_force_n,
    }
}

/// The time of the extremum of a least-squares parabola through samples
/// `a..=b` (`None` if it is not one).
fn apex_time(t: &[f64], x: &[f64], a: usize, b: usize) -> Option<f64> {
    if b < a + 2 {
        return None;
    }
    let t0 = t[a];
    // Normal equations of x = c0 + c1 τ + c2 τ², τ = t - t0.
    let mut m = [[0.0f64; 3]; 3];
    let mut r = [0.0f64; 3];
    for k in a..=b {
        let tau = t[k] - t0;
        let p = [1.0, tau, tau * tau];
        for (row, pr) in m.iter_mut().zip(p) {
            for (cell, pc) in row.iter_mut().zip(p) {
                *cell += pr * pc;
            }
        }
        for (rr, pr) in r.iter_mut().zip(p) {
            *rr += pr * x[k];
        }
    }
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-300 {
        return None;
    }
    // Cramer's rule for c1 and c2.
    let with = |col: usize| {
        let mut mm = m;
        for (row, rv) in mm.iter_mut().zip(r) {
            row[col] = rv;
        }
        det(&mm) / d
    };
    let (c1, c2) = (with(1), with(2));
    (c2 != 0.0).then(|| t0 - c1 / (2.0 * c2))
}

/// An edge of a plateau, timed by [`rest_edge`].
struct RestEdge {
    at_s: f64,
    /// How long the motion took to cross the noise band from rest: the
    /// resolution of the time.
    band_s: f64,
}

/// A least-squares line `y = c0 + c1 τ`, accumulated a sample at a time.
#[derive(Default)]
struct LineFit {
    m: f64,
    st: f64,
    sy: f64,
    stt: f64,
    sty: f64,
}

impl LineFit {
    fn push(&mut self, tau: f64, y: f64) {
        self.m += 1.0;
        self.st += tau;
        self.sy += y;
        self.stt += tau * tau;
        self.sty += tau * y;
    }

    /// Slope and intercept; `None` unless the samples fix a line.
    fn fit(&self) -> Option<(f64, f64)> {
        let den = self.m * self.stt - self.st * self.st;
        if self.m < 2.0 || den <= 0.0 {
            return None;
        }
        let slope = (self.m * self.sty - self.st * self.sy) / den;
        Some((slope, (self.sy - slope * self.st) / self.m))
    }
}

/// When the mass left the plateau at `level` that ends at sample `end`
/// (`leaving`), or reached the one that starts at sample `i`.
///
/// From rest under a nearly constant net force the departure is a parabola,
/// `|x - level| = a (t - t0)^2 / 2`, so `sqrt|x - level|` is a line in t
/// that crosses zero at t0; an arrival is the same run backwards. Fitting
/// it to the nearest moving samples (clear of the noise, before the
/// controller's response bends the motion) gives a time that does not move
/// with the noise level or the logging rate, as the last sample inside the
/// rest tolerance does. `None` when fewer than two samples qualify (slow
/// logging), the motion turns before it clears the noise, or the line is
/// not a departure from rest (a creep's): then the midpoint rule.
fn rest_edge(
    t: &[f64],
    x: &[f64],
    i: usize,
    end: usize,
    level: f64,
    tol: f64,
    leaving: bool,
) -> Option<RestEdge> {
    let n = t.len();
    let (anchor, first) = if leaving {
        (end, end + 1)
    } else {
        (i, i.checked_sub(1)?)
    };
    if first >= n || end + 1 >= n {
        return None;
    }
    let dir = (x[first] - level).signum();
    let (lo, hi) = (1.5 * tol, 6.0 * tol);
    let mut parabola = LineFit::default();
    // The farthest the motion has got.
    let mut prev = f64::NEG_INFINITY;
    // Only a slip that runs on past `hi` is a departure from rest under a
    // steady force: a small one (the creeping tail of a converging
    // transient) turns under the controller's response before it leaves the
    // noise, and a line through its few samples points anywhere.
    let mut cleared = false;
    let mut next = Some(first);
    while let Some(k) = next {
        next = if leaving {
            (k + 1 < n).then_some(k + 1)
        } else {
            k.checked_sub(1)
        };
        let d = dir * (x[k] - level);
        if d > hi {
            cleared = true;
            break;
        }
        // A turn, not the noise flipping a sample back by a quantum.
        if d < prev - tol {
            break;
        }
        prev = prev.max(d);
        if d >= lo {
            // Time away from the plateau, positive on both sides.
            let tau = (t[k] - t[anchor]).abs();
            parabola.push(tau, d.sqrt());
        }
    }
    if !cleared {
        return None;
    }
    let (slope, icpt) = parabola.fit().filter(|&(slope, _)| slope > 0.0)?;
    let (back, band_s) = (icpt / slope, lo.sqrt() / slope);
    // Until its last sample at rest the mass had moved less than `lo`,
    // which takes it `band_s` from rest: a line that puts the edge further
    // back (a creep's, bent the other way) is not this motion's parabola.
    let gap = if leaving {
        t[end + 1] - t[end]
    } else {
        t[i] - t[i - 1]
    };
    if back > 1.5 * band_s + gap {
        return None;
    }
    let at_s = if leaving {
        (t[end] - back).clamp(t[i], t[end + 1])
    } else {
        (t[i] + back).clamp(t[i - 1], t[end])
    };
    Some(RestEdge { at_s, band_s })
}

/// Time at which x crosses `target` between samples `a` and `b`, by linear
/// interpolation (x is monotone during a slip, up to noise).
fn crossing_time(
    t: &[f64],
    x: &[f64],
    a: usize,
    b: usize,
    target: f64,
    rising: bool,
) -> Option<f64> {
    for k in a..b.min(t.len() - 1) {
        let (x0, x1) = (x[k], x[k + 1]);
        let crossed = if rising {
            x0 < target && x1 >= target
        } else {
            x0 > target && x1 <= target
        };
        if crossed {
            let f = (target - x0) / (x1 - x0);
            return Some(t[k] + f * (t[k + 1] - t[k]));
        }
    }
    None
}

fn classify(sticks: &[Stick], tol: f64, notes: &mut Vec<String>) -> (Motion, Option<f64>) {
    if sticks.is_empty() {
        notes.push("no stick plateau found".into());
        return (Motion::Undetermined, None);
    }
    let last = sticks[sticks.len() - 1];
    let alternating: Vec<&Stick> = sticks.iter().filter(|s| s.side != Side::Zero).collect();
    if alternating.len() < 4 {
        if last.breakaway_force_n.is_none() && last.end_index + 1 - last.start_index >= 3 {
            return (Motion::Settled, None);
        }
        notes.push(format!(
            "{} sticks off the reference: too few to tell a cycle",
            alternating.len()
        ));
        return (Motion::Undetermined, None);
    }
    // Compare the amplitude of the last cycle with that of earlier ones.
    let amp = |w: &[&Stick]| {
        w.iter().map(|s| s.x_m).fold(f64::NEG_INFINITY, f64::max)
            - w.iter().map(|s| s.x_m).fold(f64::INFINITY, f64::min)
    };
    let k = alternating.len();
    let recent = amp(&alternating[k - 2..]);
    let earlier = amp(&alternating[k.saturating_sub(4)..k - 2]);
    let first = amp(&alternating[..2]);
    let amplitude = Some(recent);
    // Steady: the last two half-cycles match the two before within a few
    // rest tolerances and 15 %.
    let steady = (recent - earlier).abs() <= (0.15 * earlier).max(4.0 * tol);
    if steady && recent > 2.0 * tol {
        (Motion::LimitCycle, amplitude)
    } else if recent < earlier || recent < first {
        (Motion::Converging, amplitude)
    } else {
        notes.push("stick amplitude grows: the trace may start below its limit cycle".into());
        (Motion::LimitCycle, amplitude)
    }
}
