//! The operator model: tapping and dragging (thesis §3.2) as overlapping minimum-jerk
//! submovements between via points, plus 8–12 Hz physiological tremor.
//!
//! A hand moving between via points follows the minimum-jerk profile
//! x(t) = x₀ + Δ·s(τ), s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = (t − t₀)/T (Flash & Hogan 1985). Reaching
//! movements are well described as a *sum* of such submovements that may overlap in time, so
//! the planner emits (start, duration, Δ) triples and the trajectory is their superposition:
//! a stroke that starts before the previous one ends rounds the corner instead of stopping.
//!
//! The hand is a position source: the probe goes where the operator puts it. The operator
//! presses to a *force* they choose (drawn per press) and so, feeling the material, to the
//! depth F/k; that is why foam is penetrated deeper than marble for the same force.

use super::portable;
use super::rng::Rng;
use crate::names::named_enum;

named_enum! {
    /// The two motions of the thesis's recordings.
    pub enum Motion("motion") {
        /// Presses perpendicular to the surface with minimal lateral displacement ("penetration").
        Tap = "tap",
        /// Lateral strokes across the surface while pressing into it.
        Drag = "drag",
    }
}

/// Half-extents of the region the operator works in, m: well inside a Phantom Omni's
/// 160 × 120 mm workspace.
const WORKSPACE_X: f64 = 0.05;
const WORKSPACE_Y: f64 = 0.04;
/// Height above the surface between presses, m.
const HOVER: (f64, f64) = (0.002, 0.005);
/// Force the operator aims for when tapping / dragging, N. Below the 3.3 N peak so that
/// saturation is the exception; dragging presses less because friction adds to |F|.
const TAP_FORCE: (f64, f64) = (0.8, 2.8);
const DRAG_FORCE: (f64, f64) = (0.8, 2.4);
/// Deepest the operator sinks the probe while dragging, m: on a soft material they press more
/// lightly rather than plough through it. Only foam is affected (its forces scale by
/// 200 N/m · 6 mm / 2.4 N = 0.5), which matches the thesis's "friction is normally under 1 N"
/// when dragging on foam (§3.6).
const DRAG_MAX_DEPTH: f64 = 0.006;

/// Tremor: centre frequency range and bandwidth, Hz, and per-axis RMS amplitude range, m.
const TREMOR_FREQ: (f64, f64) = (8.5, 11.5);
const TREMOR_BANDWIDTH: f64 = 2.5;
const TREMOR_RMS: (f64, f64) = (0.035e-3, 0.07e-3);

/// Minimum-jerk position profile s(τ) on [0, 1] (0 before, 1 after).
pub(crate) fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// The τ at which s(τ) = `fraction` ∈ [0, 1], by bisection (s is monotone).
fn min_jerk_time_at(fraction: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if min_jerk(mid) < fraction {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// One submovement: displacement `delta` (m) over [start, start + duration] (s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Submovement {
    start: f64,
    duration: f64,
    delta: [f64; 3],
}

/// The operator's intended probe trajectory: a start point and a list of submovements.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Plan {
    origin: [f64; 3],
    moves: Vec<Submovement>,
}

impl Plan {
    /// The operator's plan for `seconds` of `motion` on a surface of `stiffness` N/m.
    pub(crate) fn new(motion: Motion, stiffness: f64, seconds: f64, rng: &mut Rng) -> Plan {
        match motion {
            Motion::Tap => plan_tap(stiffness, seconds, rng),
            Motion::Drag => plan_drag(stiffness, seconds, rng),
        }
    }

    /// Positions at t_i = i / rate_hz, i < n, row-major n × 3 (m).
    pub(crate) fn render(&self, rate_hz: f64, n: usize) -> Vec<f64> {
        let mut out = vec![0.0; 3 * n];
        // Completed submovements contribute their whole Δ from their end sample on; that part
        // is accumulated through `steps` (a difference array) so the cost is O(n + Σ lengths).
        let mut steps = vec![0.0; 3 * (n + 1)];
        let sample_at = |t: f64| ((t * rate_hz).ceil().max(0.0) as usize).min(n);
        for m in &self.moves {
            let (i0, i1) = (sample_at(m.start), sample_at(m.start + m.duration));
            for i in i0..i1 {
                let s = min_jerk((i as f64 / rate_hz - m.start) / m.duration);
                for a in 0..3 {
                    out[3 * i + a] += m.delta[a] * s;
                }
            }
            for a in 0..3 {
                steps[3 * i1 + a] += m.delta[a];
            }
        }
        let mut acc = self.origin;
        for i in 0..n {
            for a in 0..3 {
                acc[a] += steps[3 * i + a];
                out[3 * i + a] += acc[a];
            }
        }
        out
    }
}

/// Builds a [`Plan`], tracking where the hand will be once every submovement so far is done.
struct Planner {
    origin: [f64; 3],
    end: [f64; 3],
    moves: Vec<Submovement>,
}

impl Planner {
    fn new(origin: [f64; 3]) -> Self {
        Planner { origin, end: origin, moves: Vec::new() }
    }

    /// A lateral submovement to (x, y), leaving z alone.
    fn lateral(&mut self, start: f64, duration: f64, x: f64, y: f64) {
        let delta = [x - self.end[0], y - self.end[1], 0.0];
        self.end[0] = x;
        self.end[1] = y;
        self.moves.push(Submovement { start, duration, delta });
    }

    /// A vertical submovement to height z; returns when it crosses the surface z = 0, if it
    /// does (exact as long as no other vertical submovement overlaps it, which the planners
    /// below guarantee).
    fn vertical(&mut self, start: f64, duration: f64, z: f64) -> Option<f64> {
        let from = self.end[2];
        self.end[2] = z;
        self.moves.push(Submovement { start, duration, delta: [0.0, 0.0, z - from] });
        ((from > 0.0) != (z > 0.0)).then(|| start + duration * min_jerk_time_at(from / (from - z)))
    }

    fn finish(self) -> Plan {
        Plan { origin: self.origin, moves: self.moves }
    }
}

fn draw(rng: &mut Rng, range: (f64, f64)) -> f64 {
    rng.range(range.0, range.1)
}

/// A uniformly random direction in the plane, by rejection from the unit disc (no sine or
/// cosine needed).
fn unit_vector(rng: &mut Rng) -> (f64, f64) {
    loop {
        let (u, v) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        let s = u * u + v * v;
        if s > 1e-4 && s <= 1.0 {
            let norm = s.sqrt();
            return (u / norm, v / norm);
        }
    }
}

/// Reflects `v` back into [−half, half] (a step that would leave the workspace bounces).
fn reflect(v: f64, half: f64) -> f64 {
    if v > half {
        (2.0 * half - v).max(-half)
    } else if v < -half {
        (-2.0 * half - v).min(half)
    } else {
        v
    }
}

/// Tapping: press slowly and perpendicularly to a chosen force, hold (sometimes changing the
/// pressure once), release to a hover height, step a few millimetres sideways in the air, repeat.
/// The sideways step starts only once the probe has left the surface and is over before the next
/// press reaches it, so the lateral displacement during a press is the tremor alone (§3.2:
/// "ensuring minimal lateral displacements").
fn plan_tap(stiffness: f64, seconds: f64, rng: &mut Rng) -> Plan {
    let origin = [rng.range(-0.6, 0.6) * WORKSPACE_X, rng.range(-0.6, 0.6) * WORKSPACE_Y, draw(rng, HOVER)];
    let mut p = Planner::new(origin);
    let mut t = rng.range(0.05, 0.3);
    while t < seconds {
        let depth = draw(rng, TAP_FORCE) / stiffness;
        let press = rng.range(0.18, 0.35);
        p.vertical(t, press, -depth);
        t += press;

        let hold = rng.range(0.3, 0.9);
        if rng.chance(0.6) {
            let (at, dur) = (rng.range(0.1, 0.4) * hold, rng.range(0.3, 0.5) * hold);
            p.vertical(t + at, dur, -depth * rng.range(0.7, 1.3));
        }
        t += hold;

        let release = rng.range(0.15, 0.3);
        let left_at = p.vertical(t, release, draw(rng, HOVER)).unwrap_or(t);
        t += release;

        let shift = rng.range(0.15, 0.3);
        let step = rng.range(0.003, 0.012);
        let (ux, uy) = unit_vector(rng);
        let x = reflect(p.end[0] + step * ux, WORKSPACE_X);
        let y = reflect(p.end[1] + step * uy, WORKSPACE_Y);
        let shift_start = left_at + rng.range(0.0, 0.05);
        p.lateral(shift_start, shift, x, y);
        // The next press may overlap the end of the step by up to 40 ms: it needs longer than that
        // to come down from the hover height to the surface, and a real hand blends the two.
        t = t.max(shift_start + shift - rng.range(0.0, 0.04));
        if rng.chance(0.3) {
            t += rng.range(0.0, 0.2); // now and then a pause in the air
        }
    }
    p.finish()
}

/// Dragging: touch down, then a session of lateral strokes between random points of the
/// workspace (peak speeds 0.06–0.25 m/s, consecutive strokes blended or separated by a short
/// stop), the pressing force drifting from stroke to stroke; after 6–14 s lift off briefly and
/// touch down again. The thesis "tried to maximize the lateral displacement range of dragging".
fn plan_drag(stiffness: f64, seconds: f64, rng: &mut Rng) -> Plan {
    let scale = (stiffness * DRAG_MAX_DEPTH / DRAG_FORCE.1).min(1.0);
    let depth = |rng: &mut Rng| scale * draw(rng, DRAG_FORCE) / stiffness;
    let origin = [rng.range(-0.6, 0.6) * WORKSPACE_X, rng.range(-0.6, 0.6) * WORKSPACE_Y, draw(rng, HOVER)];
    let mut p = Planner::new(origin);
    let mut t = rng.range(0.05, 0.3);
    while t < seconds {
        let down = rng.range(0.2, 0.35);
        p.vertical(t, down, -depth(rng));
        t += down;
        let mut z_free = t;
        let mut xy_free = t;
        let session_end = t + rng.range(6.0, 14.0);
        while t < session_end && t < seconds {
            // A target at least 25 mm away (the workspace always has one; 32 tries make a
            // miss practically impossible, and a miss only means a shorter stroke).
            let (mut x, mut y, mut len) = (0.0, 0.0, 0.0);
            for _ in 0..32 {
                x = rng.range(-1.0, 1.0) * WORKSPACE_X;
                y = rng.range(-1.0, 1.0) * WORKSPACE_Y;
                let (dx, dy) = (x - p.end[0], y - p.end[1]);
                len = (dx * dx + dy * dy).sqrt();
                if len >= 0.025 {
                    break;
                }
            }
            // Peak speed of a minimum-jerk stroke is 1.875·L/T.
            let duration = (1.875 * len / rng.range(0.06, 0.25)).clamp(0.3, 2.0);
            p.lateral(t, duration, x, y);
            xy_free = t + duration;
            if t >= z_free && rng.chance(0.7) {
                let at = t + rng.range(0.0, 0.3) * duration;
                let dur = rng.range(0.4, 0.8) * duration;
                p.vertical(at, dur, -depth(rng));
                z_free = at + dur;
            }
            t = if rng.chance(0.2) { xy_free + rng.range(0.05, 0.3) } else { t + duration * rng.range(0.65, 1.0) };
        }
        let lift_at = xy_free.max(z_free) + rng.range(0.0, 0.1);
        let lift = rng.range(0.2, 0.3);
        p.vertical(lift_at, lift, draw(rng, HOVER));
        t = lift_at + lift + rng.range(0.1, 0.4);
    }
    p.finish()
}

/// Adds physiological tremor to row-major n × 3 positions sampled at `rate_hz`.
///
/// Each axis is white noise through a two-pole resonator (an AR(2) process) centred on a
/// frequency drawn from 8.5–11.5 Hz with 2.5 Hz bandwidth, so the tremor is a narrow-band
/// 8–12 Hz oscillation whose amplitude and phase wander, as measured tremor does, rather than
/// a pure sine. The per-axis RMS amplitude is drawn from 0.035–0.07 mm.
pub(crate) fn add_tremor(positions: &mut [f64], rate_hz: f64, rng: &mut Rng) {
    for axis in 0..3 {
        let f0 = draw(rng, TREMOR_FREQ);
        let rms = draw(rng, TREMOR_RMS);
        // Poles at r·e^{±iθ}: θ places the resonance, r its bandwidth (r = e^{−πB/fs}).
        let theta = 2.0 * std::f64::consts::PI * f0 / rate_hz;
        let r = portable::exp(-std::f64::consts::PI * TREMOR_BANDWIDTH / rate_hz);
        let a1 = 2.0 * r * portable::cos(theta);
        let a2 = -r * r;
        // Stationary variance of y = a1·y₁ + a2·y₂ + e is σ_e²(1 − a2)/((1 + a2)((1 − a2)² − a1²)).
        let gain = rms * ((1.0 + a2) * ((1.0 - a2) * (1.0 - a2) - a1 * a1) / (1.0 - a2)).sqrt();
        let (mut y1, mut y2) = (0.0, 0.0);
        // One second of warm-up (≈ 8 time constants 1/(πB)) so the tremor starts stationary.
        let warmup = rate_hz.round() as usize;
        for _ in 0..warmup {
            let y = a1 * y1 + a2 * y2 + gain * rng.normal();
            (y2, y1) = (y1, y);
        }
        for row in positions.chunks_exact_mut(3) {
            let y = a1 * y1 + a2 * y2 + gain * rng.normal();
            (y2, y1) = (y1, y);
            row[axis] += y;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_jerk_profile_and_its_inverse() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert_eq!(min_jerk(-1.0), 0.0);
        assert_eq!(min_jerk(2.0), 1.0);
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
        for f in [0.01, 0.2, 0.5, 0.77, 0.99] {
            assert!((min_jerk(min_jerk_time_at(f)) - f).abs() < 1e-12);
        }
        // Smooth start and stop: zero velocity at both ends.
        let h = 1e-6;
        assert!(min_jerk(h) / h < 1e-9 && (1.0 - min_jerk(1.0 - h)) / h < 1e-9);
    }

    #[test]
    fn a_rendered_plan_ends_where_the_planner_says() {
        let mut p = Planner::new([0.01, 0.0, 0.003]);
        p.lateral(0.1, 0.5, 0.03, -0.01);
        let crossing = p.vertical(0.3, 0.4, -0.002).unwrap();
        assert!(crossing > 0.3 && crossing < 0.7);
        let end = p.end;
        let plan = p.finish();
        let rate = 1000.0;
        let pos = plan.render(rate, 1000);
        assert_eq!(&pos[..3], &[0.01, 0.0, 0.003]);
        for a in 0..3 {
            assert!((pos[3 * 999 + a] - end[a]).abs() < 1e-15);
        }
        // The surface is crossed at the predicted time, to within a sample.
        let i = pos.chunks_exact(3).position(|r| r[2] <= 0.0).unwrap();
        assert!((i as f64 / rate - crossing).abs() <= 1.0 / rate);
    }

    #[test]
    fn taps_are_perpendicular_and_drags_are_lateral() {
        let rate = 1000.0;
        let k = 600.0;
        for (motion, seed) in [(Motion::Tap, 3), (Motion::Drag, 3)] {
            let plan = Plan::new(motion, k, 20.0, &mut Rng::stream(seed, 0));
            let pos = plan.render(rate, 20_000);
            // Lateral travel while below the surface, against vertical travel overall.
            let (mut lateral_in_contact, mut vertical) = (0.0, 0.0);
            for w in pos.chunks_exact(3).collect::<Vec<_>>().windows(2) {
                let (a, b) = (w[0], w[1]);
                vertical += (b[2] - a[2]).abs();
                if b[2] < 0.0 {
                    lateral_in_contact += ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                }
            }
            match motion {
                Motion::Tap => assert!(lateral_in_contact < 0.05 * vertical, "{lateral_in_contact} vs {vertical}"),
                Motion::Drag => assert!(lateral_in_contact > 20.0 * vertical, "{lateral_in_contact} vs {vertical}"),
            }
            // Stays in the workspace (with the small overshoot blending can produce).
            for r in pos.chunks_exact(3) {
                assert!(r[0].abs() <= 1.2 * WORKSPACE_X && r[1].abs() <= 1.2 * WORKSPACE_Y, "{r:?}");
                assert!(r[2] > -2.8 * 1.3 / k - 1e-12 && r[2] < HOVER.1 + 1e-12, "{r:?}");
            }
        }
    }

    #[test]
    fn tremor_is_small_and_oscillates_at_8_to_12_hz() {
        let rate = 1000.0;
        let n = 20_000;
        let mut pos = vec![0.0; 3 * n];
        add_tremor(&mut pos, rate, &mut Rng::stream(11, 1));
        for axis in 0..3 {
            let x: Vec<f64> = pos.chunks_exact(3).map(|r| r[axis]).collect();
            let rms = (x.iter().map(|v| v * v).sum::<f64>() / n as f64).sqrt();
            assert!(rms > 0.02e-3 && rms < 0.1e-3, "axis {axis}: rms {rms}");
            // Dominant frequency from the zero-crossing rate (two crossings per period).
            let crossings = x.windows(2).filter(|w| (w[0] > 0.0) != (w[1] > 0.0)).count();
            let f = crossings as f64 / 2.0 / (n as f64 / rate);
            assert!((7.5..=12.5).contains(&f), "axis {axis}: {f} Hz");
        }
    }

    #[test]
    fn tremor_amplitude_does_not_depend_on_the_rate() {
        for rate in [100.0, 1000.0, 100_000.0] {
            let n = (10.0 * rate) as usize;
            let mut pos = vec![0.0; 3 * n];
            add_tremor(&mut pos, rate, &mut Rng::stream(5, 1));
            let rms = (pos.iter().map(|v| v * v).sum::<f64>() / pos.len() as f64).sqrt();
            assert!(rms > 0.02e-3 && rms < 0.1e-3, "rate {rate}: rms {rms}");
        }
    }
}
