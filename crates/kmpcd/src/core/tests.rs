use super::*;
use crate::incident::IncidentKind as K;
use apst_mpc::{Controller, ControllerConfig};
use kmpc_bus::messages::ReferencePath;
use sim::{BicycleParams, ReferenceConfig};

fn core_with(safety: SafetyConfig) -> Core {
    let config = ControllerConfig::mpc();
    let model = apst_mpc::analytic::kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
    let reference = ReferenceConfig::by_name("circle")
        .unwrap()
        .build()
        .unwrap()
        .sample(config.ts, 5.0, &BicycleParams::nominal(), &config.limits)
        .unwrap();
    let controller = Controller::new(config, model).unwrap();
    Core::new(Tracker::new(controller, reference).unwrap(), safety)
}

fn core() -> Core {
    core_with(SafetyConfig::default())
}

fn state(k: u64) -> RobotState {
    RobotState {
        stamp_ns: k * 50_000_000,
        sequence: k,
        time: k as f64 * 0.05,
        x: 0.01 * k as f64,
        y: 0.0,
        theta: 0.0,
        ..RobotState::default()
    }
}

#[derive(Default, Debug)]
struct Seen {
    commands: Vec<Command>,
    incidents: Vec<Incident>,
    states: Vec<(u64, bool)>,
    steps: usize,
    plans: usize,
    references: Vec<ReferencePoint>,
    /// (sequence, commands before it, refusal)
    updates: Vec<(u64, u64, Option<String>)>,
}

impl Seen {
    fn sink(&mut self) -> impl FnMut(Output) + '_ {
        |o| match o {
            Output::Command(c) => self.commands.push(c),
            Output::Incident(i) => self.incidents.push(i),
            Output::State { msg, accepted } => self.states.push((msg.sequence, accepted)),
            Output::Step { reference, .. } => {
                self.steps += 1;
                self.references.push(reference);
            }
            Output::Plan { .. } => self.plans += 1,
            Output::ReferenceUpdate {
                sequence,
                commands,
                refused,
                ..
            } => self
                .updates
                .push((sequence, commands, refused.map(str::to_string))),
        }
    }
    fn kinds(&self) -> Vec<K> {
        self.incidents.iter().map(|i| i.kind).collect()
    }
}

#[test]
fn accepted_states_get_control_commands_answering_them() {
    let mut c = core();
    let mut seen = Seen::default();
    for k in 0..3 {
        c.on_state(k as f64 * 0.05, &state(k), &mut seen.sink());
    }
    assert_eq!(seen.kinds(), vec![K::SessionStart]);
    assert_eq!(seen.steps, 3);
    assert_eq!(seen.plans, 3, "a plan after each solve");
    assert_eq!(seen.commands.len(), 3);
    for (k, cmd) in seen.commands.iter().enumerate() {
        assert_eq!(cmd.state_sequence, k as u64);
        assert_eq!(cmd.sequence, k as u64);
        assert_eq!(CommandMode::from_u64(cmd.mode), CommandMode::Control);
        assert_eq!(cmd.flags & COMMAND_FLAG_SOLVED, COMMAND_FLAG_SOLVED);
        assert!(cmd.v.is_finite() && cmd.v.abs() <= 1.5 && cmd.delta.abs() <= 0.6);
    }
    assert_eq!(c.faults(), 0);
}

#[test]
fn non_finite_states_are_rejected_and_answered_with_a_hold() {
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(0.0, &state(0), &mut seen.sink());
    let last = seen.commands[0];
    for (i, field) in ["x", "y", "theta", "time"].iter().enumerate() {
        let mut s = state(1 + i as u64);
        match *field {
            "x" => s.x = f64::NAN,
            "y" => s.y = f64::INFINITY,
            "theta" => s.theta = f64::NEG_INFINITY,
            _ => s.time = f64::NAN,
        }
        c.on_state(0.05, &s, &mut seen.sink());
        let cmd = *seen.commands.last().unwrap();
        assert_eq!(
            CommandMode::from_u64(cmd.mode),
            CommandMode::Hold,
            "{field}"
        );
        assert_eq!(cmd.state_sequence, s.sequence);
        assert_eq!(
            (cmd.v, cmd.delta),
            (last.v, last.delta),
            "the last safe command"
        );
    }
    assert_eq!(seen.steps, 1, "the controller never saw them");
    assert_eq!(c.faults(), 4);
    assert_eq!(seen.kinds()[1..], [K::NonFiniteState; 4]);
    assert!(seen.states[1..].iter().all(|(_, accepted)| !accepted));
}

#[test]
fn out_of_order_and_repeated_states_are_rejected() {
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(0.0, &state(0), &mut seen.sink());
    c.on_state(0.05, &state(2), &mut seen.sink());
    c.on_state(0.10, &state(1), &mut seen.sink()); // older sequence
    c.on_state(0.10, &state(2), &mut seen.sink()); // repeated
    let mut same_time = state(3);
    same_time.time = state(2).time; // sequence grows, time does not
    c.on_state(0.10, &same_time, &mut seen.sink());
    assert_eq!(seen.kinds()[1..], [K::OutOfOrderState; 3]);
    assert_eq!(seen.steps, 2);
    c.on_state(0.15, &state(4), &mut seen.sink());
    assert_eq!(seen.steps, 3, "a later state is accepted again");
}

#[test]
fn a_state_far_ahead_is_a_fault_not_a_new_session() {
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(0.0, &state(0), &mut seen.sink());
    c.on_state(0.05, &state(1), &mut seen.sink());
    // an intruder's state: sequence 10⁹ ahead, then one whose time alone jumps 6 s
    let mut intruder = state(1_000_000_000);
    intruder.x = 5.0;
    c.on_state(0.07, &intruder, &mut seen.sink());
    let mut clock = state(2);
    clock.time += 6.0;
    c.on_state(0.08, &clock, &mut seen.sink());
    assert_eq!(seen.kinds()[1..], [K::ImplausibleJump; 2]);
    assert_eq!(seen.steps, 2, "the controller never saw them");
    assert!(!seen.states[2].1 && !seen.states[3].1);
    // the real plant's next state is accepted: control stays with it
    c.on_state(0.10, &state(2), &mut seen.sink());
    assert_eq!(seen.steps, 3);
    // a plant that paused for 10 s (both clocks advanced alike) resumes without a fault
    let mut resumed = state(202);
    resumed.time = 10.1;
    c.on_state(10.1, &resumed, &mut seen.sink());
    assert!(!seen.kinds().contains(&K::OutOfOrderState));
    assert_eq!(
        seen.kinds()
            .iter()
            .filter(|k| **k == K::ImplausibleJump)
            .count(),
        2
    );
    assert_eq!(seen.steps, 4);
}

#[test]
fn stale_states_hold_after_three_periods_and_stop_after_half_a_second() {
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(1.0, &state(0), &mut seen.sink());
    let control = seen.commands[0];
    c.on_tick(1.0 + 0.149, &mut seen.sink());
    assert_eq!(seen.commands.len(), 1, "nothing before 3 periods");
    c.on_tick(1.0 + 0.151, &mut seen.sink());
    let hold = *seen.commands.last().unwrap();
    assert_eq!(CommandMode::from_u64(hold.mode), CommandMode::Hold);
    assert_eq!((hold.v, hold.delta), (control.v, control.delta));
    c.on_tick(1.0 + 0.3, &mut seen.sink());
    assert_eq!(seen.commands.len(), 2, "a hold is commanded once");
    c.on_tick(1.0 + 0.501, &mut seen.sink());
    let stop = *seen.commands.last().unwrap();
    assert_eq!(CommandMode::from_u64(stop.mode), CommandMode::Stop);
    assert_eq!(stop.v, 0.0);
    assert_eq!(stop.delta, control.delta, "steering held");
    assert!(
        stop.stamp_ns >= 500_000_000,
        "plant clock estimated: {}",
        stop.stamp_ns
    );
    c.on_tick(1.0 + 0.9, &mut seen.sink());
    assert_eq!(seen.commands.len(), 3);
    assert_eq!(
        seen.kinds(),
        vec![K::SessionStart, K::StaleHold, K::StaleStop]
    );
    // states again: the controller restarts from a fresh plan
    c.on_state(2.0, &state(20), &mut seen.sink());
    assert_eq!(
        seen.kinds()[3..],
        [K::StateResumed, K::ControllerReset],
        "{:?}",
        seen.incidents
    );
    assert_eq!(
        CommandMode::from_u64(seen.commands.last().unwrap().mode),
        CommandMode::Control
    );
}

#[test]
fn a_dead_plant_gets_a_stop_and_the_next_plant_a_new_session() {
    let mut c = core();
    let mut seen = Seen::default();
    for k in 0..3 {
        c.on_state(k as f64 * 0.05, &state(k), &mut seen.sink());
    }
    c.on_plant_dead(0.2, &mut seen.sink());
    let stop = *seen.commands.last().unwrap();
    assert_eq!(CommandMode::from_u64(stop.mode), CommandMode::Stop);
    assert_eq!(stop.v, 0.0);
    assert!(!c.is_running());
    c.on_tick(5.0, &mut seen.sink());
    assert_eq!(
        seen.commands.len(),
        4,
        "no stale faults while the plant is gone"
    );
    c.on_state(6.0, &state(0), &mut seen.sink()); // a restarted plant counts from 0
    assert_eq!(
        seen.kinds(),
        vec![
            K::SessionStart,
            K::PlantDied,
            K::SessionStart,
            K::ControllerReset
        ]
    );
    assert_eq!(
        CommandMode::from_u64(seen.commands.last().unwrap().mode),
        CommandMode::Control
    );
}

#[test]
fn the_last_state_ends_the_session_without_stale_faults() {
    let mut c = core();
    let mut seen = Seen::default();
    let mut last = state(1);
    c.on_state(0.0, &state(0), &mut seen.sink());
    last.flags = STATE_FLAG_LAST;
    c.on_state(0.05, &last, &mut seen.sink());
    c.on_tick(10.0, &mut seen.sink());
    c.on_shutdown(11.0, &mut seen.sink());
    assert_eq!(
        seen.kinds(),
        vec![K::SessionStart, K::PlantFinished, K::Shutdown]
    );
    assert_eq!(seen.commands.last().unwrap().stamp_ns, last.stamp_ns);
    assert_eq!(c.faults(), 0);
}

#[test]
fn checks_can_be_switched_off() {
    let mut c = core_with(SafetyConfig {
        reject_out_of_order: false,
        ..SafetyConfig::default()
    });
    let mut seen = Seen::default();
    c.on_state(0.0, &state(3), &mut seen.sink());
    c.on_state(0.05, &state(1), &mut seen.sink());
    assert_eq!(seen.steps, 2);
    assert_eq!(c.faults(), 0);
}

#[test]
fn foreign_states_are_logged_rejected_and_never_answered_or_counted_in_the_session() {
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(0.0, &state(0), &mut seen.sink());
    c.on_state(0.05, &state(1), &mut seen.sink());
    let commands = seen.commands.len();
    // an intruder's states, far ahead, between the plant's
    for k in 0..5 {
        let mut s = state(1_000_000_000 + k);
        s.x = 5.0;
        s.y = -5.0;
        c.on_foreign_state(&s, 4242, &mut seen.sink());
    }
    assert_eq!(
        seen.commands.len(),
        commands,
        "nothing is commanded in answer"
    );
    assert_eq!(c.faults(), 5);
    let foreign: Vec<_> = seen
        .incidents
        .iter()
        .filter(|i| i.kind == K::ForeignPublisher)
        .collect();
    assert_eq!(foreign.len(), 5);
    assert!(foreign.iter().all(|i| i.value == 4242.0));
    assert!(
        seen.states
            .iter()
            .filter(|(k, _)| *k >= 1_000_000_000)
            .all(|(_, accepted)| !accepted)
    );
    // the plant's next state is in order: the session goes on, no reset, no out-of-order
    c.on_state(0.1, &state(2), &mut seen.sink());
    assert_eq!(seen.commands.len(), commands + 1);
    assert_eq!(seen.commands.last().unwrap().state_sequence, 2);
    assert_eq!(
        CommandMode::from_u64(seen.commands.last().unwrap().mode),
        CommandMode::Control
    );
    assert!(
        !seen
            .kinds()
            .iter()
            .any(|k| matches!(k, K::OutOfOrderState | K::ControllerReset))
    );
    // a foreign node is a fault too, with nothing commanded
    c.on_foreign_node(0.15, 77, &mut seen.sink());
    assert_eq!(seen.incidents.last().unwrap().kind, K::ForeignNode);
    assert_eq!(seen.incidents.last().unwrap().value, 77.0);
    assert_eq!(seen.commands.len(), commands + 1);
}

#[test]
fn a_wrapped_heading_gives_the_commands_of_the_continuous_one() {
    // the robot drives a circle of radius 1 m at 1 m/s: its heading passes π after 3.1 s
    let pose = |k: u64| {
        let t = k as f64 * 0.05;
        (t.sin(), 1.0 - t.cos(), t)
    };
    let run = |wrap: bool| {
        let mut c = core();
        let mut seen = Seen::default();
        for k in 0..100 {
            let (x, y, theta) = pose(k);
            let theta = if wrap { sim::wrap_angle(theta) } else { theta };
            let s = RobotState {
                x,
                y,
                theta,
                ..state(k)
            };
            c.on_state(k as f64 * 0.05, &s, &mut seen.sink());
        }
        assert_eq!(seen.kinds(), vec![K::SessionStart]);
        seen.commands
    };
    let (continuous, wrapped) = (run(false), run(true));
    assert!(pose(99).2 > std::f64::consts::PI, "the run crosses ±π");
    assert_eq!(continuous.len(), 100);
    for (a, b) in continuous.iter().zip(&wrapped) {
        assert!(
            (a.v - b.v).abs() < 1e-9 && (a.delta - b.delta).abs() < 1e-9,
            "state {}: {a:?} vs {b:?}",
            a.state_sequence
        );
    }
}

fn path_message(sequence: u64, points: &[[f64; 3]]) -> ReferencePath {
    ReferencePath::from_points(0, sequence, points).unwrap()
}

/// A slow straight path away from the circle: `(5, 5)` heading along +X at 0.25 m/s.
const STRAIGHT: [[f64; 3]; 3] = [[0.0, 5.0, 5.0], [2.0, 5.5, 5.0], [4.0, 6.0, 5.0]];

#[test]
fn a_path_is_switched_to_at_the_next_state_from_its_first_point() {
    let mut c = core();
    let mut seen = Seen::default();
    for k in 0..10 {
        c.on_state(k as f64 * 0.05, &state(k), &mut seen.sink());
    }
    c.on_reference(&path_message(3, &STRAIGHT), &mut seen.sink());
    assert_eq!(
        seen.updates,
        vec![(3, 10, None)],
        "taken, after 10 commands"
    );
    // not yet switched: nothing changed until the next state
    assert_eq!(seen.kinds(), vec![K::SessionStart]);
    for k in 10..14 {
        c.on_state(k as f64 * 0.05, &state(k), &mut seen.sink());
    }
    let switch = seen.incidents[1];
    assert_eq!(
        (switch.kind, switch.state_sequence, switch.value),
        (K::ReferenceSwitched, 10, 3.0)
    );
    // a plan made for the circle is dropped: this step solves for the path
    assert_eq!(seen.kinds()[2..], [K::ControllerReset]);
    assert_eq!(c.faults(), 0);
    let trajectory = reference::check_path(&STRAIGHT, c.tracker().controller().config()).unwrap();
    for (j, r) in seen.references[10..].iter().enumerate() {
        let p = trajectory.at(j);
        assert_eq!(r.sequence, 10 + j as u64, "the step's index");
        assert_eq!(
            [r.x, r.y, r.theta, r.v],
            [p.state[0], p.state[1], p.state[2], p.input[0]]
        );
    }
    assert_eq!([seen.references[10].x, seen.references[10].y], [5.0, 5.0]);
    assert_ne!(seen.references[9].y, 5.0, "the circle before the switch");
}

#[test]
fn a_refused_path_is_a_fault_with_its_reason_and_the_reference_stays() {
    let run = |paths: &[ReferencePath]| {
        let mut c = core();
        let mut seen = Seen::default();
        for k in 0..20 {
            if k == 8 {
                for p in paths {
                    c.on_reference(p, &mut seen.sink());
                }
            }
            c.on_state(k as f64 * 0.05, &state(k), &mut seen.sink());
        }
        (c.faults(), seen)
    };
    let (_, plain) = run(&[]);
    let mut nan = STRAIGHT;
    nan[1][1] = f64::NAN;
    let fast = [[0.0, 0.0, 0.0], [1.0, 50.0, 0.0]];
    let mut backwards = STRAIGHT;
    backwards[2][0] = 1.0;
    let short = ReferencePath {
        len: 1,
        ..path_message(4, &STRAIGHT)
    };
    let oversized = ReferencePath {
        len: 5000,
        ..path_message(5, &STRAIGHT)
    };
    let refused = [
        path_message(1, &nan),
        path_message(2, &fast),
        path_message(3, &backwards),
        short,
        oversized,
    ];
    let (faults, seen) = run(&refused);
    assert_eq!(faults, 5);
    let reasons: Vec<&str> = seen
        .updates
        .iter()
        .map(|u| u.2.as_deref().unwrap())
        .collect();
    assert!(reasons[0].contains("point 2: non-finite"), "{}", reasons[0]);
    assert!(
        reasons[1].contains("input box cannot follow"),
        "{}",
        reasons[1]
    );
    assert!(reasons[2].contains("point 3") && reasons[2].contains("does not increase"));
    assert!(reasons[3].contains("at least 2 points"), "{}", reasons[3]);
    assert!(reasons[4].contains("`len` = 5000"), "{}", reasons[4]);
    let refusals: Vec<_> = seen
        .incidents
        .iter()
        .filter(|i| i.kind == K::ReferenceRefused)
        .map(|i| i.value)
        .collect();
    assert_eq!(refusals, [1.0, 2.0, 3.0, 4.0, 5.0]);
    assert!(!seen.kinds().contains(&K::ReferenceSwitched));
    // the old reference stays: the same steps and commands, bit for bit, as without them
    assert_eq!(seen.references, plain.references);
    let answers = |s: &Seen| -> Vec<(u64, u64, u64)> {
        s.commands
            .iter()
            .map(|c| (c.state_sequence, c.v.to_bits(), c.delta.to_bits()))
            .collect()
    };
    assert_eq!(answers(&seen), answers(&plain));

    // a path taken after a refused one still switches; a second one before the step wins
    let mut c = core();
    let mut seen = Seen::default();
    c.on_state(0.0, &state(0), &mut seen.sink());
    c.on_reference(&path_message(7, &fast), &mut seen.sink());
    c.on_reference(&path_message(8, &STRAIGHT), &mut seen.sink());
    let later: Vec<[f64; 3]> = STRAIGHT.iter().map(|p| [p[0], p[1], p[2] + 1.0]).collect();
    c.on_reference(&path_message(9, &later), &mut seen.sink());
    c.on_state(0.05, &state(1), &mut seen.sink());
    let switches: Vec<_> = seen
        .incidents
        .iter()
        .filter(|i| i.kind == K::ReferenceSwitched)
        .map(|i| (i.state_sequence, i.value))
        .collect();
    assert_eq!(switches, [(1, 9.0)]);
    assert_eq!(seen.references[1].y, 6.0);
}
