//! The laws the servo cycle runs besides the 2.5D pipeline (whose [`ServoLaw`] impl is in
//! `task.rs`): IBVS, PBVS fed by the homography pipeline's partial pose, and image-based
//! tracking of a planned trajectory. Each is built on the goal thread and stepped on the servo
//! thread with fixed-size state only: no allocation, lock, log or blocking call in `step`.

use nalgebra::Vector2;
use viservo_control::law::ibvs::Ibvs;
use viservo_control::law::pbvs::Pbvs;
use viservo_control::law::saturation::Saturation;
use viservo_control::law::tracking::Tracking;
use viservo_control::pipeline::Pipeline25d;
use viservo_control::planner::{Plan, PlannedSample};
use viservo_control::ControlError;
use viservo_geometry::Pose;

use crate::task::{LawOutput, ServoLaw};

/// IBVS (Malis eq. 46-49) with a constant depth estimate, saturated like the 2.5D pipeline.
pub struct IbvsServo {
    pub law: Ibvs,
    pub saturation: Saturation,
}

impl ServoLaw for IbvsServo {
    fn step(
        &mut self,
        _now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        // T = -lambda L^+ (s - s*) (Malis eq. 49), then ViSP's whole-screw saturation.
        let o = self.law.compute(current, None)?;
        write_image_based(out, &self.saturation, &o);
        Ok(())
    }
}

/// PBVS (Malis Sec. 3.1) on the pose the daemon can estimate from images: the homography
/// pipeline's partial pose cR_c*, t/d* (Malis eq. 36-38), scaled by d-hat*. With
/// X_c = R X_c* + t (R = cR_c*, t = c t_c*): c*R_c = R^T and c*t_c = -R^T t, t = d-hat* (t/d*).
/// The translation is therefore known up to the error of d-hat*, which only scales the
/// straight-line approach of the optical centre (it still ends at the goal).
pub struct PbvsServo {
    /// The 2.5D pipeline is used as the estimation front end (homography, decomposition,
    /// normal tracking across cycles); its 2.5D screw is not used.
    pub front: Pipeline25d,
    pub law: Pbvs,
    pub d_hat_star: f64,
    pub saturation: Saturation,
}

impl ServoLaw for PbvsServo {
    fn step(
        &mut self,
        _now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        let est = self.front.step(current)?;
        let r_t = est.pose.rotation.transpose(); // c*R_c
        let t = est.pose.t_over_d * self.d_hat_star; // c t_c*
        let cdmc = Pose::new(r_t, -(r_t * t));
        // v = -lambda c*R_c^T c*t_c, w = -lambda theta-u (Malis Sec. 3.1).
        let o = self.law.compute(&cdmc)?;
        write_saturated(out, &self.saturation, &o);
        let tu = cdmc.theta_u();
        let tc = cdmc.translation;
        out.error = [tc.x, tc.y, tc.z, tu.x, tu.y, tu.z];
        out.error_dim = 6;
        out.theta_u = viservo_geometry::so3::log(&est.pose.rotation).into();
        out.t_over_d = est.pose.t_over_d.into();
        out.normal = est.pose.normal.into();
        out.pose_valid = true;
        Ok(())
    }
}

/// Image-based tracking of a plan (Mezouar eq. 35): the plan is sampled at the time since the
/// task's first cycle; after its end the sample is the goal (s_dot = 0), so the law finishes
/// as IBVS at the desired features with the planned depths.
pub struct TrackingServo {
    pub law: Tracking,
    pub plan: Box<dyn Plan>,
    pub saturation: Saturation,
    /// CLOCK_MONOTONIC ns of the first cycle (0 = not started).
    pub start_ns: u64,
    /// Reused every cycle (boxed with the task: it is ~10 KB).
    pub sample: PlannedSample,
}

impl TrackingServo {
    pub fn new(law: Tracking, plan: Box<dyn Plan>, saturation: Saturation) -> Self {
        Self {
            law,
            plan,
            saturation,
            start_ns: 0,
            sample: PlannedSample::default(),
        }
    }
}

impl ServoLaw for TrackingServo {
    fn step(
        &mut self,
        now_ns: u64,
        current: &[Vector2<f64>],
        out: &mut LawOutput,
    ) -> Result<(), ControlError> {
        if self.start_ns == 0 {
            self.start_ns = now_ns;
        }
        let t = now_ns.saturating_sub(self.start_ns) as f64 * 1e-9;
        self.plan.sample(t, &mut self.sample)?;
        // T = L-hat^+ (-lambda (s - s*(t)) + ds*/dt), L-hat at s*(t), Z*(t) (Mezouar eq. 35).
        let o = self.law.compute(current, &self.sample)?;
        // The cycle judges convergence against the final goal (`crate::convergence`):
        // `Converged` only once the plan has been followed to its end.
        write_image_based(out, &self.saturation, &o);
        Ok(())
    }

    fn planned_point(&self, i: usize) -> Option<Vector2<f64>> {
        (self.start_ns != 0 && i < self.sample.n).then(|| self.sample.s[i])
    }
}

/// ViSP's whole-screw saturation of a law's screw, then the fields every law reports:
/// the screw sent, whether it was scaled and ||e||.
fn write_saturated(
    out: &mut LawOutput,
    saturation: &Saturation,
    law: &viservo_control::law::LawOutput,
) {
    let screw = saturation.apply(&law.screw);
    out.screw = screw.into();
    out.saturated = screw != law.screw;
    out.error_norm = law.error_norm;
}

/// [`write_saturated`] for an image-based law: its 2N-dimensional image error is not stored
/// (it is measured - goal, per point) and it estimates no pose.
fn write_image_based(
    out: &mut LawOutput,
    saturation: &Saturation,
    law: &viservo_control::law::LawOutput,
) {
    write_saturated(out, saturation, law);
    out.error_dim = 0;
    out.pose_valid = false;
}
