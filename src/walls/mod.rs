//! Rigid planar walls on the non-periodic axes, each servo-controlled so that its mean
//! normal stress matches the target pressure.
//!
//! Wall `w = 2k + s` sits on axis `k` at `box.lo[k]` (s = 0) or `box.hi[k]` (s = 1). The
//! servo is a relaxed Newton step on the wall force: each step the wall moves inward by
//! `g (p A − F) / K`, `K = kn × max(1, contacts on the wall)` the stiffness the wall feels,
//! capped at `max_speed × dt`. `F` is an exact global sum, so the walls move by the same
//! bits on any number of ranks.

use crate::domain::SimBox;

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
}

impl Walls {
    /// Walls of a box, at rest.
    pub fn new(sbox: &SimBox, gain: f64, max_speed: f64) -> Self {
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
            let Some(p) = self.target else { continue };
            let stiff = kn * (self.contacts[w].max(1) as f64);
            let mut step = self.gain * (p * Self::area(sbox, w) - self.force[w]) / stiff;
            let cap = self.max_speed * dt;
            step = step.clamp(-cap, cap);
            // inward is +axis for a lo wall, −axis for a hi wall
            self.vel[w] = if w % 2 == 0 { step / dt } else { -step / dt };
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
