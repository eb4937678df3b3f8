//! The `[material]` and `[liquid]` tables: the contact law's parameters and the liquid of a
//! wet scene.

use super::schema::{self, Input};
use super::{Checker, InputError, Method};
use crate::laws::capillary::Capillary;
use crate::laws::combos::{Laws, Model};
use crate::laws::coulomb_spring::CoulombSpring;
use crate::laws::linear_dashpot::LinearDashpot;
use crate::laws::DampingCoef;

pub use crate::laws::linear_dashpot::Damping;

/// Contact material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Normal stiffness, N/m.
    pub kn: f64,
    /// Tangential stiffness, N/m.
    pub kt: f64,
    /// Normal damping.
    pub damping: Damping,
    /// Tangential damping rate, 1/s (None: half the normal damping coefficient).
    pub gamma_t: Option<f64>,
    /// Friction coefficient.
    pub mu: f64,
    /// Clamp the normal force at zero.
    pub normal_clamp: bool,
}

/// The liquid of a wet scene, SI units (physics.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wet {
    /// Gravimetric water content (liquid mass over solid mass).
    pub water_content: f64,
    /// Liquid density, kg/m³.
    pub density: f64,
    /// Surface tension, N/m.
    pub surface_tension: f64,
    /// Contact angle, radians.
    pub contact_angle: f64,
    /// The decay-length constant c.
    pub lambda_c: f64,
}

/// The `[material]` table of an input of `method`.
pub(super) fn material(c: &Checker, method: Method, inp: &Input) -> Result<Material, InputError> {
    let m = &inp.material;
    if method == Method::Cd {
        for (k, set) in [
            ("kn", m.kn.is_some()),
            ("kt", m.kt.is_some()),
            ("restitution", m.restitution.is_some()),
            ("gamma_n", m.gamma_n.is_some()),
            ("gamma_t", m.gamma_t.is_some()),
        ] {
            if set {
                return Err(c.err(
                    &format!("material.{k}"),
                    "is not used by method = \"cd\" (rigid particles: friction `mu` is the only material parameter); allowed in [material]: `mu`",
                ));
            }
        }
    }
    let kn = match (m.kn, method) {
        (Some(kn), _) => c.positive("material.kn", kn)?,
        (None, Method::Md) => {
            return Err(c.err(
                "material.kn",
                "is required: the normal stiffness kn, N/m; allowed: a number > 0",
            ))
        }
        // rigid: no stiffness (the MD laws are never built)
        (None, Method::Cd) => 1.0,
    };
    let kt = match m.kt {
        Some(kt) => c.non_negative("material.kt", kt)?,
        None => 2.0 / 7.0 * kn,
    };
    let damping = match (m.restitution, m.gamma_n) {
        (Some(_), Some(_)) => {
            return Err(c.err(
                "material.gamma_n",
                "give either `restitution` or `gamma_n`, not both",
            ))
        }
        (Some(e), None) => {
            if !(e > 0.0 && e <= 1.0) {
                return Err(c.err(
                    "material.restitution",
                    format!("must be in (0, 1], got {e}"),
                ));
            }
            Damping::Restitution(e)
        }
        (None, Some(g)) => Damping::Rate(c.non_negative("material.gamma_n", g)?),
        (None, None) if method == Method::Cd => Damping::Restitution(1.0),
        (None, None) => {
            return Err(c.err(
                "material.restitution",
                "is required: the normal restitution coefficient, allowed (0, 1] (or give `gamma_n` instead, a damping rate >= 0 in 1/s)",
            ))
        }
    };
    let gamma_t = match m.gamma_t {
        Some(g) => Some(c.non_negative("material.gamma_t", g)?),
        None => None,
    };
    if !(m.mu.is_finite() && m.mu >= 0.0) {
        return Err(c.err(
            "material.mu",
            format!("must be a finite number >= 0, got {}", m.mu),
        ));
    }
    if inp.effects.friction && kt == 0.0 && m.mu > 0.0 {
        return Err(c.err(
            "material.kt",
            "must be > 0 when friction is on with mu > 0 (or set effects.friction = false)",
        ));
    }
    Ok(Material {
        kn,
        kt,
        damping,
        gamma_t,
        mu: m.mu,
        normal_clamp: m.normal_clamp,
    })
}

/// The `[liquid]` table, checked against `effects.cohesion`.
pub(super) fn wet(c: &Checker, on: bool, l: Option<&schema::LiquidIn>) -> Result<Option<Wet>, InputError> {
    if !on {
        if l.is_some() {
            return Err(c.err(
                "liquid",
                "a [liquid] table needs effects.cohesion = true (a dry scene has no liquid); allowed: remove it, or set effects.cohesion = true",
            ));
        }
        return Ok(None);
    }
    let d = schema::LiquidIn::default();
    let l = l.unwrap_or(&d);
    let water_content = l.water_content.unwrap_or(0.007);
    if !(water_content.is_finite() && (0.0..=0.1).contains(&water_content)) {
        return Err(c.err(
            "liquid.water_content",
            format!("{water_content} is not a gravimetric water content of the pendular state the bridge model describes; allowed: [0, 0.1] (the paper uses 0.007)"),
        ));
    }
    let density = c.positive("liquid.density", l.density.unwrap_or(1000.0))?;
    let surface_tension = c.positive(
        "liquid.surface_tension",
        l.surface_tension.unwrap_or(0.0728),
    )?;
    let theta = l.contact_angle.unwrap_or(0.0);
    if !(theta.is_finite() && (0.0..90.0).contains(&theta)) {
        return Err(c.err(
            "liquid.contact_angle",
            format!("must be in degrees in [0, 90) (a bridge attracts only when cos θ > 0), got {theta}"),
        ));
    }
    let lambda_c = c.positive("liquid.lambda_c", l.lambda_c.unwrap_or(0.9))?;
    Ok(Some(Wet {
        water_content,
        density,
        surface_tension,
        contact_angle: theta.to_radians(),
        lambda_c,
    }))
}

impl Material {
    /// The linear spring–dashpot normal law of this material.
    pub fn linear_dashpot(&self) -> LinearDashpot {
        LinearDashpot::new(self.kn, self.damping, self.normal_clamp)
    }
}

impl super::Scene {
    /// The scene's contact laws, as values: the linear spring–dashpot normal force; the
    /// tangential spring with a Coulomb cap when friction is on and μ > 0 (its damping
    /// `gamma_t`, or half the normal damping coefficient); capillary bridges with cohesion.
    pub fn laws(&self) -> Laws {
        let m = &self.material;
        let normal = m.linear_dashpot();
        let tangential = (self.friction && m.mu > 0.0).then(|| CoulombSpring {
            kt: m.kt,
            damping: match m.gamma_t {
                Some(g) => DampingCoef::Rate(g),
                None => normal.damping_coef().scaled(0.5),
            },
            mu: m.mu,
        });
        Laws {
            model: Model::Linear { normal, tangential },
            cohesion: self
                .cohesion
                .map(|l| Capillary::new(l.surface_tension, l.contact_angle, l.lambda_c)),
        }
    }
}
