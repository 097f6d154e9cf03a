//! Conversions between the simulation's types and the protocol's wire types.

use nalgebra::Vector3;
use viservo_geometry::Pose;
use viservo_protocol::{FeatureFrame, FeaturePoint, PoseWire};

use crate::render::Image;

/// cMo on the wire as (t, theta-u).
pub fn pose_to_wire(p: &Pose) -> PoseWire {
    let tu = p.theta_u();
    PoseWire {
        translation: p.translation.into(),
        theta_u: [tu.x, tu.y, tu.z],
    }
}

/// The pose a wire value names; `None` when a component is not finite.
pub fn pose_from_wire(p: &PoseWire) -> Option<Pose> {
    if !p.is_finite() {
        return None;
    }
    Some(Pose::from_translation_theta_u(
        &Vector3::from(p.translation),
        &Vector3::from(p.theta_u),
    ))
}

/// Fills a frame of `camera_id` from an image (invalid points keep their id, flagged invalid,
/// with zero pixels so a receiver can never use stale coordinates).
pub fn image_to_frame(
    image: &Image,
    camera_id: u32,
    sequence: u64,
    capture_ns: u64,
) -> FeatureFrame {
    let mut frame = FeatureFrame::new(camera_id, sequence, capture_ns);
    // An Image never holds more than MAX_TARGET_POINTS = MAX_FRAME_POINTS points.
    for (slot, p) in frame.points.iter_mut().zip(image.points()) {
        *slot = if p.valid {
            FeaturePoint::new(p.id, p.u, p.v)
        } else {
            FeaturePoint {
                id: p.id,
                valid: 0,
                u: 0.0,
                v: 0.0,
            }
        };
    }
    frame.n_points = image.len.min(frame.points.len()) as u32;
    frame
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::MAX_TARGET_POINTS;
    use crate::render::ImagePoint;

    #[test]
    fn capacities_agree_with_the_protocol() {
        assert_eq!(MAX_TARGET_POINTS, viservo_protocol::MAX_FRAME_POINTS);
    }

    #[test]
    fn pose_round_trips_through_the_wire() {
        let p = Pose::from_translation_theta_u(
            &Vector3::new(0.1, -0.2, 0.7),
            &Vector3::new(0.3, -0.5, 1.2),
        );
        let back = pose_from_wire(&pose_to_wire(&p)).unwrap();
        assert!((back.rotation - p.rotation).norm() < 1e-12);
        assert!((back.translation - p.translation).norm() < 1e-15);
        let bad = PoseWire {
            translation: [f64::NAN, 0.0, 0.0],
            theta_u: [0.0; 3],
        };
        assert!(pose_from_wire(&bad).is_none());
    }

    #[test]
    fn frame_keeps_ids_and_validity() {
        let mut img = Image {
            points: [ImagePoint::default(); MAX_TARGET_POINTS],
            len: 2,
        };
        img.points[0] = ImagePoint {
            id: 4,
            u: 10.0,
            v: 20.0,
            valid: true,
        };
        img.points[1] = ImagePoint {
            id: 9,
            u: -3.0,
            v: 5.0,
            valid: false,
        };
        let f = image_to_frame(&img, 1, 7, 123);
        assert_eq!(
            (f.camera_id, f.sequence, f.capture_ns, f.n_points),
            (1, 7, 123, 2)
        );
        assert_eq!(f.points()[0], FeaturePoint::new(4, 10.0, 20.0));
        assert_eq!(
            (f.points()[1].id, f.points()[1].valid, f.points()[1].u),
            (9, 0, 0.0)
        );
    }
}
