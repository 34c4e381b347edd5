//! The self-trigger (eq. 37) and the adaptive horizon (eqs. 38–39), as pure functions of the
//! optimal plan.
use crate::config::{HorizonRule, Schedule};
use crate::report::TriggerReason;
use nalgebra::Vector3;

/// What decides whether step `k` solves (Algorithm 2's trigger test).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TriggerState {
    /// A plan exists.
    pub has_plan: bool,
    /// Periodic or self-triggered.
    pub schedule: Schedule,
    /// The last solve failed.
    pub retry: bool,
    /// `k ≥ k_{j+1} = k_j + I` (eq. 34).
    pub due: bool,
    /// The measured state is finite.
    pub finite: bool,
    /// The plan has an input for step `k`.
    pub plan_left: bool,
    /// The measured position left the tube around the plan.
    pub leaves_tube: bool,
}

/// Why step `k` solves, or [`TriggerReason::None`]: in this order, no plan yet, periodic MPC,
/// a failed last solve, the self-triggered time (eq. 34), a non-finite state (the attempt
/// reports it and falls back), a used-up plan, the tube.
pub fn decide_trigger(s: &TriggerState) -> TriggerReason {
    if !s.has_plan {
        TriggerReason::Initial
    } else if s.schedule == Schedule::Periodic {
        TriggerReason::Periodic
    } else if s.retry {
        TriggerReason::Retry
    } else if s.due {
        TriggerReason::Scheduled
    } else if !s.finite {
        TriggerReason::InvalidState
    } else if !s.plan_left {
        TriggerReason::PlanExhausted
    } else if s.leaves_tube {
        TriggerReason::Tube
    } else {
        TriggerReason::None
    }
}

/// Eq. 37: the largest `I ∈ [1, n]` with `I ≤ (ε / G_ref) Σ_{i<I} G_i`, where `G_i` are the
/// predicted stage costs of the optimal plan and `n = stage_costs.len()` its horizon. When no
/// `I` satisfies the rule, 1 (a solve at the next step). `ε = 0` gives 1.
pub fn self_trigger_interval(stage_costs: &[f64], epsilon: f64, g_ref: f64) -> usize {
    let scale = epsilon / g_ref;
    let mut sum = 0.0;
    let mut best = 1;
    for (i, g) in stage_costs.iter().enumerate() {
        sum += g;
        let interval = i + 1;
        if interval as f64 <= scale * sum {
            best = interval;
        }
    }
    best
}

/// Clamps an interval to `[min, min(max, n)]` (and at least 1).
pub fn clamp_interval(interval: usize, min: usize, max: usize, n: usize) -> usize {
    let hi = max.min(n).max(1);
    interval.clamp(min.min(hi).max(1), hi)
}

/// `‖P^{1/2} e‖²` with `P`'s diagonal `weight`: `e ∈ Ω` when it is at most `Γ²` (eq. 40).
pub fn terminal_norm2(e: &Vector3<f64>, weight: &[f64; 3]) -> f64 {
    (0..3).map(|r| weight[r] * e[r] * e[r]).sum()
}

/// `N̂ = min{i ≥ 1 : y_e*(k_j+i|k_j) ∈ Ω}` (eq. 39) over the predicted errors
/// `errors[i−1] = y_e*(k_j+i|k_j)`, `i = 1 … N`, with `Ω = {‖P^{1/2} y_e‖ ≤ Γ}` and `P`'s
/// diagonal `weight`; `None` when the plan never enters `Ω`.
pub fn first_entry_into_terminal_set(
    errors: &[Vector3<f64>],
    weight: &[f64; 3],
    radius: f64,
) -> Option<usize> {
    errors
        .iter()
        .position(|e| terminal_norm2(e, weight) <= radius * radius)
        .map(|i| i + 1)
}

/// Eqs. 38–39: `S = min(I − 1, N − N̂)`, `N' = max(N_min, N − S)`. When the plan does not
/// reach `Ω` (`N̂ = None`): the monotone rule keeps `N` (`S = 0`), the regrowth rule returns to
/// `N0`.
pub fn next_horizon(
    n: usize,
    interval: usize,
    n_hat: Option<usize>,
    rule: HorizonRule,
    n_min: usize,
    n0: usize,
) -> usize {
    match n_hat {
        Some(n_hat) => {
            let s = (interval.saturating_sub(1)).min(n.saturating_sub(n_hat));
            n.saturating_sub(s).max(n_min).min(n0.max(n_min))
        }
        None => match rule {
            HorizonRule::Monotone => n,
            HorizonRule::Regrow => n0,
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trigger_rules_in_their_order() {
        let between = TriggerState {
            has_plan: true,
            schedule: Schedule::SelfTriggered,
            retry: false,
            due: false,
            finite: true,
            plan_left: true,
            leaves_tube: false,
        };
        assert_eq!(decide_trigger(&between), TriggerReason::None);
        let with = |edit: fn(&mut TriggerState)| {
            let mut s = between;
            edit(&mut s);
            decide_trigger(&s)
        };
        assert_eq!(with(|s| s.has_plan = false), TriggerReason::Initial);
        assert_eq!(
            with(|s| s.schedule = Schedule::Periodic),
            TriggerReason::Periodic
        );
        assert_eq!(with(|s| s.retry = true), TriggerReason::Retry);
        assert_eq!(with(|s| s.due = true), TriggerReason::Scheduled);
        assert_eq!(with(|s| s.finite = false), TriggerReason::InvalidState);
        assert_eq!(with(|s| s.plan_left = false), TriggerReason::PlanExhausted);
        assert_eq!(with(|s| s.leaves_tube = true), TriggerReason::Tube);
        // the earlier rule wins: a due step of a plan without inputs left is scheduled
        assert_eq!(
            with(|s| {
                s.due = true;
                s.plan_left = false;
                s.leaves_tube = true;
            }),
            TriggerReason::Scheduled
        );
        // a failed solve retries before anything else of the schedule
        assert_eq!(
            with(|s| {
                s.retry = true;
                s.finite = false;
            }),
            TriggerReason::Retry
        );
    }

    use proptest::prelude::*;

    #[test]
    fn interval_on_a_hand_computed_case() {
        // ε/G_ref = 0.5: cumulative sums 4, 5, 5.5, 5.75, 5.875 → 0.5 × = 2, 2.5, 2.75, 2.875, 2.94
        // I ≤ those: I = 1 ✓ (1 ≤ 2), 2 ✓ (2 ≤ 2.5), 3 ✗ (3 > 2.75), 4 ✗, 5 ✗ → 2
        let g = [4.0, 1.0, 0.5, 0.25, 0.125];
        assert_eq!(self_trigger_interval(&g, 0.5, 1.0), 2);
        // same with G_ref: ε = 0.25, G_ref = 0.5 is the same ratio
        assert_eq!(self_trigger_interval(&g, 0.25, 0.5), 2);
        // ε/G_ref = 2: sums × 2 = 8, 10, 11, 11.5, 11.75 → every I ≤ 5 passes → 5
        assert_eq!(self_trigger_interval(&g, 2.0, 1.0), 5);
        // tiny cost: nothing passes, one step
        assert_eq!(self_trigger_interval(&[1e-9; 10], 0.9, 1.0), 1);
    }

    #[test]
    fn the_largest_interval_wins_even_past_a_gap() {
        // ε/G_ref = 1: sums 1.5, 1.5, 1.5, 4.5 → I=1 ✓, 2 ✗, 3 ✗, 4 ✓ → 4
        assert_eq!(self_trigger_interval(&[1.5, 0.0, 0.0, 3.0], 1.0, 1.0), 4);
    }

    #[test]
    fn horizon_update_on_hand_computed_cases() {
        // N = 25, I = 6, N̂ = 12: S = min(5, 13) = 5 → 20
        assert_eq!(
            next_horizon(25, 6, Some(12), HorizonRule::Regrow, 10, 25),
            20
        );
        // N = 25, I = 10, N̂ = 22: S = min(9, 3) = 3 → 22
        assert_eq!(
            next_horizon(25, 10, Some(22), HorizonRule::Monotone, 10, 25),
            22
        );
        // floor at N_min
        assert_eq!(
            next_horizon(12, 8, Some(2), HorizonRule::Regrow, 10, 25),
            10
        );
        // I = 1 never shrinks
        assert_eq!(
            next_horizon(18, 1, Some(3), HorizonRule::Regrow, 10, 25),
            18
        );
        // not reached: regrow to N0, or keep (paper)
        assert_eq!(next_horizon(14, 5, None, HorizonRule::Regrow, 10, 25), 25);
        assert_eq!(next_horizon(14, 5, None, HorizonRule::Monotone, 10, 25), 14);
    }

    #[test]
    fn terminal_entry_uses_the_weighted_norm() {
        let e = [
            Vector3::new(0.3, 0.0, 0.0),
            Vector3::new(0.05, 0.05, 0.2),
            Vector3::new(0.05, 0.05, 0.05),
        ];
        assert_eq!(
            first_entry_into_terminal_set(&e, &[1.0, 1.0, 1.0], 0.1),
            Some(3)
        );
        // a small heading weight lets the second one in: 0.0025 + 0.0025 + 0.04 · 0.1 = 0.009
        assert_eq!(
            first_entry_into_terminal_set(&e, &[1.0, 1.0, 0.1], 0.1),
            Some(2)
        );
        assert_eq!(first_entry_into_terminal_set(&e[..1], &[1.0; 3], 0.1), None);
    }

    #[test]
    fn clamping() {
        assert_eq!(clamp_interval(17, 1, 10, 25), 10);
        assert_eq!(clamp_interval(7, 1, 10, 5), 5);
        assert_eq!(clamp_interval(1, 3, 10, 25), 3);
    }

    proptest! {
        #[test]
        fn interval_is_admissible_and_maximal(
            g in proptest::collection::vec(0.0f64..10.0, 1..30),
            eps in 0.0f64..1.0,
            g_ref in 1e-3f64..10.0,
        ) {
            let i = self_trigger_interval(&g, eps, g_ref);
            prop_assert!(i >= 1 && i <= g.len());
            let sums: Vec<f64> = g.iter().scan(0.0, |s, v| { *s += v; Some(*s) }).collect();
            if i > 1 {
                prop_assert!(i as f64 <= eps / g_ref * sums[i - 1]);
            }
            for (k, s) in sums.iter().enumerate().skip(i) {
                prop_assert!((k + 1) as f64 > eps / g_ref * s);
            }
        }

        #[test]
        fn epsilon_zero_always_solves_next_step(g in proptest::collection::vec(0.0f64..1e6, 1..30)) {
            prop_assert_eq!(self_trigger_interval(&g, 0.0, 1.0), 1);
        }

        #[test]
        fn horizon_stays_in_range(n in 10usize..=25, i in 1usize..=25, nh in proptest::option::of(1usize..=25)) {
            let nh = nh.map(|v| v.min(n));
            let next = next_horizon(n, i, nh, HorizonRule::Monotone, 10, 25);
            prop_assert!(next >= 10 && next <= n);
        }
    }
}
