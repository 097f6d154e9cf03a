//! Projective displacements H ~ S_E^-1 T S_E between two reconstructions of a rigid scene
//! (Ruf-Horaud Sec. 2.5, eq. 5-6) and their algebraic invariants (Sec. 2.7 and 3).

use nalgebra::{Matrix3, Matrix4, Vector2, Vector4};

use crate::linalg::{hartley_normalization, NullSpace};

use crate::error::{GeometryError, Result, MAX_POINTS};

/// 4x4 DLT of `to[i] ~ H from[i]` (Ruf-Horaud eq. 5), N >= 5 points, no 4 of them coplanar.
///
/// Both sets are conditioned as notes/ruf-horaud.md prescribes (Hartley-normalise the first
/// three coordinates, scale the fourth, do not centre the 3D cloud: centring doubles the
/// transfer error under noise), see [`conditioning`]. The constraints are
/// the six 2x2 minors q_a (H p)_b - q_b (H p)_a = 0 of to x (H from).
///
/// The result is normalised by [`normalize_displacement`] (|det| = 1, real eigenvalue > 0).
pub fn estimate_displacement(from: &[Vector4<f64>], to: &[Vector4<f64>]) -> Result<Matrix4<f64>> {
    normalize_displacement(&estimate_homography4(from, to)?)
}

/// The same 4x4 DLT for a general space homography (any determinant sign), unit Frobenius norm.
pub fn estimate_homography4(from: &[Vector4<f64>], to: &[Vector4<f64>]) -> Result<Matrix4<f64>> {
    if from.len() != to.len() {
        return Err(GeometryError::LengthMismatch {
            desired: from.len(),
            current: to.len(),
        });
    }
    let n = from.len();
    if n > MAX_POINTS {
        return Err(GeometryError::TooManyPoints {
            max: MAX_POINTS,
            got: n,
        });
    }
    if n < 5 {
        return Err(GeometryError::TooFewPoints { needed: 5, got: n });
    }
    for (i, (p, q)) in from.iter().zip(to).enumerate() {
        if !(p.iter().chain(q.iter()).all(|v| v.is_finite())) {
            return Err(GeometryError::NotFinite { index: i });
        }
        if p.norm() == 0.0 || q.norm() == 0.0 {
            return Err(GeometryError::Degenerate {
                reason: "zero homogeneous point",
            });
        }
    }
    let c_from = conditioning(from)?;
    let c_to = conditioning(to)?;
    let mut ns = NullSpace::<16>::new();
    for (p, q) in from.iter().zip(to) {
        let (p, q) = (c_from * p, c_to * q);
        let (p, q) = (p / p.norm(), q / q.norm());
        for a in 0..4 {
            for b in (a + 1)..4 {
                let mut row = [0.0; 16];
                for j in 0..4 {
                    row[4 * b + j] = q[a] * p[j];
                    row[4 * a + j] = -q[b] * p[j];
                }
                ns.push(row);
            }
        }
    }
    let nv = ns.solve()?;
    if nv.second <= 1e-10 * nv.largest {
        return Err(GeometryError::Degenerate {
            reason: "the points do not determine a 4x4 homography (coplanar points?)",
        });
    }
    let h = nv.vector;
    let h_hat = Matrix4::from_fn(|i, j| h[4 * i + j]);
    // Undo the conditioning: q' = C_to q, p' = C_from p, q' ~ H_hat p' => H = C_to^-1 H_hat C_from.
    let c_to_inv = c_to.try_inverse().ok_or(GeometryError::Numerical {
        reason: "singular conditioning",
    })?;
    let h = c_to_inv * h_hat * c_from;
    Ok(h / h.norm())
}

/// Conditioning C = blockdiag(T, b) for one point set. In the canonical frame P1 = [I | 0] the
/// first three coordinates of M are the left image point, so T is Hartley's 2D normalisation of
/// (M0/M2, M1/M2) (centred image, not a centred 3D cloud); b then gives the fourth coordinate
/// the RMS of the first three, on unit-norm points.
fn conditioning(points: &[Vector4<f64>]) -> Result<Matrix4<f64>> {
    let mut image = [Vector2::zeros(); MAX_POINTS];
    let mut n = 0;
    for p in points {
        if p.z.abs() > 1e-12 * p.norm() {
            image[n] = Vector2::new(p.x / p.z, p.y / p.z);
            n += 1;
        }
    }
    let t = if n >= 2 {
        hartley_normalization(&image[..n]).unwrap_or_else(|_| Matrix3::identity())
    } else {
        Matrix3::identity()
    };
    let (mut s3, mut s4) = (0.0, 0.0);
    for p in points {
        let q = t * p.xyz();
        let norm = (q.norm_squared() + p.w * p.w).sqrt();
        s3 += q.norm_squared() / (norm * norm);
        s4 += p.w * p.w / (norm * norm);
    }
    if s3.is_nan() || s3 <= 1e-24 {
        return Err(GeometryError::Degenerate {
            reason: "all points on the plane x = y = z = 0",
        });
    }
    let b = if s4 > 1e-18 * s3 {
        (s3 / (3.0 * s4)).sqrt()
    } else {
        1.0
    };
    let mut c = Matrix4::zeros();
    c.fixed_view_mut::<3, 3>(0, 0).copy_from(&t);
    c[(3, 3)] = b;
    Ok(c)
}

/// Scales a projective displacement to |det H| = 1 with a positive real eigenvalue, i.e.
/// H / gamma (det H_RT = gamma^4, notes/ruf-horaud.md; trace = gamma (2 + 2 cos theta) gives
/// the sign of gamma except at theta = pi). A negative determinant cannot come from a rigid
/// motion and is a [`GeometryError::ModelMismatch`].
pub fn normalize_displacement(h: &Matrix4<f64>) -> Result<Matrix4<f64>> {
    Ok(h / displacement_gamma(h)?)
}

/// The real eigenvalue gamma of a projective displacement H = gamma S^-1 J S:
/// sign(trace H) |det H|^(1/4) (det H = gamma^4, notes/ruf-horaud.md).
pub fn displacement_gamma(h: &Matrix4<f64>) -> Result<f64> {
    if let Some(i) = h.iter().position(|v| !v.is_finite()) {
        return Err(GeometryError::NotFinite { index: i });
    }
    let det = h.determinant();
    // |det| over the product of the row norms (Hadamard's bound) is 1 for orthogonal rows and
    // invariant to the row scaling that badly scaled projective frames produce.
    let hadamard: f64 = (0..4).map(|i| h.row(i).norm()).product();
    if hadamard.is_nan() || hadamard <= 0.0 || det.abs() <= 1e-13 * hadamard {
        return Err(GeometryError::Degenerate {
            reason: "singular 4x4 homography",
        });
    }
    if det < 0.0 {
        return Err(GeometryError::ModelMismatch {
            reason: "det H < 0: not a projective displacement",
        });
    }
    Ok(det.powf(0.25) * if h.trace() < 0.0 { -1.0 } else { 1.0 })
}

/// Similarity invariants of a 4x4 homography, to test whether it is a projective displacement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisplacementInvariants {
    /// The real eigenvalue gamma = sign(trace) |det H|^(1/4) (Ruf-Horaud eq. 6 and 8).
    pub gamma: f64,
    /// Coefficients (e1, e2, e3, e4) of det(lambda I - H/gamma) =
    /// lambda^4 - e1 lambda^3 + e2 lambda^2 - e3 lambda + e4.
    pub char_poly: [f64; 4],
    /// Singular values of H/gamma - I, descending (its rank: 1 for a translation, 2 for a
    /// rotation about a fixed axis, 3 for a general screw motion).
    pub singular_values: [f64; 4],
}

impl DisplacementInvariants {
    /// Computes the invariants (Newton's identities on the traces of powers of H/gamma).
    pub fn of(h: &Matrix4<f64>) -> Result<Self> {
        let gamma = displacement_gamma(h)?;
        let a = h / gamma;
        let a2 = a * a;
        let (p1, p2, p3) = (a.trace(), a2.trace(), (a2 * a).trace());
        let e1 = p1;
        let e2 = (e1 * p1 - p2) / 2.0;
        let e3 = (e2 * p1 - e1 * p2 + p3) / 3.0;
        let e4 = a.determinant();
        // 4x4 takes nalgebra's Golub-Kahan path (only 2x2 and 3x3 are special-cased).
        let mut sv: [f64; 4] = (a - Matrix4::identity()).singular_values().into();
        sv.sort_unstable_by(|x, y| y.total_cmp(x));
        Ok(Self {
            gamma,
            char_poly: [e1, e2, e3, e4],
            singular_values: sv,
        })
    }

    /// How far the characteristic polynomial is from the rigid form
    /// (lambda - 1)^2 (lambda^2 - 2 cos(theta) lambda + 1) (Ruf-Horaud eq. 8):
    /// max(|e4 - 1|, |e3 - e1|, |e2 - (2 e1 - 2)|, excess of |cos theta| over 1).
    pub fn rigidity_residual(&self) -> f64 {
        let [e1, e2, e3, e4] = self.char_poly;
        let cos_excess = (self.cos_theta().abs() - 1.0).max(0.0);
        (e4 - 1.0)
            .abs()
            .max((e3 - e1).abs())
            .max((e2 - (2.0 * e1 - 2.0)).abs())
            .max(cos_excess)
    }

    /// cos of the rotation angle, from trace(H/gamma) = 2 + 2 cos(theta).
    pub fn cos_theta(&self) -> f64 {
        (self.char_poly[0] - 2.0) / 2.0
    }

    /// Numerical rank of H/gamma - I: singular values above `rel_tol` times the largest and
    /// above 1e-10 in absolute terms (H/gamma has a unit real eigenvalue, so a matrix that
    /// close to I is the identity motion: rank 0).
    pub fn rank(&self, rel_tol: f64) -> usize {
        let s0 = self.singular_values[0];
        let floor = (rel_tol * s0).max(1e-10);
        self.singular_values.iter().filter(|&&s| s > floor).count()
    }
}
