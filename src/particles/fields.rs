//! The per-particle fields, declared once.
//!
//! [`particle_fields!`] is the one list of the fields a particle has, with what each one is
//! for. It is an "X-macro": it hands the list to a generator macro given by name, and every
//! packed form of a particle is generated from it where that form belongs:
//!
//! - the store [`Particles`](super::Particles) (one column per field), its `permute`,
//!   `truncate`, the blank row that `push` fills, the optional columns' switches, and the
//!   records that travel between ranks: the migration record (every column a particle has),
//!   the ghost record (`ghost: true`) and the per-step refresh (`refresh: true`), with their
//!   word counts (`src/particles/mod.rs`);
//! - the checkpoint's particle table, its columns and their reading back with the value
//!   checks (`saved`, `check`; `src/io/h5/table.rs`);
//! - the state file's particle rows (`row`; `ParticleRows::owned`, `src/io/h5/mod.rs`).
//!
//! A macro, not a table of field descriptors: each column keeps its own element type (`p.x`
//! is a `Vec<V3>`, as the kernels index it), and the generated code is straight-line code
//! over typed columns, with no dispatch by field at run time and nothing type-erased; the
//! fields' word counts are constants the compiler folds. A descriptor table would need
//! either one `match` per field per particle or unsafe byte views to reach typed columns,
//! and it could not declare the struct itself.
//!
//! An entry reads
//!
//! ```text
//! /// doc
//! name: Type [optional Variant] { ghost: bool, refresh: bool, saved: S, check: C, row: R },
//! ```
//!
//! - `Type` implements [`Packed`] (its words in a message or a checkpoint column);
//! - `[optional Variant]`: the column exists only when the scene enables it
//!   ([`Optional::Variant`](Optional)); otherwise it takes no memory, no word of any message
//!   and no checkpoint column. Without it the column is always there;
//! - `ghost`: whether a ghost copy carries it (otherwise a ghost holds [`Packed::rest`]);
//!   a migrating particle carries every column it has;
//! - `refresh`: whether the ghosts' copies are refreshed every step (positions, velocities);
//! - `saved`: in which checkpoints the column is: `state` (every method's), `forces` (only
//!   when the checkpoint asks for the last step's forces, MD's), `derived` (never: computed
//!   from the others by [`Particles::derive`](super::Particles::derive));
//! - `check`: the check of a value read back: `valid` ([`Packed::valid`]: floats finite, a
//!   unit quaternion, an index that fits) or `positive` (valid and > 0);
//! - `row`: the state file's particle dataset it fills, `(name, plain)` or `(name, wrapped)`
//!   (a position wrapped into the box on periodic axes), or `()` for none.

use nalgebra::{Quaternion, UnitQuaternion, Vector4};

use super::V3;

/// Calls the generator macro `$gen` with the list of the particle fields (module doc).
macro_rules! particle_fields {
    ($gen:ident) => {
        $gen! {
            /// Global id (stable across ranks, files and reorderings).
            id: u64 { ghost: true, refresh: false, saved: state, check: valid, row: (id, plain) },
            /// Radius, m.
            radius: f64 {
                ghost: true, refresh: false, saved: state, check: positive, row: (radius, plain)
            },
            /// Density, kg/m³.
            density: f64 {
                ghost: true, refresh: false, saved: state, check: positive, row: (density, plain)
            },
            /// Mass, kg (from radius and density).
            mass: f64 { ghost: true, refresh: false, saved: derived, check: valid, row: () },
            /// 1 / mass.
            inv_mass: f64 { ghost: true, refresh: false, saved: derived, check: valid, row: () },
            /// 1 / moment of inertia (2/5 m R²).
            inv_inertia: f64 {
                ghost: true, refresh: false, saved: derived, check: valid, row: ()
            },
            /// Position (unwrapped across periodic axes), m.
            x: $crate::particles::V3 {
                ghost: true, refresh: true, saved: state, check: valid, row: (position, wrapped)
            },
            /// Velocity, m/s.
            v: $crate::particles::V3 {
                ghost: true, refresh: true, saved: state, check: valid, row: (velocity, plain)
            },
            /// Angular velocity, rad/s.
            w: $crate::particles::V3 {
                ghost: true, refresh: true, saved: state, check: valid,
                row: (angular_velocity, plain)
            },
            /// Force of the last step, N (0 on a ghost).
            f: $crate::particles::V3 {
                ghost: false, refresh: false, saved: forces, check: valid, row: ()
            },
            /// Torque of the last step, N·m (0 on a ghost).
            t: $crate::particles::V3 {
                ghost: false, refresh: false, saved: forces, check: valid, row: ()
            },
            /// Liquid held by the particle outside any bridge, quanta of the capillary law
            /// (0 on a ghost; present in a scene whose cohesion law holds liquid).
            film: u64 [optional Film] {
                ghost: false, refresh: false, saved: state, check: valid, row: ()
            },
            /// Orientation, a unit quaternion from the body frame to the lab frame (for
            /// shapes other than spheres).
            orientation: $crate::particles::Quat [optional Orientation] {
                ghost: true, refresh: true, saved: state, check: valid, row: ()
            },
            /// Index of the particle's shape in the scene's list of shapes.
            shape: u32 [optional Shape] {
                ghost: true, refresh: false, saved: state, check: valid, row: ()
            },
        }
    };
}
pub(crate) use particle_fields;

/// A value of a particle column as words: `u64` words in the migration and ghost records
/// and the checkpoint columns, `f64` in the per-step refresh (bit for bit either way).
pub trait Packed: Copy {
    /// Words of one value.
    const WORDS: usize;
    /// What is wrong with a value that is not [`Packed::valid`], for messages.
    const PROBLEM: &'static str;
    /// The value of a new particle at rest, and of a ghost for a column it does not carry.
    fn rest() -> Self;
    /// Appends the value's words.
    fn pack(&self, out: &mut Vec<u64>);
    /// The value from its words (the first [`Packed::WORDS`] of `w`).
    fn unpack(w: &[u64]) -> Self;
    /// Whether the words are a value the store may hold (floats finite, ...).
    fn valid(w: &[u64]) -> bool;
    /// Writes the value into `out` (exactly [`Packed::WORDS`] floats).
    fn pack_f64(&self, out: &mut [f64]);
    /// The value from `w` (exactly [`Packed::WORDS`] floats).
    fn unpack_f64(w: &[f64]) -> Self;
}

impl Packed for u64 {
    const WORDS: usize = 1;
    const PROBLEM: &'static str = "a bad value";
    fn rest() -> Self {
        0
    }
    fn pack(&self, out: &mut Vec<u64>) {
        out.push(*self);
    }
    fn unpack(w: &[u64]) -> Self {
        w[0]
    }
    fn valid(_: &[u64]) -> bool {
        true
    }
    fn pack_f64(&self, out: &mut [f64]) {
        out[0] = f64::from_bits(*self);
    }
    fn unpack_f64(w: &[f64]) -> Self {
        w[0].to_bits()
    }
}

impl Packed for u32 {
    const WORDS: usize = 1;
    const PROBLEM: &'static str = "an index beyond 2^32 - 1";
    fn rest() -> Self {
        0
    }
    fn pack(&self, out: &mut Vec<u64>) {
        out.push(*self as u64);
    }
    fn unpack(w: &[u64]) -> Self {
        w[0] as u32
    }
    fn valid(w: &[u64]) -> bool {
        w[0] <= u32::MAX as u64
    }
    fn pack_f64(&self, out: &mut [f64]) {
        out[0] = f64::from_bits(*self as u64);
    }
    fn unpack_f64(w: &[f64]) -> Self {
        w[0].to_bits() as u32
    }
}

impl Packed for f64 {
    const WORDS: usize = 1;
    const PROBLEM: &'static str = "a non-finite or non-positive value";
    fn rest() -> Self {
        0.0
    }
    fn pack(&self, out: &mut Vec<u64>) {
        out.push(self.to_bits());
    }
    fn unpack(w: &[u64]) -> Self {
        f64::from_bits(w[0])
    }
    fn valid(w: &[u64]) -> bool {
        f64::from_bits(w[0]).is_finite()
    }
    #[inline(always)]
    fn pack_f64(&self, out: &mut [f64]) {
        out[0] = *self;
    }
    #[inline(always)]
    fn unpack_f64(w: &[f64]) -> Self {
        w[0]
    }
}

impl Packed for V3 {
    const WORDS: usize = 3;
    const PROBLEM: &'static str = "a non-finite or non-positive value";
    fn rest() -> Self {
        V3::zeros()
    }
    fn pack(&self, out: &mut Vec<u64>) {
        out.extend(self.iter().map(|c| c.to_bits()));
    }
    fn unpack(w: &[u64]) -> Self {
        V3::new(
            f64::from_bits(w[0]),
            f64::from_bits(w[1]),
            f64::from_bits(w[2]),
        )
    }
    fn valid(w: &[u64]) -> bool {
        w[..3].iter().all(|&c| f64::from_bits(c).is_finite())
    }
    #[inline(always)]
    fn pack_f64(&self, out: &mut [f64]) {
        out.copy_from_slice(self.as_slice());
    }
    #[inline(always)]
    fn unpack_f64(w: &[f64]) -> Self {
        V3::new(w[0], w[1], w[2])
    }
}

/// An orientation: a unit quaternion (its words are `i, j, k, w`).
pub type Quat = UnitQuaternion<f64>;

impl Packed for Quat {
    const WORDS: usize = 4;
    const PROBLEM: &'static str = "an orientation that is not a finite unit quaternion";
    fn rest() -> Self {
        Quat::identity()
    }
    fn pack(&self, out: &mut Vec<u64>) {
        out.extend(self.coords.iter().map(|c| c.to_bits()));
    }
    fn unpack(w: &[u64]) -> Self {
        let c = |k: usize| f64::from_bits(w[k]);
        // the bits as they were: no renormalisation
        Quat::new_unchecked(Quaternion::from(Vector4::new(c(0), c(1), c(2), c(3))))
    }
    fn valid(w: &[u64]) -> bool {
        let c: [f64; 4] = std::array::from_fn(|k| f64::from_bits(w[k]));
        let n2: f64 = c.iter().map(|x| x * x).sum();
        c.iter().all(|x| x.is_finite()) && (n2 - 1.0).abs() <= 1e-10
    }
    #[inline(always)]
    fn pack_f64(&self, out: &mut [f64]) {
        out.copy_from_slice(self.coords.as_slice());
    }
    #[inline(always)]
    fn unpack_f64(w: &[f64]) -> Self {
        Quat::new_unchecked(Quaternion::from(Vector4::new(w[0], w[1], w[2], w[3])))
    }
}

/// The storage of one column: a `Vec` for a column every particle has, an [`OptColumn`]
/// for an optional one; the generated code treats both alike.
pub trait Column<T: Copy> {
    /// Whether the column exists (always, for a `Vec`).
    fn on(&self) -> bool;
    /// Appends `v` when the column exists.
    fn grow(&mut self, v: T);
    /// Reorders by `perm` (new index k holds old index perm[k]).
    fn reorder(&mut self, perm: &[usize]);
    /// Keeps the first `n` values.
    fn cut(&mut self, n: usize);
}

fn reorder<T: Copy>(v: &mut Vec<T>, perm: &[usize]) {
    let old = std::mem::take(v);
    v.extend(perm.iter().map(|&i| old[i]));
}

impl<T: Copy> Column<T> for Vec<T> {
    #[inline(always)]
    fn on(&self) -> bool {
        true
    }
    #[inline(always)]
    fn grow(&mut self, v: T) {
        self.push(v);
    }
    fn reorder(&mut self, perm: &[usize]) {
        reorder(self, perm);
    }
    fn cut(&mut self, n: usize) {
        self.truncate(n);
    }
}

/// An optional column: absent (no memory) until [`OptColumn::enable`]; then one value per
/// particle, read and written as a slice.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OptColumn<T> {
    on: bool,
    data: Vec<T>,
}

impl<T: Copy> OptColumn<T> {
    /// Makes the column exist, `value` for each of the `n` particles there are (nothing if
    /// it exists already).
    pub fn enable(&mut self, n: usize, value: T) {
        if !self.on {
            self.on = true;
            self.data = vec![value; n];
        }
    }
}

impl<T: Copy> Column<T> for OptColumn<T> {
    #[inline(always)]
    fn on(&self) -> bool {
        self.on
    }
    fn grow(&mut self, v: T) {
        if self.on {
            self.data.push(v);
        }
    }
    fn reorder(&mut self, perm: &[usize]) {
        if self.on {
            reorder(&mut self.data, perm);
        }
    }
    fn cut(&mut self, n: usize) {
        self.data.truncate(n);
    }
}

impl<T> std::ops::Deref for OptColumn<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.data
    }
}

impl<T> std::ops::DerefMut for OptColumn<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.data
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<T: Packed + PartialEq + std::fmt::Debug>(v: T) {
        let mut w = Vec::new();
        v.pack(&mut w);
        assert_eq!(w.len(), T::WORDS);
        assert!(T::valid(&w));
        assert_eq!(T::unpack(&w), v);
        let mut f = vec![0.0; T::WORDS];
        v.pack_f64(&mut f);
        assert_eq!(T::unpack_f64(&f), v);
    }

    #[test]
    fn values_survive_their_words_bit_for_bit() {
        round_trip(u64::MAX);
        round_trip(7u32);
        round_trip(-0.0f64);
        round_trip(V3::new(1e-300, -2.5, f64::MIN_POSITIVE));
        round_trip(Quat::from_euler_angles(0.3, -1.2, 2.0));
        assert!(!f64::valid(&[f64::NAN.to_bits()]));
        assert!(!u32::valid(&[1 << 32]));
        assert!(!Quat::valid(&[2.0f64.to_bits(), 0, 0, 0]));
    }

    #[test]
    fn an_optional_column_is_empty_until_enabled() {
        let mut c = OptColumn::<u64>::default();
        c.grow(3);
        assert!(!c.on() && c.is_empty());
        c.enable(2, 5);
        c.grow(6);
        c.reorder(&[2, 0]);
        assert_eq!(&c[..], &[6, 5]);
        c.cut(1);
        assert_eq!(&c[..], &[6]);
    }
}
