//! The (N+1)-images framework (Mezouar Sec. 7): a piecewise collineation path through relay
//! images I_0 (initial) .. I_N (desired), eq. 37-39, and the retrieval of a relay sequence from
//! an image library by the shortest path in the match graph (Sec. 7.1, steps 3-4).

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use nalgebra::{Matrix3, Vector2, Vector3};
use viservo_geometry::{decompose, homography, CameraIntrinsics, Pose};

use super::collineation::{double_eigenvalue, unit_determinant, Segment, Waypoint};
use super::mezouar::{CollineationPlan, PointModel};
use super::spec::{Criterion, GinfSource, PathForm, PlanContext};
use crate::error::ControlError;

/// Identifier of an image, or of a feature, in a library.
pub type Id = u64;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Queued {
    cost: f64,
    node: usize,
}

impl Eq for Queued {}

impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        // Min-heap on the cost.
        other
            .cost
            .total_cmp(&self.cost)
            .then(self.node.cmp(&other.node))
    }
}

impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

/// The relay sequence from `start` to `goal` (both included) in a library of images, each
/// given by its id and the ids of the features it contains (Sec. 7.1): two images are joined
/// when they share at least `min_shared` features, with the weight 1 / (number shared)
/// ("inversely proportional to the number of matched features"); the sequence is the
/// shortest path by Dijkstra. Pure function: no I/O, the library stays in memory.
///
/// Errors: an unknown or repeated image id (`InvalidParameter`), `min_shared == 0`, or no
/// path (`Planner`).
pub fn relay_sequence<F: AsRef<[Id]>>(
    library: &[(Id, F)],
    start: Id,
    goal: Id,
    min_shared: usize,
) -> Result<Vec<Id>, ControlError> {
    shortest_sequence(library, start, goal, min_shared, true)
}

/// As [`relay_sequence`], but the sequence passes through at least one relay: the direct edge
/// start-goal is left out of the graph. This is what a relay plan asked for by a goal needs
/// (with no relay it would be the two-image plan); every other edge and weight is unchanged.
pub fn relay_sequence_via_relays<F: AsRef<[Id]>>(
    library: &[(Id, F)],
    start: Id,
    goal: Id,
    min_shared: usize,
) -> Result<Vec<Id>, ControlError> {
    shortest_sequence(library, start, goal, min_shared, false)
}

/// Dijkstra on the match graph of Sec. 7.1, step 4; `direct` keeps the start-goal edge.
fn shortest_sequence<F: AsRef<[Id]>>(
    library: &[(Id, F)],
    start: Id,
    goal: Id,
    min_shared: usize,
    direct: bool,
) -> Result<Vec<Id>, ControlError> {
    if min_shared == 0 {
        return Err(ControlError::InvalidParameter {
            name: "min_shared",
            reason: "at least one shared feature is needed to match two images",
        });
    }
    let mut index = HashMap::with_capacity(library.len());
    for (i, (id, _)) in library.iter().enumerate() {
        if index.insert(*id, i).is_some() {
            return Err(ControlError::InvalidParameter {
                name: "library",
                reason: "an image id appears twice",
            });
        }
    }
    let unknown = || ControlError::InvalidParameter {
        name: "library",
        reason: "the start or goal image is not in the library",
    };
    let (s, g) = (
        *index.get(&start).ok_or_else(unknown)?,
        *index.get(&goal).ok_or_else(unknown)?,
    );
    let sorted: Vec<Vec<Id>> = library
        .iter()
        .map(|(_, f)| {
            let mut v = f.as_ref().to_vec();
            v.sort_unstable();
            v.dedup();
            v
        })
        .collect();
    let n = library.len();
    let mut dist = vec![f64::INFINITY; n];
    let mut prev = vec![usize::MAX; n];
    let mut heap = BinaryHeap::new();
    dist[s] = 0.0;
    heap.push(Queued { cost: 0.0, node: s });
    while let Some(Queued { cost, node }) = heap.pop() {
        if cost > dist[node] {
            continue;
        }
        if node == g {
            break;
        }
        for next in 0..n {
            if next == node || (!direct && ((node, next) == (s, g) || (node, next) == (g, s))) {
                continue;
            }
            let shared = count_shared(&sorted[node], &sorted[next]);
            if shared < min_shared {
                continue;
            }
            let c = cost + 1.0 / shared as f64;
            if c < dist[next] {
                dist[next] = c;
                prev[next] = node;
                heap.push(Queued {
                    cost: c,
                    node: next,
                });
            }
        }
    }
    if !dist[g].is_finite() {
        return Err(ControlError::Planner {
            reason: "no relay sequence joins the two images",
        });
    }
    let mut path = vec![library[g].0];
    let mut cur = g;
    while cur != s {
        cur = prev[cur];
        path.push(library[cur].0);
    }
    path.reverse();
    Ok(path)
}

/// Size of the intersection of two sorted, deduplicated lists.
fn count_shared(a: &[Id], b: &[Id]) -> usize {
    let (mut i, mut j, mut c) = (0, 0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            Ordering::Less => i += 1,
            Ordering::Greater => j += 1,
            Ordering::Equal => {
                c += 1;
                i += 1;
                j += 1;
            }
        }
    }
    c
}

/// Euclidean homography H_{a,b} (normalised with K-hat) from image b to image a.
fn pair_homography(
    cam: &CameraIntrinsics,
    a_px: &[Vector2<f64>],
    b_px: &[Vector2<f64>],
    refs: Option<[usize; 3]>,
) -> Result<Matrix3<f64>, ControlError> {
    let ma: Vec<Vector2<f64>> = a_px.iter().map(|p| cam.pixel_to_normalized(p)).collect();
    let mb: Vec<Vector2<f64>> = b_px.iter().map(|p| cam.pixel_to_normalized(p)).collect();
    let opts = homography::HomographyOptions {
        reference_points: refs,
        planar_tolerance: 1e-6,
        ..Default::default()
    };
    let est = homography::estimate(&mb, &ma, &opts)?;
    Ok(homography::normalize_euclidean(&est.h)?)
}

/// The piecewise plan through the images taken at `relay_poses` (object poses in the relay
/// camera frames, rendered through the true camera like the desired image), eq. 37-39:
/// 1. H_{i,i+1} between consecutive images (K-hat), chained H_{i,N} = H_{i,i+1} .. H_{N-1,N}
///    (eq. 37; each factor at the Euclidean scale, so the product is too);
/// 2. G_inf,i from the decomposition of H_{i,N} (`Estimated`) or the true camera (`True`);
///    Phi_i = G_i - G_inf,i; one w = n*^T K^-1 for all (n* is the desired frame's normal) and
///    gamma_i = Phi_i w^T / |w|^2;
/// 3. segment i -> i+1 as in eq. 38 (`Literal`) or with the optical centre on the straight line
///    between the relay positions (`Straight`); segment durations proportional to the length
///    of each piece (rotation angle plus translation in units of d-hat*).
pub fn build(
    ctx: &PlanContext,
    relay_poses: &[Pose],
    criterion: Criterion,
    form: PathForm,
    ginf: GinfSource,
    duration: f64,
) -> Result<CollineationPlan, ControlError> {
    let mut relay_images = Vec::with_capacity(relay_poses.len());
    for pose in relay_poses {
        let mut px = Vec::with_capacity(ctx.target_points.len());
        for p in &ctx.target_points {
            px.push(ctx.camera.project(&pose.transform_point(p)).ok_or(
                ControlError::InvalidParameter {
                    name: "planner.relays",
                    reason: "a target point is behind a relay camera",
                },
            )?);
        }
        relay_images.push(px);
    }
    plan_through_images(
        ctx,
        &relay_images,
        Some(relay_poses),
        criterion,
        form,
        ginf,
        duration,
    )
}

/// The same piecewise plan from relay IMAGES alone (pixels of each relay, in the order of the
/// desired image's points), as a daemon has them: only `GinfSource::Estimated` is possible
/// (G_inf,i from the decomposition of H_{i,N}, Sec. 7), since the poses are unknown.
pub fn build_from_images(
    ctx: &PlanContext,
    relay_images: &[Vec<Vector2<f64>>],
    criterion: Criterion,
    form: PathForm,
    duration: f64,
) -> Result<CollineationPlan, ControlError> {
    plan_through_images(
        ctx,
        relay_images,
        None,
        criterion,
        form,
        GinfSource::Estimated,
        duration,
    )
}

/// Eq. 37-39 through `relay_images`; `relay_poses` (same length) only for `GinfSource::True`.
fn plan_through_images(
    ctx: &PlanContext,
    relay_images: &[Vec<Vector2<f64>>],
    relay_poses: Option<&[Pose]>,
    criterion: Criterion,
    form: PathForm,
    ginf: GinfSource,
    duration: f64,
) -> Result<CollineationPlan, ControlError> {
    let cam = &ctx.camera_estimate;
    let (kh, khinv) = (cam.matrix(), cam.inverse_matrix());
    let n_points = ctx.desired_pixels.len();
    if relay_images.iter().any(|r| r.len() != n_points) {
        return Err(ControlError::InvalidParameter {
            name: "planner.relays",
            reason: "a relay image does not have as many points as the desired image",
        });
    }
    if relay_images
        .iter()
        .flatten()
        .any(|p| !(p.x.is_finite() && p.y.is_finite()))
    {
        return Err(ControlError::InvalidParameter {
            name: "planner.relays",
            reason: "a relay image point is not finite",
        });
    }
    // Images 0..=N: initial, relays, desired (poses only when known).
    let mut images: Vec<Vec<Vector2<f64>>> = vec![ctx.initial_pixels.clone()];
    images.extend(relay_images.iter().cloned());
    images.push(ctx.desired_pixels.clone());
    let poses: Option<Vec<Pose>> = relay_poses.map(|r| {
        let mut p = vec![ctx.initial_pose];
        p.extend_from_slice(r);
        p
    });
    let last = images.len() - 1;
    // Eq. 37, from the desired image backwards.
    let mut h_to_goal = vec![Matrix3::identity(); last + 1];
    for i in (0..last).rev() {
        let h = pair_homography(cam, &images[i], &images[i + 1], ctx.reference_points)?;
        h_to_goal[i] = h * h_to_goal[i + 1];
    }
    let md: Vec<Vector2<f64>> = ctx
        .desired_pixels
        .iter()
        .map(|p| cam.pixel_to_normalized(p))
        .collect();
    let mut waypoints = Vec::with_capacity(last + 1);
    for i in 0..last {
        let mut g = kh * h_to_goal[i] * khinv;
        let gi = match ginf {
            GinfSource::True => {
                let k = &ctx.camera;
                let pose_i = poses.as_ref().and_then(|p| p.get(i)).ok_or(
                    ControlError::InvalidParameter {
                        name: "planner.ginf",
                        reason: "\"true\" needs the relay poses; relay images alone allow \"estimated\" only",
                    },
                )?;
                let r = pose_i.rotation * ctx.desired_pose.rotation.transpose();
                let gi = k.matrix() * r * k.inverse_matrix();
                let inv = gi.try_inverse().ok_or(ControlError::Planner {
                    reason: "singular G_inf",
                })?;
                g /= double_eigenvalue(&(inv * g))?;
                gi
            }
            GinfSource::SelfCalibrated => {
                return Err(ControlError::InvalidParameter {
                    name: "planner.ginf",
                    reason: "\"selfcalibrated\" is implemented for the mezouar planner only",
                })
            }
            GinfSource::Estimated => {
                let mi: Vec<Vector2<f64>> = images[i]
                    .iter()
                    .map(|p| cam.pixel_to_normalized(p))
                    .collect();
                let dec = decompose::decompose(&h_to_goal[i], &md, &mi, None)?;
                if dec.pure_rotation {
                    g = unit_determinant(&g)?;
                    g
                } else {
                    // Two candidates in front (a planar target, pitfall 4): the same rule as
                    // the single-segment plan, so every waypoint picks the same plane.
                    let pose = super::mezouar::choose_candidate(&dec, None)?;
                    kh * pose.rotation * khinv
                }
            }
        };
        waypoints.push((g, gi));
    }
    // One w for every waypoint: the right singular vector of the largest Phi_i, |n-hat| = 1.
    let (mut best, mut w) = (0.0, Vector3::zeros());
    for (g, gi) in &waypoints {
        let phi = g - gi;
        let svd = phi.svd(false, true);
        let j = svd.singular_values.imax();
        if svd.singular_values[j] > best {
            if let Some(vt) = svd.v_t {
                best = svd.singular_values[j];
                let v = vt.row(j).transpose();
                w = v / (kh.transpose() * v).norm();
            }
        }
    }
    let xd: Vec<Vector3<f64>> = ctx
        .desired_pixels
        .iter()
        .map(|p| Vector3::new(p.x, p.y, 1.0))
        .collect();
    let n = xd.len();
    let mut wps: Vec<Waypoint> = waypoints
        .iter()
        .map(|(g, gi)| {
            let phi = g - gi;
            let epipole = if best > 0.0 {
                phi * w / w.norm_squared()
            } else {
                Vector3::zeros()
            };
            Waypoint {
                ginf: *gi,
                phi,
                epipole,
            }
        })
        .collect();
    // tau_k (eq. 27) from the waypoint with the largest parallax, rho_k* = 1 / (tau_k + w x_k*).
    let (mut tau, mut rho) = (vec![0.0; n], vec![1.0; n]);
    if best > 1e-12 {
        let j = (0..last)
            .max_by(|&a, &b| wps[a].epipole.norm().total_cmp(&wps[b].epipole.norm()))
            .unwrap_or(0);
        let gj = wps[j].ginf + wps[j].phi;
        for k in 0..n {
            let xc = Vector3::new(images[j][k].x, images[j][k].y, 1.0);
            let a = wps[j].epipole.cross(&xc);
            let b = (gj * xd[k]).cross(&xc);
            tau[k] = if a.norm_squared() > 1e-300 {
                -a.dot(&b) / a.norm_squared()
            } else {
                0.0
            };
        }
        let mut inv: Vec<f64> = (0..n).map(|k| tau[k] + w.dot(&xd[k])).collect();
        if inv.iter().filter(|v| **v < 0.0).count() * 2 > n {
            // (gamma_i, w) -> (-gamma_i, -w) leaves every Phi_i unchanged.
            wps.iter_mut().for_each(|p| p.epipole = -p.epipole);
            tau.iter_mut().for_each(|t| *t = -*t);
            inv.iter_mut().for_each(|v| *v = -*v);
        }
        for k in 0..n {
            if !(inv[k].is_finite() && inv[k] > 0.0) {
                return Err(ControlError::BehindCamera { index: k });
            }
            rho[k] = 1.0 / inv[k];
        }
    }
    wps.push(Waypoint::goal());
    // Segments and their durations.
    let d = ctx.depth_estimate;
    let mut segments = Vec::with_capacity(last);
    let mut lengths = Vec::with_capacity(last);
    for i in 0..last {
        let seg = Segment::new(wps[i], wps[i + 1], form)?;
        let centre = |p: &Waypoint| {
            p.ginf
                .try_inverse()
                .map(|m| khinv * (m * p.epipole) * d)
                .unwrap_or_default()
        };
        let len =
            (seg.angle().powi(2) + (centre(&wps[i]) - centre(&wps[i + 1])).norm_squared()).sqrt();
        lengths.push(len);
        segments.push(seg);
    }
    let total: f64 = lengths.iter().sum();
    let mut times = vec![0.0];
    for (i, l) in lengths.iter().enumerate() {
        let frac = if total > 0.0 {
            l / total
        } else {
            1.0 / last as f64
        };
        let t = if i + 1 == last {
            duration
        } else {
            times[i] + duration * frac
        };
        times.push(t);
    }
    CollineationPlan::new(
        segments,
        times,
        criterion,
        PointModel {
            desired: xd,
            tau,
            rho_desired: rho,
        },
        *cam,
        ctx.depth_estimate,
    )
}

#[cfg(test)]
mod sequence_tests {
    use super::*;

    /// Start 0 and goal 1 see the whole target (ids 0..12); relay 2 sees all of it, relay 3
    /// only 8 points of it, relay 4 an unrelated target.
    fn library() -> Vec<(Id, Vec<Id>)> {
        vec![
            (0, (0..12).collect()),
            (1, (0..12).collect()),
            (2, (0..12).collect()),
            (3, (4..12).collect()),
            (4, (100..112).collect()),
        ]
    }

    #[test]
    fn a_relay_sequence_never_takes_the_direct_edge() {
        let lib = library();
        // With the direct edge the shortest path is the edge itself (1/12 < 2/12).
        assert_eq!(relay_sequence(&lib, 0, 1, 4).unwrap(), vec![0, 1]);
        // Without it: through the relay sharing the most features (2/12 < 2/8).
        assert_eq!(
            relay_sequence_via_relays(&lib, 0, 1, 4).unwrap(),
            vec![0, 2, 1]
        );
        // With relay 2 gone, relay 3 (8 shared) is the only way, unless 9 are required.
        let without: Vec<_> = lib.iter().filter(|(id, _)| *id != 2).cloned().collect();
        assert_eq!(
            relay_sequence_via_relays(&without, 0, 1, 4).unwrap(),
            vec![0, 3, 1]
        );
        assert!(matches!(
            relay_sequence_via_relays(&without, 0, 1, 9),
            Err(ControlError::Planner { .. })
        ));
        // The unrelated image never joins.
        let only_unrelated = vec![lib[0].clone(), lib[1].clone(), lib[4].clone()];
        assert!(relay_sequence_via_relays(&only_unrelated, 0, 1, 1).is_err());
    }
}
