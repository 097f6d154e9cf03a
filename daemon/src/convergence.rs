//! The image error the convergence test reads: each goal point's error (measured minus goal,
//! pixels) low-passed frame by frame, then the largest distance over the points (and over
//! both cameras of a stereo task). `control.convergence_filter_s` sets the time constant.
//!
//! Why: the test is on the largest error over the points, and pixel noise alone keeps that
//! above any useful threshold. With sigma = 1 px per coordinate the largest of 12 distances is
//! ~2.4 px at the goal itself (Rayleigh), so `viservo demo --noise 1` ran into its 40 s timeout
//! at a true error of 0.39 px, the daemon reading 2.4 px. A first-order low-pass with time
//! constant tau, updated once per new frame with alpha = 1 - exp(-dt / tau), leaves a noise of
//! sigma sqrt(alpha / (2 - alpha)) per coordinate: 0.07 sigma for frames at 1 kHz and
//! tau = 0.1 s, 0.4 sigma at 30 Hz (where tau ~ 1 s gives 0.13 sigma). Its cost is lag: an
//! error decaying as exp(-lambda t) reads 1 / (1 - lambda tau) times larger (11% for
//! lambda = 1/s, tau = 0.1 s), so convergence is reported ~tau later. A frame the cycle holds
//! (the servo rate may exceed the camera's) is one sample, not one per cycle; a gap of many
//! tau forgets the past by itself (alpha -> 1).

use viservo_protocol::MAX_FRAME_POINTS;

/// One camera's filtered errors.
#[derive(Debug, Clone, Copy)]
struct CameraErrors {
    /// Points fed (0 = nothing since the last reset).
    n: usize,
    /// When the frame last fed was received (its identity: the cycle holds a frame until a
    /// newer one is received).
    receive_ns: u64,
    error: [[f64; 2]; MAX_FRAME_POINTS],
}

const EMPTY: CameraErrors = CameraErrors {
    n: 0,
    receive_ns: 0,
    error: [[0.0; 2]; MAX_FRAME_POINTS],
};

/// The low-passed per-point image errors of up to two cameras (fixed capacity, no heap).
#[derive(Debug, Clone)]
pub struct ImageErrorFilter {
    /// Time constant, seconds; 0 = no filtering (each frame's errors as measured).
    time_constant_s: f64,
    cameras: [CameraErrors; 2],
}

impl ImageErrorFilter {
    /// A filter of time constant `time_constant_s` (finite and >= 0; anything else is taken
    /// as 0, the errors as measured).
    pub fn new(time_constant_s: f64) -> Self {
        let valid = time_constant_s.is_finite() && time_constant_s > 0.0;
        Self {
            time_constant_s: if valid { time_constant_s } else { 0.0 },
            cameras: [EMPTY; 2],
        }
    }

    /// Forgets every camera's errors (a new task, a stop).
    pub fn reset(&mut self) {
        self.cameras = [EMPTY; 2];
    }

    /// Feeds camera `k`'s (0 or 1) per-point errors of the frame received at `receive_ns`.
    /// The frame last fed is not fed again; the first frame after a reset, or one with another
    /// number of points, replaces the state.
    pub fn update(&mut self, k: usize, receive_ns: u64, errors: &[[f64; 2]]) {
        let Some(cam) = self.cameras.get_mut(k) else {
            return;
        };
        let n = errors.len().min(MAX_FRAME_POINTS);
        if cam.n == n && cam.receive_ns == receive_ns {
            return;
        }
        let alpha = if cam.n != n || self.time_constant_s == 0.0 {
            1.0
        } else {
            let dt_s = receive_ns.saturating_sub(cam.receive_ns) as f64 * 1e-9;
            -(-dt_s / self.time_constant_s).exp_m1()
        };
        for (state, e) in cam.error.iter_mut().zip(&errors[..n]) {
            *state = if alpha == 1.0 {
                *e
            } else {
                [
                    state[0] + alpha * (e[0] - state[0]),
                    state[1] + alpha * (e[1] - state[1]),
                ]
            };
        }
        cam.n = n;
        cam.receive_ns = receive_ns;
    }

    /// The largest filtered distance (pixels) over the points of cameras `0..cameras`, 0 when
    /// none has been fed since the last reset; NaN when an error fed was not finite.
    pub fn max_px(&self, cameras: usize) -> f64 {
        // Squared distances, one square root at the end (pixel errors cannot overflow, so
        // `hypot`'s care is not needed on the servo thread).
        let mut max_sq = 0.0f64;
        for cam in &self.cameras[..cameras.min(2)] {
            for e in &cam.error[..cam.n] {
                let d_sq = e[0] * e[0] + e[1] * e[1];
                if d_sq.is_nan() {
                    return f64::NAN;
                }
                max_sq = max_sq.max(d_sq);
            }
        }
        max_sq.sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    const MS: u64 = 1_000_000;

    #[test]
    fn the_first_frame_is_taken_as_measured_and_a_held_frame_counts_once() {
        let mut f = ImageErrorFilter::new(0.1);
        f.update(0, 5 * MS, &[[3.0, 4.0], [0.0, 1.0]]);
        assert_eq!(f.max_px(1), 5.0);
        // A frame of zero error 1 ms later moves the state by alpha = 1 - exp(-0.01).
        let alpha = 1.0 - (-0.01f64).exp();
        f.update(0, 6 * MS, &[[0.0, 0.0], [0.0, 0.0]]);
        assert!((f.max_px(1) - 5.0 * (1.0 - alpha)).abs() < 1e-12);
        // The same frame again (same receive stamp): no second sample.
        f.update(0, 6 * MS, &[[0.0, 0.0], [0.0, 0.0]]);
        assert!((f.max_px(1) - 5.0 * (1.0 - alpha)).abs() < 1e-12);
        // A long gap forgets the past: 10 s is 100 time constants.
        f.update(0, 10_006 * MS, &[[0.0, 0.5], [0.0, 0.0]]);
        assert!((f.max_px(1) - 0.5).abs() < 1e-12);
        f.reset();
        assert_eq!(f.max_px(2), 0.0);
    }

    #[test]
    fn without_a_time_constant_the_errors_are_as_measured() {
        let mut f = ImageErrorFilter::new(0.0);
        f.update(0, MS, &[[1.0, 0.0]]);
        f.update(0, 2 * MS, &[[0.0, 0.25]]);
        assert_eq!(f.max_px(1), 0.25);
        // Invalid time constants mean the same.
        for tau in [f64::NAN, -1.0, f64::INFINITY] {
            let mut f = ImageErrorFilter::new(tau);
            f.update(0, MS, &[[1.0, 0.0]]);
            f.update(0, 2 * MS, &[[0.0, 0.25]]);
            assert_eq!(f.max_px(1), 0.25, "tau = {tau}");
        }
    }

    #[test]
    fn both_cameras_count_and_a_new_point_count_restarts() {
        let mut f = ImageErrorFilter::new(0.1);
        f.update(0, MS, &[[0.1, 0.0]; 4]);
        f.update(1, MS, &[[0.0, 0.7]; 4]);
        assert_eq!(f.max_px(1), 0.1);
        assert_eq!(f.max_px(2), 0.7);
        f.update(0, 2 * MS, &[[2.0, 0.0]; 3]);
        assert_eq!(f.max_px(1), 2.0);
        f.update(0, 3 * MS, &[[f64::NAN, 0.0]; 3]);
        assert!(f.max_px(1).is_nan());
    }

    /// The property the filter exists for, on seeded noise: 12 points at a true error of
    /// 0.2 px under 1 px of noise per coordinate at 1 kHz. Measured, the largest error stays
    /// above the 0.5 px threshold on every frame; filtered (tau = 0.1 s), after 0.5 s it stays
    /// below it, and within 0.2 px of the truth.
    #[test]
    fn noise_no_longer_hides_convergence() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let noise = Normal::new(0.0, 1.0).unwrap();
        let truth = 0.2;
        let (mut raw, mut filtered) = (ImageErrorFilter::new(0.0), ImageErrorFilter::new(0.1));
        let (mut raw_min, mut filtered_max) = (f64::INFINITY, 0.0f64);
        for k in 0..2000u64 {
            let mut errors = [[0.0; 2]; 12];
            for (i, e) in errors.iter_mut().enumerate() {
                let angle = i as f64;
                e[0] = truth * angle.cos() + noise.sample(&mut rng);
                e[1] = truth * angle.sin() + noise.sample(&mut rng);
            }
            let at = (k + 1) * MS;
            raw.update(0, at, &errors);
            filtered.update(0, at, &errors);
            raw_min = raw_min.min(raw.max_px(1));
            if k >= 500 {
                filtered_max = filtered_max.max(filtered.max_px(1));
            }
        }
        assert!(
            raw_min > 0.5,
            "the measured largest error fell to {raw_min} px"
        );
        // (0.46 px at most on this seed: 0.2 px plus the largest of 12 x 1500 filtered
        // noises of 0.07 px.)
        assert!(
            filtered_max < 0.5,
            "the filtered largest error reached {filtered_max} px"
        );
    }
}
