//! `viservo stability`: the stability conditions of the 2.5D law (Malis Sec. 4) for given true
//! and estimated intrinsics, d-hat*/d* and vision angle; `--paper-examples` recomputes the
//! numbers quoted in Sec. 4.2.

use anyhow::{bail, Context, Result};
use nalgebra::Vector3;
use viservo_control::stability::{analyze, paper_examples, StabilityInput};
use viservo_geometry::CameraIntrinsics;

#[derive(clap::Args)]
pub struct Args {
    /// Vision angle psi in degrees (gamma-bar = tan psi bounds sqrt(x^2 + y^2)).
    #[arg(long, default_value_t = 20.0)]
    vision_angle_deg: f64,
    /// True intrinsics "fx,fy,cx,cy[,skew]" (pixels).
    #[arg(long, default_value = "800,800,320,240,0")]
    camera: String,
    /// Estimated intrinsics "fx,fy,cx,cy[,skew]" [default: the true ones].
    #[arg(long)]
    camera_estimate: Option<String>,
    /// d-hat*/d*, the ratio of the estimated to the true distance to the reference plane.
    #[arg(long, default_value_t = 1.0)]
    d_ratio: f64,
    /// Normal n* of the reference plane in the desired frame, "nx,ny,nz".
    #[arg(long, default_value = "0,0,1")]
    normal: String,
    /// Also recompute the numbers quoted in Malis Sec. 4.2.
    #[arg(long)]
    paper_examples: bool,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn numbers(s: &str, what: &str) -> Result<Vec<f64>> {
    s.split(',')
        .map(|v| {
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("--{what}: `{v}` is not a number"))
        })
        .collect()
}

fn intrinsics(s: &str, what: &str) -> Result<CameraIntrinsics> {
    let v = numbers(s, what)?;
    if !(v.len() == 4 || v.len() == 5) {
        bail!(
            "--{what}: expected fx,fy,cx,cy[,skew], got {} values",
            v.len()
        );
    }
    let skew = v.get(4).copied().unwrap_or(0.0);
    CameraIntrinsics::new(v[0], v[1], v[2], v[3], skew).with_context(|| format!("--{what}"))
}

pub fn run(args: Args) -> Result<i32> {
    let camera = intrinsics(&args.camera, "camera")?;
    let estimate = match &args.camera_estimate {
        Some(s) => intrinsics(s, "camera-estimate")?,
        None => camera,
    };
    let n = numbers(&args.normal, "normal")?;
    if n.len() != 3 {
        bail!("--normal: expected nx,ny,nz");
    }
    let input = StabilityInput {
        camera,
        estimate,
        d_ratio: args.d_ratio,
        vision_angle: args.vision_angle_deg.to_radians(),
        normal: Vector3::new(n[0], n[1], n[2]),
    };
    let r = analyze(&input).context("stability analysis")?;
    let examples = if args.paper_examples {
        Some(paper_examples()?)
    } else {
        None
    };
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        if let Some(ex) = &examples {
            v["paper_examples"] = serde_json::to_value(ex)?;
        }
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(0);
    }
    let iv = |x: Option<[f64; 2]>| match x {
        Some([a, b]) => format!("{a:.4} .. {b:.4}"),
        None => "empty".to_string(),
    };
    println!(
        "Malis 2.5D stability (Sec. 4), vision angle {} deg: gamma-bar = {:.4}, g^2 = {:.4}",
        args.vision_angle_deg, r.gamma_bar, r.g2
    );
    println!(
        "  alpha_u/alpha-hat_u = {:.4}, alpha_v/alpha-hat_v = {:.4}, ||dp0|| = {:.4}",
        r.alpha_u_ratio, r.alpha_v_ratio, r.principal_point_error
    );
    println!("  (69) local asymptotic stability: {}", r.local_stability);
    println!("  nu = {:.4}, worst-case mu = {:.4}", r.nu, r.mu_max);
    println!(
        "  Theorem 2: sigma (74) = {:.4}, sigma1 (75) = {:.4}, sigma2 (76) = {:.4}",
        r.sigma, r.sigma1, r.sigma2
    );
    println!(
        "    (77): {:.4} < {:.4} -> {}",
        r.theorem2_lhs, r.theorem2_rhs, r.theorem2_holds
    );
    println!(
        "  Corollary: (79) sigma = {:.4}, (80) sigma3 = {:.4}, (82) sigma' = {:.4}",
        r.sigma, r.sigma3, r.sigma_prime
    );
    println!(
        "    (81): {:.4} < {:.4} -> {}",
        r.corollary_lhs, r.corollary_rhs, r.corollary_holds
    );
    println!("  (92) nu interval (corollary): {}", iv(r.nu_interval));
    println!(
        "  nu interval (Theorem 2, eq. 77): {}",
        iv(r.nu_interval_theorem2)
    );
    println!("  d-hat*/d* interval: {}", iv(r.d_ratio_interval));
    let [a, b] = r.d_ratio_interval_eq94;
    println!("  (94) closed form, perfect calibration: {a:.2} < d-hat*/d* < {b:.2}");
    println!(
        "  (95) d-hat*/d* interval for any normal: {}",
        iv(r.d_ratio_interval_any_normal)
    );
    println!(
        "  (85) |delta-phi| < {:.1} deg;  (87) ||dp0|| < {:.4}",
        r.skew_bound_deg, r.principal_point_bound
    );
    if let Some(ex) = examples {
        println!("Malis Sec. 4.2, recomputed:");
        for e in ex {
            println!(
                "  {}\n      paper: {}\n      here:  {}",
                e.what, e.paper, e.computed
            );
        }
    }
    Ok(0)
}
