//! rosbag2 recordings (MCAP storage) as robot logs, for `kmpc import --rosbag`.
//!
//! A bag made by `ros2 bag record -s mcap` (the default storage since Iron) is an MCAP file
//! whose channels are ROS 2 topics: schema encoding `ros2msg`, message encoding `cdr`. This
//! module reads the odometry (`nav_msgs/msg/Odometry`) and the command topic
//! (`geometry_msgs/msg/Twist`, `TwistStamped` or `ackermann_msgs/msg/AckermannDriveStamped`),
//! decodes them ([`ros2_cdr`]) and resamples them onto a grid of period `Ts`:
//!
//! - the state `[X, Y, θ]` at `t_k` is the odometry interpolated linearly between the two
//!   messages around `t_k` (θ made continuous first, so that it never jumps by 2π);
//! - the input `[v, δ]` of step `k` is the command in effect at the middle of the step,
//!   `t_k + Ts/2` (the last one stamped at or before it), held: a controller answers an
//!   odometry message a little after its stamp, and that answer drives the robot for most of
//!   the step;
//! - a Twist is turned into the bicycle's input by `v = linear.x`,
//!   `δ = atan(angular.z · ℓ / v)` (the inverse of `ω = v tan δ / ℓ`); below
//!   [`V_MIN`] the steering does not move the robot and cannot be recovered, so the previous
//!   command's `δ` is held (0 before any) and a turn in place (`ω ≠ 0` at `v ≈ 0`, which a
//!   bicycle cannot do) is counted;
//! - a grid point whose odometry interval or held command is older than `max_gap` (a pause
//!   in the recording, a controller that stopped) ends a run; the next valid point starts a
//!   new one.
//!
//! Times are integer nanoseconds, so a grid that falls on the messages' stamps gives their
//! values exactly.
use anyhow::{Context, Result, bail};
use ros2_cdr::{AckermannDrive, Odometry, Twist};
use std::path::{Path, PathBuf};

/// Below this speed (m/s) a Twist's steering angle is not recovered from its yaw rate.
pub const V_MIN: f64 = 1e-3;

/// The ROS 2 types of the odometry topic, of a `--cmd` topic (`TWIST`, `TWIST_STAMPED`) and of
/// an `--ackermann` topic.
pub use ros2_cdr::schema::{ACKERMANN, ODOMETRY, TWIST, TWIST_STAMPED};

/// Which kind of command topic a bag is read with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CommandKind {
    /// `Twist` or `TwistStamped` (decided by the topic's type), converted with ℓ.
    Twist {
        /// The wheelbase ℓ (m) of `δ = atan(ω ℓ / v)`.
        wheelbase: f64,
    },
    /// `AckermannDriveStamped`: speed and steering angle as they are.
    Ackermann,
}

/// How messages are timed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum StampSource {
    /// Their `header.stamp`. A Twist has none: the bag's publish time (rosbag2 since Jazzy
    /// writes the sender's time there; older rosbag2 and the `rosbags` package write the time
    /// it was recorded, as in the log time; kmpcd's log the stamp of the state it answers).
    #[default]
    Header,
    /// The time the recorder received them (the bag's log time), for every message.
    Log,
}

/// What to read from a bag and how to resample it.
#[derive(Debug, Clone)]
pub struct BagOptions {
    /// The odometry topic.
    pub odom: String,
    /// The command topic.
    pub cmd: String,
    /// The command topic's kind.
    pub kind: CommandKind,
    /// The grid's period (ns).
    pub ts_ns: i64,
    /// The longest odometry interval, and the oldest held command, inside a run (ns).
    pub max_gap_ns: i64,
    /// How messages are timed.
    pub stamps: StampSource,
}

/// One odometry message, its heading made continuous.
#[derive(Debug, Clone, Copy)]
struct Pose {
    t: i64,
    x: [f64; 3],
}

/// One command as the bicycle's input.
#[derive(Debug, Clone, Copy)]
struct Input {
    t: i64,
    u: [f64; 2],
}

/// A run on the grid: times (s, from the run's start), states `[X, Y, θ]`, inputs `[v, δ]`.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Segment {
    /// Times (s).
    pub t: Vec<f64>,
    /// States.
    pub x: Vec<[f64; 3]>,
    /// Inputs.
    pub u: Vec<[f64; 2]>,
}

/// What was read from one bag.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct BagSummary {
    /// The bag.
    pub path: PathBuf,
    /// The MCAP files read (a bag directory may hold several).
    pub files: usize,
    /// Odometry messages.
    pub odometry: usize,
    /// Command messages.
    pub commands: usize,
    /// The command topic's type.
    pub command_type: String,
    /// Twists with `|v| < V_MIN` and `ω ≠ 0`: turns in place, recorded with `δ` held.
    pub turn_in_place: usize,
    /// Runs on the grid (more than one when the recording pauses).
    pub runs: usize,
    /// Grid points in runs.
    pub samples: usize,
    /// Grid points left out: no command yet, or a gap longer than `max_gap`.
    pub dropped: usize,
}

/// The MCAP files of a bag: the file itself, or every `*.mcap` of a bag directory, in the
/// order rosbag2 numbers them (`run_0.mcap`, `run_1.mcap`, …, `run_10.mcap`).
fn bag_files(path: &Path) -> Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("cannot read the bag directory `{}`", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
        .collect();
    files.sort_by_key(|p| {
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .to_string();
        (name.len(), name)
    });
    if files.is_empty() {
        let sqlite = std::fs::read_dir(path)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .any(|e| e.path().extension().is_some_and(|x| x == "db3"));
        bail!(
            "the bag directory `{}` has no .mcap file{}",
            path.display(),
            if sqlite {
                " (it is in SQLite storage: convert it with `ros2 bag convert` to storage \
                 `mcap`, or record with `ros2 bag record -s mcap`)"
            } else {
                ""
            }
        );
    }
    Ok(files)
}

/// The role of a channel: the odometry, the commands (with their type), or neither.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Odometry,
    Twist,
    TwistStamped,
    Ackermann,
    Other,
}

/// The role of `channel` for `options`; a named topic of the wrong type or encoding is an
/// error.
fn role_of(channel: &mcap::Channel<'_>, options: &BagOptions, file: &str) -> Result<Role> {
    let topic = channel.topic.as_str();
    if topic != options.odom && topic != options.cmd {
        return Ok(Role::Other);
    }
    let schema = channel.schema.as_deref();
    let type_name = schema.map_or("", |s| s.name.as_str());
    if channel.message_encoding != "cdr" || schema.is_some_and(|s| s.encoding != "ros2msg") {
        bail!(
            "`{file}`: topic `{topic}` is encoded as `{}` with a `{}` schema, not as a rosbag2 \
             recording's `cdr` with `ros2msg`",
            channel.message_encoding,
            schema.map_or("(none)", |s| s.encoding.as_str())
        );
    }
    let role = if topic == options.odom {
        (type_name == ODOMETRY).then_some(Role::Odometry)
    } else {
        match (options.kind, type_name) {
            (CommandKind::Twist { .. }, TWIST) => Some(Role::Twist),
            (CommandKind::Twist { .. }, TWIST_STAMPED) => Some(Role::TwistStamped),
            (CommandKind::Ackermann, ACKERMANN) => Some(Role::Ackermann),
            _ => None,
        }
    };
    role.ok_or_else(|| {
        let expected = if topic == options.odom {
            ODOMETRY.to_string()
        } else if options.kind == CommandKind::Ackermann {
            format!("{ACKERMANN} (--ackermann)")
        } else {
            format!("{TWIST} or {TWIST_STAMPED} (--cmd; --ackermann reads {ACKERMANN})")
        };
        anyhow::anyhow!("`{file}`: topic `{topic}` has type `{type_name}`, expected {expected}")
    })
}

/// The decoded messages of a bag, in recording order, with the stamps checked.
#[derive(Default)]
struct Messages {
    poses: Vec<Pose>,
    inputs: Vec<Input>,
    command_type: &'static str,
    turn_in_place: usize,
    /// Every topic seen, with its type, for the error when a named topic is missing.
    topics: std::collections::BTreeMap<String, String>,
    heading: sim::ContinuousHeading,
}

impl Messages {
    fn odometry(&mut self, data: &[u8], log_time: i64, stamps: StampSource) -> Result<()> {
        let m = Odometry::from_cdr(data)?;
        let t = match stamps {
            StampSource::Header => m.stamp_ns,
            StampSource::Log => log_time,
        };
        if ![m.x, m.y, m.yaw].iter().all(|v| v.is_finite()) {
            bail!(
                "non-finite pose (x {}, y {}, yaw {}) at stamp {}",
                m.x,
                m.y,
                m.yaw,
                seconds(t)
            );
        }
        if let Some(last) = self.poses.last()
            && t <= last.t
        {
            bail!(
                "stamp {} is not after the previous message's {}: odometry stamps must increase \
                 (--stamps log times messages by when they were recorded)",
                seconds(t),
                seconds(last.t)
            );
        }
        let yaw = self.heading.next(m.yaw);
        self.poses.push(Pose {
            t,
            x: [m.x, m.y, yaw],
        });
        Ok(())
    }

    fn command(
        &mut self,
        role: Role,
        data: &[u8],
        log_time: i64,
        publish_time: i64,
        options: &BagOptions,
    ) -> Result<()> {
        let header = options.stamps == StampSource::Header;
        let (t, u) = match (role, options.kind) {
            (Role::Ackermann, _) => {
                let m = AckermannDrive::from_cdr(data)?;
                let t = if header { m.stamp_ns } else { log_time };
                (t, [m.speed, m.steering_angle])
            }
            (Role::Twist | Role::TwistStamped, CommandKind::Twist { wheelbase }) => {
                let (stamp, m) = if role == Role::Twist {
                    (publish_time, Twist::from_cdr(data)?)
                } else {
                    Twist::stamped_from_cdr(data)?
                };
                let t = if header { stamp } else { log_time };
                let delta = if m.v.abs() < V_MIN {
                    if m.omega != 0.0 {
                        self.turn_in_place += 1;
                    }
                    self.inputs.last().map_or(0.0, |i| i.u[1])
                } else {
                    (m.omega * wheelbase / m.v).atan()
                };
                (t, [m.v, delta])
            }
            _ => unreachable!("role_of gives command roles of the options' kind"),
        };
        if !u.iter().all(|v| v.is_finite()) {
            bail!(
                "non-finite command (v {}, δ {}) at stamp {}",
                u[0],
                u[1],
                seconds(t)
            );
        }
        if let Some(last) = self.inputs.last()
            && t < last.t
        {
            bail!(
                "stamp {} is before the previous command's {}: command stamps go backwards \
                 (--stamps log times messages by when they were recorded)",
                seconds(t),
                seconds(last.t)
            );
        }
        self.inputs.push(Input { t, u });
        Ok(())
    }
}

fn seconds(t_ns: i64) -> String {
    format!("{:.9} s", t_ns as f64 * 1e-9)
}

/// The error of a message of the bag `file` that cannot be read; for zstd-compressed chunks
/// in a kmpc built without zstd, how to build one with it.
fn unreadable(file: &str, e: mcap::McapError) -> anyhow::Error {
    let zstd_missing = matches!(&e, mcap::McapError::UnsupportedCompression(c) if c == "zstd");
    let e = anyhow::Error::new(e).context(format!("`{file}` cannot be read"));
    if zstd_missing && !cfg!(feature = "rosbag-zstd") {
        return e.context(format!(
            "`{file}` has zstd-compressed chunks, and this kmpc was built without zstd (cargo \
             feature `rosbag-zstd`, on by default; `scripts/run-all.sh` builds without it): \
             build it with `cargo build --release -p kmpc`"
        ));
    }
    e
}

/// Reads one MCAP file's messages of the two topics into `messages`.
fn read_file(path: &Path, options: &BagOptions, messages: &mut Messages) -> Result<()> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).with_context(|| format!("cannot read the bag `{file}`"))?;
    if bytes.starts_with(b"SQLite format 3") {
        bail!(
            "`{file}` is a rosbag2 in SQLite storage: convert it with `ros2 bag convert` to \
             storage `mcap`, or record with `ros2 bag record -s mcap`"
        );
    }
    let stream = mcap::MessageStream::new(&bytes)
        .with_context(|| format!("`{file}` is not an MCAP file"))?;
    // roles by channel id, found at a channel's first message
    let mut roles: Vec<Option<Role>> = Vec::new();
    let mut counts = [0usize; 2];
    for message in stream {
        let message = message.map_err(|e| unreadable(&file, e))?;
        let id = usize::from(message.channel.id);
        if roles.len() <= id {
            roles.resize(id + 1, None);
        }
        let role = match roles[id] {
            Some(r) => r,
            None => {
                let c = &message.channel;
                let type_name = c.schema.as_ref().map_or("", |s| s.name.as_str());
                messages
                    .topics
                    .insert(c.topic.clone(), type_name.to_string());
                let r = role_of(c, options, &file)?;
                roles[id] = Some(r);
                r
            }
        };
        let log_time = i64::try_from(message.log_time).unwrap_or(i64::MAX);
        let publish_time = i64::try_from(message.publish_time).unwrap_or(i64::MAX);
        let (topic, index, result) = match role {
            Role::Other => continue,
            Role::Odometry => {
                counts[0] += 1;
                let r = messages.odometry(&message.data, log_time, options.stamps);
                (&options.odom, counts[0], r)
            }
            _ => {
                counts[1] += 1;
                messages.command_type = match role {
                    Role::Twist => TWIST,
                    Role::TwistStamped => TWIST_STAMPED,
                    _ => ACKERMANN,
                };
                let r = messages.command(role, &message.data, log_time, publish_time, options);
                (&options.cmd, counts[1], r)
            }
        };
        result.with_context(|| format!("`{file}`: message {index} of `{topic}`"))?;
    }
    Ok(())
}

/// Reads the bag at `path` (a `.mcap` file or a bag directory) and resamples it.
pub fn read_bag(path: &Path, options: &BagOptions) -> Result<(Vec<Segment>, BagSummary)> {
    let files = bag_files(path)?;
    let mut messages = Messages::default();
    for file in &files {
        read_file(file, options, &mut messages)?;
    }
    for (topic, what, count) in [
        (&options.odom, "odometry", messages.poses.len()),
        (&options.cmd, "command", messages.inputs.len()),
    ] {
        if count == 0 {
            let seen: Vec<String> = messages
                .topics
                .iter()
                .map(|(t, ty)| format!("{t} ({ty})"))
                .collect();
            bail!(
                "the bag `{}` has no {what} message on `{topic}`; its topics: {}",
                path.display(),
                if seen.is_empty() {
                    "none".to_string()
                } else {
                    seen.join(", ")
                }
            );
        }
    }
    let (segments, dropped) = resample(&messages.poses, &messages.inputs, options);
    let summary = BagSummary {
        path: path.to_path_buf(),
        files: files.len(),
        odometry: messages.poses.len(),
        commands: messages.inputs.len(),
        command_type: messages.command_type.to_string(),
        turn_in_place: messages.turn_in_place,
        runs: segments.len(),
        samples: segments.iter().map(|s| s.t.len()).sum(),
        dropped,
    };
    Ok((segments, summary))
}

/// The odometry at `t` between `a` and `b` (`a.t ≤ t ≤ b.t`), linear in each coordinate.
fn interpolate(a: &Pose, b: &Pose, t: i64) -> [f64; 3] {
    if t == a.t {
        return a.x;
    }
    let w = (t - a.t) as f64 / (b.t - a.t) as f64;
    std::array::from_fn(|i| a.x[i] + w * (b.x[i] - a.x[i]))
}

/// The grid `t_0 + k Ts` from the first odometry message to the last, cut into runs at gaps
/// and where no command has come yet (module docs); also the number of grid points left out.
fn resample(poses: &[Pose], inputs: &[Input], options: &BagOptions) -> (Vec<Segment>, usize) {
    let (ts, max_gap) = (options.ts_ns, options.max_gap_ns);
    let (first, last) = (poses[0].t, poses[poses.len() - 1].t);
    let mut segments = Vec::new();
    let mut current = Segment::default();
    let mut run_start = 0i64;
    let (mut i, mut j, mut dropped) = (0usize, 0usize, 0usize);
    let mut t = first;
    while t <= last {
        // the odometry interval [i, i + 1] around t, and the command in effect at t + Ts/2
        while i + 1 < poses.len() && poses[i + 1].t <= t {
            i += 1;
        }
        let mid = t + ts / 2;
        while j + 1 < inputs.len() && inputs[j + 1].t <= mid {
            j += 1;
        }
        let exact = poses[i].t == t;
        let pose_ok = exact || poses[i + 1].t - poses[i].t <= max_gap;
        let input_ok = inputs[j].t <= mid && mid - inputs[j].t <= max_gap;
        if pose_ok && input_ok {
            if current.t.is_empty() {
                run_start = t;
            }
            let x = if exact {
                poses[i].x
            } else {
                interpolate(&poses[i], &poses[i + 1], t)
            };
            current.t.push((t - run_start) as f64 * 1e-9);
            current.x.push(x);
            current.u.push(inputs[j].u);
        } else {
            dropped += 1;
            if !current.t.is_empty() {
                segments.push(std::mem::take(&mut current));
            }
        }
        t += ts;
    }
    if !current.t.is_empty() {
        segments.push(current);
    }
    (segments, dropped)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(ts_ns: i64) -> BagOptions {
        BagOptions {
            odom: "/odom".into(),
            cmd: "/cmd_vel".into(),
            kind: CommandKind::Twist { wheelbase: 0.3 },
            ts_ns,
            max_gap_ns: 500_000_000,
            stamps: StampSource::Header,
        }
    }

    fn pose(t: i64, x: f64) -> Pose {
        Pose {
            t,
            x: [x, 2.0 * x, 0.1 * x],
        }
    }

    fn input(t: i64, v: f64) -> Input {
        Input { t, u: [v, -v] }
    }

    #[test]
    fn the_grid_interpolates_the_pose_and_holds_the_command_of_mid_step() {
        // odometry at 100 Hz, commands at 20 Hz 3 ms after each odometry stamp, grid 50 ms
        let poses: Vec<Pose> = (0..=100).map(|k| pose(k * 10_000_000, k as f64)).collect();
        let inputs: Vec<Input> = (0..20)
            .map(|k| input(k * 50_000_000 + 3_000_000, k as f64))
            .collect();
        let (segments, dropped) = resample(&poses, &inputs, &options(50_000_000));
        assert_eq!((segments.len(), dropped), (1, 0));
        let s = &segments[0];
        // from the first odometry (0 s) to the last (1 s)
        assert_eq!(s.t.len(), 21);
        for k in 0..21 {
            assert!((s.t[k] - k as f64 * 0.05).abs() < 1e-12);
            assert_eq!(s.x[k], poses[5 * k].x, "{k}");
            // the command of 50 k + 3 ms is in effect at mid-step 50 k + 25 ms
            let c = k.min(19) as f64;
            assert_eq!(s.u[k], [c, -c], "{k}");
        }
        // a grid between the odometry stamps interpolates: 20 ms steps from 0, odometry
        // every 30 ms
        let poses: Vec<Pose> = (0..=10).map(|k| pose(k * 30_000_000, k as f64)).collect();
        let (segments, _) = resample(&poses, &inputs, &options(20_000_000));
        let s = &segments[0];
        assert_eq!(s.t.len(), 16);
        for (k, x) in s.x.iter().enumerate() {
            let want = k as f64 * 20.0 / 30.0;
            assert!(
                (x[0] - want).abs() < 1e-12 && (x[2] - 0.1 * want).abs() < 1e-12,
                "{k}: {x:?}"
            );
        }
        // no command until 33 ms: the grid points at 0 and 20 ms (mid-steps 10 and 30 ms) are
        // left out
        let late: Vec<Input> = vec![input(33_000_000, 1.0)];
        let (segments, dropped) = resample(&poses, &late, &options(20_000_000));
        assert_eq!((segments[0].t.len(), dropped), (14, 2));
    }

    #[test]
    fn a_grid_on_the_stamps_gives_the_messages_exactly() {
        let poses: Vec<Pose> = (0..10)
            .map(|k| pose(k * 50_000_000, 0.1 * k as f64))
            .collect();
        let inputs: Vec<Input> = (0..10).map(|k| input(k * 50_000_000, k as f64)).collect();
        let (segments, _) = resample(&poses, &inputs, &options(50_000_000));
        let s = &segments[0];
        assert_eq!(s.x, poses.iter().map(|p| p.x).collect::<Vec<_>>());
        assert_eq!(s.u, inputs.iter().map(|i| i.u).collect::<Vec<_>>());
    }

    #[test]
    fn gaps_in_the_odometry_or_the_commands_cut_runs() {
        // odometry every 50 ms with a 2 s pause after 1 s; commands stop at 4 s
        let mut poses: Vec<Pose> = (0..=20).map(|k| pose(k * 50_000_000, 0.0)).collect();
        poses.extend((60..=120).map(|k| pose(k * 50_000_000, 0.0)));
        let inputs: Vec<Input> = (0..=80).map(|k| input(k * 50_000_000, 1.0)).collect();
        let (segments, dropped) = resample(&poses, &inputs, &options(50_000_000));
        let lens: Vec<usize> = segments.iter().map(|s| s.t.len()).collect();
        // 0..=1 s; 3 s..=4.45 s (the command of 4 s is held to 4.5 s: mid-step 4.45 + 0.025);
        // the rest: no odometry in the pause (39 points), a command older than max_gap (from
        // 4.5 s to 6 s: 31 points)
        assert_eq!(lens, vec![21, 30], "{lens:?}");
        assert_eq!(dropped, 39 + 31);
        assert_eq!(segments[1].t[0], 0.0);
    }

    #[test]
    fn twists_become_steering_angles_and_turns_in_place_hold_it() {
        let mut m = Messages::default();
        let o = options(50_000_000);
        let twist = |v: f64, w: f64| {
            let mut b = vec![0u8, 1, 0, 0];
            for x in [v, 0.0, 0.0, 0.0, 0.0, w] {
                b.extend_from_slice(&x.to_le_bytes());
            }
            b
        };
        // a Twist is timed by its publish time (the log time is the recorder's)
        m.command(Role::Twist, &twist(1.0, 1.0), 900, 10, &o)
            .unwrap();
        assert_eq!(m.inputs[0].t, 10);
        // δ = atan(ω ℓ / v) = atan(0.3)
        assert!((m.inputs[0].u[1] - 0.3f64.atan()).abs() < 1e-15);
        // reversing: ω = v tan δ / ℓ with v < 0 gives the same δ back
        let d = 0.2f64;
        m.command(Role::Twist, &twist(-0.5, -0.5 * d.tan() / 0.3), 901, 20, &o)
            .unwrap();
        assert!((m.inputs[1].u[1] - d).abs() < 1e-15);
        // standing and turning: δ held, counted
        m.command(Role::Twist, &twist(0.0, 0.4), 902, 30, &o)
            .unwrap();
        assert_eq!(m.inputs[2].u, [0.0, m.inputs[1].u[1]]);
        assert_eq!(m.turn_in_place, 1);
        // published earlier than the last: an error
        let e = m
            .command(Role::Twist, &twist(1.0, 0.0), 903, 25, &o)
            .unwrap_err();
        assert!(e.to_string().contains("go backwards"), "{e}");
        let e = m
            .command(Role::Twist, &twist(f64::NAN, 0.0), 904, 40, &o)
            .unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
    }

    #[test]
    fn odometry_stamps_must_increase_and_headings_become_continuous() {
        let mut m = Messages::default();
        let odom = |t: i64, yaw: f64| {
            let mut b = vec![0u8, 1, 0, 0];
            b.extend_from_slice(&((t / 1_000_000_000) as i32).to_le_bytes());
            b.extend_from_slice(&((t % 1_000_000_000) as u32).to_le_bytes());
            b.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0]); // frame_id "" (4 + 1 bytes), pad to 4
            b.extend_from_slice(&[1, 0, 0, 0, 0, 0, 0, 0]); // child_frame_id "", pad to 8
            let q = [0.0, 0.0, (yaw / 2.0).sin(), (yaw / 2.0).cos()];
            let pose = [1.0f64, 2.0, 0.0].into_iter().chain(q).chain([0.0; 36]);
            let twist = [0.5f64, 0.0, 0.0, 0.0, 0.0, 0.0]
                .into_iter()
                .chain([0.0; 36]);
            for x in pose.chain(twist) {
                b.extend_from_slice(&x.to_le_bytes());
            }
            b
        };
        m.odometry(&odom(1_000_000_000, 3.1), 0, StampSource::Header)
            .unwrap();
        m.odometry(&odom(1_050_000_000, -3.1), 0, StampSource::Header)
            .unwrap();
        let tau = std::f64::consts::TAU;
        assert!(
            (m.poses[1].x[2] - (tau - 3.1)).abs() < 1e-12,
            "{:?}",
            m.poses[1]
        );
        let e = m
            .odometry(&odom(1_050_000_000, 0.0), 0, StampSource::Header)
            .unwrap_err();
        assert!(e.to_string().contains("must increase"), "{e}");
        // by log time instead
        m.odometry(&odom(0, 0.0), 2_000_000_000, StampSource::Log)
            .unwrap();
        assert_eq!(m.poses[2].t, 2_000_000_000);
    }
}
