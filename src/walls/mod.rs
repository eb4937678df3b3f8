//! Rigid planar walls on the non-periodic axes, each servo-controlled so that its mean
//! normal stress matches the target pressure.
//!
//! Wall `w = 2k + s` sits on axis `k` at `box.lo[k]` (s = 0) or `box.hi[k]` (s = 1). Its
//! inward speed is the smallest of three limits, with the sign of the force error
//! `e = p A − F`:
//! - a strain rate set by an inertial number I: `ε̇ = I √(p/ρ) / <d> × clamp(e / pA, −1, 1)`,
//!   the wall moving at `ε̇ L / 2`, so that a loose packing compacts quasi-statically;
//! - a relaxed Newton step on the wall force, `g e / (K dt)`, `K = kn × max(1, contacts)`
//!   the stiffness the wall feels, so that a jammed packing does not make it oscillate
//!   (g ≈ dt/tc keeps the correction slower than a wave crossing the sample);
//! - `max_speed`; a wall that touches nothing and must move inward goes at `max_speed`.
//!
//! A zero target (the confinement removed, e.g. sample S6) takes the wall's own stress as the
//! pressure of the strain-rate limit: the wall backs off until nothing pushes it.
//!
//! `F` is an exact global sum, so the walls move by the same bits on any number of ranks.

use crate::domain::SimBox;
use crate::particles::V3;

/// The six walls (those on periodic axes are inactive).
#[derive(Debug, Clone)]
pub struct Walls {
    /// Signed velocity along its axis, m/s.
    pub vel: [f64; 6],
    /// Compressive normal force the particles exert on each wall, N.
    pub force: [f64; 6],
    /// Number of particles touching each wall.
    pub contacts: [u64; 6],
    /// Target pressure, Pa (None: walls fixed).
    pub target: Option<f64>,
    /// Servo gain in (0, 1].
    pub gain: f64,
    /// Largest wall speed, m/s.
    pub max_speed: f64,
    /// Active walls (non-periodic axes).
    pub active: [bool; 6],
    /// `I / (√ρ <d>)`: the strain rate per √p, 1/(s √Pa).
    pub rate_scale: f64,
    /// Walls moved at an imposed signed velocity instead of the servo (triaxial loading).
    pub imposed: [Option<f64>; 6],
}

impl Walls {
    /// Walls of a box, at rest; `rate_scale = I / (√ρ <d>)` (see the module doc).
    pub fn new(sbox: &SimBox, gain: f64, max_speed: f64, rate_scale: f64) -> Self {
        let mut active = [false; 6];
        for w in 0..6 {
            active[w] = !sbox.periodic[w / 2];
        }
        Self {
            vel: [0.0; 6],
            force: [0.0; 6],
            contacts: [0; 6],
            target: None,
            gain,
            max_speed,
            active,
            rate_scale,
            imposed: [None; 6],
        }
    }

    /// Unit normal of wall w pointing out of the box (from a touching particle to the wall).
    pub fn normal(w: usize) -> V3 {
        let mut n = V3::zeros();
        n[w / 2] = if w % 2 == 0 { -1.0 } else { 1.0 };
        n
    }

    /// Distance from a point inside the box to wall w.
    #[inline]
    pub fn distance(sbox: &SimBox, w: usize, x: &V3) -> f64 {
        let ax = w / 2;
        if w % 2 == 0 {
            x[ax] - sbox.lo[ax]
        } else {
            sbox.hi[ax] - x[ax]
        }
    }

    /// Area of wall w, m².
    pub fn area(sbox: &SimBox, w: usize) -> f64 {
        let l = sbox.len();
        let k = w / 2;
        l[(k + 1) % 3] * l[(k + 2) % 3]
    }

    /// Mean normal stress on wall w (compressive positive), Pa.
    pub fn stress(&self, sbox: &SimBox, w: usize) -> f64 {
        self.force[w] / Self::area(sbox, w)
    }

    /// Mean stress over the active walls, Pa (0 when none).
    pub fn mean_stress(&self, sbox: &SimBox) -> f64 {
        let (mut s, mut n) = (0.0, 0);
        for w in 0..6 {
            if self.active[w] {
                s += self.stress(sbox, w);
                n += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            s / n as f64
        }
    }

    /// Largest relative stress error over the active walls.
    pub fn stress_error(&self, sbox: &SimBox, p: f64) -> f64 {
        (0..6)
            .filter(|&w| self.active[w])
            .map(|w| ((self.stress(sbox, w) - p) / p).abs())
            .fold(0.0, f64::max)
    }

    /// Sets the wall velocities from the last forces (servo) or to zero (fixed).
    pub fn update_servo(&mut self, sbox: &SimBox, kn: f64, dt: f64) {
        for w in 0..6 {
            self.vel[w] = 0.0;
            if !self.active[w] {
                continue;
            }
            if let Some(v) = self.imposed[w] {
                self.vel[w] = v;
                continue;
            }
            let Some(p) = self.target else { continue };
            let pa = p * Self::area(sbox, w);
            let e = pa - self.force[w];
            let speed = if self.contacts[w] == 0 && e > 0.0 {
                self.max_speed
            } else {
                // at a zero target (confinement removed) the wall's own stress sets the rate
                let p_rate = if p > 0.0 {
                    p
                } else {
                    self.force[w].abs() / Self::area(sbox, w)
                };
                let strain = self.rate_scale
                    * p_rate.sqrt()
                    * 0.5
                    * sbox.len()[w / 2]
                    * (e / pa).abs().min(1.0);
                let newton = self.gain * e.abs() / (kn * self.contacts[w].max(1) as f64 * dt);
                strain.min(newton).min(self.max_speed)
            };
            let inward = speed.copysign(e);
            // inward is +axis for a lo wall, −axis for a hi wall
            self.vel[w] = if w % 2 == 0 { inward } else { -inward };
        }
    }

    /// Moves the walls over one step; returns the largest displacement.
    pub fn advance(&self, sbox: &mut SimBox, dt: f64) -> f64 {
        let mut m = 0.0f64;
        for w in 0..6 {
            if !self.active[w] || self.vel[w] == 0.0 {
                continue;
            }
            let d = self.vel[w] * dt;
            let k = w / 2;
            if w % 2 == 0 {
                sbox.lo[k] += d;
            } else {
                sbox.hi[k] += d;
            }
            m = m.max(d.abs());
        }
        m
    }
}
