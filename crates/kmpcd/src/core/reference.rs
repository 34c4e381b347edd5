//! The checks of a reference path sent at run time (`<prefix>/<robot>/reference_path`), and
//! the trajectory it becomes: the rules of a CSV reference (`[reference.path] kind = "csv"`,
//! `kmpc run --reference-file`), since the path is read as that file's points are.
//!
//! A path is taken when it has at least two points, every value finite, times strictly
//! increasing (`sim::reference::PointsPath`'s checks), and the input box can follow it: no
//! speed above `v_max` and no steering beyond `δ_max` anywhere along it
//! (`sim::Reference::input_box_warnings`, the warnings `kmpc run` and `kmpcd` print for a
//! configured reference; here they refuse the path). Its first point is at the step of the
//! switch; it is sampled at `Ts` a horizon past its last point, as a configured reference is
//! ([`apst_mpc::closed_loop::horizon_extended_reference`]).
use apst_mpc::ControllerConfig;
use sim::{BicycleParams, ReferenceConfig, ReferenceTrajectory, SimError};

/// The trajectory of a path of `[t, X, Y]` points for a controller of `config`, or why the
/// path is refused (one sentence, naming the point or the time and the value).
pub fn check_path(
    points: &[[f64; 3]],
    config: &ControllerConfig,
) -> Result<ReferenceTrajectory, String> {
    let describe = |e: SimError| match e {
        SimError::BadPoints { line, message } => format!("point {line}: {message}"),
        e => e.to_string(),
    };
    let path = ReferenceConfig::Points {
        points: points.to_vec(),
    };
    let built = path.build().map_err(describe)?;
    let duration = points[points.len() - 1][0] - points[0][0];
    let warnings = built
        .input_box_warnings(
            config.ts,
            duration,
            &BicycleParams::nominal(),
            &config.limits,
        )
        .map_err(describe)?;
    if !warnings.is_empty() {
        return Err(format!(
            "the input box cannot follow it: {}",
            warnings.join("; ")
        ));
    }
    apst_mpc::closed_loop::horizon_extended_reference(&path, config, duration)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(speed: f64, n: usize) -> Vec<[f64; 3]> {
        (0..n).map(|i| [i as f64, speed * i as f64, 1.0]).collect()
    }

    #[test]
    fn a_slow_straight_path_is_sampled_a_horizon_past_its_end() {
        let config = ControllerConfig::mpc();
        let t = check_path(&line(0.5, 3), &config).unwrap();
        assert_eq!(t.dt, config.ts);
        let expected = ((2.0 + (config.horizon + 1) as f64 * config.ts) / config.ts).round();
        assert_eq!(t.len(), expected as usize + 1);
        assert_eq!(t.at(0).state[0], 0.0);
        assert!((t.at(0).input[0] - 0.5).abs() < 1e-9);
        // times need not start at 0: the first point is the switch's step
        let later: Vec<[f64; 3]> = line(0.5, 3)
            .iter()
            .map(|p| [p[0] + 7.0, p[1], p[2]])
            .collect();
        assert_eq!(check_path(&later, &config).unwrap(), t);
    }

    #[test]
    fn bad_paths_are_refused_with_the_reason() {
        let config = ControllerConfig::mpc();
        let one = check_path(&line(0.5, 1), &config).unwrap_err();
        assert!(one.contains("at least 2 points"), "{one}");
        let mut nan = line(0.5, 3);
        nan[1][2] = f64::NAN;
        let e = check_path(&nan, &config).unwrap_err();
        assert!(e.starts_with("point 2: non-finite"), "{e}");
        let mut back = line(0.5, 3);
        back[2][0] = 0.5;
        let e = check_path(&back, &config).unwrap_err();
        assert!(
            e.contains("point 3") && e.contains("does not increase"),
            "{e}"
        );
        // faster than v_max: the input box cannot follow it
        let fast = line(10.0 * config.limits.v_max, 3);
        let e = check_path(&fast, &config).unwrap_err();
        assert!(e.starts_with("the input box cannot follow it"), "{e}");
        assert!(e.contains("v_max"), "{e}");
    }
}
