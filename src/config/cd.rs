//! The `[cd]` table of a contact-dynamics input, and the MD-only keys refused with it.

use super::schema::Input;
use super::{Checker, InputError, Method};

/// The contact-dynamics settings of a scene (`[cd]`), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CdSettings {
    /// Time step, s.
    pub dt: f64,
    /// θ of the scheme.
    pub theta: f64,
    /// Alert distance, m (None: 1e-3 of the smallest diameter).
    pub alert: Option<f64>,
    /// Share of an existing overlap removed per step, in [0, 1].
    pub push_out: f64,
    /// Largest velocity at which an overlap is pushed out, m/s (None: the bound
    /// `max_interpenetration × d_min` per 50 steps).
    pub recovery: Option<f64>,
    /// Overlap left alone, m: only what exceeds it is pushed out (None: a fifth of the
    /// bound `max_interpenetration × d_min`).
    pub slop: Option<f64>,
    /// Largest interpenetration a stage may reach, over the smallest diameter.
    pub max_interpenetration: f64,
    /// Solver settings (tolerance, criterion, sweep cap, check and exchange intervals).
    pub solver: crate::cd::nlgs::Settings,
    /// Mass of a stress-controlled wall, kg (None: a layer of particles, the total mass ×
    /// the mean diameter / the cube root of the initial box volume).
    pub wall_mass: Option<f64>,
    /// Speed cap of a stress-controlled wall, in steps of the pressure's push `p A dt / M`.
    pub wall_overshoot: f64,
    /// Times a step that reaches the sweep cap is redone as two half steps.
    pub max_halvings: u32,
    /// Times a step whose solve moved a body faster than its detection allowed for is
    /// detected and solved again.
    pub max_redetections: u32,
    /// The largest overlap a contact may gain in a step beyond its anticipated gap, over
    /// the smallest diameter (None: the default of the scene's shapes).
    pub max_violation: Option<f64>,
    /// The largest second-order term a step's rotations leave out of a contact point's
    /// gap, over the smallest diameter (None: the default; polyhedra only).
    pub max_turn_error: Option<f64>,
}

/// The `[cd]` table: required with method = "cd", refused otherwise, and the MD-only
/// tables and keys refused with it.
pub(super) fn cd_settings(
    c: &Checker,
    method: Method,
    inp: &Input,
) -> Result<Option<CdSettings>, InputError> {
    use crate::cd::nlgs::{Criterion, Order, Settings};
    if method == Method::Md {
        if inp.cd.is_some() {
            return Err(c.err(
                "cd",
                "the [cd] table belongs to method = \"cd\"; this input has method = \"md\" (its settings are in [md])",
            ));
        }
        return Ok(None);
    }
    if inp.md.is_some() {
        return Err(c.err(
            "md",
            "the [md] table belongs to method = \"md\"; a contact-dynamics input has a [cd] table instead",
        ));
    }
    if inp.effects.cohesion {
        return Err(c.err(
            "effects.cohesion",
            "capillary cohesion is available with method = \"md\" only (the wet samples S6 and S7 are MD); allowed with \"cd\": false",
        ));
    }
    for (k, set) in [
        ("servo_gain", inp.walls.servo_gain.is_some()),
        ("inertial_number", inp.walls.inertial_number.is_some()),
    ] {
        if set {
            return Err(c.err(
                &format!("walls.{k}"),
                "belongs to MD's wall servo; in contact dynamics a stress-controlled wall is a rigid body under the force p A (its mass is cd.wall_mass); allowed in [walls] with \"cd\": `friction` and `max_speed`",
            ));
        }
    }
    let Some(t) = &inp.cd else {
        return Err(c.err(
            "cd",
            "is required with method = \"cd\": a [cd] table with at least `dt`, the time step in s",
        ));
    };
    let dt = c.positive(
        "cd.dt",
        c.required(
            "cd.dt",
            t.dt,
            "with method = \"cd\": the time step in s, a number > 0",
        )?,
    )?;
    let theta = t.theta.unwrap_or(1.0);
    if !(0.5..=1.0).contains(&theta) {
        return Err(c.err("cd.theta", format!("must be in [0.5, 1], got {theta}")));
    }
    let alert = t.alert.map(|a| c.non_negative("cd.alert", a)).transpose()?;
    let push_out = t.push_out.unwrap_or(1.0);
    if !(0.0..=1.0).contains(&push_out) {
        return Err(c.err(
            "cd.push_out",
            format!("must be in [0, 1] (the share of an overlap removed per step), got {push_out}"),
        ));
    }
    let recovery = t
        .recovery_velocity
        .map(|v| c.positive("cd.recovery_velocity", v))
        .transpose()?;
    let slop = t
        .allowed_overlap
        .map(|v| c.non_negative("cd.allowed_overlap", v))
        .transpose()?;
    let max_interpenetration = c.positive(
        "cd.max_interpenetration",
        t.max_interpenetration.unwrap_or(1e-3),
    )?;
    let tolerance = t.tolerance.unwrap_or(1e-4);
    if !(tolerance.is_finite() && tolerance > 0.0 && tolerance < 1.0) {
        return Err(c.err(
            "cd.tolerance",
            format!("must be in (0, 1), got {tolerance}"),
        ));
    }
    let criterion = match t.criterion.as_deref().unwrap_or("residual") {
        "residual" => Criterion::Residual,
        "change" => Criterion::Change,
        "both" => Criterion::Both,
        "max" => Criterion::Max,
        "quad" => Criterion::Quad,
        "maxm" => Criterion::Maxm,
        o => {
            return Err(c.err(
                "cd.criterion",
                format!(
                "unknown criterion \"{o}\"; allowed: \"residual\", \"change\", \"both\", \"max\", \"quad\", \"maxm\""
            ),
            ))
        }
    };
    let order = match t.sweep.as_deref().unwrap_or("list") {
        "list" => Order::List,
        "slabs" => Order::Slabs,
        o => {
            return Err(c.err(
                "cd.sweep",
                format!("unknown sweep order \"{o}\"; allowed: \"list\", \"slabs\""),
            ))
        }
    };
    let count = |k: &str, v: Option<u64>, d: u64| -> Result<usize, InputError> {
        let v = v.unwrap_or(d);
        if v == 0 || v > u32::MAX as u64 {
            return Err(c.err(
                &format!("cd.{k}"),
                format!("must be an integer in [1, {}], got {v}", u32::MAX),
            ));
        }
        Ok(v as usize)
    };
    let solver = Settings {
        tolerance,
        max_sweeps: count("max_sweeps", t.max_sweeps, 10_000)?,
        check_every: count("check_every", t.check_every, 10)?,
        criterion,
        exchange_every: count("exchange_every", t.exchange_every, 1)?,
        order,
        max_violation: f64::INFINITY,
    };
    let wall_mass = t
        .wall_mass
        .map(|m| c.positive("cd.wall_mass", m))
        .transpose()?;
    let wall_overshoot = c.positive("cd.wall_overshoot", t.wall_overshoot.unwrap_or(3.0))?;
    let max_halvings = t.max_halvings.unwrap_or(3);
    if max_halvings > 20 {
        return Err(c.err(
            "cd.max_halvings",
            format!("must be an integer in [0, 20] (a step is halved at most that many times, down to dt / 2^20), got {max_halvings}"),
        ));
    }
    let max_redetections = t.max_redetections.unwrap_or(3);
    if max_redetections > 20 {
        return Err(c.err(
            "cd.max_redetections",
            format!("must be an integer in [0, 20] (how many times a step may be detected again), got {max_redetections}"),
        ));
    }
    let max_violation = t
        .max_violation
        .map(|v| c.positive("cd.max_violation", v))
        .transpose()?;
    let max_turn_error = t
        .max_turn_error
        .map(|v| c.positive("cd.max_turn_error", v))
        .transpose()?;
    Ok(Some(CdSettings {
        dt,
        theta,
        alert,
        push_out,
        recovery,
        slop,
        max_interpenetration,
        solver,
        wall_mass,
        wall_overshoot,
        max_halvings: max_halvings as u32,
        max_redetections: max_redetections as u32,
        max_violation,
        max_turn_error,
    }))
}
