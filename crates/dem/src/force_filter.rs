//! The platen-force low-pass that the peak and the failure rules read.
//!
//! Invariant: the filtered force depends on the simulated history only (closure, time steps
//! and platen forces), never on how often output rows are written, so the peak force and the
//! failure step are the same for every `record_every`. The window is a platen closure, not a
//! number of steps, so that halving the time step or the loading rate averages over the same
//! part of the loading curve.

use std::collections::VecDeque;

/// Upper bound on the steps in the window (memory bound during the start of the ramp, when
/// the platens barely move; the force is ~0 there).
const MAX_WINDOW_STEPS: usize = 1 << 14;

/// Time-weighted running mean of the two platen forces over the last `window_m` of closure.
#[derive(Clone, Debug)]
pub struct ForceFilter {
    window_m: f64,
    /// (closure at the end of the step, step length, top force, bottom force).
    steps: VecDeque<(f64, f64, f64, f64)>,
}

impl ForceFilter {
    /// A filter averaging over `window_m` of platen closure (0: the last step only).
    pub fn new(window_m: f64) -> Self {
        ForceFilter {
            window_m,
            steps: VecDeque::new(),
        }
    }

    /// Add one step (`closure_m` after it, its length `dt_s`, the platen forces during it)
    /// and return the filtered (top, bottom) forces. The sums are formed afresh over the
    /// window each time (no running sum), so no rounding drifts in over a long run.
    pub fn push(&mut self, closure_m: f64, dt_s: f64, top_n: f64, bottom_n: f64) -> (f64, f64) {
        self.steps.push_back((closure_m, dt_s, top_n, bottom_n));
        while self.steps.len() > MAX_WINDOW_STEPS
            || self
                .steps
                .front()
                .is_some_and(|f| self.steps.len() > 1 && closure_m - f.0 >= self.window_m)
        {
            self.steps.pop_front();
        }
        let (mut t, mut top, mut bot) = (0.0, 0.0, 0.0);
        for &(_, dt, ft, fb) in &self.steps {
            t += dt;
            top += ft * dt;
            bot += fb * dt;
        }
        if t > 0.0 {
            (top / t, bot / t)
        } else {
            (top_n, bottom_n)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_over_the_closure_window_weighted_by_time() {
        let mut f = ForceFilter::new(1.0);
        // Steps at closures 0.25, 0.5, 0.75 (binary-exact): the first falls out once closure
        // reaches 1.25.
        assert_eq!(f.push(0.25, 1.0, 10.0, 20.0), (10.0, 20.0));
        assert_eq!(
            f.push(0.5, 3.0, 2.0, 4.0),
            ((10.0 + 6.0) / 4.0, (20.0 + 12.0) / 4.0)
        );
        assert_eq!(
            f.push(0.75, 1.0, 6.0, 0.0),
            ((10.0 + 6.0 + 6.0) / 5.0, 32.0 / 5.0)
        );
        // 1.25 - 0.25 = 1.0 >= window: the first step leaves.
        let (t, b) = f.push(1.25, 1.0, 0.0, 0.0);
        assert_eq!((t, b), ((6.0 + 6.0) / 5.0, 12.0 / 5.0));
        // A zero window keeps the last step only.
        let mut g = ForceFilter::new(0.0);
        g.push(0.1, 1.0, 5.0, 5.0);
        assert_eq!(g.push(0.2, 1.0, 7.0, 3.0), (7.0, 3.0));
    }

    #[test]
    fn window_is_bounded_when_the_closure_stalls() {
        let mut f = ForceFilter::new(1.0);
        for k in 0..(MAX_WINDOW_STEPS + 10) {
            f.push(0.0, 1.0, k as f64, 0.0);
        }
        assert_eq!(f.steps.len(), MAX_WINDOW_STEPS);
    }
}
