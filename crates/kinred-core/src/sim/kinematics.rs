//! The device's kinematics: a Phantom Omni-like 3-R arm whose optical encoders measure joint
//! angles, not Cartesian coordinates.
//!
//! The arm (all values nominal, approximate; see docs/simulator.md):
//!
//! - joint 1, θ1: base yaw about the vertical axis through the shoulder, 0 pointing along +y,
//!   positive towards +x;
//! - joint 2, θ2: shoulder pitch, the upper arm's elevation above the horizontal;
//! - joint 3, θ3: the forearm's pitch against the base, 0 pointing straight down, positive
//!   away from the base. As on the Omni, whose elbow is driven through a cable from a motor in
//!   the base, the encoder reads the forearm's angle against the base, not against the upper
//!   arm, so θ3 enters the kinematics on its own;
//! - links of L = 0.133 m each (upper arm and forearm).
//!
//! With ρ the horizontal distance of the endpoint from the yaw axis and h its height relative to
//! the shoulder, the forward kinematics are
//!
//!   ρ = L·cos θ2 + L·sin θ3,  h = L·sin θ2 − L·cos θ3,
//!   x = ρ·sin θ1,  y = −L + ρ·cos θ1,  z = L + h,
//!
//! the shoulder sitting at [`SHOULDER`] = (0, −L, L). So the workspace centre (0, 0, 0), on the
//! surface, is the pose θ = (0, 0, 0): upper arm horizontal, forearm vertical, a right angle at
//! the elbow, where the arm is best conditioned. The operator's whole workspace (x ±0.05 m,
//! y ±0.04 m, z from −0.02 to +0.006 m) keeps the elbow between about 72° and 126° and the
//! endpoint 0.093 m or more from the yaw axis, far from the stretched, folded and on-axis
//! singularities.
//!
//! One encoder count is [`COUNT`] = 2π / 15 240 rad, so one count of any joint moves the endpoint
//! by L·COUNT = 54.8 µm at the centre, the Omni's nominal "~0.055 mm". Elsewhere the step varies
//! with the pose and points along the joint's own direction of motion, mixing the Cartesian
//! axes, as on the real device.

use super::portable;

/// Upper-arm and forearm length, m: nominal, approximate (the Omni's commonly quoted 133 mm).
pub const LINK: f64 = 0.133;
/// Shoulder position (the yaw axis meets the shoulder's pitch axis there) in the simulator's
/// frame, m: 133 mm behind the workspace centre along −y and 133 mm above the surface.
pub const SHOULDER: [f64; 3] = [0.0, -LINK, LINK];
/// Encoder counts per joint revolution, the same on all three joints (chosen, see the docs).
pub const COUNTS_PER_REV: f64 = 15_240.0;
/// One encoder count, rad.
pub const COUNT: f64 = 2.0 * std::f64::consts::PI / COUNTS_PER_REV;

/// Joint angles (θ1, θ2, θ3) in rad of the endpoint at `p` (m), elbow up: the elbow above the
/// line from the shoulder to the endpoint, the Omni's only assembly. A point beyond reach gives
/// the stretched arm pointing at it. Angles are in (−π, π].
pub fn inverse(p: [f64; 3]) -> [f64; 3] {
    let (x, y, h) = (p[0] - SHOULDER[0], p[1] - SHOULDER[1], p[2] - SHOULDER[2]);
    let rho = (x * x + y * y).sqrt();
    let yaw = portable::atan2(x, y);
    // In the arm's vertical plane: the endpoint at distance d from the shoulder, in direction φ;
    // the upper arm is α above that line, by the law of cosines in the isosceles triangle.
    let d = (rho * rho + h * h).sqrt();
    let phi = portable::atan2(h, rho);
    let alpha = portable::acos((0.5 * d / LINK).clamp(-1.0, 1.0));
    let shoulder = wrap(phi + alpha);
    let (elbow_rho, elbow_h) = (LINK * portable::cos(shoulder), LINK * portable::sin(shoulder));
    // The forearm points from the elbow to the endpoint: L·(sin θ3, −cos θ3).
    let forearm = portable::atan2(rho - elbow_rho, elbow_h - h);
    [yaw, shoulder, forearm]
}

/// Endpoint position (m) of the joint angles `q` (rad, each in [−π, π]).
pub fn forward(q: [f64; 3]) -> [f64; 3] {
    let (s1, c1) = (portable::sin(q[0]), portable::cos(q[0]));
    let rho = LINK * portable::cos(q[1]) + LINK * portable::sin(q[2]);
    let h = LINK * portable::sin(q[1]) - LINK * portable::cos(q[2]);
    [SHOULDER[0] + rho * s1, SHOULDER[1] + rho * c1, SHOULDER[2] + h]
}

/// How far the endpoint moves (m) when joint 1, 2 or 3 alone steps by one count from `q`: the
/// device's Cartesian resolution at that pose, per joint.
pub fn count_step(q: [f64; 3]) -> [f64; 3] {
    let at = forward(q);
    [0, 1, 2].map(|j| {
        let mut r = q;
        r[j] += COUNT;
        let moved = forward(r);
        super::env::norm3(&[0, 1, 2].map(|a| moved[a] - at[a]))
    })
}

/// An angle brought into (−π, π] (exact for the small excursions [`inverse`] produces).
fn wrap(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    if a > PI {
        a - TAU
    } else if a <= -PI {
        a + TAU
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The operator's workspace with margin: x ±0.06 m, y ±0.048 m, z from −0.02 to +0.006 m.
    fn workspace() -> impl Iterator<Item = [f64; 3]> {
        (0..=12).flat_map(|i| {
            (0..=12).flat_map(move |j| {
                (0..=6)
                    .map(move |k| [-0.06 + 0.01 * i as f64, -0.048 + 0.008 * j as f64, -0.02 + 0.026 * k as f64 / 6.0])
            })
        })
    }

    #[test]
    fn the_centre_is_the_right_angled_home_pose() {
        let q = inverse([0.0, 0.0, 0.0]);
        for a in q {
            assert!(a.abs() < 1e-15, "{q:?}");
        }
        let p = forward([0.0; 3]);
        assert!(p.iter().all(|v| v.abs() < 1e-17), "{p:?}");
        // One count of each joint moves the endpoint L·COUNT there: ~0.055 mm.
        for step in count_step([0.0; 3]) {
            assert!((step - LINK * COUNT).abs() < 1e-9 && (step - 55e-6).abs() < 0.5e-6, "{step}");
        }
    }

    #[test]
    fn inverse_and_forward_kinematics_agree_over_the_workspace() {
        for p in workspace() {
            let q = inverse(p);
            let back = forward(q);
            for a in 0..3 {
                assert!((back[a] - p[a]).abs() < 1e-15, "{p:?} -> {q:?} -> {back:?}");
            }
            let again = inverse(back);
            for j in 0..3 {
                assert!((again[j] - q[j]).abs() < 1e-13, "{q:?} vs {again:?}");
            }
        }
        // And the other way round, from joint angles around the home pose.
        for (i, q) in [[0.3, -0.2, 0.4], [-0.45, 0.5, -0.3], [0.1, 0.05, 0.6]].into_iter().enumerate() {
            let back = inverse(forward(q));
            for j in 0..3 {
                assert!((back[j] - q[j]).abs() < 1e-13, "{i}: {q:?} vs {back:?}");
            }
        }
    }

    #[test]
    fn the_workspace_is_far_from_singularities_and_the_resolution_near_nominal() {
        let mut steps = Vec::new();
        for p in workspace() {
            let q = inverse(p);
            // Elbow angle between upper arm and forearm: π/2 − (θ2 − θ3); stretched at π, folded at 0.
            let elbow = std::f64::consts::FRAC_PI_2 - (q[1] - q[2]);
            assert!((1.0..2.4).contains(&elbow), "{p:?}: elbow {elbow} rad");
            let rho = ((p[0] - SHOULDER[0]).powi(2) + (p[1] - SHOULDER[1]).powi(2)).sqrt();
            assert!(rho > 0.08, "{p:?}: {rho} m from the yaw axis");
            // The elbow branch is the elbow-up one throughout.
            let elbow_h = LINK * q[1].sin();
            let line_h = (p[2] - SHOULDER[2]) * (LINK * q[1].cos()) / rho;
            assert!(elbow_h > line_h, "{p:?}: elbow below the line");
            steps.extend(count_step(q));
        }
        steps.sort_by(f64::total_cmp);
        let (lo, median, hi) = (steps[0], steps[steps.len() / 2], steps[steps.len() - 1]);
        assert!(lo > 35e-6 && hi < 80e-6, "one count moves the endpoint {lo}..{hi} m");
        assert!((median - 55e-6).abs() < 5e-6, "median step {median} m");
    }

    #[test]
    fn a_count_moves_the_endpoint_along_several_axes() {
        // Away from the centre a single joint's count has components on more than one
        // Cartesian axis: the positions are not on a per-axis grid.
        let q = inverse([0.04, 0.03, -0.005]);
        let at = forward(q);
        let mut r = q;
        r[0] += COUNT;
        let moved = forward(r);
        let d = [0, 1, 2].map(|a| (moved[a] - at[a]).abs());
        assert!(d[0] > 10e-6 && d[1] > 5e-6, "{d:?}");
    }
}
