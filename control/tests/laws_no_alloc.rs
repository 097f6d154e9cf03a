//! A counting global allocator shows that the per-step functions allocate nothing:
//! `Pipeline25d::step` (DLT and HL), the IBVS, PBVS and 2.5D laws and the saturation, over
//! thousands of steps of a moving camera.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use nalgebra::{Vector2, Vector3};
use viservo_control::law::ibvs::{Ibvs, IbvsConfig, IbvsDepth, InteractionAt};
use viservo_control::law::law25d::{Features25d, Law25d, Law25dConfig};
use viservo_control::law::pbvs::{Pbvs, PbvsConfig};
use viservo_control::law::saturation::Saturation;
use viservo_control::pipeline::{Pipeline25d, PipelineConfig};
use viservo_geometry::homography::Method;
use viservo_geometry::se3::exp_map_direct;
use viservo_geometry::{CameraIntrinsics, Pose};

struct Counting;

thread_local! {
    static COUNT: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        COUNT.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        COUNT.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    COUNT.with(|c| c.get())
}

const STEPS: usize = 3000;

fn target(planar: bool) -> Vec<Vector3<f64>> {
    let mut pts = vec![
        Vector3::new(-0.1, -0.1, 0.0),
        Vector3::new(0.12, -0.08, 0.0),
        Vector3::new(0.0, 0.12, 0.0),
        Vector3::new(0.1, 0.1, 0.05),
        Vector3::new(-0.12, 0.08, -0.06),
        Vector3::new(0.05, -0.15, 0.08),
        Vector3::new(-0.05, 0.02, 0.1),
        Vector3::new(0.15, 0.02, -0.05),
        Vector3::new(-0.15, -0.05, 0.04),
        Vector3::new(0.07, 0.05, 0.06),
        Vector3::new(-0.02, -0.08, -0.03),
        Vector3::new(0.11, -0.12, 0.02),
    ];
    if planar {
        for p in &mut pts {
            p.z = 0.0;
        }
    }
    pts
}

fn project(pose: &Pose, pts: &[Vector3<f64>], out: &mut [Vector2<f64>]) {
    for (o, p) in out.iter_mut().zip(pts) {
        let x = pose.transform_point(p);
        *o = Vector2::new(x.x / x.z, x.y / x.z);
    }
}

/// Runs the image-fed loop for STEPS steps; returns the allocations made inside the steps.
fn pipeline_allocations(method: Method, planar: bool) -> usize {
    let pts = target(planar);
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let mut cmo = Pose::from_translation_theta_u(
        &Vector3::new(0.09, 0.08, 0.88),
        &Vector3::new(-0.15, 0.15, -0.76),
    );
    let mut goal = vec![Vector2::zeros(); pts.len()];
    project(&cdmo, &pts, &mut goal);
    let cfg = PipelineConfig {
        camera: CameraIntrinsics::new(800.0, 800.0, 320.0, 240.0, 0.0).unwrap(),
        reference_points: [0, 1, 2],
        control_point: 0,
        d_hat_star: 0.6,
        gain: 0.5,
        method,
        planar: Some(planar),
        image_noise: None,
        saturation: Some(Saturation::new(0.2, 0.5).unwrap()),
        normal_prior: None,
    };
    let mut pipeline = Pipeline25d::new(cfg, &goal).unwrap();
    let mut current = vec![Vector2::zeros(); pts.len()];
    let mut inside = 0;
    for _ in 0..STEPS {
        project(&cmo, &pts, &mut current);
        let before = allocations();
        let step = pipeline.step(&current).unwrap();
        inside += allocations() - before;
        cmo = exp_map_direct(&step.screw, 0.01).inverse().compose(&cmo);
    }
    let end = cdmo.compose(&cmo.inverse());
    assert!(
        end.translation.norm() < 1e-3,
        "the loop must also converge: {end:?}"
    );
    inside
}

#[test]
fn per_step_functions_do_not_allocate() {
    assert_eq!(
        pipeline_allocations(Method::Dlt, true),
        0,
        "Pipeline25d::step with DLT"
    );
    assert_eq!(
        pipeline_allocations(Method::Auto, true),
        0,
        "Pipeline25d::step with Auto"
    );
    assert_eq!(
        pipeline_allocations(Method::Hl, false),
        0,
        "Pipeline25d::step with HL"
    );

    let pts = target(true);
    let cdmo = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
    let mut goal = vec![Vector2::zeros(); pts.len()];
    project(&cdmo, &pts, &mut goal);
    let depth = vec![0.6; pts.len()];
    let ibvs = Ibvs::new(
        IbvsConfig {
            gain: 0.5,
            interaction: InteractionAt::Mean,
            depth: IbvsDepth::PerPoint,
        },
        &goal,
        Some(&depth),
    )
    .unwrap();
    let pbvs = Pbvs::new(PbvsConfig { gain: 0.5 }).unwrap();
    let law = Law25d::new(Law25dConfig {
        gain: 0.5,
        d_hat_star: 0.6,
    })
    .unwrap();
    let sat = Saturation::new(0.1, 0.3).unwrap();
    let mut cmo = Pose::from_translation_theta_u(
        &Vector3::new(0.05, 0.02, 0.7),
        &Vector3::new(0.1, -0.1, 0.3),
    );
    let mut current = vec![Vector2::zeros(); pts.len()];
    let mut z = vec![0.0; pts.len()];
    let mut inside = 0;
    for _ in 0..STEPS {
        project(&cmo, &pts, &mut current);
        for (zi, p) in z.iter_mut().zip(&pts) {
            *zi = cmo.transform_point(p).z;
        }
        let before = allocations();
        let v = ibvs.compute(&current, Some(&z)).unwrap().screw;
        let cdmc = cdmo.compose(&cmo.inverse());
        let _ = pbvs.compute(&cdmc).unwrap();
        let f = Features25d::from_poses(&cmo, &cdmo, &pts[0], 0.6).unwrap();
        let _ = law.compute(&f).unwrap();
        let v = sat.apply(&v);
        inside += allocations() - before;
        cmo = exp_map_direct(&v, 0.01).inverse().compose(&cmo);
    }
    assert_eq!(inside, 0, "IBVS / PBVS / 2.5D / saturation");
}
