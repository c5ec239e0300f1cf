//! Residuals at one point, or at many side by side: a Jacobian's columns,
//! a grid's points.
//!
//! A fit's searches run side by side (its families, each family's two
//! directions), but each of them is a chain of steps, and where one chain
//! is left alone (the last family, its reports) one core idles unless the
//! chain's own independent evaluations share the cores. They do here. What
//! keeps that deterministic: every point of a batch is granted its
//! evaluation from the budget in order, before any of them runs, so where
//! the cap cuts a batch it cuts its tail, whatever the threads' timing.

use rayon::prelude::*;

/// A point's residuals under the budget: `grant` takes one evaluation (or
/// refuses it), `eval` runs it (`None` where the model is invalid or the
/// run was stopped part-way).
#[derive(Clone, Copy)]
pub(crate) struct Residuals<'a> {
    grant: &'a (dyn Fn() -> bool + Sync),
    eval: &'a (dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync),
}

fn granted() -> bool {
    true
}

/// How many of a batch of `n` points `grant` grants, asked in order and
/// no further than its first refusal: the batch's head, which then runs.
pub(crate) fn granted_in_order(grant: &dyn Fn() -> bool, n: usize) -> usize {
    (0..n).take_while(|_| grant()).count()
}

impl<'a> Residuals<'a> {
    pub(crate) fn new(
        grant: &'a (dyn Fn() -> bool + Sync),
        eval: &'a (dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync),
    ) -> Self {
        Residuals { grant, eval }
    }

    /// Residuals whose evaluations need no grant: those a caller has
    /// counted already (a report's, out of the reserve), or a test's.
    pub(crate) fn free(eval: &'a (dyn Fn(&[f64]) -> Option<Vec<f64>> + Sync)) -> Self {
        Residuals {
            grant: &granted,
            eval,
        }
    }

    /// The residuals at `z`; `None` where its evaluation was refused.
    pub(crate) fn at(&self, z: &[f64]) -> Option<Vec<f64>> {
        if (self.grant)() {
            (self.eval)(z)
        } else {
            None
        }
    }

    /// The residuals at each of `zs`, run side by side. The points are
    /// granted in order before any runs, up to the first refusal; that one
    /// and those after it are `None`.
    pub(crate) fn at_each(&self, zs: &[Vec<f64>]) -> Vec<Option<Vec<f64>>> {
        let n = granted_in_order(self.grant, zs.len());
        let mut out: Vec<Option<Vec<f64>>> = zs[..n].par_iter().map(|z| (self.eval)(z)).collect();
        out.resize(zs.len(), None);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    #[test]
    fn a_batch_is_granted_in_order_and_cut_at_its_tail() {
        let left = AtomicUsize::new(3);
        let grant = || {
            left.fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| n.checked_sub(1))
                .is_ok()
        };
        let ran = AtomicUsize::new(0);
        let eval = |z: &[f64]| {
            ran.fetch_add(1, Ordering::Relaxed);
            Some(vec![2.0 * z[0]])
        };
        let res = Residuals::new(&grant, &eval);
        let zs: Vec<Vec<f64>> = (0..5).map(|i| vec![i as f64]).collect();
        for _ in 0..20 {
            left.store(3, Ordering::Relaxed);
            ran.store(0, Ordering::Relaxed);
            let out = res.at_each(&zs);
            assert_eq!(
                out,
                vec![
                    Some(vec![0.0]),
                    Some(vec![2.0]),
                    Some(vec![4.0]),
                    None,
                    None
                ]
            );
            assert_eq!(ran.load(Ordering::Relaxed), 3, "the refused never run");
        }
        assert_eq!(res.at(&[1.0]), None, "the budget is spent");
        assert_eq!(Residuals::free(&eval).at(&[1.0]), Some(vec![2.0]));
    }
}
