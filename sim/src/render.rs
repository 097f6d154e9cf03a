//! The simulated camera: projects the target through the TRUE intrinsics, adds seeded Gaussian
//! pixel noise, and marks points behind the camera or outside the image invalid.

use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use viservo_geometry::{CameraIntrinsics, Pose};

use crate::config::{CameraConfig, ConfigError, SimConfig, MAX_TARGET_POINTS};

/// One observed feature. `u, v` are meaningful only when `valid`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImagePoint {
    pub id: u32,
    pub u: f64,
    pub v: f64,
    pub valid: bool,
}

/// One image: a fixed-capacity list of features (no allocation per frame).
#[derive(Debug, Clone, Copy)]
pub struct Image {
    pub points: [ImagePoint; MAX_TARGET_POINTS],
    pub len: usize,
}

impl Image {
    pub fn points(&self) -> &[ImagePoint] {
        &self.points[..self.len]
    }

    pub fn valid_count(&self) -> usize {
        self.points().iter().filter(|p| p.valid).count()
    }
}

/// The camera and the target it looks at.
#[derive(Debug, Clone)]
pub struct Camera {
    intrinsics: CameraIntrinsics,
    width: f64,
    height: f64,
    points: [Vector3<f64>; MAX_TARGET_POINTS],
    ids: [u32; MAX_TARGET_POINTS],
    len: usize,
    noise_std: f64,
}

impl Camera {
    /// Camera 0 of the configuration.
    pub fn from_config(cfg: &SimConfig) -> Result<Self, ConfigError> {
        Self::with_camera(cfg, &cfg.camera)
    }

    /// The target of `cfg` seen through `camera` (used for the rig's camera 1).
    pub fn with_camera(cfg: &SimConfig, camera: &CameraConfig) -> Result<Self, ConfigError> {
        let mut points = [Vector3::zeros(); MAX_TARGET_POINTS];
        let mut ids = [0u32; MAX_TARGET_POINTS];
        for (i, p) in cfg.target.points.iter().enumerate().take(MAX_TARGET_POINTS) {
            points[i] = Vector3::from(*p);
            ids[i] = cfg.feature_id(i);
        }
        Ok(Self {
            intrinsics: camera.intrinsics()?,
            width: f64::from(camera.width),
            height: f64::from(camera.height),
            points,
            ids,
            len: cfg.target.points.len().min(MAX_TARGET_POINTS),
            noise_std: cfg.noise.pixel_std,
        })
    }

    pub fn intrinsics(&self) -> &CameraIntrinsics {
        &self.intrinsics
    }

    /// The image seen from `c_m_o` (object pose in the camera frame), with noise drawn from `rng`
    /// when given. A point is valid when it is in front of the camera and its noisy pixel lies in
    /// [0, width) x [0, height).
    pub fn render(&self, c_m_o: &Pose, rng: Option<&mut ChaCha8Rng>) -> Image {
        let mut image = Image {
            points: [ImagePoint::default(); MAX_TARGET_POINTS],
            len: self.len,
        };
        let mut rng = rng;
        for i in 0..self.len {
            let out = &mut image.points[i];
            out.id = self.ids[i];
            let Some(p) = self
                .intrinsics
                .project(&c_m_o.transform_point(&self.points[i]))
            else {
                continue;
            };
            let (mut u, mut v) = (p.x, p.y);
            if let Some(r) = rng.as_deref_mut() {
                if self.noise_std > 0.0 {
                    u += self.noise_std * r.sample::<f64, _>(StandardNormal);
                    v += self.noise_std * r.sample::<f64, _>(StandardNormal);
                }
            }
            out.u = u;
            out.v = v;
            out.valid = (0.0..self.width).contains(&u) && (0.0..self.height).contains(&v);
        }
        image
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn config(noise: f64) -> SimConfig {
        let text = format!(
            r#"
            [camera]
            fx = 400.0
            fy = 380.0
            cx = 320.0
            cy = 240.0
            skew = 2.0
            width = 640
            height = 480
            [target]
            points = [[0.0, 0.0, 0.0], [0.1, -0.05, 0.02], [-0.08, 0.06, -0.03], [0.0, 0.0, -2.0]]
            ids = [7, 3, 11, 5]
            [start_pose]
            t = [0.0, 0.0, 0.5]
            theta_u = [0.0, 0.0, 0.0]
            [noise]
            pixel_std = {noise}
            seed = 4
            "#
        );
        SimConfig::parse(&text, "test").unwrap()
    }

    #[test]
    fn noise_free_render_matches_pinhole_projection_and_flags_behind_camera() {
        let cfg = config(0.0);
        let cam = Camera::from_config(&cfg).unwrap();
        let pose = Pose::from_translation_theta_u(
            &Vector3::new(0.02, -0.01, 0.6),
            &Vector3::new(0.1, -0.2, 0.3),
        );
        let img = cam.render(&pose, None);
        assert_eq!(img.len, 4);
        let k = cfg.camera.intrinsics().unwrap().matrix();
        for (i, p) in img.points()[..3].iter().enumerate() {
            let x = pose.transform_point(&Vector3::from(cfg.target.points[i]));
            let h = k * (x / x.z);
            assert!(p.valid);
            assert!((p.u - h.x).abs() < 1e-9 && (p.v - h.y).abs() < 1e-9);
            assert_eq!(p.id, cfg.feature_id(i));
        }
        // The fourth point is 2 m behind the object origin, i.e. behind the camera.
        assert!(!img.points[3].valid);
        assert_eq!(img.valid_count(), 3);
    }

    #[test]
    fn point_outside_the_image_is_invalid() {
        let cam = Camera::from_config(&config(0.0)).unwrap();
        // Shift the target far to the side: every point projects left of u = 0.
        let pose = Pose::from_translation_theta_u(&Vector3::new(-2.0, 0.0, 0.5), &Vector3::zeros());
        assert_eq!(cam.render(&pose, None).valid_count(), 0);
    }

    #[test]
    fn noise_has_the_configured_spread_and_is_reproducible() {
        let cam = Camera::from_config(&config(0.5)).unwrap();
        let pose = Pose::from_translation_theta_u(&Vector3::new(0.0, 0.0, 0.6), &Vector3::zeros());
        let clean = cam.render(&pose, None);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (mut sum2, mut n) = (0.0, 0.0);
        for _ in 0..4000 {
            let noisy = cam.render(&pose, Some(&mut rng));
            for (a, b) in noisy.points()[..3].iter().zip(clean.points()) {
                sum2 += (a.u - b.u).powi(2) + (a.v - b.v).powi(2);
                n += 2.0;
            }
        }
        let std = (sum2 / n).sqrt();
        assert!((std - 0.5).abs() < 0.02, "measured std {std}");
        let mut r1 = ChaCha8Rng::seed_from_u64(9);
        let mut r2 = ChaCha8Rng::seed_from_u64(9);
        assert_eq!(
            cam.render(&pose, Some(&mut r1)).points,
            cam.render(&pose, Some(&mut r2)).points
        );
    }
}
