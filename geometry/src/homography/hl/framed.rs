//! HL's non-reference points mapped into the frame of the three reference points.

use nalgebra::{Vector2, Vector3};

use super::frame::ReferenceFrame;

/// The non-reference points in the reference frame: current m~ and desired m~* (unit norm),
/// and where the original points are, in matching order. (Indices rather than copies of the
/// original points: writing the fixed-capacity arrays is a visible part of HL's cost.)
/// `CAP` sizes the arrays: zeroing and moving 256 entries of each cost more than filling them
/// at N = 12, so callers pick a capacity near N (`hl::estimate_configured`). With more than CAP
/// non-reference points, CAP of them evenly spread in input order are kept (the refined HL's
/// linear stage, `hl::LINEAR_STAGE_POINTS`).
pub(crate) struct FramedPoints<'a, const CAP: usize> {
    pub cur: [Vector3<f64>; CAP],
    pub des: [Vector3<f64>; CAP],
    index: [u16; CAP],
    desired: &'a [Vector2<f64>],
    current: &'a [Vector2<f64>],
    pub len: usize,
}

impl<'a, const CAP: usize> FramedPoints<'a, CAP> {
    /// The points of `desired`/`current` not in `skip` (distinct indices of those slices),
    /// all of them up to `CAP`, else `CAP` evenly spread ones.
    pub(crate) fn new(
        frame: &ReferenceFrame,
        desired: &'a [Vector2<f64>],
        current: &'a [Vector2<f64>],
        skip: &[usize],
    ) -> Self {
        let mut out = Self {
            cur: [Vector3::zeros(); CAP],
            des: [Vector3::zeros(); CAP],
            index: [0; CAP],
            desired,
            current,
            len: 0,
        };
        // Bresenham's spread: the k-th of the m candidates is kept when floor((k + 1) CAP / m)
        // steps, i.e. all of them when m <= CAP and exactly CAP otherwise (without a
        // division per point).
        let m = desired.len().min(current.len()).saturating_sub(skip.len());
        let mut carry = 0;
        for (i, (d, c)) in desired.iter().zip(current).enumerate() {
            if skip.contains(&i) {
                continue;
            }
            carry += CAP;
            if carry < m {
                continue;
            }
            carry -= m;
            if out.len == CAP {
                break;
            }
            let n = out.len;
            out.cur[n] = frame.current(c);
            out.des[n] = frame.desired(d);
            out.index[n] = i as u16; // i < MAX_POINTS = 256 (validated by the callers)
            out.len += 1;
        }
        out
    }

    /// The original current point of non-reference point j.
    #[inline]
    pub(crate) fn cur_raw(&self, j: usize) -> Vector2<f64> {
        self.current[self.index[j] as usize]
    }

    /// The original desired point of non-reference point j.
    #[inline]
    pub(crate) fn des_raw(&self, j: usize) -> Vector2<f64> {
        self.desired[self.index[j] as usize]
    }
}
