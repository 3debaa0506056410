//! The four virtual materials of the thesis's recordings (§3.2): marble, wood, ceramic tiles,
//! foam, with the contact parameters the penalty renderer in [`super::env`] uses.

use crate::names::named_enum;

/// Contact parameters of one material, SI units.
///
/// The thesis gives only μ and δ for marble and foam (§3.2, captions of Fig. 3.5 and 4.2);
/// everything else is chosen, for these reasons:
///
/// - **Stiffness.** A Phantom Omni renders about 1.0 N/mm stably along its weakest axis (z,
///   SensAble's specification), so the hardest surface, marble, is set at that limit:
///   1000 N/m. A glazed ceramic tile is nearly as hard (850 N/m); wood gives a little under
///   the stylus (600 N/m); foam is soft (200 N/m), so pressing it with the 1–2.5 N an operator
///   uses sinks the probe 5–12 mm instead of 1–2.5 mm. Distinct values keep the four datasets
///   distinguishable, as the thesis meant them to be "various in … hardness".
/// - **Viscosity δ.** Marble 0.4 and foam 0.9 N·s/m are the thesis's. Wood (0.6) sits between
///   them because its fibres damp more than stone; glazed ceramic (0.3) damps least.
/// - **Dynamic friction μ.** Marble 0.9 and foam 0.8 are the thesis's, which also says foam has
///   the least friction of the four (§3.6). Unfinished wood grain is the roughest (0.95); a
///   glazed tile is smoother than marble but still above foam (0.85).
/// - **Static friction μ_s.** The stick-slip proxy needs μ_s > μ to stick at all; μ_s = μ + 0.1
///   for every material gives a clear but not violent break-away.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaterialParams {
    /// Penalty stiffness k, N/m: normal force per metre of penetration, and the stiffness of
    /// the tangential spring between probe and friction proxy.
    pub stiffness: f64,
    /// Viscosity δ, N·s/m: extra normal force per m/s of penetration rate.
    pub viscosity: f64,
    /// Dynamic (sliding) friction coefficient μ: while sliding, |F_t| = μ·F_n.
    pub friction: f64,
    /// Static (sticking) friction coefficient μ_s ≥ μ: the proxy sticks while |F_t| ≤ μ_s·F_n.
    pub static_friction: f64,
    /// Whether μ and δ come from the thesis (marble, foam) or were chosen here (wood, ceramic).
    pub from_thesis: bool,
}

named_enum! {
    /// One of the thesis's four virtual materials (`ALL` in the thesis's order).
    pub enum Material("material") { Marble = "marble", Wood = "wood", Ceramic = "ceramic", Foam = "foam" }
}

impl Material {
    /// The contact parameters; see [`MaterialParams`] for where each value comes from.
    pub fn params(&self) -> MaterialParams {
        // (k N/m, δ N·s/m, μ, μ_s, from the thesis); μ_s is written out rather than computed as
        // μ + 0.1 so that it is the exact decimal in the file header.
        let (stiffness, viscosity, friction, static_friction, from_thesis) = match self {
            Material::Marble => (1000.0, 0.4, 0.9, 1.0, true),
            Material::Wood => (600.0, 0.6, 0.95, 1.05, false),
            Material::Ceramic => (850.0, 0.3, 0.85, 0.95, false),
            Material::Foam => (200.0, 0.9, 0.8, 0.9, true),
        };
        MaterialParams { stiffness, viscosity, friction, static_friction, from_thesis }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_values_are_kept_and_the_rest_is_plausible() {
        let marble = Material::Marble.params();
        let foam = Material::Foam.params();
        assert_eq!((marble.friction, marble.viscosity), (0.9, 0.4));
        assert_eq!((foam.friction, foam.viscosity), (0.8, 0.9));
        for m in Material::ALL {
            let p = m.params();
            assert!(p.static_friction > p.friction, "{m}: the proxy must be able to stick");
            // Renderable by a Phantom Omni; foam is the softest, marble the hardest.
            assert!((100.0..=1500.0).contains(&p.stiffness), "{m}");
            assert!(p.stiffness >= foam.stiffness && p.stiffness <= marble.stiffness, "{m}");
            // The thesis: foam has the least friction of the four.
            assert!(p.friction >= foam.friction, "{m}");
            assert_eq!(p.from_thesis, matches!(m, Material::Marble | Material::Foam));
        }
        assert!(foam.stiffness <= 300.0);
    }
}
