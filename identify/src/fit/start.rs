//! Where the searches start: a coarse grid over each family's slipping
//! curve, scored per direction of breakaway.
//!
//! A slip towards +x is shaped by the positive curve alone (the negative
//! one enters only through a turn), so one grid point scores both
//! directions at once and the best point of each direction combines into
//! one start: a grid of `n` points searches `n²` combinations.

use rayon::prelude::*;

use crate::controller::Experiment;
use crate::friction::{Direction, Family};

use super::batch::granted_in_order;
use super::objective::{residuals, sum_sq, Shots, Stop};
use super::params::{Kind, Spec};
use super::shots::Measured;

/// Per direction: the shape parameters of one grid point, in the order of
/// [`Kind`]s of that direction (`F0Frac`, `DropFrac`, `V0`, `B`, as the
/// family has them).
fn grid(family: Family) -> Vec<[f64; 4]> {
    const B: [f64; 6] = [0.05, 0.3, 1.5, 5.0, 15.0, 40.0];
    let mut g = Vec::new();
    match family {
        Family::Coulomb => {
            for b in [0.02, 0.05, 0.15, 0.4, 1.0, 2.5, 6.0, 15.0, 40.0] {
                g.push([1.0, 0.0, 0.0, b]);
            }
        }
        Family::Stiction => {
            for f0 in [0.35, 0.5, 0.62, 0.72, 0.8, 0.87, 0.93, 0.97] {
                for b in B {
                    g.push([f0, 0.0, 0.0, b]);
                }
            }
        }
        Family::Exponential => {
            for drop in [0.08, 0.2, 0.35, 0.5, 0.7] {
                for v0 in [0.01, 0.04, 0.15, 0.4] {
                    for b in B {
                        g.push([1.0, drop, v0, b]);
                    }
                }
            }
        }
        Family::General => {
            for f0 in [0.6, 0.8, 0.93] {
                for drop in [0.1, 0.3] {
                    for v0 in [0.02, 0.1] {
                        for b in [0.1, 1.0, 5.0, 20.0] {
                            g.push([f0, drop, v0, b]);
                        }
                    }
                }
            }
        }
    }
    g
}

/// Where the grid puts a fitted static level, relative to the centre of its
/// range (the level the breakaway readings point to). The readings can be
/// off by a few per cent (a creeping breakaway, the noise's kicks), and
/// Coulomb's slips, which leave the plateau at the slipping level itself,
/// change shape so fast with Fs that a search started on the wrong side of
/// the right level can stall.
const FS_OFFSETS: [f64; 3] = [0.0, -0.04, 0.04];

/// `z` with both directions' shape parameters set from `plus` and `minus`
/// (the fifth entry: the static level's offset from its centre, as a
/// fraction of it).
fn z_for(spec: &Spec, plus: &[f64; 5], minus: &[f64; 5]) -> Vec<f64> {
    spec.params
        .iter()
        .map(|p| {
            let g = if p.kind.direction() == Direction::Positive {
                plus
            } else {
                minus
            };
            let v = match p.kind {
                Kind::Fs(_) => 0.5 * (p.lo + p.hi) * (1.0 + g[4]),
                Kind::F0Frac(_) => g[0],
                Kind::DropFrac(_) => g[1],
                Kind::V0(_) => g[2],
                Kind::B(_) => g[3],
            };
            p.z_inside(v)
        })
        .collect()
}

/// The grid points' indices, best first by one direction's score.
fn ranked(scores: &[(f64, f64)], pick: fn(&(f64, f64)) -> f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| pick(&scores[a]).total_cmp(&pick(&scores[b])));
    idx
}

/// The best starts of `spec`'s family, best first: each direction's best
/// grid point combined, then the runners-up. Returns the starts and the
/// number of cost evaluations the scan spent.
///
/// Every shape of the grid is scored at the level the breakaway readings
/// point to, and only the best of them at the levels beside it: which
/// shapes fit a trace hardly depends on a level a few per cent off, and
/// scoring every shape at every level spent a third of an exponential
/// search on its grid.
///
/// Each point is scored on every other slip of each direction
/// ([`Shots::Sampled`], where a direction has enough of them): ranking grid
/// points takes the shape the slips share, not each slip, and the scan
/// costs half (on the recovery sweep's seeds 11-16 the stiction and Coulomb
/// fits came out the same to the digit, and one exponential fit of six
/// ended 23 lower in chi-square).
///
/// At most `limit` grid points are scored at the first level (every
/// `n`-th, when the grid is larger), each only if `spend` grants it an
/// evaluation.
pub(crate) fn starts(
    m: &Measured,
    exp: &Experiment,
    spec: &Spec,
    count: usize,
    limit: usize,
    spend: &(dyn Fn() -> bool + Sync),
    stop: &Stop,
) -> (Vec<Vec<f64>>, u64) {
    let fitted_fs = spec.params.iter().any(|p| matches!(p.kind, Kind::Fs(_)));
    let offsets: &[f64] = if fitted_fs {
        &FS_OFFSETS
    } else {
        &FS_OFFSETS[..1]
    };
    let shapes = grid(spec.family);
    let mut spent = 0u64;
    // Each point's two half-costs, the points granted in order and then
    // scored side by side (a refused one scores nothing).
    let mut score_all = |ps: &[[f64; 5]]| -> Vec<(f64, f64)> {
        let n = granted_in_order(spend, ps.len());
        spent += n as u64;
        let mut out: Vec<(f64, f64)> = ps[..n]
            .par_iter()
            .map(|p| {
                let Ok(model) = spec.model(&z_for(spec, p, p)) else {
                    return (f64::INFINITY, f64::INFINITY);
                };
                let half = |d| {
                    residuals(m, exp, &model, Shots::Sampled(d), stop)
                        .map_or(f64::INFINITY, |r| sum_sq(&r))
                };
                (half(Direction::Positive), half(Direction::Negative))
            })
            .collect();
        out.resize(ps.len(), (f64::INFINITY, f64::INFINITY));
        out
    };
    // Every shape at the level the readings point to, and the other levels
    // for the shapes that score best there (per direction, twice as many
    // as the starts), unless the grid is so small that scoring it whole
    // costs no more.
    let refined = 2 * count;
    let offset_all = shapes.len() <= 2 * refined;
    let first: Vec<[f64; 5]> = shapes
        .iter()
        .flat_map(|p| {
            let n = if offset_all { offsets.len() } else { 1 };
            offsets[..n]
                .iter()
                .map(move |&o| [p[0], p[1], p[2], p[3], o])
        })
        .collect();
    let stride = first.len().div_ceil(limit.max(1)).max(1);
    let mut g: Vec<[f64; 5]> = first.into_iter().step_by(stride).collect();
    let mut scores: Vec<(f64, f64)> = score_all(&g);
    if !offset_all {
        let mut chosen = ranked(&scores, |s| s.0);
        chosen.truncate(refined);
        chosen.extend(ranked(&scores, |s| s.1).into_iter().take(refined));
        chosen.sort_unstable();
        chosen.dedup();
        let more: Vec<[f64; 5]> = chosen
            .iter()
            .flat_map(|&i| offsets[1..].iter().map(move |&o| (i, o)))
            .map(|(i, o)| [g[i][0], g[i][1], g[i][2], g[i][3], o])
            .collect();
        scores.extend(score_all(&more));
        g.extend(more);
    }
    let plus = ranked(&scores, |s| s.0);
    let minus = ranked(&scores, |s| s.1);
    let out = (0..count.max(1))
        .map(|k| {
            let (a, b) = (plus[k.min(plus.len() - 1)], minus[k.min(minus.len() - 1)]);
            z_for(spec, &g[a], &g[b])
        })
        .collect();
    // Each grid point simulated every other slip once (two half-costs of
    // half the slips): an evaluation's worth or less.
    (out, spent)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::shots::ix;
    use crate::fit::Objective;
    use crate::friction::FrictionModel;
    use crate::synthetic::{rig_trace, LoggerOptions};

    #[test]
    fn the_levels_beside_the_readings_are_scored_for_the_best_shapes_alone() {
        let truth =
            FrictionModel::exponential(1.744, -1.439, 0.35, -0.3, 0.02, -0.03, 4.0, 3.0, 0.0)
                .unwrap();
        let rig = Experiment::table_4_10();
        let trace = rig_trace(
            &truth,
            &rig,
            &LoggerOptions {
                noise_m: 5e-5,
                controller_noise_m: 7.5e-5,
                skip_s: 30.0,
                seed: 11,
                ..LoggerOptions::new(60.0, 100.0)
            },
        )
        .unwrap();
        let exp = rig.with_initial_state(None).unwrap();
        let obj = Objective::new(&trace, &exp).unwrap();
        let m = &obj.measured;
        let level = |d: Direction| m.readings[ix(d)].as_ref().unwrap().level_n(d.sign());
        let fs = (level(Direction::Positive), level(Direction::Negative));
        let spec = Spec::new(Family::Exponential, fs, true, 100.0, 0.0);
        let count = 5;
        let (found, spent) = starts(m, &exp, &spec, count, usize::MAX, &|| true, &Stop::NEVER);
        let shapes = grid(Family::Exponential);
        // Each shape once, and two more levels for at most twice the starts'
        // count of best shapes per direction: not the whole grid's three.
        assert!(spent as usize > shapes.len(), "{spent}");
        assert!(
            spent as usize <= shapes.len() + 2 * 2 * 2 * count,
            "{spent}"
        );
        // The best point of the whole grid, per direction, is the best start.
        let mut best = [(f64::INFINITY, Vec::new()), (f64::INFINITY, Vec::new())];
        for p in &shapes {
            for &o in &FS_OFFSETS {
                let z = z_for(
                    &spec,
                    &[p[0], p[1], p[2], p[3], o],
                    &[p[0], p[1], p[2], p[3], o],
                );
                let model = spec.model(&z).unwrap();
                for d in [Direction::Positive, Direction::Negative] {
                    let c = sum_sq(
                        &residuals(m, &exp, &model, Shots::Sampled(d), &Stop::NEVER).unwrap(),
                    );
                    if c < best[ix(d)].0 {
                        best[ix(d)] = (c, z.clone());
                    }
                }
            }
        }
        for (i, p) in spec.params.iter().enumerate() {
            let d = p.kind.direction();
            assert_eq!(found[0][i], best[ix(d)].1[i], "{:?}", p.kind);
        }
    }

    #[test]
    fn every_family_has_a_grid_inside_its_bounds() {
        for family in Family::ALL {
            let spec = Spec::new(family, (1.5, -1.3), false, 100.0, 0.0);
            for p in grid(family) {
                let p = [p[0], p[1], p[2], p[3], 0.0];
                let z = z_for(&spec, &p, &p);
                assert!(spec.model(&z).is_ok(), "{family:?} {p:?}");
            }
        }
    }
}
