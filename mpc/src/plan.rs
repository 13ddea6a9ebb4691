//! A robot's nominal plan: what it predicts, follows and publishes.

use crate::model::{Input, State};

/// A nominal plan made at tick `k`: `states[κ]` is the predicted nominal state at
/// time `(k + κ)·dt`, κ = 0..=N, and `inputs[κ]` the nominal input on that step.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Tick at which the plan was made.
    pub k: u64,
    /// N + 1 predicted states.
    pub states: Vec<State>,
    /// N predicted inputs.
    pub inputs: Vec<Input>,
    /// Made by a robot parked at its goal: every state within twice the settle radius
    /// of it (`Controller::settle_radius`). Set by the controller on the plans it
    /// makes and publishes; a pair's separating plane is not tilted when either plan is
    /// parked (the `liveness` module docs, "Parked neighbours").
    pub parked: bool,
}

impl Plan {
    /// The predicted state at absolute tick `t` (≥ `self.k`); past the end of the
    /// horizon the plan holds its last state (the terminal controller is u = 0).
    /// An empty plan gives NaNs.
    pub fn state_at(&self, t: u64) -> State {
        let i = t.saturating_sub(self.k) as usize;
        match self.states.len() {
            0 => [f64::NAN; 3],
            n => self.states[i.min(n - 1)],
        }
    }

    /// A robot standing still at `x` from tick `k` on (what a robot announces before
    /// its first plan), with `horizon` steps.
    pub fn stationary(k: u64, x: State, horizon: usize) -> Self {
        Self {
            k,
            states: vec![x; horizon + 1],
            inputs: vec![[0.0; 3]; horizon],
            parked: false,
        }
    }

    /// This plan shifted to start at tick `k` (≥ `self.k`): states from k on, holding
    /// the last one, inputs shifted with u = 0 once exhausted; same length.
    pub fn shifted(&self, k: u64) -> Self {
        let n = self.inputs.len();
        let off = k.saturating_sub(self.k) as usize;
        Self {
            k,
            states: (0..=n)
                .map(|i| self.state_at(self.k + (off + i) as u64))
                .collect(),
            inputs: (0..n)
                .map(|i| self.inputs.get(off + i).copied().unwrap_or([0.0; 3]))
                .collect(),
            parked: self.parked,
        }
    }

    pub(crate) fn is_finite(&self) -> bool {
        !self.states.is_empty()
            && self.states.iter().all(|s| s.iter().all(|v| v.is_finite()))
            && self.inputs.iter().all(|u| u.iter().all(|v| v.is_finite()))
    }
}
