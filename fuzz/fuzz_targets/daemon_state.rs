//! The daemon's state validation on arbitrary payload bytes: `RobotState` samples built from
//! the raw bytes of the shared-memory payload (9 little-endian 8-byte fields, any bit pattern)
//! and clock ticks, fed to `daemon::core::Core::on_state` / `on_tick`. Every published command
//! must be finite and inside the input box.
//!
//! Input: byte 0 picks the safety rules (bit 0: `reject_non_finite`, bit 1:
//! `reject_out_of_order`); then at most 16 events, each a byte: even for a state of the next
//! 72 bytes, odd for a clock tick `byte / 2` ms after the last event.
//!
//! A core takes some 10 ms to build (its solvers are set up for every horizon), so each
//! safety variant's core lives across inputs, as it does in the daemon; an input is one session
//! that ends with the plant's death (the next state starts a new session and resets the
//! controller).
#![no_main]
use apst_mpc::{Controller, ControllerConfig};
use kmpc_bus::messages::RobotState;
use kmpcd::config::SafetyConfig;
use kmpcd::core::{Core, Output};
use kmpcd::tracker::Tracker;
use libfuzzer_sys::fuzz_target;
use sim::{BicycleParams, InputLimits, ReferenceConfig};
use std::cell::RefCell;

const STATE_BYTES: usize = 72;
const MAX_EVENTS: usize = 16;

fn core(safety: SafetyConfig) -> Core {
    // a short horizon: the validation is under test, and a solve is most of an input's time
    let mut config = ControllerConfig::mpc();
    config.horizon = 5;
    config.adaptive_horizon.min = 5;
    let model = apst_mpc::analytic::kinematic_bilinear(5, config.ts, &BicycleParams::nominal());
    let reference = ReferenceConfig::by_name("circle")
        .expect("a built-in reference")
        .build()
        .expect("a valid reference")
        .sample(config.ts, 20.0, &BicycleParams::nominal(), &config.limits)
        .expect("a sampled reference");
    let controller = Controller::new(config, model).expect("a valid controller");
    Core::new(
        Tracker::new(controller, reference).expect("a tracker"),
        safety,
    )
}

fn word(b: &[u8], i: usize) -> u64 {
    u64::from_le_bytes(b[8 * i..8 * i + 8].try_into().expect("8 bytes"))
}

/// The payload as the daemon sees it in shared memory.
fn state_from_bytes(b: &[u8]) -> RobotState {
    RobotState {
        stamp_ns: word(b, 0),
        sequence: word(b, 1),
        time: f64::from_bits(word(b, 2)),
        x: f64::from_bits(word(b, 3)),
        y: f64::from_bits(word(b, 4)),
        theta: f64::from_bits(word(b, 5)),
        v: f64::from_bits(word(b, 6)),
        delta: f64::from_bits(word(b, 7)),
        flags: word(b, 8),
    }
}

/// The rules of variant `v` (bit 0: `reject_non_finite`, bit 1: `reject_out_of_order`).
fn safety(v: usize) -> SafetyConfig {
    SafetyConfig {
        reject_non_finite: v & 1 != 0,
        reject_out_of_order: v & 2 != 0,
        ..SafetyConfig::default()
    }
}

thread_local! {
    static CORES: RefCell<Vec<Core>> = RefCell::new((0..4).map(|v| core(safety(v))).collect());
}

fn check(o: Output, limits: &InputLimits) {
    if let Output::Command(c) = o {
        assert!(
            c.v.is_finite() && c.delta.is_finite(),
            "a non-finite command {c:?}"
        );
        assert!(
            limits.contains(&sim::Input::new(c.v, c.delta), 1e-9),
            "a command outside the input box {c:?}"
        );
    }
}

fuzz_target!(
    // the cores are built before the first input, not on its clock
    init: {
        CORES.with(|_| {});
    },
    |data: &[u8]| {
        let Some((&rules, mut rest)) = data.split_first() else {
            return;
        };
        let variant = (rules & 3) as usize;
        CORES.with(|cores| {
            let mut cores = cores.borrow_mut();
            let core = &mut cores[variant];
            let limits = ControllerConfig::mpc().limits;
            let mut now = 1.0;
            let mut sink = |o: Output| check(o, &limits);
            for _ in 0..MAX_EVENTS {
                let Some((&kind, tail)) = rest.split_first() else {
                    break;
                };
                if kind % 2 == 0 {
                    if tail.len() < STATE_BYTES {
                        break;
                    }
                    core.on_state(now, &state_from_bytes(&tail[..STATE_BYTES]), &mut sink);
                    rest = &tail[STATE_BYTES..];
                } else {
                    now += f64::from(kind / 2) * 1e-3;
                    core.on_tick(now, &mut sink);
                    rest = tail;
                }
            }
            core.on_plant_dead(now + 1.0, &mut sink);
        });
    }
);
