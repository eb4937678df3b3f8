//! The `[particles]` table: a generated loose packing or one read from a file.

use std::path::{Path, PathBuf};

use super::schema::ParticlesIn;
use super::{Checker, InputError, SizeDistribution};

/// Where the particles come from.
#[derive(Debug, Clone, PartialEq)]
pub enum PackingSource {
    /// A random loose packing generated from a seed.
    Generate {
        /// Number of particles.
        count: usize,
        /// Smallest diameter, m.
        d_min: f64,
        /// Largest diameter, m.
        d_max: f64,
        /// Size distribution.
        distribution: SizeDistribution,
        /// Density, kg/m³.
        density: f64,
        /// Random seed.
        seed: u64,
        /// Solid fraction of the loose packing.
        solid_fraction: f64,
        /// Box aspect ratio.
        aspect: [f64; 3],
    },
    /// A packing read from a file.
    File {
        /// Resolved path.
        path: PathBuf,
        /// Relax deep overlaps instead of refusing them.
        relax: bool,
        /// Largest accepted overlap, fraction of the smaller radius.
        max_overlap: f64,
    },
}

/// The `[particles]` table of the input file `path`.
pub(super) fn packing(
    c: &Checker,
    path: &Path,
    p: &ParticlesIn,
) -> Result<PackingSource, InputError> {
    let packing = if let Some(f) = &p.file {
        for (k, set) in [
            ("count", p.count.is_some()),
            ("d_min", p.d_min.is_some()),
            ("d_max", p.d_max.is_some()),
            ("density", p.density.is_some()),
            ("solid_fraction", p.solid_fraction.is_some()),
        ] {
            if set {
                return Err(c.err(
                    &format!("particles.{k}"),
                    "is not allowed with `particles.file` (the file gives the particles)",
                ));
            }
        }
        let base = path.parent().unwrap_or(Path::new("."));
        let fp = base.join(f);
        if !fp.is_file() {
            return Err(c.err(
                "particles.file",
                format!("cannot read the packing file {}", fp.display()),
            ));
        }
        let ext = fp.extension().and_then(|e| e.to_str()).unwrap_or("");
        if ext != "csv" && ext != "h5" {
            return Err(c.err(
                "particles.file",
                format!("unknown packing format \".{ext}\"; allowed: .csv, .h5"),
            ));
        }
        let relax = match p.overlap.as_str() {
            "refuse" => false,
            "relax" => true,
            o => {
                return Err(c.err(
                    "particles.overlap",
                    format!("unknown value \"{o}\"; allowed: \"refuse\", \"relax\""),
                ))
            }
        };
        let max_overlap = c.positive("particles.max_overlap", p.max_overlap)?;
        PackingSource::File {
            path: fp,
            relax,
            max_overlap,
        }
    } else {
        let why = |what: &str| {
            format!("for a generated packing: {what} (or give `particles.file` to read a packing)")
        };
        let count = c.required(
            "particles.count",
            p.count,
            &why(&format!(
                "the number of particles, an integer in [1, {}]",
                u32::MAX / 2
            )),
        )?;
        if count == 0 || count > u32::MAX as u64 / 2 {
            return Err(c.err(
                "particles.count",
                format!("must be in [1, {}], got {count}", u32::MAX / 2),
            ));
        }
        let d_min = c.positive(
            "particles.d_min",
            c.required(
                "particles.d_min",
                p.d_min,
                &why("the smallest diameter in m, a number > 0"),
            )?,
        )?;
        let d_max = c.positive(
            "particles.d_max",
            c.required(
                "particles.d_max",
                p.d_max,
                &why("the largest diameter in m, a number >= d_min"),
            )?,
        )?;
        if d_max < d_min {
            return Err(c.err(
                "particles.d_max",
                format!("must be >= d_min ({d_min}), got {d_max}"),
            ));
        }
        let density = c.positive(
            "particles.density",
            c.required(
                "particles.density",
                p.density,
                &why("the solid density in kg/m³, a number > 0"),
            )?,
        )?;
        let nu = c.required(
            "particles.solid_fraction",
            p.solid_fraction,
            &why("the solid fraction of the loose packing, in (0, 0.4]"),
        )?;
        if !(nu > 0.0 && nu < 0.74) {
            return Err(c.err(
                "particles.solid_fraction",
                format!("must be in (0, 0.4] (the solid fraction of the generated loose packing; no sphere packing exceeds 0.74), got {nu}"),
            ));
        }
        if nu > 0.4 {
            return Err(c.err(
                "particles.solid_fraction",
                format!("{nu} is too dense for a random loose packing (random sequential addition reaches about 0.35); allowed: (0, 0.4]"),
            ));
        }
        // every sphere's volume and the box's must be ordinary double-precision numbers
        let sphere = |d: f64| std::f64::consts::PI / 6.0 * d * d * d;
        if !(sphere(d_min) >= f64::MIN_POSITIVE) {
            return Err(c.err(
                "particles.d_min",
                format!("{d_min:e} m is too small: the volume of such a sphere is not representable in double precision; allowed: at least 1.6e-102 m (diameters are in m, e.g. 1e-3)"),
            ));
        }
        let box_volume = count as f64 * sphere(d_max) / nu;
        if !box_volume.is_finite() {
            return Err(c.err(
                "particles.d_max",
                format!("{d_max:e} m is too large: the box of {count} such spheres at solid fraction {nu} is beyond the range of double precision ({box_volume:e} m³); allowed: count × π d_max³ / (6 solid_fraction) below 1.8e308 m³ (diameters are in m, e.g. 1e-3)"),
            ));
        }
        let distribution = match p.distribution.as_str() {
            "uniform" => SizeDistribution::Uniform,
            "uniform_volume" => SizeDistribution::UniformVolume,
            d => {
                return Err(c.err(
                    "particles.distribution",
                    format!(
                        "unknown distribution \"{d}\"; allowed: \"uniform\", \"uniform_volume\""
                    ),
                ))
            }
        };
        for (i, a) in p.aspect.iter().enumerate() {
            c.positive(&format!("particles.aspect[{i}]"), *a)?;
        }
        PackingSource::Generate {
            count: count as usize,
            d_min,
            d_max,
            distribution,
            density,
            seed: p.seed,
            solid_fraction: nu,
            aspect: p.aspect,
        }
    };
    Ok(packing)
}

/// Whether the packing is read from a granmpi state file.
pub(super) fn is_h5(p: &PackingSource) -> bool {
    matches!(p, PackingSource::File { path, .. } if path.extension().is_some_and(|e| e == "h5"))
}
