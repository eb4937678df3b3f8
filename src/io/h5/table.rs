//! The extra tables of a file (a checkpoint's): named columns of u64 or f64 words, each rank
//! its own rows; and the helpers that put exact values into them.

use crate::particles::{Particles, V3};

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

/// A table of the first `n` particles of `p`: id, radius, density, position, velocity and
/// angular velocity, every float as its bits (a method's checkpoint adds its own columns).
pub fn particle_table(name: &str, p: &Particles, n: usize) -> Table {
    let mut t = Table::new(name, n);
    let bits = |v: &[f64]| Column::U64(v[..n].iter().map(|r| r.to_bits()).collect());
    let flat = |v: &[V3]| Column::U64(v[..n].iter().flat_map(bits3).collect());
    t.col("id", 1, Column::U64(p.id[..n].to_vec()))
        .col("radius", 1, bits(&p.radius))
        .col("density", 1, bits(&p.density))
        .col("x", 3, flat(&p.x))
        .col("v", 3, flat(&p.v))
        .col("w", 3, flat(&p.w));
    t
}

/// Words of a float.
pub fn fbits(x: f64) -> Vec<u64> {
    vec![x.to_bits()]
}

