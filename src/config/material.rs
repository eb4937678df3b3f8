//! The `[material]` and `[liquid]` tables: the contact law's parameters and the liquid of a
//! wet scene.

use super::schema::{self, Input};
use super::{Checker, InputError, Method};
use crate::laws::capillary::Capillary;
use crate::laws::combos::{Laws, Model};
use crate::laws::coulomb_spring::CoulombSpring;
use crate::laws::hertz_mindlin::HertzMindlin;
use crate::laws::linear_dashpot::LinearDashpot;
use crate::laws::DampingCoef;

pub use crate::laws::linear_dashpot::Damping;

/// Contact material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Material {
    /// Normal stiffness, N/m (the linear law's; 0 with the Hertz law).
    pub kn: f64,
    /// Tangential stiffness, N/m (the linear law's; 0 with the Hertz law).
    pub kt: f64,
    /// Normal damping (with the Hertz law: its restitution coefficient).
    pub damping: Damping,
    /// Tangential damping rate, 1/s (None: half the normal damping coefficient; always None
    /// with the Hertz law, whose tangential damping is its own).
    pub gamma_t: Option<f64>,
    /// Friction coefficient.
    pub mu: f64,
    /// Clamp the normal force at zero.
    pub normal_clamp: bool,
    /// The normal law (and with it the tangential one).
    pub normal: Normal,
}

/// The normal law of a material, with the parameters that are its own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Normal {
    /// Linear spring–dashpot: `kn`, `kt`, `damping`, `gamma_t` of the [`Material`].
    Linear,
    /// Hertz with viscoelastic damping and a Mindlin tangential spring (LIGGGHTS's `hertz`).
    Hertz(HertzMindlin),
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
            ("normal", m.normal.is_some()),
            ("young", m.young.is_some()),
            ("poisson", m.poisson.is_some()),
            ("impact_velocity", m.impact_velocity.is_some()),
        ] {
            if set {
                return Err(c.err(
                    &format!("material.{k}"),
                    "is not used by method = \"cd\" (rigid particles: friction `mu` is the only material parameter); allowed in [material]: `mu`",
                ));
            }
        }
    }
    match m.normal.as_deref() {
        None | Some("linear") => linear(c, method, inp),
        Some("hertz") => hertz(c, inp),
        Some(other) => Err(c.err(
            "material.normal",
            format!("unknown normal law \"{other}\"; allowed: \"linear\" (spring-dashpot, the default), \"hertz\" (Hertz-Mindlin)"),
        )),
    }
}

/// The linear spring–dashpot's material.
fn linear(c: &Checker, method: Method, inp: &Input) -> Result<Material, InputError> {
    let m = &inp.material;
    for (k, set, what) in [
        ("young", m.young.is_some(), "Young's modulus"),
        ("poisson", m.poisson.is_some(), "Poisson's ratio"),
        (
            "impact_velocity",
            m.impact_velocity.is_some(),
            "reference impact velocity",
        ),
    ] {
        if set {
            return Err(c.err(
                &format!("material.{k}"),
                format!("is the Hertz law's {what}, not used by the linear spring-dashpot (material.normal = \"linear\", the default); allowed: set material.normal = \"hertz\", or remove it (the linear law's keys: `kn`, `kt`, `restitution`, `gamma_n`, `gamma_t`, `mu`, `normal_clamp`)"),
            ));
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
        (Some(e), None) => Damping::Restitution(restitution(c, e)?),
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
    let mu = mu(c, m.mu)?;
    if inp.effects.friction && kt == 0.0 && mu > 0.0 {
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
        mu,
        normal_clamp: m.normal_clamp,
        normal: Normal::Linear,
    })
}

/// A friction coefficient, finite and >= 0.
fn mu(c: &Checker, mu: f64) -> Result<f64, InputError> {
    if mu.is_finite() && mu >= 0.0 {
        Ok(mu)
    } else {
        Err(c.err(
            "material.mu",
            format!("must be a finite number >= 0, got {mu}"),
        ))
    }
}

/// A restitution coefficient, in (0, 1].
fn restitution(c: &Checker, e: f64) -> Result<f64, InputError> {
    if e > 0.0 && e <= 1.0 {
        Ok(e)
    } else {
        Err(c.err(
            "material.restitution",
            format!("must be in (0, 1], got {e}"),
        ))
    }
}

/// The Hertz–Mindlin material (MD: the CD refusals come first).
fn hertz(c: &Checker, inp: &Input) -> Result<Material, InputError> {
    let m = &inp.material;
    const ALLOWED: &str = "allowed with material.normal = \"hertz\": `young`, `poisson`, `restitution`, `impact_velocity`, `mu`, `normal_clamp`";
    for (k, set, what) in [
        ("kn", m.kn.is_some(), "the linear law's normal stiffness (the Hertz stiffness follows from `young`, `poisson` and the overlap)"),
        ("kt", m.kt.is_some(), "the linear law's tangential stiffness (the Mindlin stiffness 8 G* √(R* δ) follows from `young` and `poisson`)"),
        ("gamma_n", m.gamma_n.is_some(), "a damping rate of the linear law (the Hertz law's damping is set by `restitution`, as LIGGGHTS's)"),
        ("gamma_t", m.gamma_t.is_some(), "a damping rate of the linear law (the Mindlin damping follows from `restitution`, as LIGGGHTS's)"),
    ] {
        if set {
            return Err(c.err(
                &format!("material.{k}"),
                format!("is not used with material.normal = \"hertz\": it is {what}; {ALLOWED}"),
            ));
        }
    }
    if inp.effects.cohesion {
        return Err(c.err(
            "material.normal",
            "\"hertz\" with effects.cohesion = true is not compiled (a liquid bridge's viscous part is the normal law's dashpot across the gap, and the Hertz dashpot vanishes with the overlap; see docs/models.md); allowed: material.normal = \"linear\" with cohesion, or \"hertz\" with effects.cohesion = false",
        ));
    }
    let young = c.required(
        "material.young",
        m.young,
        "with material.normal = \"hertz\": Young's modulus E, Pa; allowed: a number > 0",
    )?;
    let young = c.positive("material.young", young)?;
    let poisson = c.required(
        "material.poisson",
        m.poisson,
        "with material.normal = \"hertz\": Poisson's ratio; allowed: a number in (-1, 0.5]",
    )?;
    if !(poisson > -1.0 && poisson <= 0.5) {
        return Err(c.err(
            "material.poisson",
            format!(
                "must be in (-1, 0.5] (the range of an isotropic elastic solid), got {poisson}"
            ),
        ));
    }
    let e = c.required(
        "material.restitution",
        m.restitution,
        "with material.normal = \"hertz\": the normal restitution coefficient; allowed: (0, 1]",
    )?;
    let restitution = restitution(c, e)?;
    let impact_velocity =
        c.positive("material.impact_velocity", m.impact_velocity.unwrap_or(1.0))?;
    let mu = mu(c, m.mu)?;
    let h = HertzMindlin {
        young,
        poisson,
        restitution,
        impact_velocity,
    };
    if !(h.effective_modulus().is_finite() && h.effective_shear_modulus().is_finite()) {
        return Err(c.err(
            "material.young",
            format!("{young:e} Pa with poisson = {poisson} gives an effective modulus E/(2(1 - nu^2)) that is not a finite number; allowed: a smaller modulus"),
        ));
    }
    Ok(Material {
        kn: 0.0,
        kt: 0.0,
        damping: Damping::Restitution(restitution),
        gamma_t: None,
        mu,
        normal_clamp: m.normal_clamp,
        normal: Normal::Hertz(h),
    })
}

/// The `[liquid]` table, checked against `effects.cohesion`.
pub(super) fn wet(
    c: &Checker,
    on: bool,
    l: Option<&schema::LiquidIn>,
) -> Result<Option<Wet>, InputError> {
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
    /// The scene's contact laws, as values. Linear: the spring–dashpot normal force and,
    /// when friction is on and μ > 0, the tangential spring with a Coulomb cap (its damping
    /// `gamma_t`, or half the normal damping coefficient); capillary bridges with cohesion.
    /// Hertz: the Hertz normal force and, with friction and μ > 0, the Mindlin spring (dry:
    /// the input layer refuses cohesion with it).
    pub fn laws(&self) -> Laws {
        let m = &self.material;
        let friction = self.friction && m.mu > 0.0;
        let model = match m.normal {
            Normal::Linear => {
                let normal = m.linear_dashpot();
                let tangential = friction.then(|| CoulombSpring {
                    kt: m.kt,
                    damping: match m.gamma_t {
                        Some(g) => DampingCoef::Rate(g),
                        None => normal.damping_coef().scaled(0.5),
                    },
                    mu: m.mu,
                });
                Model::Linear { normal, tangential }
            }
            Normal::Hertz(h) => Model::HertzMindlin {
                normal: h.normal(m.normal_clamp),
                tangential: friction.then(|| h.tangential(m.mu)),
            },
        };
        Laws {
            model,
            cohesion: self
                .cohesion
                .map(|l| Capillary::new(l.surface_tension, l.contact_angle, l.lambda_c)),
        }
    }
}
