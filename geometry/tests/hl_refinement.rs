//! HL's Sampson refinement under noise (hl/refine.rs): at N = 8 and 9, where the linear
//! answer's F = [e]x H keeps one or two residual degrees of freedom, the refined motion is
//! kept unless its cost per degree of freedom is significantly higher (an F-test), and it is
//! clearly more accurate than the paper's linear HL.

mod estimators_support;

use estimators_support::{noisy, random_rotation, scene, Shape, SIGMA};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use viservo_geometry::decompose::decompose_estimate;
use viservo_geometry::homography::hl;
use viservo_geometry::so3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[test]
fn refined_hl_beats_the_linear_hl_at_eight_and_nine_points() {
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for n in [8, 9] {
        let (mut refined, mut linear, mut kept) = (Vec::new(), Vec::new(), 0);
        for _ in 0..300 {
            let r = random_rotation(&mut rng, 0.5);
            let t = Vector3::new(
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
                rng.gen_range(-1.0..1.0),
            )
            .normalize()
                * 0.2;
            let s = scene(&mut rng, n, Shape::Volume, r, t);
            let (des, cur) = (noisy(&mut rng, &s.desired), noisy(&mut rng, &s.current));
            let error = |est: &viservo_geometry::homography::HomographyEstimate| {
                let dec = decompose_estimate(est, &des, &cur, None).ok()?;
                let pose = dec.chosen_pose()?;
                Some(so3::distance(&pose.rotation, &r).to_degrees())
            };
            let refs = Some([0, 1, 2]);
            let a = hl::estimate_with_noise(&des, &cur, refs, Some(SIGMA)).unwrap();
            let b = hl::estimate_linear(&des, &cur, refs, Some(SIGMA)).unwrap();
            // The refinement rebuilds H from the refined motion: it differs from the linear H
            // exactly when the refined answer was kept.
            kept += usize::from((a.h - b.h).norm() > 1e-9);
            refined.push(error(&a).unwrap_or(180.0));
            linear.push(error(&b).unwrap_or(180.0));
        }
        let (a, b) = (median(refined), median(linear));
        // With the plain ratio test of the costs that the F-test replaced: 218 and 262 of
        // 300 kept, 2.06 and 1.56 deg (now 276 and 295, 1.67 and 1.34 deg; linear 5.08, 3.42).
        assert!(kept >= 270, "N = {n}: refined answer kept in {kept} of 300");
        assert!(a < 0.8 * b, "N = {n}: refined {a} deg vs linear {b} deg");
    }
}
