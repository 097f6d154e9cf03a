//! `viservo homography [--method dlt|hl|vp|el|auto]`: estimates the homography between two
//! views from JSON on stdin and decomposes it (offline tool).
//!
//! Input: `{"K": [[..],[..],[..]], "points_desired": [[u,v],..], "points_current": [[u,v],..],
//! "reference_points": [i,j,k] (optional), "planar": bool (optional), "normal_prior": [x,y,z]
//! (optional), "image_noise_px": standard deviation of the point noise (optional, > 0)}` in
//! pixels; unknown fields are rejected. The normal prior n* of the reference plane (desired
//! frame, finite, any non-zero scale, pointing away from the desired camera: a plane in front
//! has n*^T m* > 0) is given to the estimator (HL keeps, among the minima of its refinement,
//! one whose plane agrees with it: `hl::estimate_with_normal_prior`) and to the decomposition.
//! Without a normal prior, or with one that does not tell the candidates apart, HL and VP on
//! data with parallax choose the candidate whose epipolar geometry fits all points
//! (`decompose::decompose_estimate`). Output: the method that ran, the reference points, the
//! pixel homography H (H[2][2] = 1), the Euclidean one K^-1 H K (middle singular value 1,
//! Malis eq. 35-36), every physically valid decomposition (R, t/d*, n*), the chosen one, the
//! pure-rotation flag, r = det H_e (eq. 37) and the RMS transfer error in pixels. Bad input:
//! exit code 2 and `{"error": "<reason>"}` on stdout.

use std::io::Read;

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use viservo_geometry::decompose::decompose_estimate;
use viservo_geometry::homography::{self, HomographyOptions, Method};
use viservo_geometry::CameraIntrinsics;

#[derive(clap::Args)]
pub struct Args {
    /// Estimator: dlt, hl, vp, el or auto (DLT for planar data or N < 8, else HL).
    #[arg(long, default_value = "auto")]
    pub method: String,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Input {
    #[serde(rename = "K")]
    k: [[f64; 3]; 3],
    points_desired: Vec<[f64; 2]>,
    points_current: Vec<[f64; 2]>,
    #[serde(default)]
    reference_points: Option<[usize; 3]>,
    #[serde(default)]
    planar: Option<bool>,
    #[serde(default)]
    normal_prior: Option<[f64; 3]>,
    #[serde(default)]
    image_noise_px: Option<f64>,
}

#[derive(Serialize)]
struct Solution {
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    t_over_d: [f64; 3],
    n: [f64; 3],
}

#[derive(Serialize)]
struct Output {
    method: &'static str,
    reference_points: Option<[usize; 3]>,
    #[serde(rename = "H")]
    h: [[f64; 3]; 3],
    #[serde(rename = "H_euclidean")]
    h_euclidean: [[f64; 3]; 3],
    solutions: Vec<Solution>,
    chosen: Option<usize>,
    pure_rotation: bool,
    r: f64,
    transfer_rms_px: f64,
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [m[(i, 0)], m[(i, 1)], m[(i, 2)]])
}

fn vec3(v: &Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub fn run(args: Args) -> anyhow::Result<i32> {
    let mut text = String::new();
    let result = std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read stdin: {e}"))
        .and_then(|_| compute(&args, &text));
    match result {
        Ok(out) => {
            println!("{}", serde_json::to_string(&out)?);
            Ok(0)
        }
        Err(reason) => {
            println!("{}", serde_json::json!({ "error": reason }));
            Ok(2)
        }
    }
}

fn compute(args: &Args, text: &str) -> Result<Output, String> {
    let method = Method::parse(&args.method)
        .ok_or_else(|| format!("unknown method '{}' (dlt, hl, vp, el, auto)", args.method))?;
    let input: Input =
        serde_json::from_str(text).map_err(|e| format!("invalid input JSON: {e}"))?;
    let k = Matrix3::from_fn(|i, j| input.k[i][j]);
    let camera = CameraIntrinsics::from_matrix(&k).map_err(|e| e.to_string())?;
    let to_points = |pts: &[[f64; 2]]| -> Vec<Vector2<f64>> {
        pts.iter()
            .map(|p| camera.pixel_to_normalized(&Vector2::new(p[0], p[1])))
            .collect()
    };
    let desired = to_points(&input.points_desired);
    let current = to_points(&input.points_current);
    let prior = input.normal_prior.map(Vector3::from);
    let options = HomographyOptions {
        method,
        reference_points: input.reference_points,
        planar: input.planar,
        // Pixels to normalised units along x (HL checks that it is positive and finite).
        image_noise: input.image_noise_px.map(|px| px / camera.fx),
        // The estimator refuses a zero or non-finite prior (`InvalidNormalPrior`), HL chooses
        // among the minima of its refinement by it, and the decomposition among its candidates.
        normal_prior: prior,
        ..HomographyOptions::default()
    };
    let est = homography::estimate(&desired, &current, &options).map_err(|e| e.to_string())?;
    let dec =
        decompose_estimate(&est, &desired, &current, prior.as_ref()).map_err(|e| e.to_string())?;
    // Report the physically valid candidates; `chosen` indexes that list.
    let mut solutions = Vec::new();
    let mut chosen = None;
    for i in 0..dec.count {
        if !dec.in_front[i] {
            continue;
        }
        if dec.chosen == Some(i) {
            chosen = Some(solutions.len());
        }
        let c = &dec.candidates[i];
        solutions.push(Solution {
            r: rows(&c.rotation),
            t_over_d: vec3(&c.t_over_d),
            n: vec3(&c.normal),
        });
    }
    let h_pix = k * est.h * camera.inverse_matrix();
    let scale = h_pix[(2, 2)];
    if scale.is_nan() || scale.abs() <= 1e-12 * h_pix.norm() {
        return Err("the pixel homography has H[2][2] = 0 and cannot be scaled to 1".into());
    }
    let h_pix = h_pix / scale;
    Ok(Output {
        method: est.method.name(),
        reference_points: est.reference_points,
        h: rows(&h_pix),
        h_euclidean: rows(&est.h),
        solutions,
        chosen,
        pure_rotation: dec.pure_rotation,
        r: dec.det_h,
        transfer_rms_px: transfer_rms(&h_pix, &input.points_desired, &input.points_current),
    })
}

/// RMS over the points of |p_cur - H p_des| in pixels (infinite if a point maps to infinity).
fn transfer_rms(h: &Matrix3<f64>, desired: &[[f64; 2]], current: &[[f64; 2]]) -> f64 {
    let mut sum = 0.0;
    for (d, c) in desired.iter().zip(current) {
        let q = h * Vector3::new(d[0], d[1], 1.0);
        sum += ((q.x / q.z - c[0]).powi(2) + (q.y / q.z - c[1]).powi(2)).max(0.0);
    }
    (sum / desired.len().max(1) as f64).sqrt()
}
