//! Seeded simulator of the thesis's probe-on-material recordings (§3.2, Fig. 3.3): a Phantom
//! Omni-like probe tapping or dragging on marble, wood, ceramic tiles or foam at 1 kHz.
//!
//! The thesis's CHAI3D recordings are not public, so the eight datasets (4 materials × 2
//! motions) are regenerated here:
//!
//! 1. [`operator`](mod@operator) plans the hand's path (minimum-jerk submovements) and adds 8–12 Hz tremor;
//! 2. the device measures that position as a Phantom Omni does, in joint space: the probe's
//!    joint angles on a 3-R arm ([`kinematics`](mod@kinematics)), a little noise, optical
//!    encoders of 15 240 counts per revolution (one count ≈ the Omni's nominal 0.055 mm at the
//!    workspace centre), then forward kinematics back to Cartesian metres, recorded to 1 µm;
//! 3. velocity is the backward difference of the measured position (eq. 3.1);
//! 4. [`env`](mod@env) renders the surface's penalty force from that *measured* state, as CHAI3D
//!    renders from the device's reading: penetration and friction from the measured position,
//!    the damper from the eq. 3.1 velocity. The true probe state only drives where the probe
//!    goes. The device reports the force it commands: saturated at 3.3 N, 1 mN resolution, no
//!    sensor noise, exactly 0 in free air.
//!
//! A (config, seed) pair names one output forever: the PRNG is our own (`sim/rng.rs`), the few
//! transcendental functions, the kinematics' trigonometry included, are computed from
//! IEEE-exact arithmetic (`sim/portable.rs`), and nothing iterates a hash map or runs on a
//! thread. The operator's plan depends only on the seed, the motion and the material's stiffness
//! (the depth to press to), so the same seed on two materials is the same operator doing the
//! same thing on each — a controlled comparison.

pub mod env;
pub mod kinematics;
pub mod material;
pub mod operator;
mod portable;
pub(crate) mod rng;

pub use material::{Material, MaterialParams};
pub use operator::Motion;

use crate::{Error, Result};
use env::{norm3, saturate, Surface, PHANTOM_OMNI_MAX_FORCE};
use operator::Plan;
use rng::Rng;

/// Version of the simulation model, written in the header. Bump it whenever a change alters the
/// output for some seed, so a file always says which model made it.
pub const MODEL_VERSION: u32 = 3;

/// Longest simulation accepted, s.
pub const MAX_SECONDS: f64 = 3600.0;
/// Accepted sampling rates, Hz.
pub const MIN_RATE_HZ: f64 = 100.0;
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// Most samples one call produces: an hour at the thesis's 1 kHz. Above 1 kHz this caps the
/// duration (10 min at 10 kHz), so a request can never ask for tens of gigabytes.
pub const MAX_SAMPLES: usize = 3_600_000;

/// Standard deviation of the joint-angle noise added before the encoders quantise, rad: 3 µm at
/// the 133 mm links, about 1/18 of a count. It only decides the count near a count boundary.
const JOINT_NOISE: f64 = 2.25e-5;
/// The measured position is recorded in whole micrometres, the six decimals of metres that the
/// thesis's file format keeps (Fig. 3.3), so a written file holds exactly the simulated values.
/// It is 1/55 of an encoder count, far below the device's resolution.
const RECORD_RESOLUTION_UM: f64 = 1.0;
/// Force resolution: forces are whole multiples of 1/FORCE_COUNTS N (1 mN).
const FORCE_COUNTS: f64 = 1e3;

/// Independent random streams of one seed (see [`Rng::stream`]). Stream 3 was the force noise
/// of model v1; a Phantom reports the force it commands, so v2 and v3 have none. Stream 2 is
/// the joint-angle noise (the Cartesian position noise in v1 and v2).
const STREAM_PLAN: u64 = 0;
const STREAM_TREMOR: u64 = 1;
const STREAM_POSITION_NOISE: u64 = 2;

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    pub material: Material,
    pub motion: Motion,
    /// Duration, s: (0, 3600].
    pub seconds: f64,
    pub seed: u64,
    /// Sampling rate, Hz: [100, 100000]; the thesis's 1 kHz by default.
    pub rate_hz: f64,
}

impl SimConfig {
    /// A 1 kHz simulation, the thesis's rate.
    pub fn new(material: Material, motion: Motion, seconds: f64, seed: u64) -> Self {
        SimConfig { material, motion, seconds, seed, rate_hz: 1000.0 }
    }

    /// Checks the ranges and returns the number of samples N = round(seconds · rate_hz).
    pub fn samples(&self) -> Result<usize> {
        if !(self.seconds.is_finite() && self.seconds > 0.0) {
            return Err(Error::config("seconds", format!("must be finite and > 0, got {}", self.seconds)));
        }
        if self.seconds > MAX_SECONDS {
            return Err(Error::config("seconds", format!("at most {MAX_SECONDS} s, got {}", self.seconds)));
        }
        if !(MIN_RATE_HZ..=MAX_RATE_HZ).contains(&self.rate_hz) {
            return Err(Error::config(
                "rate_hz",
                format!("must be in [{MIN_RATE_HZ}, {MAX_RATE_HZ}] Hz, got {}", self.rate_hz),
            ));
        }
        let n = (self.seconds * self.rate_hz).round();
        if n < 1.0 {
            return Err(Error::config(
                "seconds",
                format!("{} s is less than one sample at {} Hz", self.seconds, self.rate_hz),
            ));
        }
        if n > MAX_SAMPLES as f64 {
            return Err(Error::config(
                "seconds",
                format!(
                    "{} s at {} Hz is {n} samples, more than the limit of {MAX_SAMPLES}",
                    self.seconds, self.rate_hz
                ),
            ));
        }
        Ok(n as usize)
    }
}

/// A simulated recording: N samples at t_i = i / rate_hz, SI units, arrays row-major N × 3
/// (x, y, z), z the surface normal (z < 0 is inside the material).
#[derive(Debug, Clone, PartialEq)]
pub struct SimOutput {
    /// s.
    pub time: Vec<f64>,
    /// Force on the operator's hand, N (the thesis's SF columns).
    pub force: Vec<f64>,
    /// Velocity, m/s: backward difference of `position` (eq. 3.1; the MV columns).
    pub velocity: Vec<f64>,
    /// Measured probe position, m (the MP columns).
    pub position: Vec<f64>,
    /// Human-readable lines describing model, parameters, units and seed, without a leading '#'.
    pub header: Vec<String>,
}

impl SimOutput {
    /// Number of samples N.
    pub fn len(&self) -> usize {
        self.time.len()
    }

    pub fn is_empty(&self) -> bool {
        self.time.is_empty()
    }
}

/// Runs the simulation `cfg` describes; errors name the out-of-range field.
pub fn simulate(cfg: &SimConfig) -> Result<SimOutput> {
    let n = cfg.samples()?;
    let rate = cfg.rate_hz;
    let params = cfg.material.params();

    let plan = Plan::new(cfg.motion, params.stiffness, cfg.seconds, &mut Rng::stream(cfg.seed, STREAM_PLAN));
    let mut probe = plan.render(rate, n);
    operator::add_tremor(&mut probe, rate, &mut Rng::stream(cfg.seed, STREAM_TREMOR));

    // The device measures joint angles: inverse kinematics of the probe, noise, whole encoder
    // counts, forward kinematics of the counts, recorded in whole micrometres.
    let mut noise = Rng::stream(cfg.seed, STREAM_POSITION_NOISE);
    let mut micrometres = Vec::with_capacity(3 * n);
    for p in probe.chunks_exact(3) {
        let q = kinematics::inverse([p[0], p[1], p[2]]);
        let counts = q.map(|a| ((a + JOINT_NOISE * noise.normal()) / kinematics::COUNT).round());
        let x = kinematics::forward(counts.map(|c| c * kinematics::COUNT));
        micrometres.extend(x.map(|v| (v * 1e6 / RECORD_RESOLUTION_UM).round()));
    }
    drop(probe);
    // A whole number of micrometres divided once by 1e6 is the double nearest the decimal
    // position, so files print it exactly.
    let position: Vec<f64> = micrometres.iter().map(|&c| c * RECORD_RESOLUTION_UM / 1e6).collect();

    // Eq. 3.1: v_0 = 0, v_i = (x_i − x_{i−1}) / Ts. Taken on the integer micrometres, so for an
    // integer rate_hz the only rounding is the final division: v_i is the double nearest the
    // exact difference quotient of the printed positions.
    let mut velocity = vec![0.0; 3 * n];
    for i in 1..n {
        for a in 0..3 {
            velocity[3 * i + a] =
                (micrometres[3 * i + a] - micrometres[3 * (i - 1) + a]) * RECORD_RESOLUTION_UM * rate / 1e6;
        }
    }
    drop(micrometres);

    // The device loop renders from what it measures, not from the true probe state: the
    // measured position (penetration, friction proxy) and eq. 3.1's velocity of it (damper).
    let mut surface = Surface::new(params, rate);
    let mut force = vec![0.0; 3 * n];
    for ((x, v), out) in position.chunks_exact(3).zip(velocity.chunks_exact(3)).zip(force.chunks_exact_mut(3)) {
        let contact = surface.render_measured([x[0], x[1], x[2]], [v[0], v[1], v[2]]);
        // A Phantom has no force sensor and reports the force it commands: exactly 0 in free air
        // (and when the normal-force clamp leaves nothing to command), no sensor noise in contact.
        if contact.force[2] > 0.0 {
            out.copy_from_slice(&quantise_force(contact.force));
        }
    }

    let time = (0..n).map(|i| i as f64 / rate).collect();
    Ok(SimOutput { time, force, velocity, position, header: header(cfg, n) })
}

/// Saturates to the device's peak and quantises to 1 mN without leaving the saturation ball:
/// rounding each component can push the norm just above 3.3 N, so then the largest component
/// steps one count towards zero until the vector is inside.
fn quantise_force(mut f: [f64; 3]) -> [f64; 3] {
    saturate(&mut f, PHANTOM_OMNI_MAX_FORCE);
    let mut counts = f.map(|v| (v * FORCE_COUNTS).round());
    loop {
        let q = counts.map(|c| c / FORCE_COUNTS);
        if norm3(&q) <= PHANTOM_OMNI_MAX_FORCE {
            return q;
        }
        let mut largest = 0;
        for a in 1..3 {
            if counts[a].abs() > counts[largest].abs() {
                largest = a;
            }
        }
        counts[largest] -= counts[largest].signum();
    }
}

fn header(cfg: &SimConfig, n: usize) -> Vec<String> {
    let p = cfg.material.params();
    let source = if p.from_thesis { "mu and delta from the thesis" } else { "chosen, see docs/simulator.md" };
    let motion = match cfg.motion {
        Motion::Tap => "tap: presses perpendicular to the surface to a chosen force, minimal lateral motion",
        Motion::Drag => "drag: lateral strokes across the surface while pressing into it",
    };
    vec![
        format!("kinred simulated kinesthetic recording, simulator model v{MODEL_VERSION} (after Deng 2023, sec. 3.2)"),
        "device: Phantom Omni-like probe on a flat virtual surface z = 0 (z < 0 inside), CHAI3D-style penalty rendering"
            .to_string(),
        format!(
            "material: {} (stiffness {} N/m, viscosity {} N*s/m, dynamic friction {}, static friction {}; {source})",
            cfg.material.name(),
            p.stiffness,
            p.viscosity,
            p.friction,
            p.static_friction
        ),
        format!("motion: {motion}; minimum-jerk submovements plus 8-12 Hz tremor"),
        format!("seed: {}", cfg.seed),
        format!("rate: {} Hz, samples: {n}, duration: {} s", cfg.rate_hz, cfg.seconds),
        "units: time s, force N, velocity m/s, position m".to_string(),
        "columns: time, SF_x SF_y SF_z force on the hand, MV_x MV_y MV_z velocity, MP_x MP_y MP_z measured position"
            .to_string(),
        format!(
            "position: measured in joint space on a Phantom Omni-like 3-R arm (yaw, shoulder and elbow pitch, links {} mm, \
             shoulder at ({}, {}, {}) mm): joint angles + gaussian noise (sd {} urad), optical encoders of {} counts/rev \
             ({:.1} um per count at the workspace centre, the Omni's nominal ~0.055 mm), forward kinematics, recorded to {} um",
            kinematics::LINK * 1e3,
            kinematics::SHOULDER[0] * 1e3,
            kinematics::SHOULDER[1] * 1e3,
            kinematics::SHOULDER[2] * 1e3,
            JOINT_NOISE * 1e6,
            kinematics::COUNTS_PER_REV,
            kinematics::LINK * kinematics::COUNT * 1e6,
            RECORD_RESOLUTION_UM
        ),
        "velocity: backward difference of the measured position (thesis eq. 3.1), v_0 = 0".to_string(),
        format!(
            "force: rendered from the measured position and velocity, F_n = max(0, k*d - delta*v_z), \
             stick-slip friction |F_t| <= mu_s*F_n (= mu*F_n sliding), |F| saturated at {PHANTOM_OMNI_MAX_FORCE} N, \
             reported as commanded (no sensor noise), quantised to {} mN, exactly 0 in free air",
            1e3 / FORCE_COUNTS
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(material: Material, motion: Motion, seconds: f64, seed: u64) -> SimOutput {
        simulate(&SimConfig::new(material, motion, seconds, seed)).unwrap()
    }

    fn rows(v: &[f64]) -> impl Iterator<Item = [f64; 3]> + '_ {
        v.chunks_exact(3).map(|r| [r[0], r[1], r[2]])
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn contact_fraction(out: &SimOutput) -> f64 {
        rows(&out.force).filter(|f| f[2] > 0.0).count() as f64 / out.len() as f64
    }

    #[test]
    fn the_same_config_gives_bit_identical_output() {
        for motion in Motion::ALL {
            let a = run(Material::Wood, motion, 5.0, 17);
            let b = run(Material::Wood, motion, 5.0, 17);
            assert_eq!(bits(&a.time), bits(&b.time));
            assert_eq!(bits(&a.force), bits(&b.force));
            assert_eq!(bits(&a.velocity), bits(&b.velocity));
            assert_eq!(bits(&a.position), bits(&b.position));
            assert_eq!(a.header, b.header);
        }
    }

    #[test]
    fn seed_zero_is_pinned() {
        // A fingerprint of one dataset: if this changes, the datasets changed, and
        // MODEL_VERSION must be bumped (and this value updated).
        let out = run(Material::Marble, Motion::Tap, 2.0, 0);
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for x in out.force.iter().chain(&out.velocity).chain(&out.position) {
            for byte in x.to_bits().to_le_bytes() {
                h = (h ^ byte as u64).wrapping_mul(0x100_0000_01b3);
            }
        }
        assert_eq!(h, FINGERPRINT_MARBLE_TAP_2S_SEED0, "simulator output changed: got {h:#x}");
    }

    const FINGERPRINT_MARBLE_TAP_2S_SEED0: u64 = 0x4011_87f0_e477_c2af;

    #[test]
    fn different_seeds_give_different_output() {
        for motion in Motion::ALL {
            let a = run(Material::Ceramic, motion, 5.0, 0);
            let b = run(Material::Ceramic, motion, 5.0, 1);
            assert_ne!(bits(&a.position), bits(&b.position));
            assert_ne!(bits(&a.force), bits(&b.force));
            assert_ne!(a.header, b.header, "the header names the seed");
        }
    }

    #[test]
    fn shapes_time_axis_and_finiteness() {
        for (seconds, rate, n) in [(2.5, 1000.0, 2500), (0.0104, 500.0, 5), (1.0, 100.0, 100), (0.01, 100_000.0, 1000)]
        {
            let cfg = SimConfig { rate_hz: rate, ..SimConfig::new(Material::Foam, Motion::Drag, seconds, 3) };
            let out = simulate(&cfg).unwrap();
            assert_eq!(out.len(), n);
            assert!(!out.is_empty());
            for v in [&out.force, &out.velocity, &out.position] {
                assert_eq!(v.len(), 3 * n);
                assert!(v.iter().all(|x| x.is_finite()));
            }
            assert_eq!(out.time[0], 0.0);
            for (i, &t) in out.time.iter().enumerate() {
                assert_eq!(t, i as f64 / rate);
            }
        }
    }

    #[test]
    fn header_describes_model_parameters_units_and_seed() {
        let out = run(Material::Foam, Motion::Tap, 1.0, 42);
        let text = out.header.join("\n");
        for needle in [
            "foam",
            "stiffness 200 N/m",
            "viscosity 0.9",
            "dynamic friction 0.8",
            "seed: 42",
            "1000 Hz",
            "units: time s, force N, velocity m/s, position m",
            "eq. 3.1",
            "3.3 N",
            "tap",
        ] {
            assert!(text.contains(needle), "header lacks {needle:?}:\n{text}");
        }
        assert!(out.header.iter().all(|l| !l.starts_with('#') && !l.contains('\n')));
    }

    #[test]
    fn velocity_is_the_backward_difference_of_the_measured_position() {
        for motion in Motion::ALL {
            let out = run(Material::Marble, motion, 3.0, 5);
            let rate = 1000.0;
            assert_eq!(&out.velocity[..3], &[0.0, 0.0, 0.0]);
            for i in 1..out.len() {
                for a in 0..3 {
                    let expect = (out.position[3 * i + a] - out.position[3 * (i - 1) + a]) * rate;
                    let got = out.velocity[3 * i + a];
                    assert!((got - expect).abs() <= 1e-12, "sample {i} axis {a}: {got} vs {expect}");
                }
            }
        }
    }

    #[test]
    fn positions_sit_on_the_joint_encoder_lattice_and_forces_on_the_mn_grid() {
        let out = run(Material::Wood, Motion::Drag, 3.0, 8);
        for &x in &out.position {
            let um = (x * 1e6 / RECORD_RESOLUTION_UM).round();
            assert_eq!(x, um * RECORD_RESOLUTION_UM / 1e6, "printable in whole micrometres");
        }
        // Every measured position is the forward kinematics of whole encoder counts: its joint
        // angles are whole counts, up to the 0.5 µm of recording (under 0.01 count at ≥ 90 mm).
        let mut off_axis_grid = 0;
        for x in rows(&out.position) {
            let q = kinematics::inverse(x);
            for a in q {
                let c = a / kinematics::COUNT;
                assert!((c - c.round()).abs() < 0.02, "{x:?}: joint angle {c} counts");
            }
            // Not on a 55 µm per-axis grid, as model v2's positions were.
            off_axis_grid += x.iter().any(|v| (v * 1e6 / 55.0 - (v * 1e6 / 55.0).round()).abs() > 0.05) as usize;
        }
        assert!(off_axis_grid > 9 * out.len() / 10, "{off_axis_grid} of {}", out.len());
        for &f in &out.force {
            assert_eq!(f, (f * FORCE_COUNTS).round() / FORCE_COUNTS);
        }
    }

    #[test]
    fn a_thesis_format_file_holds_exactly_the_simulated_values() {
        // The writer keeps six decimals (Fig. 3.3): whole micrometres, mm/s and mN all survive
        // a write and a read bit for bit, so a written dataset is the simulated one.
        use crate::recording::{parse_recording, write_thesis, ReadOptions, Recording, Track};
        let out = run(Material::Foam, Motion::Drag, 3.0, 21);
        let track = |data: &Vec<f64>| Some(Track { dof: 3, data: data.clone() });
        let rec = Recording {
            time: out.time.clone(),
            force: track(&out.force),
            velocity: track(&out.velocity),
            position: track(&out.position),
            velocity_derived: false,
            header: out.header.clone(),
        };
        let mut bytes = Vec::new();
        write_thesis(&rec, &mut bytes).unwrap();
        let back = parse_recording(&bytes, "mem.txt", &ReadOptions::default()).unwrap();
        for (got, want) in [(&back.force, &out.force), (&back.velocity, &out.velocity), (&back.position, &out.position)]
        {
            assert_eq!(bits(&got.as_ref().unwrap().data), bits(want));
        }
    }

    #[test]
    fn the_velocity_is_not_on_a_per_axis_grid() {
        // Model v2's per-axis 55 µm grid made eq. 3.1's velocity a multiple of 0.055 m/s per
        // axis, and a moving probe's velocity repeated exactly from tick to tick. With joint
        // encoders a count moves the endpoint along the joint's own direction, by an amount that
        // depends on the pose, so nonzero velocities rarely repeat exactly.
        let out = run(Material::Marble, Motion::Drag, 20.0, 3);
        let v: Vec<[f64; 3]> = rows(&out.velocity).collect();
        let moving = v.iter().filter(|r| **r != [0.0; 3]).count();
        let repeats = v.windows(2).filter(|w| w[0] == w[1] && w[0] != [0.0; 3]).count();
        assert!(moving > out.len() / 2, "{moving} of {} samples moving", out.len());
        assert!((repeats as f64) < 0.1 * moving as f64, "{repeats} exact nonzero repeats of {moving}");
        let on_grid = v.iter().flatten().filter(|&&c| (c / 0.055 - (c / 0.055).round()).abs() < 1e-9).count();
        assert!((on_grid as f64) < 0.5 * (3 * out.len()) as f64, "{on_grid} components on the 0.055 m/s grid");
    }

    #[test]
    fn force_never_exceeds_the_devices_peak_and_never_pulls() {
        let mut saturated = 0;
        for material in Material::ALL {
            for motion in Motion::ALL {
                let out = run(material, motion, 20.0, 2);
                for f in rows(&out.force) {
                    let norm = norm3(&f);
                    assert!(norm <= PHANTOM_OMNI_MAX_FORCE, "{material} {motion}: |F| = {norm}");
                    assert!(f[2] >= 0.0);
                    saturated += (norm > PHANTOM_OMNI_MAX_FORCE - 0.01) as usize;
                }
            }
        }
        assert!(saturated > 0, "no dataset ever reaches the saturation, so this test checks nothing");
    }

    #[test]
    fn quantised_force_stays_inside_the_saturation_ball() {
        // Saturated forces in many directions: plain rounding pushes some an ulp or a count
        // outside 3.3 N; quantise_force must pull every one back inside.
        let mut rng = Rng::stream(1, 99);
        let mut rounded_outside = 0;
        for _ in 0..20_000 {
            let f = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(0.0, 1.0)].map(|v| 10.0 * v);
            let mut s = f;
            saturate(&mut s, PHANTOM_OMNI_MAX_FORCE);
            rounded_outside +=
                (norm3(&s.map(|v| (v * FORCE_COUNTS).round() / FORCE_COUNTS)) > PHANTOM_OMNI_MAX_FORCE) as usize;
            let q = quantise_force(f);
            let norm = norm3(&q);
            assert!(norm <= PHANTOM_OMNI_MAX_FORCE, "{f:?} -> {q:?}");
            if norm3(&f) >= PHANTOM_OMNI_MAX_FORCE {
                assert!(norm > PHANTOM_OMNI_MAX_FORCE - 2e-3, "{f:?} -> {q:?}: saturated too far");
            }
        }
        assert!(rounded_outside > 0, "the stepping branch was never exercised");
        assert_eq!(quantise_force([0.1234, -0.0004, 1.0]), [0.123, -0.0, 1.0]);
    }

    #[test]
    fn free_air_gives_exactly_zero_force() {
        for motion in Motion::ALL {
            let out = run(Material::Ceramic, motion, 10.0, 4);
            let mut in_air = 0;
            for (f, p) in rows(&out.force).zip(rows(&out.position)) {
                if p[2] >= 0.0 {
                    in_air += 1;
                    assert_eq!(f, [0.0, 0.0, 0.0], "force in free air at z = {}", p[2]);
                }
            }
            assert!(in_air > 0);
        }
    }

    #[test]
    fn contact_happens_most_of_the_time() {
        for material in Material::ALL {
            for seed in [0, 1] {
                let tap = contact_fraction(&run(material, Motion::Tap, 30.0, seed));
                let drag = contact_fraction(&run(material, Motion::Drag, 30.0, seed));
                assert!(tap >= 0.5, "{material} tap seed {seed}: {tap}");
                assert!(drag >= 0.8, "{material} drag seed {seed}: {drag}");
                assert!(tap < 0.95, "{material} tap seed {seed}: taps must leave the surface ({tap})");
            }
        }
    }

    #[test]
    fn force_is_the_rendering_of_the_measured_state_inside_the_friction_cone() {
        for material in Material::ALL {
            let p = material.params();
            let out = run(material, Motion::Drag, 20.0, 6);
            // Re-render the published measured positions and velocities: the reported force is
            // exactly that rendering, quantised to 1 mN (a Phantom reports what it commands).
            let mut surface = Surface::new(p, 1000.0);
            let (mut sliding, mut contact) = (0, 0);
            for ((pos, vel), measured) in rows(&out.position).zip(rows(&out.velocity)).zip(rows(&out.force)) {
                let c = surface.render_measured(pos, vel);
                let ft = (c.force[0] * c.force[0] + c.force[1] * c.force[1]).sqrt();
                assert!(ft <= p.static_friction * c.force[2] + 1e-12, "{material}: {:?}", c.force);
                if c.sliding {
                    sliding += 1;
                    assert!((ft - p.friction * c.force[2]).abs() <= 1e-9, "{material}: sliding off the dynamic cone");
                }
                contact += c.in_contact() as usize;
                let expect = if c.force[2] > 0.0 { quantise_force(c.force) } else { [0.0; 3] };
                assert_eq!(measured, expect, "{material}");
            }
            // While dragging the proxy must slide on a good share of the contact ticks (it sticks
            // on the others: between encoder steps the measured position does not move).
            assert!(sliding as f64 > 0.05 * contact as f64, "{material}: dragging barely slides ({sliding}/{contact})");
        }
    }

    #[test]
    fn the_normal_force_follows_the_published_columns() {
        // Independently of env.rs: F_z = max(0, k·(−z) − δ·v_z) from the MP and MV columns,
        // wherever saturation did not scale the vector.
        for material in Material::ALL {
            let p = material.params();
            for motion in Motion::ALL {
                let out = run(material, motion, 10.0, 12);
                let mut checked = 0;
                for ((f, x), v) in rows(&out.force).zip(rows(&out.position)).zip(rows(&out.velocity)) {
                    if x[2] >= 0.0 || norm3(&f) > PHANTOM_OMNI_MAX_FORCE - 0.05 {
                        continue;
                    }
                    let expect = (p.stiffness * -x[2] - p.viscosity * v[2]).max(0.0);
                    assert!((f[2] - expect).abs() <= 0.5e-3 + 1e-12, "{material} {motion}: {} vs {expect}", f[2]);
                    checked += 1;
                }
                assert!(checked > 1000, "{material} {motion}");
            }
        }
    }

    #[test]
    fn foam_is_penetrated_deeper_than_marble_for_the_same_force() {
        let depth_at = |material| {
            let out = run(material, Motion::Tap, 30.0, 0);
            let depths: Vec<f64> = rows(&out.force)
                .zip(rows(&out.position))
                .filter(|(f, _)| (1.0..1.5).contains(&f[2]))
                .map(|(_, p)| -p[2])
                .collect();
            assert!(depths.len() > 500, "{material}: too few samples near 1.25 N");
            depths.iter().sum::<f64>() / depths.len() as f64
        };
        let (foam, marble) = (depth_at(Material::Foam), depth_at(Material::Marble));
        // F = k·d: the ratio of depths is the inverse ratio of stiffnesses (1000/200 = 5).
        assert!(foam > 4.0 * marble && foam < 6.0 * marble, "foam {foam} m, marble {marble} m");
    }

    #[test]
    fn tapping_is_normal_force_and_dragging_is_lateral_motion_with_friction() {
        for material in Material::ALL {
            let mu = material.params().friction;
            let stats = |motion| {
                let out = run(material, motion, 20.0, 9);
                let (mut ft, mut fz, mut vxy, mut vz, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for (f, v) in rows(&out.force).zip(rows(&out.velocity)) {
                    if f[2] > 0.0 {
                        ft += (f[0] * f[0] + f[1] * f[1]).sqrt();
                        fz += f[2];
                        vxy += (v[0] * v[0] + v[1] * v[1]).sqrt();
                        vz += v[2].abs();
                        n += 1.0;
                    }
                }
                (ft / n, fz / n, vxy / n, vz / n)
            };
            let (tap_ft, tap_fz, _, _) = stats(Motion::Tap);
            assert!(tap_ft < 0.15 * tap_fz, "{material} tap: lateral {tap_ft} N vs normal {tap_fz} N");
            assert!(tap_fz > 0.5 && tap_fz < 3.0, "{material} tap: mean normal force {tap_fz} N");
            let (drag_ft, drag_fz, drag_vxy, drag_vz) = stats(Motion::Drag);
            assert!(drag_ft > 0.6 * mu * drag_fz, "{material} drag: friction {drag_ft} N vs normal {drag_fz} N");
            assert!(drag_vxy > 0.03 && drag_vxy > 2.0 * drag_vz, "{material} drag: {drag_vxy} vs {drag_vz} m/s");
        }
    }

    #[test]
    fn bad_configs_name_the_field() {
        let ok = SimConfig::new(Material::Marble, Motion::Tap, 1.0, 0);
        let cases = [
            (SimConfig { seconds: 0.0, ..ok }, "seconds"),
            (SimConfig { seconds: -1.0, ..ok }, "seconds"),
            (SimConfig { seconds: f64::NAN, ..ok }, "seconds"),
            (SimConfig { seconds: f64::INFINITY, ..ok }, "seconds"),
            (SimConfig { seconds: 3600.5, ..ok }, "seconds"),
            (SimConfig { seconds: 1e-4, ..ok }, "seconds"),
            (SimConfig { rate_hz: 99.9, ..ok }, "rate_hz"),
            (SimConfig { rate_hz: 100_001.0, ..ok }, "rate_hz"),
            (SimConfig { rate_hz: f64::NAN, ..ok }, "rate_hz"),
            (SimConfig { rate_hz: 0.0, ..ok }, "rate_hz"),
            (SimConfig { seconds: 3600.0, rate_hz: 2000.0, ..ok }, "seconds"),
        ];
        for (cfg, expect) in cases {
            match simulate(&cfg) {
                Err(Error::Config { field, reason }) => {
                    assert_eq!(field, expect, "{cfg:?}: {reason}");
                    assert!(!reason.is_empty());
                }
                other => panic!("{cfg:?}: expected a config error, got {other:?}"),
            }
        }
        // The limits themselves are accepted.
        assert_eq!(SimConfig { seconds: 3600.0, ..ok }.samples().unwrap(), 3_600_000);
        assert_eq!(SimConfig { rate_hz: 100.0, ..ok }.samples().unwrap(), 100);
        assert_eq!(SimConfig { rate_hz: 100_000.0, seconds: 0.5, ..ok }.samples().unwrap(), 50_000);
    }
}
