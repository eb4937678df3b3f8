//! The particle store: one Vec per quantity (structure of arrays), owned particles only for
//! now (the domain-decomposition layer appends ghosts after them).

pub mod generate;
pub mod stress;

use nalgebra::Vector3;

/// 3-vector of f64.
pub type V3 = Vector3<f64>;

/// Spheres with translation and rotation.
#[derive(Debug, Clone, Default)]
pub struct Particles {
    /// Global id (stable across ranks, files and reorderings).
    pub id: Vec<u64>,
    /// Radius, m.
    pub radius: Vec<f64>,
    /// Density, kg/m³.
    pub density: Vec<f64>,
    /// Mass, kg.
    pub mass: Vec<f64>,
    /// 1 / mass.
    pub inv_mass: Vec<f64>,
    /// 1 / moment of inertia (2/5 m R²).
    pub inv_inertia: Vec<f64>,
    /// Position (unwrapped across periodic axes), m.
    pub x: Vec<V3>,
    /// Velocity, m/s.
    pub v: Vec<V3>,
    /// Angular velocity, rad/s.
    pub w: Vec<V3>,
    /// Force of the last step, N.
    pub f: Vec<V3>,
    /// Torque of the last step, N·m.
    pub t: Vec<V3>,
    /// Liquid held by the particle outside any bridge, quanta of the capillary law (0 in a
    /// dry scene).
    pub film: Vec<u64>,
}

impl Particles {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Appends a sphere at rest.
    pub fn push(&mut self, id: u64, radius: f64, density: f64, x: V3) {
        let mass = density * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        self.id.push(id);
        self.radius.push(radius);
        self.density.push(density);
        self.mass.push(mass);
        self.inv_mass.push(1.0 / mass);
        self.inv_inertia.push(1.0 / (0.4 * mass * radius * radius));
        self.x.push(x);
        self.v.push(V3::zeros());
        self.w.push(V3::zeros());
        self.f.push(V3::zeros());
        self.t.push(V3::zeros());
        self.film.push(0);
    }

    /// Reorders every array by `perm` (new index k holds old index perm[k]).
    pub fn permute(&mut self, perm: &[usize]) {
        fn apply<T: Copy>(v: &mut Vec<T>, perm: &[usize]) {
            let old = std::mem::take(v);
            v.extend(perm.iter().map(|&i| old[i]));
        }
        apply(&mut self.id, perm);
        apply(&mut self.radius, perm);
        apply(&mut self.density, perm);
        apply(&mut self.mass, perm);
        apply(&mut self.inv_mass, perm);
        apply(&mut self.inv_inertia, perm);
        apply(&mut self.x, perm);
        apply(&mut self.v, perm);
        apply(&mut self.w, perm);
        apply(&mut self.f, perm);
        apply(&mut self.t, perm);
        apply(&mut self.film, perm);
    }

    /// Keeps the first `n` particles (drops the ghosts that follow the owned ones).
    pub fn truncate(&mut self, n: usize) {
        self.id.truncate(n);
        self.radius.truncate(n);
        self.density.truncate(n);
        self.mass.truncate(n);
        self.inv_mass.truncate(n);
        self.inv_inertia.truncate(n);
        self.x.truncate(n);
        self.v.truncate(n);
        self.w.truncate(n);
        self.f.truncate(n);
        self.t.truncate(n);
        self.film.truncate(n);
    }

    /// Smallest and largest radius (0, 0 when empty).
    pub fn radius_range(&self) -> (f64, f64) {
        let mut lo = f64::INFINITY;
        let mut hi = 0.0f64;
        for &r in &self.radius {
            lo = lo.min(r);
            hi = hi.max(r);
        }
        if self.is_empty() {
            (0.0, 0.0)
        } else {
            (lo, hi)
        }
    }

    /// Smallest mass (infinite when empty).
    pub fn min_mass(&self) -> f64 {
        self.mass.iter().copied().fold(f64::INFINITY, f64::min)
    }

    /// Total solid volume, m³, summed in id order.
    pub fn solid_volume(&self) -> f64 {
        let mut acc = crate::exact::ExactSum::new();
        for &r in &self.radius {
            acc.add(4.0 / 3.0 * std::f64::consts::PI * r * r * r);
        }
        acc.value()
    }
}
