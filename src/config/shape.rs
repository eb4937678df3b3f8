//! The `[shape]` table: spheres (the default) or convex polyhedra (contact dynamics only).

use super::schema::ShapeIn;
use super::{Checker, InputError, Method};
use crate::geometry::polyhedron::{Shape, ShapeError, MAX_FEATURES};

/// The particles' shape.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeSpec {
    /// Spheres.
    Sphere,
    /// Convex polyhedra: `prototypes` shapes, each the hull of `vertices` random points on
    /// the ellipsoid of semi-axes `axes` (or one regular `solid`), each particle one of them
    /// at random, turned at random (uniform on the rotations), from `seed`. A particle's
    /// `radius` is its shape's circumscribed radius.
    Polyhedra {
        /// Points per random hull.
        vertices: usize,
        /// Semi-axes of the ellipsoid (the largest scaled to 1).
        axes: [f64; 3],
        /// How many distinct shapes.
        prototypes: usize,
        /// A regular solid instead of random hulls.
        solid: Option<Solid>,
        /// Seed of the shapes, the shape of each particle and its orientation.
        seed: u64,
        /// The shapes, built once when the input is checked (every rank builds the same
        /// table from the seed).
        table: std::sync::Arc<Vec<Shape>>,
    },
}

/// A regular solid (tests, hard cases).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solid {
    /// A cube.
    Cube,
    /// A regular tetrahedron.
    Tetrahedron,
    /// A regular octahedron.
    Octahedron,
}

impl ShapeSpec {
    /// The table of shapes (none for spheres).
    pub fn shapes(&self) -> std::sync::Arc<Vec<Shape>> {
        match self {
            ShapeSpec::Sphere => Default::default(),
            ShapeSpec::Polyhedra { table, .. } => table.clone(),
        }
    }

    /// Whether the particles are polyhedra.
    pub fn is_polyhedra(&self) -> bool {
        matches!(self, ShapeSpec::Polyhedra { .. })
    }
}

/// The `[shape]` table, checked against the method and the effects.
pub(super) fn shape(
    c: &Checker,
    method: Method,
    cohesion: bool,
    default_seed: u64,
    s: Option<&ShapeIn>,
) -> Result<ShapeSpec, InputError> {
    let Some(s) = s else {
        return Ok(ShapeSpec::Sphere);
    };
    match s.kind.as_str() {
        "sphere" => {
            absent(
                c,
                &[
                    ("vertices", s.vertices.is_some()),
                    ("axes", s.axes.is_some()),
                    ("prototypes", s.prototypes.is_some()),
                    ("solid", s.solid.is_some()),
                    ("seed", s.seed.is_some()),
                ],
                "is a key of polyhedra: allowed with shape.kind = \"polyhedron\"",
            )?;
            return Ok(ShapeSpec::Sphere);
        }
        "polyhedron" => {}
        k => {
            return Err(c.err(
                "shape.kind",
                format!("unknown shape \"{k}\"; allowed: \"sphere\", \"polyhedron\""),
            ))
        }
    }
    if method != Method::Cd {
        return Err(c.err(
            "shape.kind",
            "polyhedra are rigid bodies of contact dynamics: allowed with method = \"cd\" (MD has spheres only)",
        ));
    }
    if cohesion {
        return Err(c.err(
            "shape.kind",
            "capillary bridges between polyhedra are not modelled: allowed with effects.cohesion = false",
        ));
    }
    let solid = match s.solid.as_deref() {
        None => None,
        Some("cube") => Some(Solid::Cube),
        Some("tetrahedron") => Some(Solid::Tetrahedron),
        Some("octahedron") => Some(Solid::Octahedron),
        Some(o) => {
            return Err(c.err(
                "shape.solid",
                format!(
                    "unknown solid \"{o}\"; allowed: \"cube\", \"tetrahedron\", \"octahedron\""
                ),
            ))
        }
    };
    if solid.is_some() {
        absent(
            c,
            &[
                ("vertices", s.vertices.is_some()),
                ("axes", s.axes.is_some()),
                ("prototypes", s.prototypes.is_some()),
            ],
            "is a key of random polyhedra: not allowed with shape.solid",
        )?;
    }
    let vertices = s.vertices.unwrap_or(20);
    if !(4..=MAX_FEATURES as u64 / 3).contains(&vertices) {
        return Err(c.err(
            "shape.vertices",
            format!(
                "must be an integer in [4, {}] (points of each random hull), got {vertices}",
                MAX_FEATURES / 3
            ),
        ));
    }
    let axes = s.axes.unwrap_or([1.0; 3]);
    if axes.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(c.err(
            "shape.axes",
            format!("must be three finite numbers > 0 (the ellipsoid's semi-axes), got {axes:?}"),
        ));
    }
    let top = axes.iter().cloned().fold(0.0, f64::max);
    let axes = axes.map(|a| a / top);
    if axes.iter().any(|&a| a < 0.05) {
        return Err(c.err(
            "shape.axes",
            format!("{axes:?} (scaled to a largest of 1): a semi-axis below 0.05 of the largest makes shapes too flat to resolve; allowed: ratios >= 0.05"),
        ));
    }
    let prototypes = s.prototypes.unwrap_or(64);
    if !(1..=4096).contains(&prototypes) {
        return Err(c.err(
            "shape.prototypes",
            format!("must be an integer in [1, 4096], got {prototypes}"),
        ));
    }
    let vertices = vertices as usize;
    let prototypes = if solid.is_some() {
        1
    } else {
        prototypes as usize
    };
    let seed = s.seed.unwrap_or(default_seed);
    // the shapes themselves: a seed that gives a degenerate hull is refused here
    let table = build(vertices, axes, prototypes, solid, seed).map_err(|e| {
        c.err(
            "shape.vertices",
            format!("a random hull failed ({e}); allowed: another shape.seed or more vertices"),
        )
    })?;
    Ok(ShapeSpec::Polyhedra {
        vertices,
        axes,
        prototypes,
        solid,
        seed,
        table: std::sync::Arc::new(table),
    })
}

/// The table of `prototypes` random hulls of `vertices` points on the ellipsoid `axes`
/// from `seed`, or the one `solid`.
fn build(
    vertices: usize,
    axes: [f64; 3],
    prototypes: usize,
    solid: Option<Solid>,
    seed: u64,
) -> Result<Vec<Shape>, ShapeError> {
    match solid {
        Some(s) => Ok(vec![match s {
            Solid::Cube => Shape::cube(),
            Solid::Tetrahedron => Shape::tetrahedron(),
            Solid::Octahedron => Shape::octahedron(),
        }]),
        None => (0..prototypes as u64)
            .map(|k| Shape::random(vertices, axes, seed.wrapping_mul(1_000_003).wrapping_add(k)))
            .collect(),
    }
}

/// Refuses the first key of `[shape]` that is set, with `why`.
fn absent(c: &Checker, keys: &[(&str, bool)], why: &str) -> Result<(), InputError> {
    match keys.iter().find(|k| k.1) {
        Some((k, _)) => Err(c.err(&format!("shape.{k}"), why)),
        None => Ok(()),
    }
}
