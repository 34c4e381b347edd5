use super::*;
use crate::plant::integrate;
use crate::wrap_angle;

fn traj(cfg: &ReferenceConfig, duration: f64) -> ReferenceTrajectory {
    cfg.build()
        .unwrap()
        .sample(
            0.01,
            duration,
            &BicycleParams::nominal(),
            &InputLimits::default(),
        )
        .unwrap()
}

/// Drives the nominal model with `u_r` for `window` samples from `x_r(k)`, for every 10th `k`.
/// Returns the largest position and heading deviation from `x_r`, and the bounds they must
/// respect.
///
/// The feed-forward formula of docs/design.md#references neglects the slip angle's rate `β̇_r`: the
/// model's heading rate is `v κ` where the reference's is `v κ − β̇_r`. So over a window the
/// heading may drift by the change of `β_r` in it, and the position by that angle times the
/// distance driven — and by no more: that is what "consistent" means here. (Where `κ` is constant,
/// as on the circle, the feed-forward is exact.)
fn feed_forward_check(t: &ReferenceTrajectory, window: usize) {
    feed_forward_check_with(t, window, &BicycleParams::nominal());
}

/// [`feed_forward_check`] on the bicycle of parameters `p` (the reference sampled for them).
fn feed_forward_check_with(t: &ReferenceTrajectory, window: usize, p: &BicycleParams) {
    let p = *p;
    let beta = |k: usize| {
        let v = t.points[k].input[0];
        (p.rear_axle_distance * t.points[k].curvature * (1.0 + p.understeer_gain * v * v)).asin()
    };
    for start in (0..t.len().saturating_sub(window)).step_by(10) {
        let mut x = t.points[start].state;
        let (mut beta_change, mut distance) = (0.0f64, 0.0f64);
        for k in start..start + window {
            x = integrate(&p, &x, &t.points[k].input, &State::zeros(), t.dt, 4);
            beta_change = beta_change.max((beta(k + 1) - beta(start)).abs());
            distance += t.points[k].input[0] * t.dt;
            let r = t.points[k + 1].state;
            let pos = ((x[0] - r[0]).powi(2) + (x[1] - r[1]).powi(2)).sqrt();
            let head = wrap_angle(x[2] - r[2]).abs();
            let head_bound = beta_change + 1e-3;
            // margin for the zero-order hold of u_r over each sample (κ and v change within it)
            let pos_bound = 1.05 * distance * beta_change + 1e-3;
            assert!(
                head <= head_bound && pos <= pos_bound,
                "from t = {}: at t = {} heading error {head} (bound {head_bound}), \
                 position error {pos} (bound {pos_bound})",
                t.points[start].t,
                t.points[k + 1].t
            );
        }
    }
}

#[test]
fn circle_geometry_and_feed_forward() {
    let c = Circle::default();
    let t = traj(&ReferenceConfig::Circle(c), 20.0);
    for p in &t.points {
        let r = ((p.state[0] - c.center[0]).powi(2) + (p.state[1] - c.center[1]).powi(2)).sqrt();
        assert!((r - c.radius).abs() < 1e-12);
        assert!((p.curvature - 1.0 / c.radius).abs() < 1e-9);
        assert!((p.input[0] - c.speed).abs() < 1e-12);
    }
    // heading is continuous (unwrapped) and grows by v/R per second
    let last = t.points.last().unwrap();
    let beta = (BicycleParams::nominal().rear_axle_distance / c.radius).asin();
    assert!((last.state[2] - (20.0 * c.speed / c.radius - beta)).abs() < 1e-9);
    feed_forward_check(&t, t.len() - 1);
}

#[test]
fn lane_change_offsets_and_feed_forward() {
    let c = DoubleLaneChange::default();
    let t = traj(&ReferenceConfig::DoubleLaneChange(c), 20.0);
    assert!((t.points[0].state[1] - c.start[1]).abs() < 1e-3);
    // in the middle of the shifted section the offset is reached
    let mid = ((c.shifts[0] + c.shifts[1]) / 2.0 / c.speed / t.dt) as usize;
    assert!((t.points[mid].state[1] - (c.start[1] + c.offset)).abs() < 1e-2);
    // after the second shift it is back
    let end = t.points.last().unwrap();
    assert!((end.state[1] - c.start[1]).abs() < 1e-3);
    assert!((end.state[0] - (c.start[0] + 20.0 * c.speed)).abs() < 1e-9);
    // the path speed stays within the speed limit, so u_r is not clipped
    assert!(
        t.points
            .iter()
            .all(|p| p.input[0] < InputLimits::default().v_max)
    );
    feed_forward_check(&t, 100);
}

#[test]
fn square_corners_and_feed_forward() {
    let c = Square::default();
    let t = traj(&ReferenceConfig::Square(c), 30.0);
    let (lo_x, lo_y) = (c.corner[0], c.corner[1]);
    let (hi_x, hi_y) = (lo_x + c.side, lo_y + c.side);
    for p in &t.points {
        let (x, y) = (p.state[0], p.state[1]);
        assert!(x >= lo_x - 1e-9 && x <= hi_x + 1e-9 && y >= lo_y - 1e-9 && y <= hi_y + 1e-9);
        // corners are rounded: no point nearer to a square corner than the rounding allows
        for (cx, cy) in [(lo_x, lo_y), (hi_x, lo_y), (hi_x, hi_y), (lo_x, hi_y)] {
            let d = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            let min = c.corner_radius * (2f64.sqrt() - 1.0);
            assert!(d >= min - 1e-9, "point ({x}, {y}) cuts corner ({cx}, {cy})");
        }
        assert!(p.curvature.abs() < 1e-9 || (p.curvature - 1.0 / c.corner_radius).abs() < 1e-9);
    }
    // the extreme points of the path touch each side
    let max_x = t.points.iter().map(|p| p.state[0]).fold(f64::MIN, f64::max);
    let max_y = t.points.iter().map(|p| p.state[1]).fold(f64::MIN, f64::max);
    assert!((max_x - hi_x).abs() < 1e-6 && (max_y - hi_y).abs() < 1e-6);
    assert!((t.points[0].state[0] - (lo_x + c.start_offset)).abs() < 1e-12);
    // at the corners the curvature jumps, and with it β_r and the reference heading
    feed_forward_check(&t, 100);
}

#[test]
fn figure_eight_is_periodic_and_consistent() {
    let c = FigureEight::default();
    let t = traj(&ReferenceConfig::FigureEight(c), 40.0);
    let period = TAU_OVER(c.omega());
    let k = (period / t.dt).round() as usize;
    let (a, b) = (t.points[0].state, t.points[k].state);
    assert!(((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() < 0.02);
    feed_forward_check(&t, 100);
}

#[allow(non_snake_case)]
fn TAU_OVER(w: f64) -> f64 {
    std::f64::consts::TAU / w
}

#[test]
fn points_path_interpolates_and_is_consistent() {
    // points sampled from the default circle at 0.5 s
    let c = Circle::default();
    let pts: Vec<[f64; 3]> = (0..41)
        .map(|i| {
            let t = i as f64 * 0.5;
            let s = c.sample(t);
            [t, s.position.x, s.position.y]
        })
        .collect();
    let t = traj(
        &ReferenceConfig::Points {
            points: pts.clone(),
        },
        18.0,
    );
    for p in &pts[..37] {
        let k = (p[0] / t.dt).round() as usize;
        let s = t.points[k].state;
        assert!((s[0] - p[1]).abs() < 1e-9 && (s[1] - p[2]).abs() < 1e-9);
    }
    // between the knots the spline stays close to the circle
    for pt in &t.points[100..1700] {
        let r = ((pt.state[0] - c.center[0]).powi(2) + (pt.state[1] - c.center[1]).powi(2)).sqrt();
        assert!((r - c.radius).abs() < 2e-3, "radius {r}");
    }
    let beyond = t.at(100_000);
    assert_eq!(beyond.input, Input::zeros());
}

#[test]
fn csv_parsing_and_errors() {
    let ok = parse_points_csv("t,X,Y\n0,0,0\n# comment\n\n1,1,0\n2,2,1\n").unwrap();
    assert_eq!(ok.len(), 3);
    let e = parse_points_csv("t,X,Y\n0,0,0\n1,abc,0\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 3"), "{e}");
    let e = parse_points_csv("0,0\n").unwrap_err().to_string();
    assert!(e.contains("3 columns"), "{e}");
    let e = PointsPath::new(&[[0.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
        .unwrap_err()
        .to_string();
    assert!(e.contains("does not increase"), "{e}");
    let e = PointsPath::new(&[[0.0, 0.0, 0.0]]).unwrap_err().to_string();
    assert!(e.contains("at least 2"), "{e}");
}

#[test]
fn unknown_reference_name_is_an_error() {
    let e = ReferenceConfig::by_name("spiral").unwrap_err().to_string();
    assert!(e.contains("spiral") && e.contains("circle"), "{e}");
    for name in ["circle", "double-lane-change", "square", "figure-eight"] {
        ReferenceConfig::by_name(name).unwrap().validate().unwrap();
    }
}

/// The circle sampled for the plant's own parameters (`K > 0`), driven open loop on that plant
/// with its `u_r` from `x_r(0)`, stays on the circle and on the reference's heading: the
/// understeer is in the feed-forward. The nominal formula (`K` ignored) on the same geometry
/// drifts.
#[test]
fn understeer_feed_forward_drives_the_plant_along_the_circle() {
    let p = BicycleParams::plant();
    assert!(p.understeer_gain > 0.0);
    let c = Circle::default();
    let reference = ReferenceConfig::Circle(c).build().unwrap();
    let limits = InputLimits::default();
    let t = reference.sample(0.05, 20.0, &p, &limits).unwrap();
    let no_k = BicycleParams {
        understeer_gain: 0.0,
        ..p
    };
    let t_no_k = reference.sample(0.05, 20.0, &no_k, &limits).unwrap();
    let drive = |t: &ReferenceTrajectory| {
        let mut x = t.points[0].state;
        let mut worst = (0.0f64, 0.0f64);
        for k in 0..t.len() - 1 {
            x = integrate(&p, &x, &t.points[k].input, &State::zeros(), t.dt, 4);
            let r = t.points[k + 1].state;
            let pos = ((x[0] - r[0]).powi(2) + (x[1] - r[1]).powi(2)).sqrt();
            let radius =
                ((x[0] - c.center[0]).powi(2) + (x[1] - c.center[1]).powi(2)).sqrt() - c.radius;
            worst = (
                worst.0.max(pos),
                worst.1.max(wrap_angle(x[2] - r[2]).abs().max(radius.abs())),
            );
        }
        worst
    };
    let (pos, other) = drive(&t);
    assert!(
        pos < 1e-6 && other < 1e-6,
        "position {pos}, heading/radius {other}"
    );
    let (pos_no_k, _) = drive(&t_no_k);
    assert!(pos_no_k > 0.1, "without K the plant drifts: {pos_no_k}");
    // and the consistency check of the other paths holds for these parameters too
    let eight = ReferenceConfig::FigureEight(FigureEight::default())
        .build()
        .unwrap()
        .sample(0.01, 40.0, &p, &limits)
        .unwrap();
    feed_forward_check_with(&eight, 100, &p);
}

/// With `K = 0` the sampled reference is bit for bit that of the nominal formula
/// (docs/design.md#references) `β_r = asin(ℓr κ)`, `δ_r = atan(ℓ κ / cos β_r)`.
#[test]
fn zero_understeer_is_bit_identical_to_the_nominal_formula() {
    let p = BicycleParams::nominal();
    assert_eq!(p.understeer_gain, 0.0);
    let limits = InputLimits::default();
    for name in ["circle", "double-lane-change", "square", "figure-eight"] {
        let t = ReferenceConfig::by_name(name)
            .unwrap()
            .build()
            .unwrap()
            .sample(0.05, 30.0, &p, &limits)
            .unwrap();
        for pt in &t.points {
            let kappa = pt.curvature;
            let beta = (p.rear_axle_distance * kappa).clamp(-1.0, 1.0).asin();
            let delta = (p.wheelbase * kappa / beta.cos())
                .atan()
                .clamp(-limits.delta_max, limits.delta_max);
            assert_eq!(
                pt.input[1].to_bits(),
                delta.to_bits(),
                "{name} at t = {}",
                pt.t
            );
        }
    }
}

#[test]
fn csv_columns_are_read_by_header_name_and_errors_name_the_file_line() {
    // the header says which column is which
    let p = parse_points_csv("X,Y,t\n1,2,0\n3,4,1\n").unwrap();
    assert_eq!(p, vec![[0.0, 1.0, 2.0], [1.0, 3.0, 4.0]]);
    let p = parse_points_csv("id, y ,t,x\n7,2,0,1\n8,4,1,3\n").unwrap();
    assert_eq!(p, vec![[0.0, 1.0, 2.0], [1.0, 3.0, 4.0]]);
    // without a header: t,X,Y
    let p = parse_points_csv("0,1,2\n1,3,4\n").unwrap();
    assert_eq!(p, vec![[0.0, 1.0, 2.0], [1.0, 3.0, 4.0]]);
    let e = |text: &str| parse_points_csv(text).unwrap_err().to_string();
    // the bad row is on line 4 of the file
    assert_eq!(
        e("t,X,Y\n0,0,0\n1,1,0\n1,2,0\n"),
        "reference points, line 4: time 1 does not increase (previous 1)"
    );
    // comments and blank lines count as lines
    assert_eq!(
        e("# a path\nt,X,Y\n0,0,0\n\n1,abc,0\n"),
        "reference points, line 5: `abc` in column `X` is not a number"
    );
    assert_eq!(
        e("t,X\n0,0\n"),
        "reference points, line 1: no column `Y` in the header `t,X`"
    );
    assert_eq!(
        e("t,X,Y\n0,0,0\n1,0\n"),
        "reference points, line 3: 2 fields, the header has 3"
    );
}

/// The four corners of a square with sides of `side` m driven at 1 m/s, closed: the
/// waypoints of a sparse path.
fn sparse_square(side: f64) -> ReferenceConfig {
    let corners = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.0, 0.0]];
    ReferenceConfig::Points {
        points: corners
            .iter()
            .enumerate()
            .map(|(i, c)| [side * i as f64, side * c[0], side * c[1]])
            .collect(),
    }
}

#[test]
fn sparse_waypoints_are_joined_without_bulging_past_the_corners() {
    let t = traj(&sparse_square(4.0), 16.0);
    // how far the path leaves the square the waypoints span
    let outside = t
        .points
        .iter()
        .map(|p| {
            let (x, y) = (p.state[0], p.state[1]);
            [-x, x - 4.0, -y, y - 4.0].into_iter().fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    // a natural cubic spline through these points swings 0.70 m wide of the square (0.60 m
    // through the first four alone); the corner-tightened Catmull–Rom curve half as far
    assert!(outside < 0.36, "the path leaves the square by {outside} m");
    let open = ReferenceConfig::Points {
        points: vec![
            [0.0, 0.0, 0.0],
            [4.0, 4.0, 0.0],
            [8.0, 4.0, 4.0],
            [12.0, 0.0, 4.0],
        ],
    };
    let outside_open = traj(&open, 12.0)
        .points
        .iter()
        .map(|p| {
            let (x, y) = (p.state[0], p.state[1]);
            [-x, x - 4.0, -y, y - 4.0].into_iter().fold(0.0, f64::max)
        })
        .fold(0.0, f64::max);
    assert!(
        outside_open < 0.36,
        "the open path leaves the square by {outside_open} m"
    );
    // it passes every waypoint at its time
    for (i, c) in [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]]
        .iter()
        .enumerate()
    {
        let s = t.points[i * 400].state;
        assert!(
            (s[0] - c[0]).abs() < 1e-9 && (s[1] - c[1]).abs() < 1e-9,
            "{i}: {s:?}"
        );
    }
    // the heading and the speed are continuous (no jump between samples 10 ms apart), the
    // robot keeps moving through the corners
    for w in t.points[..1600].windows(2) {
        let dtheta = (w[1].state[2] - w[0].state[2]).abs();
        let dv = (w[1].input[0] - w[0].input[0]).abs();
        assert!(
            dtheta < 0.05 && dv < 0.02,
            "at t = {}: Δθ {dtheta}, Δv {dv}",
            w[0].t
        );
        assert!(
            w[0].input[0] > 0.3,
            "at t = {}: v {}",
            w[0].t,
            w[0].input[0]
        );
    }
    // where the corners are within the steering box, the feed-forward is consistent with the
    // nominal model (curvature, slip, heading)
    feed_forward_check(&traj(&sparse_square(12.0), 48.0), 10);
}

#[test]
fn a_path_beyond_the_input_box_is_warned_about_with_the_time_and_the_value() {
    let box_ = InputLimits::default();
    let nominal = BicycleParams::nominal();
    let warnings = |cfg: &ReferenceConfig, duration: f64| {
        cfg.build()
            .unwrap()
            .input_box_warnings(0.05, duration, &nominal, &box_)
            .unwrap()
    };
    // 100 m/s along a straight line
    let fast = ReferenceConfig::Points {
        points: vec![[0.0, 0.0, 0.0], [1.0, 100.0, 0.0]],
    };
    assert_eq!(
        warnings(&fast, 2.0),
        vec![
            "the reference asks for more speed than v_max = 1.5 m/s from t = 0.00 s, up to \
             100.000 m/s at t = 0.00 s: the speed is clamped and the robot falls behind"
                .to_string()
        ]
    );
    // a 0.2-m circle at 0.5 m/s: κ = 5 1/m needs more steering than 0.6 rad
    let tight = ReferenceConfig::Circle(Circle {
        radius: 0.2,
        speed: 0.5,
        ..Circle::default()
    });
    let w = warnings(&tight, 2.0);
    assert_eq!(w.len(), 1, "{w:?}");
    assert!(
        w[0].starts_with(
            "the reference asks for more steering than delta_max = 0.6 rad from t = 0.00 s, up to"
        ) && w[0].contains("(curvature 5.000 1/m at 0.500 m/s)"),
        "{}",
        w[0]
    );
    // the built-in paths fit the box
    for name in ["circle", "double-lane-change", "square", "figure-eight"] {
        assert!(
            warnings(&ReferenceConfig::by_name(name).unwrap(), 20.0).is_empty(),
            "{name}"
        );
    }
    // the 4-m square's corners are tighter than the robot turns; the 12-m square's are not
    assert_eq!(
        warnings(&sparse_square(4.0), 16.0),
        vec![
            "the reference asks for more steering than delta_max = 0.6 rad from t = 3.55 s, up \
             to 1.224 rad at t = 8.00 s (curvature 3.243 1/m at 0.500 m/s): the steering is \
             clamped and the robot cuts the turn"
                .to_string()
        ]
    );
    assert!(warnings(&sparse_square(12.0), 48.0).is_empty());
}

#[test]
fn a_path_with_a_huge_coordinate_is_refused_naming_its_line() {
    // the fuzzer's reference_csv crash: a point at 1e183 m among points a metre apart
    let text = "#usil1eJ0,0,33\n0.259,0312,1895\n0.5,0.6,1.00E183\n.7,1.9,1113";
    let points = crate::reference::parse_points_csv(text).unwrap();
    let err = ReferenceConfig::Points { points }.validate().unwrap_err();
    assert!(
        err.to_string().contains("too large to interpolate"),
        "{err}"
    );
}
