//! What the controller estimates from the measurements: the pose filter in front of it, the
//! observer's `d̂` (and, with input compensation, its compensator), held together so that a
//! step reads and updates them as one.
use crate::MpcError;
use crate::config::{ControllerConfig, ObserverMode};
use crate::relifted::OutputDisturbance;
use koopman::KoopmanModel;
use nalgebra::{Vector2, Vector3};

/// The estimators of [`super::Controller`] (module docs).
pub(super) struct Estimation {
    /// The steady-state Kalman filter of the measured pose ([`eso::pose_filter`]); it passes
    /// the pose through when its noise is not configured.
    pub(super) pose_filter: eso::PoseFilter,
    /// The extended state observer, unless the observer is off.
    pub(super) eso: Option<eso::Eso>,
    /// With input compensation, `(C B)†`.
    pub(super) compensator: Option<eso::Compensator>,
    /// The observer's `d̂(k)`: world part and body part.
    pub(super) disturbance: OutputDisturbance,
    /// With a noisy pose and `[observer.filter] joint` (the default): the pose and `d̂`
    /// estimated together ([`eso::joint`]); it takes the pose filter's and the observer's
    /// place.
    pub(super) joint: Option<eso::JointFilter>,
}

impl Estimation {
    /// The estimators of `config` for `model`.
    pub(super) fn new(config: &ControllerConfig, model: &KoopmanModel) -> Result<Self, MpcError> {
        let observer = &config.observer;
        let (eso, compensator) = match observer.mode {
            ObserverMode::Off => (None, None),
            mode => {
                let e = eso::Eso::new(&observer.eso).map_err(MpcError::Observer)?;
                let c = if mode == ObserverMode::Compensation {
                    Some(
                        eso::Compensator::new(&model.cb(), observer.eso.pinv_tolerance)
                            .map_err(MpcError::Observer)?,
                    )
                } else {
                    None
                };
                (Some(e), c)
            }
        };
        let pose_filter = eso::PoseFilter::new(&observer.filter, observer.eso.measurement_noise)
            .map_err(MpcError::Observer)?;
        let noise = observer.eso.measurement_noise;
        let joint = (eso.is_some()
            && observer.filter.enabled
            && observer.filter.joint
            && noise.iter().all(|s| *s > 0.0))
        .then(|| eso::JointFilter::new(observer.filter.process_noise, noise));
        Ok(Self {
            pose_filter,
            joint,
            eso,
            compensator,
            disturbance: OutputDisturbance {
                world: Vector3::zeros(),
                body: Vector2::zeros(),
            },
        })
    }

    /// Forgets the pose filter's prediction and the observer's state (uninitialized until
    /// the next sample).
    pub(super) fn reset(&mut self) {
        self.pose_filter.reset();
        if let Some(j) = &mut self.joint {
            j.reset();
        }
        if let Some(e) = &mut self.eso {
            e.reset(&Vector3::from_element(f64::NAN));
        }
    }

    /// After the step's one-step prediction `y_n(k)` for the input that drives the plant
    /// (`y_next`) at the estimated pose `x`: the observer's update (eqs. 21–23), then the
    /// pose filter's prediction `x̂⁻_{k+1} = y_n(k) + d̂` (`d̂` at the heading of `x`, zero
    /// without an observer).
    pub(super) fn update(&mut self, x: &Vector3<f64>, y_next: &Vector3<f64>) {
        if let Some(j) = &mut self.joint {
            j.predict(y_next, x[2]);
            return;
        }
        if let Some(e) = &mut self.eso {
            let _ = e.update(x, y_next);
        }
        if self.pose_filter.is_active() {
            let d = self
                .eso
                .as_ref()
                .map_or_else(Vector3::zeros, |e| e.disturbance_at(x[2]));
            self.pose_filter.predict(&(y_next + d));
        }
    }

    /// The estimate of the pose from the measured `y`: the joint filter's, else the pose
    /// filter's (`y` itself when that is off).
    pub(super) fn correct(&mut self, y: &Vector3<f64>) -> Vector3<f64> {
        match &mut self.joint {
            Some(j) => j.correct(y),
            None => self.pose_filter.correct(y),
        }
    }

    /// Algorithm 2's first step for the estimators: the observer starts at the first finite
    /// `measured` state; `d̂`'s parts are kept for the prediction and the targets; returns
    /// `d̂(k)` in the world frame at `heading` (the state the problem starts from; without a
    /// finite state, the world part alone), None without an observer.
    pub(super) fn observe(
        &mut self,
        measured: &Vector3<f64>,
        heading: f64,
        finite: bool,
    ) -> Option<Vector3<f64>> {
        if let Some(j) = &self.joint {
            let (world, body) = j.disturbance_parts();
            self.disturbance = OutputDisturbance { world, body };
            return Some(if finite {
                j.disturbance_at(heading)
            } else {
                world
            });
        }
        if let Some(e) = self.eso.as_mut().filter(|e| !e.is_initialized() && finite) {
            e.reset(measured);
        }
        let e = self.eso.as_ref()?;
        let (world, body) = e.disturbance_parts();
        self.disturbance = OutputDisturbance { world, body };
        Some(if finite {
            e.disturbance_at(heading)
        } else {
            *e.disturbance()
        })
    }

    /// True when a step needs the one-step prediction `y_n(k)`: an observer or an active
    /// pose filter.
    pub(super) fn needs_prediction(&self) -> bool {
        self.eso.is_some() || self.pose_filter.is_active() || self.joint.is_some()
    }
}
