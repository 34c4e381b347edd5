//! The discrete extended state observer in output space (docs/design.md#observer, paper eqs.
//! 21–24).
//!
//! # Model and observer
//!
//! The total disturbance `d` is whatever the model's one-step output prediction misses:
//!
//! ```text
//! y(k+1) = y_n(k) + d(k),     y_n(k) = C (A z(k) + B(z(k)) w(k)),   z(k) = φ(y(k))
//! ```
//!
//! with the *measured* lift `z(k) = φ(y(k))` (docs/design.md#observer); `y_n` is computed by the
//! caller for the input actually applied. With `e1(k) = ŷ(k) − y(k)`:
//!
//! ```text
//! ŷ(k+1) = y_n(k) + d̂(k) − E1 g(e1(k))
//! d̂(k+1) = d̂(k) − E2 g(e1(k))          integrating form (docs/design.md#observer, default)
//! d̂(k+1) =      − E2 g(e1(k))          paper form (eq. 23)
//! ```
//!
//! # Error systems (eq. 24)
//!
//! Let `e2(k) = d̂(k) − d(k)` and `Δd(k) = d(k+1) − d(k)`. Subtracting the plant from the
//! observer, channel by channel, with `g(e) = e`:
//!
//! ```text
//! integrating:  e1⁺ = e2 − E1 e1,   e2⁺ = e2 − E2 e1 − Δd   ⇒  Φ = [[−E1, 1], [−E2, 1]],  ξ = [0; −Δd]
//! paper:        e1⁺ = e2 − E1 e1,   e2⁺ =    − E2 e1 − d⁺   ⇒  Φ = [[−E1, 1], [−E2, 0]],  ξ = [0; −d(k+1)]
//! ```
//!
//! Both are eq. 24, `e⁺ = Φ e + ξ`. The paper's `CA − E1` block becomes `−E1` here because the
//! observer re-lifts the measurement every sample instead of propagating its own estimate (and the
//! paper's `CA` is `3 × L`, so its block form only reads literally for `L = 3`); its
//! `ξ = [0; −χ(k)]` with `χ(k) = z₂(k+1) = d(k+1)` (eq. 21) is the paper form's input above. So
//! the integrating form is driven by the *change* `Δd` of the disturbance (a constant is estimated
//! with zero error), the paper form by the disturbance *itself*: for a constant `d` its fixed
//! point is `e1 = −d/(1 + E1 + E2)`, `d̂ = E2/(1 + E1 + E2) · d`, with the bandwidth gains
//! `d̂ = ω²/(1 − ω)² · d` (unbiased only at `ω = 1/2`, where `ŷ` is off by `−4d`).
//!
//! For the whole observer the state is `e = [e1_X, e1_Y, e1_θ, e2_X, e2_Y, e2_θ]` and `Φ` has the
//! paper's block form `[[−E1, I], [−E2, cI]]` with diagonal `E1`, `E2` and `c = 1` (integrating)
//! or `c = 0` (paper) — [`Eso::error_matrix`].
//!
//! With the `fal` feedback ([`crate::Feedback::Fal`]) `g(e) = e` while `|e1| ≤ δ` per channel, so
//! these error systems, the gain design and the certificate hold in that zone.
use crate::EsoError;
use crate::certificate::{Certificate, CertificateRegion, DisturbanceInput};
use crate::config::{DisturbanceFrame, EsoConfig, EsoForm, Feedback, Gains};
use crate::two_frame::TwoFrameFilter;
use nalgebra::{DMatrix, Vector2, Vector3};
use std::fmt;

/// Why a sample was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RejectReason {
    /// The measured output had a NaN or infinity.
    NonFiniteMeasurement,
    /// The caller's nominal prediction had a NaN or infinity.
    NonFiniteNominal,
    /// The update would have produced a non-finite estimate (overflow).
    NonFiniteEstimate,
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            RejectReason::NonFiniteMeasurement => "non-finite measurement",
            RejectReason::NonFiniteNominal => "non-finite nominal prediction",
            RejectReason::NonFiniteEstimate => "the update would make the estimate non-finite",
        })
    }
}

/// Outcome of one [`Eso::update`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EsoStatus {
    /// The sample was used.
    Accepted,
    /// The sample was ignored; the observer kept its previous estimate.
    Rejected {
        /// Why.
        reason: RejectReason,
    },
}

impl EsoStatus {
    /// True for [`EsoStatus::Accepted`].
    pub fn is_accepted(&self) -> bool {
        matches!(self, EsoStatus::Accepted)
    }
}

/// [`DisturbanceFrame::Both`]: the filter's random-walk variance of the world part per step
/// (m²): a standard deviation of 1 mm per step, as large as the measurement's, so that a push
/// that jumps is taken up by the world part quickly. Smaller steps (0.2–0.8 mm) take up a push
/// more slowly; 1.6 mm leaves APST-MPC behind periodic MPC on the lane change (the measurements
/// are in docs/results.md and docs/design.md "Frame and use").
pub const TWO_FRAME_WORLD_NOISE: f64 = 1.0e-6;
/// [`DisturbanceFrame::Both`]: the same for the body part (0.8 mm per step: a mismatch changes
/// with the path more slowly than a push can jump).
pub const TWO_FRAME_BODY_NOISE: f64 = 6.4e-7;
/// [`DisturbanceFrame::Both`]: the one-step disturbance's measurement variance (m²) for an
/// exact pose: what the model's one step leaves unexplained.
pub const TWO_FRAME_MEASUREMENT_NOISE: f64 = 1e-6;

/// The two-frame filter's measurement variance: [`TWO_FRAME_MEASUREMENT_NOISE`] plus the
/// pose noise of the two poses in `y(k+1) − y_n(k)`, `2 σ_p²` ([`EsoConfig::measurement_noise`]).
pub fn two_frame_measurement_variance(config: &EsoConfig) -> f64 {
    let sigma = config.measurement_noise[0];
    TWO_FRAME_MEASUREMENT_NOISE + 2.0 * sigma * sigma
}
/// [`DisturbanceFrame::Both`]: the initial variance of each part (m² per step²: 10 cm).
pub const TWO_FRAME_INITIAL_VARIANCE: f64 = 1e-2;

/// The extended state observer of the three output channels (X, Y, θ); see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Eso {
    config: EsoConfig,
    gains: Gains,
    channel_radius: [f64; 3],
    y_hat: Vector3<f64>,
    /// `d̂`'s world-frame part (X, Y, θ); the position part is zero in the body frame.
    d_hat: Vector3<f64>,
    /// `d̂`'s body-frame position part (zero in the world frame).
    d_body: Vector2<f64>,
    /// With [`DisturbanceFrame::Both`]: the filter of the position part, and the previous
    /// step's nominal position prediction with the heading it was taken at.
    two_frame: Option<TwoFrameFilter>,
    last_nominal: Option<(Vector2<f64>, f64)>,
    initialized: bool,
    rejected: u64,
}

/// Spectral radius of `[[−e1, 1], [−e2, c]]`, in closed form.
pub(crate) fn channel_spectral_radius(e1: f64, e2: f64, c: f64) -> f64 {
    let tr = c - e1;
    let det = e2 - e1 * c;
    let disc = tr * tr - 4.0 * det;
    if disc < 0.0 {
        det.sqrt() // complex pair: |λ|² = det
    } else {
        let r = disc.sqrt();
        ((tr + r).abs() / 2.0).max((tr - r).abs() / 2.0)
    }
}

impl Eso {
    /// Builds the observer. Refuses an invalid configuration and gains whose error system is not
    /// Schur stable ([`EsoError::UnstableGains`], with the spectral radius).
    ///
    /// The state starts at `ŷ = 0, d̂ = 0` and uninitialized: call [`Eso::reset`] with the first
    /// measurement, or the first [`Eso::update`] does it.
    pub fn new(config: &EsoConfig) -> Result<Eso, EsoError> {
        config.validate()?;
        let gains = config.gains();
        let c = form_coupling(config.form);
        let mut channel_radius = [0.0; 3];
        for (i, radius) in channel_radius.iter_mut().enumerate() {
            let rho = channel_spectral_radius(gains.e1[i], gains.e2[i], c);
            if rho.is_nan() || rho >= 1.0 {
                return Err(EsoError::UnstableGains {
                    channel: i,
                    spectral_radius: rho,
                    e1: gains.e1[i],
                    e2: gains.e2[i],
                });
            }
            *radius = rho;
        }
        Ok(Eso {
            config: *config,
            gains,
            channel_radius,
            y_hat: Vector3::zeros(),
            d_hat: Vector3::zeros(),
            d_body: Vector2::zeros(),
            two_frame: (config.frame == DisturbanceFrame::Both).then(|| {
                TwoFrameFilter::new(
                    TWO_FRAME_WORLD_NOISE,
                    TWO_FRAME_BODY_NOISE,
                    two_frame_measurement_variance(config),
                    TWO_FRAME_INITIAL_VARIANCE,
                )
            }),
            last_nominal: None,
            initialized: false,
            rejected: 0,
        })
    }

    /// Restarts at `ŷ = y0`, `d̂ = 0`. A non-finite `y0` leaves the observer uninitialized (the
    /// next accepted update initializes it).
    pub fn reset(&mut self, y0: &Vector3<f64>) {
        self.d_hat = Vector3::zeros();
        self.d_body = Vector2::zeros();
        if let Some(f) = &mut self.two_frame {
            f.reset();
        }
        self.last_nominal = None;
        if y0.iter().all(|v| v.is_finite()) {
            self.y_hat = *y0;
            self.initialized = true;
        } else {
            self.y_hat = Vector3::zeros();
            self.initialized = false;
        }
    }

    /// One sample: `e1 = ŷ(k) − y(k)`; `ŷ(k+1) = y_n(k) + d̂(k) − E1 g(e1)`;
    /// `d̂(k+1) = d̂(k) − E2 g(e1)` (integrating) or `−E2 g(e1)` (paper),
    /// where `y_nominal_next = y_n(k) = C(A φ(y(k)) + B(z) w(k))` is the model's one-step output
    /// prediction for the applied input (computed by the caller).
    ///
    /// Headings must be continuous (unwrapped) in both arguments. A non-finite input is rejected
    /// and the state is left untouched. Before the first [`Eso::reset`] the first accepted
    /// sample sets `ŷ(k) = y(k)`. Allocation free.
    pub fn update(
        &mut self,
        y_measured: &Vector3<f64>,
        y_nominal_next: &Vector3<f64>,
    ) -> EsoStatus {
        if !y_measured.iter().all(|v| v.is_finite()) {
            return self.reject(RejectReason::NonFiniteMeasurement);
        }
        if !y_nominal_next.iter().all(|v| v.is_finite()) {
            return self.reject(RejectReason::NonFiniteNominal);
        }
        let y_hat = if self.initialized {
            self.y_hat
        } else {
            *y_measured
        };
        let e1 = y_hat - y_measured;
        let g = match self.config.feedback {
            Feedback::Linear => e1,
            fb => e1.map(|e| fb.apply(e)),
        };
        // the frames: the body part is held in the frame of the measured heading θ(k)
        let heading = y_measured[2];
        // both frames: the filter's position part first, from the step that just ended
        let mut split = None;
        if let Some(filter) = &self.two_frame {
            let mut filter = filter.clone();
            if let Some((nominal, at)) = self.last_nominal {
                let z = Vector2::new(y_measured[0], y_measured[1]) - nominal;
                if !filter.update(&z, at) {
                    return self.reject(RejectReason::NonFiniteEstimate);
                }
            }
            split = Some(filter);
        }
        let disturbance_now = match &split {
            Some(f) => {
                let xy = f.at(heading);
                Vector3::new(xy[0], xy[1], self.d_hat[2])
            }
            None => self.disturbance_at(heading),
        };
        let y_next = y_nominal_next + disturbance_now - self.gains.e1.component_mul(&g);
        let correction = self.gains.e2.component_mul(&g);
        // the position part's correction, split between the frames
        let (s, c) = heading.sin_cos();
        let cx = Vector2::new(correction[0], correction[1]);
        let c_body = Vector2::new(c * cx[0] + s * cx[1], -s * cx[0] + c * cx[1]);
        let (world_share, body_share) = match self.config.frame {
            DisturbanceFrame::World => (1.0, 0.0),
            DisturbanceFrame::Body => (0.0, 1.0),
            // the position part is the filter's
            DisturbanceFrame::Both => (0.0, 0.0),
        };
        let c_world = Vector3::new(
            world_share * correction[0],
            world_share * correction[1],
            correction[2],
        );
        let (mut d_next, mut body_next) = match self.config.form {
            EsoForm::Integrating => (self.d_hat - c_world, self.d_body - c_body * body_share),
            EsoForm::Paper => (-c_world, -c_body * body_share),
        };
        if let Some(f) = &split {
            let w = f.world();
            (d_next[0], d_next[1]) = (w[0], w[1]);
            body_next = f.body();
        }
        if !(y_next.iter().all(|v| v.is_finite())
            && d_next.iter().all(|v| v.is_finite())
            && body_next.iter().all(|v| v.is_finite()))
        {
            return self.reject(RejectReason::NonFiniteEstimate);
        }
        self.y_hat = y_next;
        self.d_hat = d_next;
        self.d_body = body_next;
        if let Some(f) = split {
            self.two_frame = Some(f);
            self.last_nominal = Some((Vector2::new(y_nominal_next[0], y_nominal_next[1]), heading));
        }
        self.initialized = true;
        EsoStatus::Accepted
    }

    fn reject(&mut self, reason: RejectReason) -> EsoStatus {
        self.rejected += 1;
        EsoStatus::Rejected { reason }
    }

    /// `d̂` in the world frame for a robot at `heading`: the world part plus the body part
    /// turned by `heading`.
    pub fn disturbance_at(&self, heading: f64) -> Vector3<f64> {
        let (s, c) = heading.sin_cos();
        let b = &self.d_body;
        self.d_hat + Vector3::new(c * b[0] - s * b[1], s * b[0] + c * b[1], 0.0)
    }

    /// `d̂`'s two parts: in the world frame (X, Y, θ) and the body frame's position part (the
    /// first's position part is zero in the body frame, the second is zero in the world frame).
    pub fn disturbance_parts(&self) -> (Vector3<f64>, Vector2<f64>) {
        (self.d_hat, self.d_body)
    }

    /// `d̂`'s world-frame part: the disturbance estimate for the next step in the world frame
    /// (all of it there; with a body part use [`Eso::disturbance_at`]). Two uses: input
    /// compensation `u = u_n − (CB)† d̂` ([`crate::Compensator`], eq. 41) or offset-free
    /// prediction (the MPC adds `d̂` to its output predictions).
    pub fn disturbance(&self) -> &Vector3<f64> {
        &self.d_hat
    }

    /// `ŷ`: the observer's estimate of the next output.
    pub fn estimate(&self) -> &Vector3<f64> {
        &self.y_hat
    }

    /// The configuration.
    pub fn config(&self) -> &EsoConfig {
        &self.config
    }

    /// The gains in use.
    pub fn gains(&self) -> &Gains {
        &self.gains
    }

    /// Whether [`Eso::reset`] or an accepted update has set the state.
    pub fn is_initialized(&self) -> bool {
        self.initialized
    }

    /// Samples rejected since construction.
    pub fn rejected_count(&self) -> u64 {
        self.rejected
    }

    /// Spectral radius of each channel's 2×2 error matrix (X, Y, θ).
    pub fn channel_spectral_radius(&self) -> [f64; 3] {
        self.channel_radius
    }

    /// Spectral radius of [`Eso::error_matrix`] (the largest of the channels').
    pub fn spectral_radius(&self) -> f64 {
        self.channel_radius.iter().copied().fold(0.0, f64::max)
    }

    /// `Φ` of the error system (eq. 24), `6 × 6`, for `e = [e1 (3); e2 (3)]`:
    /// `[[−E1, I], [−E2, I]]` (integrating) or `[[−E1, I], [−E2, 0]]` (paper).
    pub fn error_matrix(&self) -> DMatrix<f64> {
        let c = form_coupling(self.config.form);
        let mut phi = DMatrix::zeros(6, 6);
        for i in 0..3 {
            phi[(i, i)] = -self.gains.e1[i];
            phi[(i, i + 3)] = 1.0;
            phi[(i + 3, i)] = -self.gains.e2[i];
            phi[(i + 3, i + 3)] = c;
        }
        phi
    }

    /// The certificate of Theorem 1 with `D = I` for `‖Δd‖ ≤ delta_d_bound` (integrating form) or
    /// `‖d‖ ≤ delta_d_bound` (paper form); see [`Certificate`].
    pub fn certificate(&self, delta_d_bound: f64) -> Result<Certificate, EsoError> {
        self.certificate_with(delta_d_bound, &DMatrix::identity(6, 6))
    }

    /// The certificate with a chosen positive definite `D` (`6 × 6`) in eq. 27.
    pub fn certificate_with(
        &self,
        delta_d_bound: f64,
        d: &DMatrix<f64>,
    ) -> Result<Certificate, EsoError> {
        let input = match self.config.form {
            EsoForm::Integrating => DisturbanceInput::Increment,
            EsoForm::Paper => DisturbanceInput::Level,
        };
        let region = match self.config.feedback {
            Feedback::Linear => CertificateRegion::Global,
            Feedback::Fal { delta, .. } => CertificateRegion::LinearZone { delta },
        };
        Certificate::compute(&self.error_matrix(), d, delta_d_bound, input, region)
    }
}

fn form_coupling(form: EsoForm) -> f64 {
    match form {
        EsoForm::Integrating => 1.0,
        EsoForm::Paper => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::GainDesign;

    #[test]
    fn closed_form_radius_matches_eigenvalues() {
        for (form, e1, e2) in [
            (EsoForm::Integrating, 0.4, 0.09),
            (EsoForm::Integrating, -0.2, 0.8),
            (EsoForm::Paper, -1.0, 0.25),
            (EsoForm::Paper, 0.3, 0.6),
        ] {
            let config = EsoConfig {
                form,
                gains: GainDesign::Direct {
                    e1: [e1, 0.4, 0.4],
                    e2: [e2, 0.09, 0.09],
                },
                ..EsoConfig::default()
            };
            let Ok(eso) = Eso::new(&config) else {
                continue;
            };
            let numeric = crate::lyapunov::spectral_radius(&eso.error_matrix());
            assert!(
                (eso.spectral_radius() - numeric).abs() < 1e-7,
                "{form:?} {e1} {e2}"
            );
        }
    }

    #[test]
    fn unstable_gains_are_refused_with_the_radius() {
        let config = EsoConfig {
            gains: GainDesign::Direct {
                e1: [0.4, 0.4, 2.5],
                e2: [0.09, 0.09, 0.5],
            },
            ..EsoConfig::default()
        };
        match Eso::new(&config) {
            Err(EsoError::UnstableGains {
                channel,
                spectral_radius,
                ..
            }) => {
                assert_eq!(channel, 2);
                let phi = DMatrix::from_row_slice(2, 2, &[-2.5, 1.0, -0.5, 1.0]);
                let expected = crate::lyapunov::spectral_radius(&phi);
                assert!((spectral_radius - expected).abs() < 1e-12);
                assert!(spectral_radius >= 1.0);
            }
            other => panic!("{other:?}"),
        }
        // the paper form with the integrating form's gains is another system
        let config = EsoConfig {
            form: EsoForm::Paper,
            gains: GainDesign::Direct {
                e1: [1.5; 3],
                e2: [0.25; 3],
            },
            ..EsoConfig::default()
        };
        assert!(matches!(
            Eso::new(&config),
            Err(EsoError::UnstableGains { .. })
        ));
    }

    #[test]
    fn error_matrix_has_the_block_form() {
        let eso = Eso::new(&EsoConfig::bandwidth(0.7)).unwrap();
        let phi = eso.error_matrix();
        let (e1, e2) = (1.0 - 1.4, 0.09);
        for i in 0..3 {
            assert_eq!(phi[(i, i)], -e1);
            assert_eq!(phi[(i, i + 3)], 1.0);
            assert!((phi[(i + 3, i)] + e2).abs() < 1e-15);
            assert_eq!(phi[(i + 3, i + 3)], 1.0);
        }
        assert_eq!(phi.iter().filter(|v| **v != 0.0).count(), 12);
        assert!((eso.spectral_radius() - 0.7).abs() < 1e-7);
    }

    /// `R(heading) v`: a vector of the robot's frame in the world frame.
    fn turned(heading: f64, v: &Vector2<f64>) -> Vector2<f64> {
        let (s, c) = heading.sin_cos();
        Vector2::new(c * v[0] - s * v[1], s * v[0] + c * v[1])
    }

    /// A robot turning at a constant rate with a disturbance fixed in its own frame (a model
    /// mismatch on a turn): the body-frame observer estimates it without bias, the world-frame
    /// one lags behind the rotating vector.
    #[test]
    fn a_body_fixed_disturbance_on_a_turn_is_estimated_without_bias_in_the_body_frame() {
        let d_body = Vector3::new(0.004, -0.002, 0.001);
        let rate = 0.03; // rad per step
        let estimate = |frame| {
            let mut eso = Eso::new(&EsoConfig {
                frame,
                ..EsoConfig::default()
            })
            .unwrap();
            let mut y: Vector3<f64> = Vector3::zeros();
            let mut worst: f64 = 0.0;
            for k in 0..600 {
                let (s, c) = y[2].sin_cos();
                let d = d_next(&y, &d_body);
                // the model's prediction: straight on at 5 cm per step, turning at `rate`
                let nominal = y + Vector3::new(0.05 * c, 0.05 * s, rate);
                assert!(eso.update(&y, &nominal).is_accepted());
                y = nominal + d;
                if k > 300 {
                    worst = worst.max((eso.disturbance_at(y[2]) - d_next(&y, &d_body)).norm());
                }
            }
            worst
        };
        fn d_next(y: &Vector3<f64>, d_body: &Vector3<f64>) -> Vector3<f64> {
            let xy = turned(y[2], &d_body.xy());
            Vector3::new(xy[0], xy[1], d_body[2])
        }
        let body = estimate(DisturbanceFrame::Body);
        let world = estimate(DisturbanceFrame::World);
        assert!(body < 1e-12, "body frame: {body}");
        assert!(world > 1e-5, "world frame: {world}");
    }

    /// A turning robot pushed by a constant world-frame force *and* a mismatch fixed in its
    /// own frame: only the both-frames observer estimates the sum without bias, and it finds
    /// each part, within half a turn.
    #[test]
    fn a_world_push_and_a_body_mismatch_on_a_turn_are_split_in_the_both_frame() {
        let d_world = Vector3::new(-0.003, 0.002, 0.0005);
        let d_body = Vector2::new(0.004, -0.002);
        let rate = 0.06; // rad per step: half a turn in about 52 steps
        let total = |heading: f64| {
            let xy = turned(heading, &d_body);
            d_world + Vector3::new(xy[0], xy[1], 0.0)
        };
        let run = |frame| {
            let mut eso = Eso::new(&EsoConfig {
                frame,
                ..EsoConfig::default()
            })
            .unwrap();
            let mut y: Vector3<f64> = Vector3::zeros();
            let mut worst: f64 = 0.0;
            for k in 0..400 {
                let (s, c) = y[2].sin_cos();
                let nominal = y + Vector3::new(0.05 * c, 0.05 * s, rate);
                assert!(eso.update(&y, &nominal).is_accepted());
                let d = total(y[2]);
                y = nominal + d;
                if k > 60 {
                    // the estimate for the next step, at the heading it is taken at
                    worst = worst.max((eso.disturbance_at(y[2]) - total(y[2])).norm());
                }
            }
            (worst, eso.disturbance_parts())
        };
        let (both, (world, body)) = run(DisturbanceFrame::Both);
        assert!(both < 1e-6, "both frames: {both}");
        assert!((world.xy() - d_world.xy()).norm() < 1e-6, "{world:?}");
        assert!((world[2] - d_world[2]).abs() < 1e-9, "{world:?}");
        assert!((body - d_body).norm() < 1e-6, "{body:?}");
        for frame in [DisturbanceFrame::World, DisturbanceFrame::Body] {
            let (worst, _) = run(frame);
            assert!(worst > 1e-4, "{frame:?}: {worst}");
        }
    }

    /// Under 1 cm of pose noise, the two-frame filter told the noise level passes much less of
    /// it into `d̂` than the one that assumes an exact pose, and still takes up a constant push.
    #[test]
    fn the_two_frame_filter_told_the_noise_passes_less_of_it_into_the_estimate() {
        let sigma = 0.01;
        assert_eq!(
            two_frame_measurement_variance(&EsoConfig {
                measurement_noise: [sigma, 0.01],
                ..EsoConfig::default()
            }),
            TWO_FRAME_MEASUREMENT_NOISE + 2.0 * sigma * sigma
        );
        let push = Vector3::new(0.002, -0.001, 0.0);
        let run = |noise: [f64; 2]| {
            let mut eso = Eso::new(&EsoConfig {
                frame: DisturbanceFrame::Both,
                measurement_noise: noise,
                ..EsoConfig::default()
            })
            .unwrap();
            // a deterministic stand-in for Gaussian noise: the sum of four uniforms, scaled
            let mut seed: u64 = 12345;
            let mut uniform = move || {
                seed = seed
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            };
            let mut gauss = move || (0..4).map(|_| uniform()).sum::<f64>() * 3f64.sqrt();
            let mut x: Vector3<f64> = Vector3::zeros();
            let (mut jitter, mut mean) = (0.0, Vector3::zeros());
            let mut last = Vector3::zeros();
            for k in 0..2000 {
                let (s, c) = x[2].sin_cos();
                let step = Vector3::new(0.05 * c, 0.05 * s, 0.02);
                let y = x + Vector3::new(sigma * gauss(), sigma * gauss(), 0.0);
                assert!(eso.update(&y, &(y + step)).is_accepted());
                x += step + push;
                let d = eso.disturbance_at(y[2]);
                if k > 1000 {
                    jitter += (d - last).xy().norm_squared();
                    mean += d / 999.0;
                }
                last = d;
            }
            ((jitter / 999.0f64).sqrt(), mean)
        };
        let (told, told_mean) = run([sigma, 0.01]);
        let (exact, _) = run([0.0, 0.0]);
        assert!(
            told < exact / 5.0,
            "step-to-step change of d̂: {told} vs {exact}"
        );
        assert!(told < 3e-3, "{told}");
        assert!((told_mean - push).xy().norm() < 1e-3, "{told_mean:?}");
    }
}
