//! The paper's data set (§5.1) and a far-from-origin test set.
//!
//! Each trajectory starts at a state `x0` (zero for the paper's set), is driven by smooth random
//! inputs ([`crate::ou`]) and is integrated with the true plant. Trajectory `i` uses its own
//! random stream (ChaCha8, stream `i`), so generation is parallel and yet bit-reproducible.
//!
//! When the plant has imperfections ([`crate::robot`]: `plant.robot = "realistic"`, …), a
//! trajectory records what a real robot's log holds: the **measured** poses (noisy, the
//! heading made continuous along the trajectory as [`crate::ContinuousHeading`] does at a
//! controller's input) and the **commands sent**, not the actuators' states; the robot's
//! noise seed is drawn from the trajectory's stream.
use crate::error::{check_positive, check_range};
use crate::ou::OuProcess;
use crate::plant::integrate;
use crate::{ContinuousHeading, Input, Plant, PlantConfig, Robot, SimError, State};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

/// What a data set is made of.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DatasetConfig {
    /// Number of trajectories `N` (paper: 20,000).
    pub trajectories: usize,
    /// Steps per trajectory `S` (paper: 200, i.e. 201 states).
    pub steps: usize,
    /// Sample time (s) (paper: 0.02).
    pub dt: f64,
    /// Seed of the inputs and of the split.
    pub seed: u64,
    /// The simulated robot.
    pub plant: PlantConfig,
    /// Speed process. Its mean is mostly forward: a symmetric speed distribution leaves a fitted
    /// model with almost no steering authority (docs/design.md#ou-process).
    pub speed: OuProcess,
    /// Steering process.
    pub steering: OuProcess,
    /// Fraction of trajectories in the training split.
    pub train_fraction: f64,
    /// Fraction of trajectories in the validation split (the test split gets the rest).
    pub val_fraction: f64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        Self {
            trajectories: 20_000,
            steps: 200,
            dt: 0.02,
            seed: 0,
            plant: PlantConfig::default(),
            speed: OuProcess {
                mean_range: [0.2, 1.2],
                std: 0.45,
                time_constant: 1.0,
            },
            steering: OuProcess {
                mean_range: [-0.15, 0.15],
                std: 0.3,
                time_constant: 0.5,
            },
            train_fraction: 0.8,
            val_fraction: 0.1,
        }
    }
}

impl DatasetConfig {
    /// Checks every field and names the first bad one.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range(
            "dataset.trajectories",
            self.trajectories as f64,
            1.0,
            10_000_000.0,
        )?;
        check_range("dataset.steps", self.steps as f64, 1.0, 1_000_000.0)?;
        check_positive("dataset.dt", self.dt, 10.0)?;
        self.plant.validate()?;
        self.speed.validate("dataset.speed")?;
        self.steering.validate("dataset.steering")?;
        check_range("dataset.train_fraction", self.train_fraction, 0.0, 1.0)?;
        check_range(
            "dataset.val_fraction",
            self.val_fraction,
            0.0,
            1.0 - self.train_fraction,
        )
    }
}

/// A far-from-origin test set: random start poses, any heading, `|X|, |Y| ≤ radius`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FarTestConfig {
    /// Number of trajectories.
    pub trajectories: usize,
    /// Bound on `|X|` and `|Y|` of the start pose (m).
    pub radius: f64,
    /// Seed (independent of the main set's).
    pub seed: u64,
}

impl Default for FarTestConfig {
    fn default() -> Self {
        Self {
            trajectories: 2_000,
            radius: 50.0,
            seed: 1_000_003,
        }
    }
}

impl FarTestConfig {
    /// Checks `trajectories ≥ 1` and `radius ∈ [0, 1e6]`.
    pub fn validate(&self) -> Result<(), SimError> {
        check_range(
            "far_test.trajectories",
            self.trajectories as f64,
            1.0,
            10_000_000.0,
        )?;
        check_range("far_test.radius", self.radius, 0.0, 1e6)
    }
}

/// Trajectories stored flat, row-major: `x` has shape `(n, steps + 1, 3)`, `u` `(n, steps, 2)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// Number of trajectories.
    pub n: usize,
    /// Steps per trajectory.
    pub steps: usize,
    /// Sample time (s).
    pub dt: f64,
    /// The plant that produced the data.
    pub plant: PlantConfig,
    /// States, `n × (steps + 1) × 3`.
    pub x: Vec<f64>,
    /// Inputs, `n × steps × 2`.
    pub u: Vec<f64>,
}

/// Which split a data set is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Split {
    /// Training (80 %).
    Train,
    /// Validation (10 %).
    Val,
    /// Test (10 %).
    Test,
}

impl Split {
    /// All splits in file order.
    pub const ALL: [Split; 3] = [Split::Train, Split::Val, Split::Test];

    /// Lower-case name (`train`, `val`, `test`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

/// The three splits of a data set.
#[derive(Debug, Clone, PartialEq)]
pub struct Splits {
    /// Training split.
    pub train: Dataset,
    /// Validation split.
    pub val: Dataset,
    /// Test split.
    pub test: Dataset,
}

impl Splits {
    /// The split named `split`.
    pub fn get(&self, split: Split) -> &Dataset {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }
}

impl Dataset {
    /// State `k` of trajectory `i`.
    pub fn state(&self, i: usize, k: usize) -> State {
        let o = (i * (self.steps + 1) + k) * 3;
        State::new(self.x[o], self.x[o + 1], self.x[o + 2])
    }

    /// Input `k` of trajectory `i`.
    pub fn input(&self, i: usize, k: usize) -> Input {
        let o = (i * self.steps + k) * 2;
        Input::new(self.u[o], self.u[o + 1])
    }

    /// The trajectories at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Dataset {
        let xs = (self.steps + 1) * 3;
        let us = self.steps * 2;
        let mut x = Vec::with_capacity(indices.len() * xs);
        let mut u = Vec::with_capacity(indices.len() * us);
        for &i in indices {
            x.extend_from_slice(&self.x[i * xs..(i + 1) * xs]);
            u.extend_from_slice(&self.u[i * us..(i + 1) * us]);
        }
        Dataset {
            n: indices.len(),
            steps: self.steps,
            dt: self.dt,
            plant: self.plant,
            x,
            u,
        }
    }

    /// Checks shapes and finiteness (for data that came from outside).
    pub fn validate(&self) -> Result<(), SimError> {
        if self.x.len() != self.n * (self.steps + 1) * 3 {
            return Err(SimError::invalid(
                "x",
                format!("{} values", self.x.len()),
                &format!("n × (steps + 1) × 3 = {}", self.n * (self.steps + 1) * 3),
            ));
        }
        if self.u.len() != self.n * self.steps * 2 {
            return Err(SimError::invalid(
                "u",
                format!("{} values", self.u.len()),
                &format!("n × steps × 2 = {}", self.n * self.steps * 2),
            ));
        }
        if let Some(p) = self.x.iter().position(|v| !v.is_finite()) {
            return Err(SimError::invalid(
                "x",
                format!("non-finite at flat index {p}"),
                "finite values",
            ));
        }
        if let Some(p) = self.u.iter().position(|v| !v.is_finite()) {
            return Err(SimError::invalid(
                "u",
                format!("non-finite at flat index {p}"),
                "finite values",
            ));
        }
        check_positive("dt", self.dt, 10.0)
    }
}

/// Generates the paper's data set: every trajectory from the zero state.
///
/// `progress` is called with the number of trajectories finished so far (from worker threads).
pub fn generate(
    config: &DatasetConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset, SimError> {
    config.validate()?;
    Ok(generate_from(
        config,
        config.seed,
        config.trajectories,
        progress,
        |_| State::zeros(),
    ))
}

/// Generates the far-from-origin test set with the inputs of `config` and start poses drawn
/// uniformly with `|X|, |Y| ≤ far.radius` and any heading.
pub fn generate_far_test(
    config: &DatasetConfig,
    far: &FarTestConfig,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Dataset, SimError> {
    config.validate()?;
    far.validate()?;
    let radius = far.radius;
    Ok(generate_from(
        config,
        far.seed,
        far.trajectories,
        progress,
        move |rng| {
            State::new(
                rng.random_range(-radius..=radius),
                rng.random_range(-radius..=radius),
                rng.random_range(-PI..PI),
            )
        },
    ))
}

fn generate_from(
    config: &DatasetConfig,
    seed: u64,
    n: usize,
    progress: &(dyn Fn(usize) + Sync),
    start: impl Fn(&mut ChaCha8Rng) -> State + Sync,
) -> Dataset {
    let steps = config.steps;
    let xs = (steps + 1) * 3;
    let us = steps * 2;
    let mut x = vec![0.0; n * xs];
    let mut u = vec![0.0; n * us];
    let workers = std::thread::available_parallelism()
        .map(|p| p.get())
        .unwrap_or(1)
        .clamp(1, 16);
    let per = n.div_ceil(workers).max(1);
    let done = AtomicUsize::new(0);
    std::thread::scope(|scope| {
        for (chunk, (xc, uc)) in x
            .chunks_mut(per * xs)
            .zip(u.chunks_mut(per * us))
            .enumerate()
        {
            let start = &start;
            let done = &done;
            scope.spawn(move || {
                let mut v = vec![0.0; steps];
                let mut d = vec![0.0; steps];
                for (j, (xt, ut)) in xc.chunks_mut(xs).zip(uc.chunks_mut(us)).enumerate() {
                    let i = chunk * per + j;
                    let mut rng = ChaCha8Rng::seed_from_u64(seed);
                    rng.set_stream(i as u64);
                    let x0 = start(&mut rng);
                    simulate_one(config, &mut rng, x0, &mut v, &mut d, xt, ut);
                    let finished = done.fetch_add(1, Ordering::Relaxed) + 1;
                    if finished.is_multiple_of(256) || finished == n {
                        progress(finished);
                    }
                }
            });
        }
    });
    Dataset {
        n,
        steps,
        dt: config.dt,
        plant: config.plant,
        x,
        u,
    }
}

fn simulate_one(
    config: &DatasetConfig,
    rng: &mut ChaCha8Rng,
    x0: State,
    v: &mut [f64],
    d: &mut [f64],
    xt: &mut [f64],
    ut: &mut [f64],
) {
    let limits = config.plant.limits;
    config.speed.sample_path(rng, config.dt, limits.v_max, v);
    config
        .steering
        .sample_path(rng, config.dt, limits.delta_max, d);
    if !config.plant.is_ideal() {
        let seed = rng.next_u64();
        return simulate_robot(config, seed, x0, v, d, xt, ut);
    }
    let mut state = x0;
    xt[..3].copy_from_slice(state.as_slice());
    let zero = State::zeros();
    for k in 0..config.steps {
        let input = Input::new(v[k], d[k]);
        ut[2 * k] = input[0];
        ut[2 * k + 1] = input[1];
        state = integrate(
            &config.plant.params,
            &state,
            &input,
            &zero,
            config.dt,
            config.plant.substeps,
        );
        xt[3 * (k + 1)..3 * (k + 2)].copy_from_slice(state.as_slice());
    }
}

/// One trajectory of the robot with imperfections: the measured poses and the commands sent.
fn simulate_robot(
    config: &DatasetConfig,
    seed: u64,
    x0: State,
    v: &[f64],
    d: &[f64],
    xt: &mut [f64],
    ut: &mut [f64],
) {
    let plant = Plant::new(
        PlantConfig {
            seed,
            ..config.plant
        },
        config.dt,
    )
    .expect("validated with the data set's configuration");
    let mut robot = Robot::new(plant, x0);
    let mut heading = ContinuousHeading::new();
    let mut record = |k: usize, robot: &Robot, xt: &mut [f64]| {
        let y = robot.measured();
        xt[3 * k..3 * k + 3].copy_from_slice(&[y[0], y[1], heading.next(y[2])]);
    };
    record(0, &robot, xt);
    for k in 0..config.steps {
        let input = Input::new(v[k], d[k]);
        ut[2 * k] = input[0];
        ut[2 * k + 1] = input[1];
        robot.step(&input, k as f64 * config.dt);
        record(k + 1, &robot, xt);
    }
}

/// Splits a data set by a seeded shuffle into train / val / test.
///
/// Sizes: `round(N · train_fraction)`, `round(N · val_fraction)`, and the rest.
pub fn split(data: &Dataset, config: &DatasetConfig) -> Splits {
    let n = data.n;
    let mut order: Vec<usize> = (0..n).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    // the trajectories use streams 0..N; the shuffle uses the last one
    rng.set_stream(u64::MAX);
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        order.swap(i, j);
    }
    let n_train = ((n as f64) * config.train_fraction).round() as usize;
    let n_val = (((n as f64) * config.val_fraction).round() as usize).min(n - n_train);
    Splits {
        train: data.select(&order[..n_train]),
        val: data.select(&order[n_train..n_train + n_val]),
        test: data.select(&order[n_train + n_val..]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> DatasetConfig {
        DatasetConfig {
            trajectories: 50,
            steps: 40,
            ..DatasetConfig::default()
        }
    }

    #[test]
    fn shapes_split_sizes_and_limits() {
        let cfg = small();
        let data = generate(&cfg, &|_| {}).unwrap();
        assert_eq!(data.x.len(), 50 * 41 * 3);
        assert_eq!(data.u.len(), 50 * 40 * 2);
        for i in 0..data.n {
            assert_eq!(data.state(i, 0), State::zeros());
        }
        let lim = cfg.plant.limits;
        assert!(
            data.u
                .chunks(2)
                .all(|u| u[0].abs() <= lim.v_max && u[1].abs() <= lim.delta_max)
        );
        // mostly forward speed
        let forward =
            data.u.chunks(2).filter(|u| u[0] > 0.0).count() as f64 / (data.u.len() / 2) as f64;
        assert!(forward > 0.8, "forward fraction {forward}");
        let s = split(&data, &cfg);
        assert_eq!((s.train.n, s.val.n, s.test.n), (40, 5, 5));
        // the split is a partition: every trajectory appears exactly once
        let mut all: Vec<Vec<f64>> = [&s.train, &s.val, &s.test]
            .iter()
            .flat_map(|d| d.x.chunks(41 * 3).map(|c| c.to_vec()).collect::<Vec<_>>())
            .collect();
        let mut orig: Vec<Vec<f64>> = data.x.chunks(41 * 3).map(|c| c.to_vec()).collect();
        all.sort_by(|a, b| a.partial_cmp(b).unwrap());
        orig.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(all, orig);
    }

    #[test]
    fn reproducible_by_seed_and_independent_of_threads() {
        let cfg = small();
        let a = generate(&cfg, &|_| {}).unwrap();
        let b = generate(&cfg, &|_| {}).unwrap();
        assert_eq!(a, b);
        let other = generate(
            &DatasetConfig {
                seed: 1,
                ..cfg.clone()
            },
            &|_| {},
        )
        .unwrap();
        assert_ne!(a.u, other.u);
        // a smaller set gives the same first trajectories: trajectory i depends only on (seed, i)
        let fewer = generate(
            &DatasetConfig {
                trajectories: 7,
                ..cfg.clone()
            },
            &|_| {},
        )
        .unwrap();
        assert_eq!(&a.x[..fewer.x.len()], &fewer.x[..]);
        assert_eq!(split(&a, &cfg), split(&b, &cfg));
    }

    #[test]
    fn states_follow_from_inputs_through_the_plant() {
        let cfg = small();
        let data = generate(&cfg, &|_| {}).unwrap();
        for i in [0, 17, 49] {
            for k in [0, 10, 39] {
                let next = integrate(
                    &cfg.plant.params,
                    &data.state(i, k),
                    &data.input(i, k),
                    &State::zeros(),
                    cfg.dt,
                    cfg.plant.substeps,
                );
                assert_eq!(next, data.state(i, k + 1));
            }
        }
    }

    #[test]
    fn a_realistic_robot_records_measured_poses_and_the_commands_sent() {
        let ideal = small();
        let mut cfg = small();
        cfg.plant.robot = Some(crate::RobotPreset::Realistic);
        cfg.validate().unwrap();
        let a = generate(&cfg, &|_| {}).unwrap();
        assert_eq!(a, generate(&cfg, &|_| {}).unwrap(), "seeded");
        let clean = generate(&ideal, &|_| {}).unwrap();
        // the same commands (the OU paths come first from each trajectory's stream)
        assert_eq!(a.u, clean.u);
        // the poses: measured, not the true ones; noisy at the start (σ = 1 cm)
        assert_ne!(a.x, clean.x);
        let x0 = a.state(3, 0);
        assert!(x0 != State::zeros() && x0.norm() < 0.1, "{x0}");
        // the heading is continuous along each trajectory
        for i in 0..a.n {
            for k in 0..a.steps {
                assert!((a.state(i, k + 1)[2] - a.state(i, k)[2]).abs() < 1.0);
            }
        }
        // the true trajectory, replayed through the same robot, lies under the noise
        let plant = Plant::new(
            PlantConfig {
                seed: 0,
                ..cfg.plant
            },
            cfg.dt,
        )
        .unwrap();
        let mut robot = Robot::new(plant, State::zeros());
        for k in 0..a.steps {
            robot.step(&a.input(3, k), k as f64 * cfg.dt);
        }
        let (truth, measured) = (robot.state(), a.state(3, a.steps));
        let dp = ((truth[0] - measured[0]).powi(2) + (truth[1] - measured[1]).powi(2)).sqrt();
        assert!(dp < 0.06, "{dp}");
    }

    #[test]
    fn far_test_starts_far_with_any_heading() {
        let cfg = small();
        let far = FarTestConfig {
            trajectories: 200,
            ..FarTestConfig::default()
        };
        let d = generate_far_test(&cfg, &far, &|_| {}).unwrap();
        let starts: Vec<State> = (0..d.n).map(|i| d.state(i, 0)).collect();
        assert!(
            starts
                .iter()
                .all(|s| s[0].abs() <= 50.0 && s[1].abs() <= 50.0)
        );
        assert!(starts.iter().any(|s| s[0].abs() > 30.0));
        assert!(starts.iter().any(|s| s[2] > 2.5) && starts.iter().any(|s| s[2] < -2.5));
    }

    #[test]
    fn bad_config_is_named() {
        let mut cfg = small();
        cfg.dt = 0.0;
        assert!(
            generate(&cfg, &|_| {})
                .unwrap_err()
                .to_string()
                .contains("dataset.dt")
        );
        let mut cfg = small();
        cfg.trajectories = 0;
        assert!(
            generate(&cfg, &|_| {})
                .unwrap_err()
                .to_string()
                .contains("dataset.trajectories")
        );
        let mut cfg = small();
        cfg.val_fraction = 0.5;
        assert!(
            generate(&cfg, &|_| {})
                .unwrap_err()
                .to_string()
                .contains("dataset.val_fraction")
        );
    }
}
