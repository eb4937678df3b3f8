//! The extra tables of a file (a checkpoint's): named columns of u64 or f64 words, each rank
//! its own rows; the helpers that put exact values into them; and the checkpoint's particle
//! table, generated from the particle fields' declaration
//! ([`particle_fields!`](crate::particles::fields)).

use crate::particles::{fields, Column as _, Optional, Packed, Particles, V3};

/// A column of an extra table: `width` values per row, flattened.
#[derive(Debug, Clone, PartialEq)]
pub enum Column {
    /// Unsigned integers (ids, counts, or the bits of floats that must survive exactly).
    U64(Vec<u64>),
    /// Floats.
    F64(Vec<f64>),
}

impl Column {
    fn len(&self) -> usize {
        match self {
            Column::U64(v) => v.len(),
            Column::F64(v) => v.len(),
        }
    }
}

/// An extra table of a file: group `name` (a path such as `checkpoint/pairs`) with
/// one dataset per column, this rank's rows (each rank writes its own, like the particles).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Group path.
    pub name: String,
    /// This rank's rows.
    pub rows: usize,
    /// (name, width, values) of each column.
    pub cols: Vec<(String, usize, Column)>,
}

impl Table {
    /// An empty table of `rows` rows.
    pub fn new(name: &str, rows: usize) -> Self {
        Table {
            name: name.to_string(),
            rows,
            cols: Vec::new(),
        }
    }

    /// Adds a column of `width` values per row.
    pub fn col(&mut self, name: &str, width: usize, data: Column) -> &mut Self {
        assert_eq!(
            data.len(),
            width * self.rows,
            "column {name} of {}",
            self.name
        );
        self.cols.push((name.to_string(), width, data));
        self
    }

    /// The column `name`, as integers, with `width` values per row.
    pub fn u64s(&self, name: &str, width: usize) -> Result<&[u64], String> {
        match self.find(name, width)? {
            Column::U64(v) => Ok(v),
            Column::F64(_) => Err(format!(
                "dataset /{}/{name} holds floats, integers expected",
                self.name
            )),
        }
    }

    /// The column `name`, as floats, with `width` values per row.
    pub fn f64s(&self, name: &str, width: usize) -> Result<&[f64], String> {
        match self.find(name, width)? {
            Column::F64(v) => Ok(v),
            Column::U64(_) => Err(format!(
                "dataset /{}/{name} holds integers, floats expected",
                self.name
            )),
        }
    }

    /// Whether the table has a column `name`.
    pub fn has(&self, name: &str) -> bool {
        self.cols.iter().any(|c| c.0 == name)
    }

    fn find(&self, name: &str, width: usize) -> Result<&Column, String> {
        let (_, w, c) = self
            .cols
            .iter()
            .find(|c| c.0 == name)
            .ok_or_else(|| format!("dataset /{}/{name} is missing", self.name))?;
        if *w != width || c.len() != width * self.rows {
            return Err(format!(
                "dataset /{}/{name} has {} values, {} rows of {width} expected",
                self.name,
                c.len(),
                self.rows
            ));
        }
        Ok(c)
    }
}

/// The bits of a vector.
pub fn bits3(v: &V3) -> [u64; 3] {
    [v.x.to_bits(), v.y.to_bits(), v.z.to_bits()]
}

/// A vector from its bits (the first three words of `w`).
pub fn from_bits3(w: &[u64]) -> V3 {
    V3::new(
        f64::from_bits(w[0]),
        f64::from_bits(w[1]),
        f64::from_bits(w[2]),
    )
}

/// A table of one row on rank 0 and none elsewhere, each value a column of u64 words.
pub fn scalar_table(name: &str, root: bool, values: &[(&str, Vec<u64>)]) -> Table {
    let mut t = Table::new(name, root as usize);
    for (k, v) in values {
        let data = if root { v.clone() } else { Vec::new() };
        t.col(k, v.len(), Column::U64(data));
    }
    t
}

/// The words of scalar `key` (one row), `n` of them.
pub fn scalar<'a>(t: &'a Table, key: &str, n: usize) -> Result<&'a [u64], String> {
    if t.rows != 1 {
        return Err(format!("/{} must have 1 row, it has {}", t.name, t.rows));
    }
    t.u64s(key, n)
}

/// Which of a particle's columns a checkpoint holds (`saved: state` always, `forces` when
/// asked for, `derived` never).
macro_rules! saved {
    (state, $forces:expr) => {
        true
    };
    (forces, $forces:expr) => {
        $forces
    };
    (derived, $forces:expr) => {
        false
    };
}

/// Whether the words `w` of a column of type `$ty` pass the field's check.
macro_rules! check {
    (valid, $ty:ty, $w:expr) => {
        <$ty as Packed>::valid($w)
    };
    (positive, $ty:ty, $w:expr) => {
        <$ty as Packed>::valid($w) && <$ty as Packed>::unpack($w) > 0.0
    };
}

/// Whether table `$t` has the column of field `$name`: always for a column every particle
/// has (its absence is an error), when the table has it for an optional one.
macro_rules! present {
    ($t:ident, $name:ident) => {
        true
    };
    ($t:ident, $name:ident, $var:ident) => {
        $t.has(stringify!($name))
    };
}

/// The checkpoint particle table's generator (see [`fields`]).
macro_rules! particle_table {
    ($(
        $(#[$doc:meta])*
        $name:ident : $ty:ty $([optional $var:ident])? {
            ghost: $ghost:literal, refresh: $refresh:literal, saved: $saved:ident,
            check: $check:ident, row: $row:tt $(,)?
        }
    ),* $(,)?) => {
        /// A table of the first `n` particles of `p`: a column for each of their saved
        /// columns (id, radius, density, position, velocity, angular velocity, the optional
        /// columns that exist; the last force and torque when `forces`), named after the
        /// field, every value as its exact words (a method's checkpoint adds its own columns).
        pub fn particle_table(name: &str, p: &Particles, n: usize, forces: bool) -> Table {
            let mut t = Table::new(name, n);
            $(
                if saved!($saved, forces) && p.$name.on() {
                    let mut words = Vec::with_capacity(n * <$ty as Packed>::WORDS);
                    for v in &p.$name[..n] {
                        v.pack(&mut words);
                    }
                    t.col(stringify!($name), <$ty as Packed>::WORDS, Column::U64(words));
                }
            )*
            t
        }

        /// The particles of a checkpoint's table written by [`particle_table`] with the same
        /// `forces`, those rows `keep` takes, in the table's order: every row checked first
        /// (finite floats, radius and density > 0, each id once; a message that names the
        /// particle, the row and the table). An optional column the table has is enabled;
        /// a column it lacks is absent (optional) or an error.
        pub fn read_particle_table(
            t: &Table,
            forces: bool,
            mut keep: impl FnMut(usize) -> Result<bool, String>,
        ) -> Result<Particles, String> {
            #[allow(non_camel_case_types)]
            struct Cols<'a> {
                $($name: Option<&'a [u64]>,)*
            }
            let c = Cols {
                $($name: if saved!($saved, forces) && present!(t, $name $(, $var)?) {
                    Some(t.u64s(stringify!($name), <$ty as Packed>::WORDS)?)
                } else {
                    None
                },)*
            };
            let id = t.u64s("id", 1)?;
            for i in 0..t.rows {
                $(
                    if let Some(col) = c.$name {
                        let w = <$ty as Packed>::WORDS;
                        if !check!($check, $ty, &col[w * i..w * (i + 1)]) {
                            return Err(format!(
                                "particle {} (row {i} of /{}) has {}",
                                id[i],
                                t.name,
                                <$ty as Packed>::PROBLEM
                            ));
                        }
                    }
                )*
            }
            let mut sorted = id.to_vec();
            sorted.sort_unstable();
            if let Some(d) = sorted.windows(2).find(|w| w[0] == w[1]) {
                return Err(format!("particle {} appears twice in /{}", d[0], t.name));
            }
            let mut p = Particles::default();
            $($(
                if c.$name.is_some() {
                    p.enable(Optional::$var);
                }
            )?)*
            for i in 0..t.rows {
                if !keep(i)? {
                    continue;
                }
                let k = p.len();
                p.push_blank();
                $(
                    if let Some(col) = c.$name {
                        p.$name[k] = <$ty as Packed>::unpack(&col[<$ty as Packed>::WORDS * i..]);
                    }
                )*
                p.derive(k);
            }
            Ok(p)
        }
    };
}

fields::particle_fields!(particle_table);

/// Words of a float.
pub fn fbits(x: f64) -> Vec<u64> {
    vec![x.to_bits()]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::Quat;

    fn spheres(with: &[Optional]) -> Particles {
        let mut p = Particles::default();
        for &c in with {
            p.enable(c);
        }
        for k in 0..3usize {
            let s = k as f64;
            p.push(20 - k as u64, 1e-3 + 1e-4 * s, 2600.0, V3::new(s, -s, 0.5));
            p.v[k] = V3::new(0.25, s, -1e-3);
            p.w[k] = V3::new(-s, 0.0, 2.0);
            p.f[k] = V3::new(1e-5, -s, 0.0);
            p.t[k] = V3::new(0.0, 1e-8, s);
            if p.has(Optional::Film) {
                p.film[k] = 7 * k as u64;
            }
            if p.has(Optional::Orientation) {
                p.orientation[k] = Quat::from_euler_angles(s, 0.3, -0.2);
            }
            if p.has(Optional::Shape) {
                p.shape[k] = k as u32;
            }
        }
        p
    }

    fn names(t: &Table) -> Vec<&str> {
        t.cols.iter().map(|c| c.0.as_str()).collect()
    }

    #[test]
    fn a_dry_table_has_the_sphere_columns_only() {
        let p = spheres(&[]);
        let t = particle_table("ck/p", &p, 3, false);
        assert_eq!(names(&t), ["id", "radius", "density", "x", "v", "w"]);
        let t = particle_table("ck/p", &p, 2, true);
        assert_eq!(
            names(&t),
            ["id", "radius", "density", "x", "v", "w", "f", "t"]
        );
        assert_eq!(t.rows, 2);
        assert_eq!(t.u64s("x", 3).unwrap()[3], 1.0f64.to_bits());
        let q = read_particle_table(&t, true, |_| Ok(true)).unwrap();
        for c in Optional::ALL {
            assert!(!q.has(*c));
        }
        let mut want = p.clone();
        want.truncate(2);
        assert_eq!(q, want);
        // without the forces: zero
        let q = read_particle_table(&particle_table("ck/p", &p, 3, false), false, |_| Ok(true));
        assert!(q.unwrap().f.iter().all(|f| *f == V3::zeros()));
    }

    #[test]
    fn the_optional_columns_round_trip_through_a_checkpoint_table() {
        let p = spheres(Optional::ALL);
        let t = particle_table("ck/p", &p, 3, true);
        assert_eq!(
            names(&t),
            [
                "id",
                "radius",
                "density",
                "x",
                "v",
                "w",
                "f",
                "t",
                "film",
                "orientation",
                "shape"
            ]
        );
        assert_eq!(read_particle_table(&t, true, |_| Ok(true)).unwrap(), p);
        // a table with the film only enables the film
        let p = spheres(&[Optional::Film]);
        let t = particle_table("ck/p", &p, 3, true);
        let q = read_particle_table(&t, true, |_| Ok(true)).unwrap();
        assert!(q.has(Optional::Film) && !q.has(Optional::Orientation) && !q.has(Optional::Shape));
        assert_eq!(q, p);
        // the rows kept, in order
        let q = read_particle_table(&t, true, |k| Ok(k != 1)).unwrap();
        assert_eq!((q.id.clone(), q.film.to_vec()), (vec![20, 18], vec![0, 14]));
    }

    #[test]
    fn bad_values_are_refused_with_the_particle_the_row_and_the_table() {
        let p = spheres(Optional::ALL);
        let good = particle_table("checkpoint/p", &p, 3, true);
        let set = |col: &str, k: usize, w: u64| {
            let mut t = good.clone();
            let c = t.cols.iter_mut().find(|c| c.0 == col).unwrap();
            let Column::U64(v) = &mut c.2 else {
                unreachable!()
            };
            v[k] = w;
            read_particle_table(&t, true, |_| Ok(true)).unwrap_err()
        };
        let bad = "particle 19 (row 1 of /checkpoint/p) has a non-finite or non-positive value";
        assert_eq!(set("v", 4, f64::NAN.to_bits()), bad);
        assert_eq!(set("radius", 1, 0.0f64.to_bits()), bad);
        assert_eq!(set("density", 1, (-1.0f64).to_bits()), bad);
        assert_eq!(set("t", 3, f64::INFINITY.to_bits()), bad);
        assert_eq!(
            set("orientation", 4, 2.0f64.to_bits()),
            "particle 19 (row 1 of /checkpoint/p) has an orientation that is not a finite unit quaternion"
        );
        assert!(set("shape", 1, 1 << 40).contains("beyond"));
        assert_eq!(
            set("id", 2, 20),
            "particle 20 appears twice in /checkpoint/p"
        );
        // a column missing
        let mut t = good.clone();
        t.cols.retain(|c| c.0 != "w");
        let e = read_particle_table(&t, true, |_| Ok(true)).unwrap_err();
        assert_eq!(e, "dataset /checkpoint/p/w is missing");
    }
}
