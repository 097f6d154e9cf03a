#[path = "../src/cmd/compare/scene.rs"]
#[allow(dead_code)]
mod scene;
use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::Normal;
use viservo_geometry::decompose::decompose;
use viservo_geometry::homography::{el, hl};
use viservo_geometry::so3;

fn sampson(des: &[Vector2<f64>], cur: &[Vector2<f64>], r: &Matrix3<f64>, t: &Vector3<f64>) -> f64 {
    let e = so3::skew(&t.normalize()) * r;
    des.iter()
        .zip(cur)
        .map(|(a, b)| {
            let (a, b) = (Vector3::new(a.x, a.y, 1.0), Vector3::new(b.x, b.y, 1.0));
            let (ea, eb) = (e * a, e.transpose() * b);
            b.dot(&ea).powi(2) / (ea.x * ea.x + ea.y * ea.y + eb.x * eb.x + eb.y * eb.y)
        })
        .sum()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let case_ix: usize = args[1].parse().unwrap();
    let seed: u64 = args[2].parse().unwrap();
    let case = scene::CASES[case_ix];
    let noise = Normal::new(0.0, 1.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed + case_ix as u64);
    let sigma = 1.0 / scene::camera().fx;
    let points = scene::target(&mut rng, case.planar);
    let (des_px, cur_px, _) = scene::project(&points, &case);
    let (rt, tt) = (case.rotation(), case.translation());
    for _ in 0..100 {
        let des = scene::noisy_normalised(&mut rng, &des_px, &noise);
        let cur = scene::noisy_normalised(&mut rng, &cur_px, &noise);
        for n in [8usize, 9, 10, 11, 12] {
            let (d, c) = (&des[..n], &cur[..n]);
            let truth = sampson(d, c, &rt, &tt);
            let (el_err, el_cost) = match el::estimate_motion(d, c) {
                Ok(el) => (
                    so3::distance(&rt, &el.rotation).to_degrees(),
                    sampson(d, c, &el.rotation, &el.translation) / truth,
                ),
                Err(_) => (f64::NAN, f64::NAN),
            };
            let chosen = {
                let est = hl::estimate_with_noise(d, c, Some([0, 1, 2]), Some(sigma)).unwrap();
                let normal = Vector3::new(0.0, 0.0, 1.0);
                let dec =
                    viservo_geometry::decompose::decompose_estimate(&est, d, c, Some(&normal))
                        .unwrap();
                (
                    so3::distance(&rt, &dec.chosen_pose().unwrap().rotation).to_degrees(),
                    est.epipole.is_some(),
                    dec.pure_rotation,
                )
            };
            let est = hl::estimate_with_noise(d, c, Some([0, 1, 2]), Some(sigma)).unwrap();
            let (mut err, mut cost) = (f64::NAN, f64::NAN);
            if let Some(e) = est.epipole {
                let dec = decompose(&est.h, d, c, None).unwrap();
                let mut best = -1.0;
                for i in (0..dec.count).filter(|&i| dec.in_front[i]) {
                    let p = &dec.candidates[i];
                    let a = p.t_over_d.normalize().dot(&e).abs();
                    if a > best {
                        best = a;
                        err = so3::distance(&rt, &p.rotation).to_degrees();
                        cost = sampson(d, c, &p.rotation, &p.t_over_d) / truth;
                    }
                }
            }
            println!(
                "{n} {err:.3} {cost:.4} {el_err:.3} {el_cost:.4} {:.3} {} {}",
                chosen.0, chosen.1 as u8, chosen.2 as u8
            );
        }
    }
}
