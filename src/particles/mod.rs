//! The particle store: one column per field (structure of arrays), owned particles first,
//! then the ghosts the domain-decomposition layer appends after them.
//!
//! The fields are declared once, in [`fields::particle_fields!`]; the store, its records
//! for migration, ghosts and the per-step refresh are generated from that list here, the
//! checkpoint's particle table and the state file's rows in `io::h5`.

pub mod fields;
pub mod generate;
pub mod stress;

use nalgebra::Vector3;

pub use fields::{Column, OptColumn, Packed, Quat};

/// 3-vector of f64.
pub type V3 = Vector3<f64>;

/// The store's generator (see [`fields`]).
macro_rules! store {
    ($(
        $(#[$doc:meta])*
        $name:ident : $ty:ty $([optional $var:ident])? {
            ghost: $ghost:literal, refresh: $refresh:literal, saved: $saved:ident,
            check: $check:ident, row: $row:tt $(,)?
        }
    ),* $(,)?) => {
        /// The optional columns: each absent (no memory, no word in any message, no
        /// checkpoint column) unless the scene enables it ([`Particles::enable`]).
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum Optional {
            $($(
                #[doc = concat!("The column `", stringify!($name), "`.")]
                $var,
            )?)*
        }

        impl Optional {
            /// Every optional column.
            pub const ALL: &'static [Optional] = &[$($(Optional::$var,)?)*];

            /// The column's name (its field, and its checkpoint column).
            pub fn name(self) -> &'static str {
                match self {
                    $($(Optional::$var => stringify!($name),)?)*
                }
            }
        }

        /// Spheres with translation and rotation (and, when enabled, the optional columns).
        /// Every column holds one value per particle; an optional column is empty while
        /// absent.
        #[derive(Debug, Clone, Default, PartialEq)]
        pub struct Particles {
            $(
                $(#[$doc])*
                pub $name: column_type!($ty $(, $var)?),
            )*
        }

        impl Particles {
            /// Appends a particle whose every column holds its [`Packed::rest`] value (fill
            /// it in, then [`Particles::derive`]).
            pub fn push_blank(&mut self) {
                $(self.$name.grow(<$ty as Packed>::rest());)*
            }

            /// Reorders every column by `perm` (new index k holds old index perm[k]).
            pub fn permute(&mut self, perm: &[usize]) {
                $(self.$name.reorder(perm);)*
            }

            /// Keeps the first `n` particles (drops the ghosts that follow the owned ones).
            pub fn truncate(&mut self, n: usize) {
                $(self.$name.cut(n);)*
            }

            /// Makes the optional column `c` exist, at its rest value for the particles
            /// there are (nothing when it exists already).
            pub fn enable(&mut self, c: Optional) {
                let n = self.len();
                match c {
                    $($(Optional::$var => self.$name.enable(n, <$ty as Packed>::rest()),)?)*
                }
            }

            /// Whether the optional column `c` exists.
            pub fn has(&self, c: Optional) -> bool {
                match c {
                    $($(Optional::$var => self.$name.on(),)?)*
                }
            }

            /// The optional columns that exist, one bit each (bit `c as u32`).
            pub fn optional_mask(&self) -> u64 {
                let mut m = 0;
                $($(
                    if self.$name.on() {
                        m |= 1 << (Optional::$var as u32);
                    }
                )?)*
                m
            }

            /// Words of a migrating particle: every column it has.
            pub fn record_words(&self) -> usize {
                0 $(+ if self.$name.on() { <$ty as Packed>::WORDS } else { 0 })*
            }

            /// Words of a ghost copy: the columns a ghost carries.
            pub fn ghost_words(&self) -> usize {
                0 $(+ if $ghost && self.$name.on() { <$ty as Packed>::WORDS } else { 0 })*
            }

            /// Numbers of the per-step refresh of a ghost: the columns refreshed every step.
            pub fn refresh_words(&self) -> usize {
                0 $(+ if $refresh && self.$name.on() { <$ty as Packed>::WORDS } else { 0 })*
            }

            /// Appends the migration record of particle `i` ([`Particles::record_words`]
            /// words, bit for bit).
            pub fn put_record(&self, i: usize, out: &mut Vec<u64>) {
                $(
                    if self.$name.on() {
                        self.$name[i].pack(out);
                    }
                )*
            }

            /// Appends the particle of a migration record; returns the words it took.
            pub fn push_record(&mut self, w: &[u64]) -> usize {
                let mut o = 0;
                $(
                    if self.$name.on() {
                        self.$name.grow(<$ty as Packed>::unpack(&w[o..]));
                        o += <$ty as Packed>::WORDS;
                    }
                )*
                o
            }

            /// Appends the ghost record of particle `i` ([`Particles::ghost_words`] words).
            pub fn put_ghost(&self, i: usize, out: &mut Vec<u64>) {
                $(
                    if $ghost && self.$name.on() {
                        self.$name[i].pack(out);
                    }
                )*
            }

            /// Appends a ghost from its record (the columns a ghost does not carry at their
            /// rest value); returns the words it took.
            pub fn push_ghost(&mut self, w: &[u64]) -> usize {
                let mut o = 0;
                $(
                    if $ghost && self.$name.on() {
                        self.$name.grow(<$ty as Packed>::unpack(&w[o..]));
                        o += <$ty as Packed>::WORDS;
                    } else {
                        self.$name.grow(<$ty as Packed>::rest());
                    }
                )*
                o
            }

            /// Writes the refreshed columns of the particles `list` into `out`,
            /// [`Particles::refresh_words`] numbers each, in the order of `list`.
            #[inline]
            pub fn pack_refresh(&self, list: &[u32], out: &mut [f64]) {
                let width = self.refresh_words();
                #[allow(non_camel_case_types)]
                struct Cols<'a> {
                    $($name: Option<&'a [$ty]>,)*
                }
                let c = Cols {
                    $($name: if $refresh && self.$name.on() { Some(&self.$name[..]) } else { None },)*
                };
                for (q, &i) in list.iter().enumerate() {
                    let i = i as usize;
                    let o = &mut out[width * q..width * (q + 1)];
                    let mut k = 0;
                    $(
                        if let Some(col) = c.$name {
                            col[i].pack_f64(&mut o[k..k + <$ty as Packed>::WORDS]);
                            k += <$ty as Packed>::WORDS;
                        }
                    )*
                    debug_assert_eq!(k, width);
                }
            }

            /// Sets the refreshed columns of the ghosts `first..` from `w` (what
            /// [`Particles::pack_refresh`] wrote on the owners' rank).
            #[inline]
            pub fn unpack_refresh(&mut self, first: usize, w: &[f64]) {
                let width = self.refresh_words();
                #[allow(non_camel_case_types)]
                struct Cols<'a> {
                    $($name: Option<&'a mut [$ty]>,)*
                }
                let mut c = Cols {
                    $($name: if $refresh && self.$name.on() {
                        Some(&mut self.$name[..])
                    } else {
                        None
                    },)*
                };
                for (q, o) in w.chunks_exact(width).enumerate() {
                    let g = first + q;
                    let mut k = 0;
                    $(
                        if let Some(col) = &mut c.$name {
                            col[g] = <$ty as Packed>::unpack_f64(&o[k..k + <$ty as Packed>::WORDS]);
                            k += <$ty as Packed>::WORDS;
                        }
                    )*
                    debug_assert_eq!(k, width);
                }
            }

            /// Copies the refreshed columns of particle `i` to particle `g` (a periodic image
            /// on the same rank).
            #[inline]
            pub fn copy_refresh(&mut self, i: usize, g: usize) {
                $(
                    if $refresh && self.$name.on() {
                        self.$name[g] = self.$name[i];
                    }
                )*
            }
        }
    };
}

/// A column's storage: a `Vec` for a column every particle has, an [`OptColumn`] for an
/// optional one.
macro_rules! column_type {
    ($t:ty) => {
        Vec<$t>
    };
    ($t:ty, $var:ident) => {
        OptColumn<$t>
    };
}

fields::particle_fields!(store);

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
        let i = self.len();
        self.push_blank();
        self.id[i] = id;
        self.radius[i] = radius;
        self.density[i] = density;
        self.x[i] = x;
        self.derive(i);
    }

    /// Sets the derived columns of particle `i` (mass, 1/m, 1/I of a solid sphere) from its
    /// radius and density.
    pub fn derive(&mut self, i: usize) {
        let (radius, density) = (self.radius[i], self.density[i]);
        let mass = density * 4.0 / 3.0 * std::f64::consts::PI * radius.powi(3);
        self.mass[i] = mass;
        self.inv_mass[i] = 1.0 / mass;
        self.inv_inertia[i] = 1.0 / (0.4 * mass * radius * radius);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Three spheres in motion, with the optional columns `with`.
    pub(crate) fn moving(with: &[Optional]) -> Particles {
        let mut p = Particles::default();
        for &c in with {
            p.enable(c);
        }
        for k in 0..3u64 {
            let i = p.len();
            let s = k as f64;
            p.push(10 + k, 1e-3 * (1.0 + s), 2600.0, V3::new(s, 2.0 * s, -s));
            p.v[i] = V3::new(0.1 * s, 0.2, -0.3);
            p.w[i] = V3::new(-s, 1.5, 3.0);
            p.f[i] = V3::new(1e-6, s, 0.0);
            p.t[i] = V3::new(0.0, 0.0, 1e-9 * s);
            if p.has(Optional::Film) {
                p.film[i] = 100 + k;
            }
            if p.has(Optional::Orientation) {
                p.orientation[i] = Quat::from_euler_angles(0.1 * s, -0.7, 1.0 + s);
            }
            if p.has(Optional::Shape) {
                p.shape[i] = 2 * k as u32 + 1;
            }
        }
        p
    }

    #[test]
    fn a_dry_sphere_store_has_no_optional_column_and_the_words_of_before() {
        let p = moving(&[]);
        for &c in Optional::ALL {
            assert!(!p.has(c), "{}", c.name());
        }
        assert!(p.film.is_empty() && p.orientation.is_empty() && p.shape.is_empty());
        assert_eq!(p.optional_mask(), 0);
        // id, radius, density, mass, 1/m, 1/I, x, v, w, f, t
        assert_eq!(p.record_words(), 21);
        assert_eq!(p.ghost_words(), 15);
        assert_eq!(p.refresh_words(), 9);
        let mut w = Vec::new();
        p.put_record(1, &mut w);
        assert_eq!(w.len(), 21);
        assert_eq!(w[0], 11);
        assert_eq!(f64::from_bits(w[6]), 1.0);
        assert_eq!(f64::from_bits(w[20]), 1e-9);
    }

    #[test]
    fn optional_columns_cost_their_words_only_when_enabled() {
        let p = moving(&[Optional::Film]);
        assert_eq!(
            (p.record_words(), p.ghost_words(), p.refresh_words()),
            (22, 15, 9)
        );
        let p = moving(Optional::ALL);
        assert_eq!(p.optional_mask(), 0b111);
        // + film 1, orientation 4, shape 1; a ghost carries the orientation and the shape,
        // the refresh the orientation
        assert_eq!(p.record_words(), 27);
        assert_eq!(p.ghost_words(), 20);
        assert_eq!(p.refresh_words(), 13);
        assert_eq!(p.film.len(), 3);
        assert_eq!(p.orientation.len(), 3);
        // enabling again changes nothing
        let mut q = p.clone();
        q.enable(Optional::Film);
        assert_eq!(q, p);
    }

    #[test]
    fn push_permute_truncate_keep_every_column_in_step() {
        let mut p = moving(Optional::ALL);
        p.permute(&[2, 0]);
        assert_eq!(p.id, vec![12, 10]);
        assert_eq!(&p.film[..], &[102, 100]);
        assert_eq!(&p.shape[..], &[5, 1]);
        assert_eq!(p.orientation[1], Quat::from_euler_angles(0.0, -0.7, 1.0));
        p.truncate(1);
        assert_eq!(
            (p.len(), p.film.len(), p.orientation.len(), p.shape.len()),
            (1, 1, 1, 1)
        );
        p.push(7, 0.5, 1.0, V3::zeros());
        assert_eq!((p.film[1], p.shape[1]), (0, 0));
        assert_eq!(p.orientation[1], Quat::identity());
        assert_eq!(
            p.mass[1],
            1.0 * 4.0 / 3.0 * std::f64::consts::PI * 0.5f64.powi(3)
        );
    }

    #[test]
    fn records_carry_every_column_bit_for_bit() {
        let p = moving(Optional::ALL);
        let mut q = Particles::default();
        for &c in Optional::ALL {
            q.enable(c);
        }
        let mut w = Vec::new();
        for i in 0..p.len() {
            p.put_record(i, &mut w);
        }
        let mut o = 0;
        while o < w.len() {
            o += q.push_record(&w[o..]);
        }
        assert_eq!(q, p);
        // a ghost: its carried columns, rest values for the others
        let mut g = q.clone();
        g.truncate(0);
        let mut w = Vec::new();
        p.put_ghost(2, &mut w);
        assert_eq!(g.push_ghost(&w), p.ghost_words());
        assert_eq!(
            (g.id[0], g.x[0], g.orientation[0], g.shape[0]),
            (12, p.x[2], p.orientation[2], 5)
        );
        assert_eq!((g.f[0], g.t[0], g.film[0]), (V3::zeros(), V3::zeros(), 0));
        // the refresh: positions, velocities, angular velocities, orientations
        let mut moved = p.clone();
        for i in 0..3 {
            moved.x[i] += V3::new(1e-3, 0.0, 0.0);
            moved.w[i] *= 2.0;
            moved.orientation[i] = Quat::from_euler_angles(0.5, 0.5, i as f64);
        }
        let mut buf = vec![0.0; 2 * p.refresh_words()];
        moved.pack_refresh(&[2, 0], &mut buf);
        let mut r = p.clone();
        r.unpack_refresh(1, &buf[..p.refresh_words()]);
        assert_eq!(
            (r.x[1], r.w[1], r.orientation[1]),
            (moved.x[2], moved.w[2], moved.orientation[2])
        );
        assert_eq!(r.f[1], p.f[1]);
        r.copy_refresh(0, 2);
        assert_eq!(
            (r.x[2], r.v[2], r.orientation[2]),
            (p.x[0], p.v[0], p.orientation[0])
        );
    }
}
