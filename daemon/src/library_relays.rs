//! Relays from the goal library (Mezouar-Chaumette Sec. 7.1, steps 3-4), on the goal thread:
//! the match graph over the images stored in the library (the `goal` image of every stored
//! goal of the goal's camera), the current image and the goal image; two images are joined
//! when they share at least `min_shared` feature ids, with the weight 1 / (number shared), and
//! the relay sequence is the shortest path by Dijkstra
//! (`viservo_control::planner::relay::relay_sequence_via_relays`). The direct current-goal
//! edge is left out: a relay plan goes through at least one relay (with none it would be the
//! two-image Mezouar plan).
//!
//! The relay plan (eq. 37-39) tracks one set of points from the current image through every
//! relay to the goal, so the resolved goal keeps the goal points visible in every image of the
//! sequence (the task then needs enough of them for its law). Tracking a different feature
//! set on each segment, which relays sharing nothing with the goal would need, is not done.

use viservo_control::planner::relay::{relay_sequence_via_relays, Id};
use viservo_control::ControlError;
use viservo_protocol::goal::planner_flags;
use viservo_protocol::{FeatureFrame, FeaturePoint, GoalSpec, ImagePoints, RejectCode};

use crate::task::Rejection;

/// A goal whose relays were retrieved from the library.
#[derive(Debug, Clone)]
pub struct ResolvedRelays {
    /// The goal with `relays` filled, the `RELAYS_FROM_LIBRARY` flag cleared and its points
    /// restricted to those visible in every image of the sequence.
    pub spec: GoalSpec,
    /// Library names of the relays, in visiting order.
    pub names: Vec<String>,
    /// Goal points dropped because a relay does not see them.
    pub dropped_points: usize,
}

/// The valid feature ids of an image.
fn ids(points: &[FeaturePoint]) -> Vec<Id> {
    points
        .iter()
        .filter(|p| p.is_valid())
        .map(|p| Id::from(p.id))
        .collect()
}

/// Retrieves the relay sequence of `spec` from `library` (name, stored goal) given the
/// current image `view`. `NoRelayPath` when no sequence exists or it is longer than a goal
/// holds; `TaskFailed` without a current image.
pub fn resolve(
    spec: &GoalSpec,
    view: Option<&FeatureFrame>,
    library: &[(String, GoalSpec)],
    min_shared: usize,
) -> Result<ResolvedRelays, Rejection> {
    if spec.n_relays != 0 {
        return Err(Rejection::new(
            RejectCode::InvalidValue,
            "relays from the library and relays in the goal: give one or the other",
        ));
    }
    let view = view.ok_or_else(|| {
        Rejection::new(
            RejectCode::TaskFailed,
            "no recent frame of the goal's camera: the relay graph starts from the current image",
        )
    })?;
    // Nodes: 0 the current image, 1 the goal image, 2 + i library goal i.
    let mut graph: Vec<(Id, Vec<Id>)> = vec![(0, ids(view.points())), (1, ids(spec.goal.points()))];
    graph.extend(
        library
            .iter()
            .enumerate()
            .map(|(i, (_, g))| (2 + i as Id, ids(g.goal.points()))),
    );
    let sequence = relay_sequence_via_relays(&graph, 0, 1, min_shared).map_err(|e| match e {
        ControlError::Planner { .. } => Rejection::new(
            RejectCode::NoRelayPath,
            format!(
                "no relay sequence in the library ({} images of camera {}) joins the current \
                 image to the goal sharing >= {min_shared} features per step",
                library.len(),
                spec.camera_id
            ),
        ),
        other => Rejection::new(RejectCode::TaskFailed, format!("relay retrieval: {other}")),
    })?;
    let relays: Vec<&(String, GoalSpec)> = sequence[1..sequence.len() - 1]
        .iter()
        .map(|&node| &library[(node - 2) as usize])
        .collect();
    if relays.len() > viservo_protocol::MAX_RELAY_IMAGES {
        return Err(Rejection::new(
            RejectCode::NoRelayPath,
            format!(
                "the shortest relay sequence has {} relays, a goal holds at most {}",
                relays.len(),
                viservo_protocol::MAX_RELAY_IMAGES
            ),
        ));
    }
    // The points tracked through the whole sequence.
    let seen_everywhere = |id: u32| {
        let in_image = |pts: &[FeaturePoint]| pts.iter().any(|p| p.id == id && p.is_valid());
        in_image(view.points()) && relays.iter().all(|(_, g)| in_image(g.goal.points()))
    };
    let kept: Vec<FeaturePoint> = spec
        .goal
        .points()
        .iter()
        .copied()
        .filter(|p| seen_everywhere(p.id))
        .collect();
    let mut out = *spec;
    let dropped_points = spec.goal.points().len() - kept.len();
    out.goal = ImagePoints::from_points(&kept)
        .map_err(|e| Rejection::new(RejectCode::PointCount, e.to_string()))?;
    for (slot, (_, g)) in out.relays.iter_mut().zip(&relays) {
        *slot = g.goal;
    }
    out.n_relays = relays.len() as u32;
    out.options.planner_flags &= !planner_flags::RELAYS_FROM_LIBRARY;
    Ok(ResolvedRelays {
        spec: out,
        names: relays.iter().map(|(n, _)| n.clone()).collect(),
        dropped_points,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(ids: impl IntoIterator<Item = u32>) -> ImagePoints {
        let pts: Vec<FeaturePoint> = ids
            .into_iter()
            .map(|i| FeaturePoint::new(i, 10.0 + i as f64, 20.0 + 2.0 * i as f64))
            .collect();
        ImagePoints::from_points(&pts).unwrap()
    }

    fn frame(ids: impl IntoIterator<Item = u32>) -> FeatureFrame {
        let mut f = FeatureFrame::new(0, 1, 1);
        for p in image(ids).points() {
            f.push(*p).unwrap();
        }
        f
    }

    fn goal(ids: impl IntoIterator<Item = u32>) -> GoalSpec {
        let mut g = GoalSpec::EMPTY;
        g.goal = image(ids);
        g.options.planner = viservo_protocol::PlannerKind::Relay as u32;
        g.options.planner_flags = planner_flags::RELAYS_FROM_LIBRARY;
        g
    }

    fn entry(name: &str, ids: impl IntoIterator<Item = u32>) -> (String, GoalSpec) {
        (name.to_owned(), goal(ids))
    }

    #[test]
    fn the_relay_sharing_most_features_is_chosen_and_named() {
        let library = vec![
            entry("a-partial", 4..12),
            entry("b-full", 0..12),
            entry("c-unrelated", 100..112),
        ];
        let r = resolve(&goal(0..12), Some(&frame(0..12)), &library, 4).unwrap();
        assert_eq!(r.names, vec!["b-full"]);
        assert_eq!(r.spec.n_relays, 1);
        assert_eq!(r.spec.relays[0], library[1].1.goal);
        assert_eq!(
            r.spec.options.planner_flags & planner_flags::RELAYS_FROM_LIBRARY,
            0
        );
        assert_eq!(r.dropped_points, 0);
        assert_eq!(r.spec.goal, goal(0..12).goal);
    }

    #[test]
    fn goal_points_a_relay_misses_are_dropped() {
        let library = vec![entry("partial", 4..12)];
        let r = resolve(&goal(0..12), Some(&frame(0..12)), &library, 4).unwrap();
        assert_eq!(r.names, vec!["partial"]);
        assert_eq!(r.dropped_points, 4);
        let kept: Vec<u32> = r.spec.goal.points().iter().map(|p| p.id).collect();
        assert_eq!(kept, (4..12).collect::<Vec<_>>());
    }

    #[test]
    fn no_path_no_view_and_two_relay_sources_are_typed_refusals() {
        let library = vec![entry("unrelated", 100..112), entry("thin", 0..3)];
        let code = |r: Result<ResolvedRelays, Rejection>| r.unwrap_err().code;
        assert_eq!(
            code(resolve(&goal(0..12), Some(&frame(0..12)), &library, 4)),
            RejectCode::NoRelayPath
        );
        assert_eq!(
            code(resolve(&goal(0..12), Some(&frame(0..12)), &[], 4)),
            RejectCode::NoRelayPath
        );
        assert_eq!(
            code(resolve(&goal(0..12), None, &library, 4)),
            RejectCode::TaskFailed
        );
        let mut both = goal(0..12);
        both.n_relays = 1;
        assert_eq!(
            code(resolve(&both, Some(&frame(0..12)), &library, 4)),
            RejectCode::InvalidValue
        );
    }
}
