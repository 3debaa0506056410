//! Penalty-based haptic rendering of a flat surface at z = 0, as CHAI3D renders its materials:
//! a normal spring-damper and a finger-proxy stick-slip friction, saturated like a Phantom Omni.
//!
//! Its input is what a device loop has, not the true probe state: the device's *measured*
//! (encoder-quantised, noisy) position x and a velocity estimate v from it. The probe
//! penetrates when x_z < 0, by d = −x_z. Per 1 kHz tick:
//!
//! - normal force F_n = max(0, k·d + δ·ḋ), ḋ = −v_z the penetration rate. [`Surface::render`]
//!   takes v as eq. 3.1's backward difference of the positions it is given (v_0 = 0);
//!   [`Surface::render_measured`] takes the caller's estimate. The clamp keeps a fast withdrawal
//!   from pulling the probe into the surface.
//! - friction: a proxy point on the surface is tied to the probe by the tangential spring
//!   F_t = k·(proxy − probe)_xy. While |F_t| ≤ μ_s·F_n the proxy sticks; beyond that it slides
//!   towards the probe until |F_t| = μ·F_n. This is CHAI3D's finger-proxy friction cone: while
//!   sliding the force is exactly μ·F_n and points back along the path, i.e. opposes the
//!   lateral motion; when the hand stops the proxy holds, so friction does not vanish at zero
//!   velocity as a smooth tanh(v/v₀) law would, and breaking away needs μ_s·F_n.
//! - saturation: the force vector is scaled so |F| ≤ 3.3 N, the Phantom Omni's peak force. The
//!   direction is kept, so F_t ≤ μ_s·F_n still holds after saturation.
//!
//! So the sensor's resolution reaches the force as k × (position step) through the spring and
//! δ × (velocity step) through the damper, as it does on a real device.
//!
//! The renderer is a streaming object (one call per tick, no allocation), so the closed
//! teleoperation loop can drive it with the teleoperator's position as well as the simulator.

use super::material::MaterialParams;

/// Peak force of a Phantom Omni, N (SensAble's specification: 3.3 N at the nominal position).
pub const PHANTOM_OMNI_MAX_FORCE: f64 = 3.3;

/// What the surface does to the probe in one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Force on the probe, N: x, y friction and z normal force, after saturation.
    pub force: [f64; 3],
    /// Penetration depth d = max(0, −z), m; 0 means free air.
    pub depth: f64,
    /// The proxy slid this tick (|F_t| = μ·F_n before saturation) rather than stuck.
    pub sliding: bool,
    /// The force was scaled down to the device's peak force.
    pub saturated: bool,
}

impl Contact {
    const FREE_AIR: Contact = Contact { force: [0.0; 3], depth: 0.0, sliding: false, saturated: false };

    /// The probe is below the surface.
    pub fn in_contact(&self) -> bool {
        self.depth > 0.0
    }
}

/// Penalty renderer of one material's flat surface at z = 0 (see the module docs).
#[derive(Debug, Clone)]
pub struct Surface {
    params: MaterialParams,
    rate_hz: f64,
    max_force: f64,
    /// Friction proxy (x, y) on the surface; meaningful only while `touching`.
    proxy: [f64; 2],
    /// The previous tick's position, for the eq. 3.1 velocity of [`Surface::render`]; `None`
    /// on the first tick (v_0 = 0).
    prev_position: Option<[f64; 3]>,
    touching: bool,
}

impl Surface {
    /// A renderer ticking at `rate_hz` (> 0, the caller's loop rate) that saturates at the
    /// Phantom Omni's 3.3 N.
    pub fn new(params: MaterialParams, rate_hz: f64) -> Self {
        Surface {
            params,
            rate_hz,
            max_force: PHANTOM_OMNI_MAX_FORCE,
            proxy: [0.0; 2],
            prev_position: None,
            touching: false,
        }
    }

    /// The force norm the renderer saturates at, N.
    pub fn max_force(&self) -> f64 {
        self.max_force
    }

    pub fn params(&self) -> &MaterialParams {
        &self.params
    }

    /// One tick with the device at the measured position `probe` (m). The velocity the damper
    /// uses is eq. 3.1's backward difference of the positions this renderer was given (0 on the
    /// first tick). Depends on the previous ticks through that difference and the friction proxy.
    pub fn render(&mut self, probe: [f64; 3]) -> Contact {
        let velocity = match self.prev_position {
            Some(prev) => [0, 1, 2].map(|a| (probe[a] - prev[a]) * self.rate_hz),
            None => [0.0; 3],
        };
        self.render_measured(probe, velocity)
    }

    /// One tick with the device's own velocity estimate `velocity` (m/s) alongside its measured
    /// position, as a device loop that already differentiates its encoder counts has it: the
    /// penetration rate is ḋ = −v_z. [`Surface::render`] is this with eq. 3.1 computed here.
    pub fn render_measured(&mut self, probe: [f64; 3], velocity: [f64; 3]) -> Contact {
        self.prev_position = Some(probe);
        let depth = (-probe[2]).max(0.0);
        if depth <= 0.0 {
            self.touching = false;
            return Contact::FREE_AIR;
        }
        let depth_rate = -velocity[2];
        if !self.touching {
            // First contact: the proxy lands where the probe entered, so no friction yet.
            self.proxy = [probe[0], probe[1]];
            self.touching = true;
        }
        let MaterialParams { stiffness: k, viscosity, friction, static_friction, .. } = self.params;
        let normal = (k * depth + viscosity * depth_rate).max(0.0);

        let dx = self.proxy[0] - probe[0];
        let dy = self.proxy[1] - probe[1];
        let offset = (dx * dx + dy * dy).sqrt();
        let sliding = k * offset > static_friction * normal;
        if sliding {
            // Outside the static cone: slide the proxy to the dynamic cone's edge, along the
            // line to the probe, so that |F_t| = μ·F_n.
            let scale = friction * normal / (k * offset);
            self.proxy = [probe[0] + dx * scale, probe[1] + dy * scale];
        }
        let mut force = [k * (self.proxy[0] - probe[0]), k * (self.proxy[1] - probe[1]), normal];
        let saturated = saturate(&mut force, self.max_force);
        Contact { force, depth, sliding, saturated }
    }

    /// Back to a probe that has never touched the surface.
    pub fn reset(&mut self) {
        self.proxy = [0.0; 2];
        self.prev_position = None;
        self.touching = false;
    }
}

/// Scales `force` so its norm is at most `max_force`, keeping its direction; true if it did.
pub(crate) fn saturate(force: &mut [f64; 3], max_force: f64) -> bool {
    let norm = norm3(force);
    if norm > max_force {
        let scale = max_force / norm;
        force.iter_mut().for_each(|f| *f *= scale);
        true
    } else {
        false
    }
}

/// Euclidean norm by √ of the sum of squares (not `hypot`, which is libm and not portable).
pub(crate) fn norm3(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Material;

    const RATE: f64 = 1000.0;

    fn lateral(f: &[f64; 3]) -> f64 {
        (f[0] * f[0] + f[1] * f[1]).sqrt()
    }

    #[test]
    fn free_air_is_exactly_zero() {
        let mut s = Surface::new(Material::Marble.params(), RATE);
        for z in [0.0, 1e-9, 0.01] {
            let c = s.render([0.01, -0.02, z]);
            assert_eq!(c, Contact::FREE_AIR);
            assert!(!c.in_contact());
        }
    }

    #[test]
    fn normal_force_is_spring_plus_damper() {
        let p = Material::Foam.params();
        let mut s = Surface::new(p, RATE);
        s.render([0.0, 0.0, 0.001]);
        let c1 = s.render([0.0, 0.0, -0.002]);
        // From 1 mm above to 2 mm below in one tick: eq. 3.1 gives v_z = −3 m/s, so ḋ = 3 m/s.
        assert!((c1.force[2] - (p.stiffness * 0.002 + p.viscosity * 3.0)).abs() < 1e-12);
        let c2 = s.render([0.0, 0.0, -0.002]);
        assert!((c2.force[2] - p.stiffness * 0.002).abs() < 1e-12, "at rest only the spring");
        assert_eq!(&c2.force[..2], &[0.0, 0.0]);
    }

    #[test]
    fn the_damper_uses_the_velocity_estimate_it_is_given() {
        let p = Material::Wood.params();
        let mut s = Surface::new(p, RATE);
        // The first tick has no previous position: eq. 3.1's v_0 = 0, only the spring.
        let c0 = s.render([0.0, 0.0, -0.001]);
        assert!((c0.force[2] - p.stiffness * 0.001).abs() < 1e-12);
        let c = s.render_measured([0.0, 0.0, -0.001], [0.3, 0.0, -0.05]);
        assert!((c.force[2] - (p.stiffness * 0.001 + p.viscosity * 0.05)).abs() < 1e-12);
        // render() is render_measured() with eq. 3.1 of the positions it was given.
        let (mut a, mut b) = (Surface::new(p, RATE), Surface::new(p, RATE));
        let path = [[0.0, 0.0, 0.0005], [0.0, 0.0, -0.0005], [0.0004, 0.0, -0.0012], [0.0012, 0.0, -0.0011]];
        let mut prev = path[0];
        for (i, x) in path.into_iter().enumerate() {
            let v = if i == 0 { [0.0; 3] } else { [0, 1, 2].map(|k| (x[k] - prev[k]) * RATE) };
            assert_eq!(a.render(x), b.render_measured(x, v));
            prev = x;
        }
    }

    #[test]
    fn a_fast_withdrawal_never_pulls() {
        let p = Material::Foam.params();
        let mut s = Surface::new(p, RATE);
        s.render([0.0, 0.0, -0.010]);
        // From 10 mm to 0.1 mm in one tick: k·d + δ·ḋ = 0.02 − 8.91 < 0, clamped to 0.
        let c = s.render([0.0, 0.0, -0.0001]);
        assert!(c.in_contact());
        assert_eq!(c.force, [0.0, 0.0, 0.0]);
    }

    #[test]
    fn friction_sticks_then_slides_at_mu_times_normal() {
        let p = Material::Wood.params();
        let mut s = Surface::new(p, RATE);
        let depth = 0.003;
        let normal = p.stiffness * depth;
        s.render([0.0, 0.0, -depth]);
        s.render([0.0, 0.0, -depth]);
        // Sticking: a small lateral offset is a linear spring.
        let c = s.render([0.001, 0.0, -depth]);
        assert!(!c.sliding);
        assert!((c.force[0] + p.stiffness * 0.001).abs() < 1e-12, "{:?}", c.force);
        // Push until the static cone breaks: then friction is exactly μ·F_n against the motion.
        let mut slid = false;
        for i in 2..40 {
            let c = s.render([0.001 * i as f64, 0.0, -depth]);
            let ft = lateral(&c.force);
            assert!(ft <= p.static_friction * c.force[2] + 1e-12, "cone violated at {i}");
            if c.sliding {
                slid = true;
                assert!((ft - p.friction * normal).abs() < 1e-12);
                assert!(c.force[0] < 0.0, "friction opposes +x motion");
            }
        }
        assert!(slid, "the probe moved 39 mm and never slid");
        // Stopping: the proxy holds, friction stays (no zero-velocity collapse).
        let c = s.render([0.039, 0.0, -depth]);
        assert!(!c.sliding && lateral(&c.force) > 0.5 * p.friction * normal);
    }

    #[test]
    fn force_saturates_at_the_devices_peak_keeping_direction() {
        let mut s = Surface::new(Material::Marble.params(), RATE);
        s.render([0.0, 0.0, -0.001]);
        let c = s.render([0.0, 0.0, -0.010]); // 10 N unsaturated
        assert!(c.saturated);
        assert!((norm3(&c.force) - PHANTOM_OMNI_MAX_FORCE).abs() < 1e-12);
        let mut f = [3.0, 0.0, 4.0];
        assert!(saturate(&mut f, 2.5));
        assert!((f[0] - 1.5).abs() < 1e-15 && (f[2] - 2.0).abs() < 1e-15);
        let mut g = [0.3, 0.4, 1.0];
        assert!(!saturate(&mut g, 3.3));
        assert_eq!(g, [0.3, 0.4, 1.0]);
    }

    #[test]
    fn leaving_the_surface_resets_the_proxy() {
        let p = Material::Ceramic.params();
        let mut s = Surface::new(p, RATE);
        s.render([0.0, 0.0, -0.002]);
        s.render([0.0005, 0.0, -0.002]);
        s.render([0.0005, 0.0, 0.001]);
        let c = s.render([0.0005, 0.0, -0.002]);
        assert_eq!(&c.force[..2], &[0.0, 0.0], "a new touch starts without friction");
        let mut fresh = Surface::new(p, RATE);
        s.reset();
        assert_eq!(s.render([0.0, 0.0, -0.001]), fresh.render([0.0, 0.0, -0.001]));
    }
}
