//! Dictionaries `φ(x)` for EDMD (docs/design.md#edmd).
//!
//! Every dictionary starts with the identity part `X, Y, θ` (features 0, 1, 2). The default adds
//! functions of the heading only, `sin kθ, cos kθ` for `k = 1..K`: the robot's motion does not
//! depend on where it is or which way it faces, so position must not enter a nonlinear feature.
//! Monomials `Xᵃ Yᵇ θᶜ` and Gaussian RBFs with seeded centres are options (they break that
//! symmetry and extrapolate badly away from the data).
use crate::{Feature, KoopmanError};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which features follow the identity part `X, Y, θ`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DictionaryConfig {
    /// Heading harmonics `K`: `sin kθ, cos kθ` for `k = 1..=K` (0 = none).
    pub harmonics: u32,
    /// Add the constant `1`.
    pub constant: bool,
    /// Add every monomial `Xᵃ Yᵇ θᶜ` with `2 ≤ a + b + c ≤ degree` (0 or 1 = none).
    pub monomial_degree: u32,
    /// Number of Gaussian RBFs `exp(−‖x − c‖² / (2 σ²))` (0 = none).
    pub rbf_count: usize,
    /// Their width `σ`.
    pub rbf_width: f64,
    /// Seed of the centres.
    pub rbf_seed: u64,
    /// Centres are drawn uniformly in this box, `[lo, hi]` per state (X, Y, θ).
    pub rbf_bounds: [[f64; 2]; 3],
}

impl Default for DictionaryConfig {
    fn default() -> Self {
        Self {
            harmonics: 2,
            constant: false,
            monomial_degree: 0,
            rbf_count: 0,
            rbf_width: 1.0,
            rbf_seed: 0,
            rbf_bounds: [[-10.0, 10.0], [-10.0, 10.0], [-3.2, 3.2]],
        }
    }
}

impl DictionaryConfig {
    /// Checks the ranges and names the first bad field.
    pub fn validate(&self) -> Result<(), KoopmanError> {
        let bad = |field: &str, value: String, allowed: &str| KoopmanError::InvalidConfig {
            field: format!("dictionary.{field}"),
            value,
            allowed: allowed.into(),
        };
        if self.harmonics > 64 {
            return Err(bad("harmonics", self.harmonics.to_string(), "0..=64"));
        }
        if self.monomial_degree > 8 {
            return Err(bad(
                "monomial_degree",
                self.monomial_degree.to_string(),
                "0..=8",
            ));
        }
        if self.rbf_count > 2000 {
            return Err(bad("rbf_count", self.rbf_count.to_string(), "0..=2000"));
        }
        if self.rbf_count > 0 {
            if !(self.rbf_width.is_finite() && self.rbf_width > 0.0) {
                return Err(bad("rbf_width", self.rbf_width.to_string(), "> 0"));
            }
            for (i, [lo, hi]) in self.rbf_bounds.iter().enumerate() {
                if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                    return Err(bad(
                        &format!("rbf_bounds[{i}]"),
                        format!("[{lo}, {hi}]"),
                        "finite, lo ≤ hi",
                    ));
                }
            }
        }
        Ok(())
    }

    /// The features, identity part first: `[X, Y, θ, (1), sin θ, cos θ, …, monomials, RBFs]`.
    pub fn features(&self) -> Result<Vec<Feature>, KoopmanError> {
        self.validate()?;
        let mut f: Vec<Feature> = (0..3).map(|index| Feature::State { index }).collect();
        if self.constant {
            f.push(Feature::Constant);
        }
        for k in 1..=self.harmonics {
            f.push(Feature::SinHeading { harmonic: k });
            f.push(Feature::CosHeading { harmonic: k });
        }
        for degree in 2..=self.monomial_degree {
            for a in (0..=degree).rev() {
                for b in (0..=degree - a).rev() {
                    f.push(Feature::Monomial {
                        exponents: [a, b, degree - a - b],
                    });
                }
            }
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.rbf_seed);
        for _ in 0..self.rbf_count {
            let mut center = [0.0; 3];
            for (c, [lo, hi]) in center.iter_mut().zip(self.rbf_bounds) {
                *c = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
            }
            f.push(Feature::Rbf {
                center,
                width: self.rbf_width,
            });
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_identity_plus_two_heading_harmonics() {
        let f = DictionaryConfig::default().features().unwrap();
        assert_eq!(f.len(), 7);
        assert_eq!(f[2], Feature::State { index: 2 });
        assert_eq!(f[6], Feature::CosHeading { harmonic: 2 });
    }

    #[test]
    fn monomials_are_all_of_each_degree() {
        let c = DictionaryConfig {
            harmonics: 0,
            monomial_degree: 3,
            ..Default::default()
        };
        // degree 2: 6 monomials, degree 3: 10
        assert_eq!(c.features().unwrap().len(), 3 + 6 + 10);
    }

    #[test]
    fn rbf_centres_are_seeded_and_inside_the_box() {
        let c = DictionaryConfig {
            rbf_count: 20,
            rbf_seed: 7,
            ..Default::default()
        };
        let a = c.features().unwrap();
        assert_eq!(a, c.features().unwrap());
        let other = DictionaryConfig {
            rbf_seed: 8,
            ..c.clone()
        }
        .features()
        .unwrap();
        assert_ne!(a, other);
        for f in &a[7..] {
            let Feature::Rbf { center, .. } = f else {
                panic!("{f:?}")
            };
            for (x, [lo, hi]) in center.iter().zip(c.rbf_bounds) {
                assert!(*x >= lo && *x < hi);
            }
        }
        let bad = DictionaryConfig {
            rbf_width: 0.0,
            ..c
        };
        assert!(bad.features().is_err());
    }
}
