//! CSV packings: `id,radius,density,x,y,z[,vx,vy,vz,wx,wy,wz]` (SI), one header line,
//! lines starting with `#` ignored (e.g. `../shared/bench/dense-8000.csv`).

use std::path::Path;

use crate::particles::{Particles, V3};

/// Reads a CSV packing. Errors name the file and line.
pub fn read(path: &Path) -> Result<Particles, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let mut p = Particles::default();
    let mut header_seen = false;
    let mut ids = std::collections::HashSet::new();
    for (ln, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if !header_seen {
            header_seen = true;
            if line.starts_with("id") {
                continue;
            }
        }
        let at = |m: String| format!("{}:{}: {m}", path.display(), ln + 1);
        let cols: Vec<&str> = line.split(',').map(|c| c.trim()).collect();
        if cols.len() != 6 && cols.len() != 12 {
            return Err(at(format!(
                "expected 6 or 12 columns (id,radius,density,x,y,z[,vx,vy,vz,wx,wy,wz]), found {}",
                cols.len()
            )));
        }
        let id: u64 = cols[0]
            .parse()
            .map_err(|_| at(format!("id `{}` is not a non-negative integer", cols[0])))?;
        let mut v = [0.0f64; 11];
        for (k, c) in cols[1..].iter().enumerate() {
            v[k] = c
                .parse()
                .map_err(|_| at(format!("column {} `{c}` is not a number", k + 2)))?;
            if !v[k].is_finite() {
                return Err(at(format!("column {} is not finite", k + 2)));
            }
        }
        if v[0] <= 0.0 || v[1] <= 0.0 {
            return Err(at("radius and density must be > 0".into()));
        }
        if !ids.insert(id) {
            return Err(at(format!("duplicate id {id}")));
        }
        p.push(id, v[0], v[1], V3::new(v[2], v[3], v[4]));
        if cols.len() == 12 {
            let i = p.len() - 1;
            p.v[i] = V3::new(v[5], v[6], v[7]);
            p.w[i] = V3::new(v[8], v[9], v[10]);
        }
    }
    if p.is_empty() {
        return Err(format!("{}: no particles", path.display()));
    }
    Ok(p)
}
