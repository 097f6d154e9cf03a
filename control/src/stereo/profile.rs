//! Velocity profiles imposed on a path by time dilation (Ruf-Horaud Sec. 5.4, eq. 34).

use crate::error::ControlError;

/// A velocity profile v(u), u in [0, 1], and its time dilation x(u) = (1/lambda) int_0^u v,
/// lambda such that x(1) = 1 (Ruf-Horaud eq. 34).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VelocityProfile {
    /// v = 1: the path is run at constant speed (x(u) = u).
    Constant,
    /// The three-phase profile of Ruf-Horaud Fig. 7: v rises linearly during the first
    /// `accel` fraction, stays at 1, falls linearly to 0 during the last `decel` fraction.
    Trapezoid { accel: f64, decel: f64 },
}

impl VelocityProfile {
    /// Checked trapezoid: accel, decel in [0, 1] with accel + decel <= 1.
    pub fn trapezoid(accel: f64, decel: f64) -> Result<Self, ControlError> {
        let ok = |v: f64| v.is_finite() && (0.0..=1.0).contains(&v);
        if !ok(accel) {
            return Err(ControlError::InvalidParameter {
                name: "profile.accel",
                reason: "must be in [0, 1]",
            });
        }
        if !ok(decel) || accel + decel > 1.0 {
            return Err(ControlError::InvalidParameter {
                name: "profile.decel",
                reason: "must be in [0, 1] with accel + decel <= 1",
            });
        }
        Ok(Self::Trapezoid { accel, decel })
    }

    /// (x(u), dx/du) for u clamped to [0, 1] (eq. 34; closed form of the integral).
    pub fn dilate(&self, u: f64) -> (f64, f64) {
        let u = if u.is_nan() { 0.0 } else { u.clamp(0.0, 1.0) };
        match *self {
            VelocityProfile::Constant => (u, 1.0),
            VelocityProfile::Trapezoid { accel: a, decel: d } => {
                let lambda = 1.0 - 0.5 * (a + d);
                let (integral, v) = if u < a {
                    (u * u / (2.0 * a), u / a)
                } else if u <= 1.0 - d {
                    (0.5 * a + (u - a), 1.0)
                } else {
                    let r = 1.0 - u;
                    (0.5 * a + (1.0 - d - a) + 0.5 * d - r * r / (2.0 * d), r / d)
                };
                (integral / lambda, v / lambda)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_dilation_is_monotone_from_0_to_1_and_matches_its_velocity() {
        for (a, d) in [(0.25, 0.25), (0.5, 0.5), (0.0, 0.3), (0.1, 0.0)] {
            let p = VelocityProfile::trapezoid(a, d).unwrap();
            assert!(p.dilate(0.0).0.abs() < 1e-15);
            assert!((p.dilate(1.0).0 - 1.0).abs() < 1e-12);
            let mut prev = 0.0;
            for k in 1..=1000 {
                let u = k as f64 / 1000.0;
                let (x, v) = p.dilate(u);
                assert!(x >= prev - 1e-15);
                // dx/du against a central difference.
                let h = 1e-7;
                if u > h && u < 1.0 - h {
                    let fd = (p.dilate(u + h).0 - p.dilate(u - h).0) / (2.0 * h);
                    assert!((fd - v).abs() < 1e-5, "a {a} d {d} u {u}: {fd} vs {v}");
                }
                prev = x;
            }
        }
        // Starts and stops at rest when accel, decel > 0.
        let p = VelocityProfile::trapezoid(0.25, 0.25).unwrap();
        assert_eq!(p.dilate(0.0).1, 0.0);
        assert!(p.dilate(1.0).1.abs() < 1e-12);
        // Cruise speed 1/lambda = 1/0.75.
        assert!((p.dilate(0.5).1 - 1.0 / 0.75).abs() < 1e-12);
    }

    #[test]
    fn trapezoid_rejects_bad_fractions() {
        assert!(VelocityProfile::trapezoid(0.6, 0.6).is_err());
        assert!(VelocityProfile::trapezoid(-0.1, 0.2).is_err());
        assert!(VelocityProfile::trapezoid(f64::NAN, 0.2).is_err());
        assert_eq!(VelocityProfile::Constant.dilate(0.3), (0.3, 1.0));
    }
}
