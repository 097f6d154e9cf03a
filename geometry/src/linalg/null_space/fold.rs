//! The Householder fold of buffered rows into the triangular factor R of [`NullSpace`]
//! (`null_space.rs`): blocks of rows, vectorised over fixed lengths.

use super::BLOCK;

/// Folds the first L rows of `block` into R, on a copy of those rows alone (`factor` leaves
/// the buffer as it is): copying the whole block (1.3 KB at C = 7) cost more than the fold of
/// a short last block (`hl_count`, N = 12).
pub(super) fn fold_prefix<const C: usize, const L: usize>(
    r: &mut [[f64; C]; C],
    block: &[[f64; BLOCK]; C],
) {
    let mut part = [[0.0f64; L]; C];
    for (p, b) in part.iter_mut().zip(block) {
        p.copy_from_slice(&b[..L]);
    }
    fold::<C, L>(r, &mut part);
}

/// The first of the `buffered` rows of the block with a non-finite entry (unused slots are
/// zero). Checked per block rather than per row: the sum of the columns (non-finite when an
/// entry is, or when finite entries overflow, which the exact scan then clears) vectorises,
/// where a test of every entry of every pushed row was about a third of the cost of a push.
pub(super) fn first_non_finite<const C: usize>(
    block: &[[f64; BLOCK]; C],
    buffered: usize,
) -> Option<usize> {
    let mut lanes = [0.0f64; BLOCK];
    for col in block {
        for (s, v) in lanes.iter_mut().zip(col) {
            *s += v;
        }
    }
    if lanes.iter().all(|s| s.is_finite()) {
        return None;
    }
    (0..buffered).find(|&i| block.iter().any(|col| !col[i].is_finite()))
}

/// Folds the buffered rows (the L rows of `block`: a full block, or a copy of the prefix of
/// one) into R: Householder QR of [R; B] column by column. Column k of the stack is
/// (R_kk, 0, .., 0, B_0k, .., B_(L-1)k) (R is already triangular), so each reflection
/// touches row k of R and the block only. Unused block rows are zero (the block is all zero
/// after every fold), so the loops run over a fixed length L, which the compiler vectorises:
/// a full block, or the rows of a last partial block rounded up to a multiple of four.
///
/// The products B_k . B_j (j >= k) that reflection k needs are formed in the pass of
/// reflection k - 1 that updates B_j (`update_dot`), instead of in a pass of their own over
/// the updated columns: the same products in the same order (bit-identical R), a third fewer
/// loads of the block (`hl_count`, N = 12: -1.0k instructions per HL).
pub(super) fn fold<const C: usize, const L: usize>(
    r: &mut [[f64; C]; C],
    block: &mut [[f64; L]; C],
) {
    debug_assert!(L <= BLOCK && L.is_multiple_of(4));
    // dots[j] = B_k . B_j for j >= k (dots[k] = |B_k|^2), for the current k.
    let mut dots = [0.0f64; C];
    fresh_dots::<C, L>(block, 0, &mut dots);
    for k in 0..C {
        let (head, tail) = block.split_at_mut(k + 1);
        let bk = &mut head[k];
        let tail_sq = dots[k];
        if tail_sq == 0.0 {
            fresh_dots::<C, L>(block, k + 1, &mut dots);
            continue;
        }
        let rkk = r[k][k];
        let mut norm = (rkk * rkk + tail_sq).sqrt();
        if norm.is_finite() && dots[k + 1..].iter().all(|d| d.is_finite()) {
            // The reflection below with v = (1, bk / v0) written out on the unscaled bk:
            // v^T (R_kj, B_j) = R_kj + (B_k . B_j) / v0, and B_j -= (w / v0) B_k.
            let alpha = if rkk >= 0.0 { -norm } else { norm };
            let v0 = rkk - alpha;
            let tau = -v0 / alpha;
            let inv_v0 = 1.0 / v0;
            r[k][k] = alpha;
            let rk = &mut r[k];
            let weight = |rkj: &mut f64, d: f64| {
                let w = tau * (*rkj + d * inv_v0);
                *rkj -= w;
                w * inv_v0
            };
            if let Some((next, rest)) = tail.split_first_mut() {
                // B_(k+1) first, then each later B_j with its product with the new B_(k+1).
                let wv = weight(&mut rk[k + 1], dots[k + 1]);
                dots[k + 1] = update_dot::<L>(next, bk, wv, None);
                for ((bj, rkj), d) in rest
                    .iter_mut()
                    .zip(rk[k + 2..].iter_mut())
                    .zip(dots[k + 2..].iter_mut())
                {
                    let wv = weight(rkj, *d);
                    *d = update_dot::<L>(bj, bk, wv, Some(next));
                }
            }
            *bk = [0.0; L];
            continue;
        }
        if !norm.is_finite() {
            // Squares overflowed (entries above ~1e154): scale, then the same.
            let s = bk.iter().fold(rkk.abs(), |a, v| a.max(v.abs()));
            let scaled: f64 = bk.iter().map(|v| (v / s).powi(2)).sum();
            norm = s * ((rkk / s).powi(2) + scaled).sqrt();
        }
        // Reflection I - tau v v^T with v = (1, bk / v0), mapping the column to (alpha, 0..);
        // alpha takes the sign opposite to R_kk so v0 = R_kk - alpha never cancels, and
        // v^T v = -2 alpha v0 gives tau = 2 v0^2 / v^T v = -v0 / alpha.
        let alpha = if rkk >= 0.0 { -norm } else { norm };
        let v0 = rkk - alpha;
        let tau = -v0 / alpha;
        let inv_v0 = 1.0 / v0;
        for x in bk.iter_mut() {
            *x *= inv_v0;
        }
        r[k][k] = alpha;
        let rk = &mut r[k];
        for (bj, rkj) in tail.iter_mut().zip(rk[k + 1..].iter_mut()) {
            let w = tau * (*rkj + dot_block::<L>(bk, bj));
            *rkj -= w;
            for (b, a) in bj.iter_mut().zip(bk.iter()) {
                *b -= w * a;
            }
        }
        *bk = [0.0; L];
        fresh_dots::<C, L>(block, k + 1, &mut dots);
    }
}

/// dots[j] = B_k . B_j for j >= k, each in a pass of its own (k < C).
fn fresh_dots<const C: usize, const L: usize>(
    block: &[[f64; L]; C],
    k: usize,
    dots: &mut [f64; C],
) {
    if let Some(bk) = block.get(k) {
        for (d, bj) in dots[k..].iter_mut().zip(&block[k..]) {
            *d = dot_block::<L>(bk, bj);
        }
    }
}

/// B_j -= wv B_k over the first L entries, returning the product of the updated B_j with
/// `with` (with itself for None), summed as in [`dot_block`] (bit-identical to it, by
/// [`sum_lanes`]).
#[inline(always)]
fn update_dot<const L: usize>(
    bj: &mut [f64; L],
    bk: &[f64; L],
    wv: f64,
    with: Option<&[f64; L]>,
) -> f64 {
    let mut s = [0.0f64; 4];
    match with {
        None => {
            for (cb, ca) in bj.chunks_exact_mut(4).zip(bk.chunks_exact(4)) {
                for l in 0..4 {
                    cb[l] -= wv * ca[l];
                    s[l] += cb[l] * cb[l];
                }
            }
        }
        Some(next) => {
            for ((cb, ca), cn) in bj
                .chunks_exact_mut(4)
                .zip(bk.chunks_exact(4))
                .zip(next.chunks_exact(4))
            {
                for l in 0..4 {
                    cb[l] -= wv * ca[l];
                    s[l] += cn[l] * cb[l];
                }
            }
        }
    }
    sum_lanes(s)
}

/// Dot product over the first L entries of two block columns with four partial sums (strict
/// floating point would otherwise serialise the reduction).
#[inline]
fn dot_block<const L: usize>(a: &[f64; L], b: &[f64; L]) -> f64 {
    let mut s = [0.0f64; 4];
    for (ca, cb) in a.chunks_exact(4).zip(b.chunks_exact(4)) {
        for l in 0..4 {
            s[l] += ca[l] * cb[l];
        }
    }
    sum_lanes(s)
}

/// (s0 + s1) + (s2 + s3), the one reduction order of every dot product of the fold. The sums
/// pass through `black_box` first: seeing this final order, the compiler otherwise kept the
/// lanes as the vector pairs (s0, s2), (s1, s3) and shuffled every loaded chunk to match
/// (`hl_count`, N = 12: 1.5k instructions per HL); the values are the same.
#[inline(always)]
fn sum_lanes(s: [f64; 4]) -> f64 {
    let s = std::hint::black_box(s);
    (s[0] + s[1]) + (s[2] + s[3])
}
