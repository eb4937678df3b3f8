//! Rigid planar walls on the non-periodic axes, the same for both methods: their velocity,
//! the force of the particles on them, the pressure they hold or the speed imposed on them.
//! What moves a wall is the method's: MD's servo (below), CD's rigid-body wall under `−p A`
//! (`cd::step`).
//!
//! Wall `w = 2k + s` sits on axis `k` at `box.lo[k]` (s = 0) or `box.hi[k]` (s = 1). Its
//! velocity is along its outward normal (positive: the box grows), for both methods.
//!
//! **MD's servo.** A servo wall's inward speed is the smallest of three limits, with the sign
//! of the force error `e = p A − F`:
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

/// MD's wall servo: its gain and limits (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Servo {
    /// Servo gain in (0, 1].
    pub gain: f64,
    /// Largest wall speed, m/s.
    pub max_speed: f64,
    /// `I / (√ρ <d>)`: the strain rate per √p, 1/(s √Pa).
    pub rate_scale: f64,
    /// The stiffness a wall feels per touching particle, N/m (the normal law's, for the
    /// lightest particle: `NormalLaw::stiffness`).
    pub stiffness: f64,
}

/// The six walls (those on periodic axes are inactive).
#[derive(Debug, Clone, PartialEq)]
pub struct Walls {
    /// Velocity along the outward normal (positive: the box grows), m/s.
    pub vel: [f64; 6],
    /// Compressive normal force the particles exert on each wall, N.
    pub force: [f64; 6],
    /// Number of particles touching each wall (MD).
    pub contacts: [u64; 6],
    /// The pressure the moving walls hold, Pa (None: walls fixed).
    pub target: Option<f64>,
    /// Active walls (non-periodic axes).
    pub active: [bool; 6],
    /// Walls moved at an imposed velocity along their outward normal instead of by the
    /// pressure (triaxial loading).
    pub imposed: [Option<f64>; 6],
    /// MD's servo (unused by CD).
    pub servo: Servo,
}

impl Walls {
    /// Walls of a box, at rest, fixed.
    pub fn fixed(sbox: &SimBox) -> Self {
        Self {
            vel: [0.0; 6],
            force: [0.0; 6],
            contacts: [0; 6],
            target: None,
            active: std::array::from_fn(|w| !sbox.periodic[w / 2]),
            imposed: [None; 6],
            servo: Servo::default(),
        }
    }

    /// Walls of a box, at rest, with MD's servo: `rate_scale = I / (√ρ <d>)`, `stiffness` the
    /// stiffness a wall feels per touching particle (see the module doc).
    pub fn new(sbox: &SimBox, gain: f64, max_speed: f64, rate_scale: f64, stiffness: f64) -> Self {
        Self {
            servo: Servo {
                gain,
                max_speed,
                rate_scale,
                stiffness,
            },
            ..Self::fixed(sbox)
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

    /// The velocity of wall w along its axis (+axis positive), m/s.
    #[inline]
    pub fn axis_velocity(&self, w: usize) -> f64 {
        if w % 2 == 0 {
            -self.vel[w]
        } else {
            self.vel[w]
        }
    }

    /// Mean normal stress on wall w (compressive positive), Pa.
    pub fn stress(&self, sbox: &SimBox, w: usize) -> f64 {
        self.force[w] / Self::area(sbox, w)
    }

    /// The stress of every wall, Pa.
    pub fn stresses(&self, sbox: &SimBox) -> [f64; 6] {
        std::array::from_fn(|w| self.stress(sbox, w))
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

    /// Rate of deformation of the box: the largest `|ε̇|` over the axes, 1/s (a rigid drift
    /// of the box does not count).
    pub fn strain_rate(&self, sbox: &SimBox) -> f64 {
        let l = sbox.len();
        let v = self.vel;
        (0..3)
            .map(|k| (v[2 * k] + v[2 * k + 1]).abs() / l[k])
            .fold(0.0, f64::max)
    }

    /// Starts a triaxial loading along `axis`: its two walls move inwards at `speed` m/s
    /// whatever the forces on them; the others hold the pressure.
    pub fn impose_inward(&mut self, axis: usize, speed: f64) {
        self.imposed[2 * axis] = Some(-speed);
        self.imposed[2 * axis + 1] = Some(-speed);
    }

    /// MD's servo: sets the wall velocities from the last forces (a target), the imposed
    /// ones, or zero (fixed).
    pub fn update_servo(&mut self, sbox: &SimBox, dt: f64) {
        let s = self.servo;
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
                s.max_speed
            } else {
                // at a zero target (confinement removed) the wall's own stress sets the rate
                let p_rate = if p > 0.0 {
                    p
                } else {
                    self.force[w].abs() / Self::area(sbox, w)
                };
                let strain = s.rate_scale
                    * p_rate.sqrt()
                    * 0.5
                    * sbox.len()[w / 2]
                    * (e / pa).abs().min(1.0);
                let newton = s.gain * e.abs() / (s.stiffness * self.contacts[w].max(1) as f64 * dt);
                strain.min(newton).min(s.max_speed)
            };
            // inward, along the outward normal
            self.vel[w] = -speed.copysign(e);
        }
    }

    /// MD: moves the walls over one step; returns the largest displacement.
    pub fn advance(&self, sbox: &mut SimBox, dt: f64) -> f64 {
        let mut m = 0.0f64;
        for w in 0..6 {
            if !self.active[w] || self.vel[w] == 0.0 {
                continue;
            }
            let d = self.vel[w] * dt;
            let k = w / 2;
            if w % 2 == 0 {
                sbox.lo[k] -= d;
            } else {
                sbox.hi[k] += d;
            }
            m = m.max(d.abs());
        }
        m
    }
}
