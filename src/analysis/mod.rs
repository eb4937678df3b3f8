//! Analysis of state files (`granmpi analyze`): force pdfs and fits, coordination,
//! particle stresses and pressures, the bi-percolation of pressure signs, anisotropy; then
//! the report (`report.md`, `summary.json`, CSV tables, figures).
//!
//! The analysis is a serial pass over one file at a time: at the paper's sizes (8,000 to
//! 20,000 particles, 10⁴–10⁵ contacts) reading the file and every statistic take well under
//! a second (docs/analysis.md gives the measured time), far below the cost of a parallel
//! start-up, so there is nothing to distribute. Under `mpirun` the lowest rank does the
//! work and the others wait for its exit code.

pub mod fabric;
pub mod network;
pub mod pdf;
pub mod plot;
pub mod report;
pub mod sample;
pub mod stress;

use nalgebra::Matrix3;
use serde::Serialize;

use fabric::{Anisotropy, DirectionRow};
use network::{Coordination, Percolation, Span};
use pdf::{ExpFit, Pdf, PowerFit};
pub use sample::{AnalysisError, Sample};

/// Lower end of the strong-force range of the β fit, in `fn/<fn>`.
pub const STRONG_FROM: f64 = 1.0;
/// Fit range of the weak-force power law, in `fn/<fn>`.
pub const WEAK_RANGE: (f64, f64) = (1e-2, 1.0);
/// Bins of the mean force by direction (equal solid angle).
pub const DIRECTION_BINS: usize = 9;

/// Force statistics over `<fn>` (the mean compressive force).
#[derive(Debug, Clone, Serialize)]
pub struct Forces {
    /// Force-carrying particle–particle contacts and bonds.
    pub contacts: usize,
    /// `<fn>`: mean of the compressive normal forces, N.
    pub mean_compressive: f64,
    /// Contacts with fn > 0, fn = 0, fn < 0.
    pub compressive: usize,
    /// fn = 0.
    pub zero: usize,
    /// fn < 0 (tensile bonds; in a dry MD file, contacts pulled by their dashpot).
    pub tensile: usize,
    /// Width of the linear bins, in `fn/<fn>`.
    pub bin_width: f64,
    /// Fraction of the compressive forces below the mean.
    pub below_mean_fraction: f64,
    /// The pdf of `fn/<fn>` at zero (the bin `[0, h)`), and its Poisson error.
    pub pdf_at_zero: f64,
    /// Its error.
    pub pdf_at_zero_error: f64,
    /// Where the pdf is largest (bin centre, `fn/<fn>`).
    pub peak: f64,
    /// Largest `fn/<fn>`.
    pub max: f64,
    /// Fit `exp(−β fn/<fn>)` over the strong forces `fn ≥ <fn>`.
    pub beta: Option<ExpFit>,
    /// Fit `(fn/<fn>)^(−a)` over the weak forces, [`WEAK_RANGE`].
    pub weak_power: Option<PowerFit>,
    /// Polyhedra: the compressive contacts (pairs) that are vertex, edge and face contacts.
    pub touch: Option<[usize; 3]>,
}

/// Force statistics of a wet file over `f0 = κ R_max`.
#[derive(Debug, Clone, Serialize)]
pub struct WetForces {
    /// f0, N.
    pub f0: f64,
    /// p0 = f0 / <d>², Pa.
    pub p0: f64,
    /// Width of the linear bins, in `fn/f0`.
    pub bin_width: f64,
    /// Smallest and largest `fn/f0`.
    pub min: f64,
    /// Largest.
    pub max: f64,
    /// pdf of fn/f0 at zero from the tensile side (bin `[−h, 0)`) and the compressive side
    /// (`[0, h)`).
    pub pdf_at_zero: [f64; 2],
    /// Fit `exp(−αw fn/f0)` over the compressive forces, `fn/f0 ∈ [0, ∞)`.
    pub alpha_compressive: Option<ExpFit>,
    /// Fit `exp(−αw |fn|/f0)` over the tensile forces, `|fn|/f0 ∈ [0, 1]` (the cut at f0).
    pub alpha_tensile: Option<ExpFit>,
}

/// Particle pressures.
#[derive(Debug, Clone, Serialize)]
pub struct Pressures {
    /// What the pdf divides by: "p0" (wet) or "<p>" (dry).
    pub scale_name: String,
    /// Its value, Pa.
    pub scale: f64,
    /// Mean particle pressure, Pa.
    pub mean: f64,
    /// Standard deviation, Pa.
    pub std: f64,
    /// Fractions of particles with p > 0, p < 0, p = 0.
    pub positive_fraction: f64,
    /// p < 0.
    pub negative_fraction: f64,
    /// p = 0.
    pub zero_fraction: f64,
    /// Width of the linear bins, in units of the scale.
    pub bin_width: f64,
}

/// The check that the particle stresses add up to the macroscopic stress.
#[derive(Debug, Clone, Serialize)]
pub struct StressCheck {
    /// Box volume V, m³.
    pub volume: f64,
    /// `Σ V_i σ_i / V` (row-major, Pa, compression positive).
    pub particle_sum: [f64; 9],
    /// Its pressure tr/3.
    pub particle_sum_pressure: f64,
    /// Its deviator q = σ₁ − σ₃ over p.
    pub q_over_p: f64,
    /// Per axis: the stress on the walls (mean normal force of the two walls over their
    /// area); null on a periodic axis.
    pub wall_stress: [Option<f64>; 3],
    /// Per axis: (particle sum − wall stress) / max(|wall stress|, mean |p_i|).
    pub relative_difference: [Option<f64>; 3],
    /// Largest difference between the file's particle stresses and the stresses
    /// recomputed here from its contacts, over the largest |σ| component.
    pub file_vs_contacts: f64,
}

/// Everything computed for one file.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Label.
    pub label: String,
    /// The file.
    pub file: String,
    /// "md" or "cd".
    pub method: String,
    /// Stage that wrote the file.
    pub stage: String,
    /// Step.
    pub step: u64,
    /// Whether the stage converged.
    pub converged: bool,
    /// A wet scene.
    pub wet: bool,
    /// Particles.
    pub particles: usize,
    /// Solid fraction.
    pub solid_fraction: f64,
    /// Mean diameter, m.
    pub mean_diameter: f64,
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Forces over <fn>.
    pub forces: Forces,
    /// Forces over f0 (wet files).
    pub wet_forces: Option<WetForces>,
    /// Coordination.
    pub coordination: Coordination,
    /// Stress check.
    pub stress: StressCheck,
    /// Particle pressures.
    pub pressure: Pressures,
    /// Bi-percolation.
    pub percolation: Percolation,
    /// Anisotropy of the compressive contacts.
    pub anisotropy: Anisotropy,
    /// Anisotropy of the tensile bonds (wet files).
    pub anisotropy_tensile: Option<Anisotropy>,
    /// Mean compressive force by direction (to the major stress direction).
    pub direction: Vec<DirectionRow>,
    /// The input the run was made from (stored in the file).
    pub input: String,
}

/// A file's statistics and the binned densities behind them.
#[derive(Debug, Clone)]
pub struct Analysis {
    /// The numbers.
    pub summary: Summary,
    /// pdf of fn/<fn>, linear bins.
    pub force_pdf: Pdf,
    /// pdf of fn/<fn>, log bins below the mean.
    pub force_pdf_log: Pdf,
    /// pdf of fn/f0 (wet files).
    pub force_pdf_f0: Option<Pdf>,
    /// pdf of the particle pressure over its scale.
    pub pressure_pdf: Pdf,
    /// The sample.
    pub sample: Sample,
}

fn mat(s: &[f64; 9]) -> Matrix3<f64> {
    Matrix3::from_row_slice(s)
}

/// The fit of `exp(−α |fn|/f0)` to one side of the forces over f0 `y`: `side` = 1 the
/// compressive side on `[0, ∞)`, −1 the tensile side on `[0, 1]` (the cut at −f0), with the
/// χ² against that side's own pdf.
pub fn side_fit(y: &[f64], side: f64) -> Option<ExpFit> {
    let v: Vec<f64> = y.iter().map(|x| side * x).filter(|&x| x > 0.0).collect();
    let to = if side > 0.0 { f64::INFINITY } else { 1.0 };
    pdf::exponential_fit(&v, 0.0, to, Some(&pdf::linear(&v, pdf::bin_width(&v))))
}

/// Computes every statistic of a sample.
pub fn analyze(sample: Sample) -> Analysis {
    let s = &sample;
    let n = s.n();
    let mean_d = s.mean_diameter();
    // forces over <fn>
    let comp: Vec<f64> = s.fnormal.iter().copied().filter(|&f| f > 0.0).collect();
    let mean_c = if comp.is_empty() {
        f64::NAN
    } else {
        comp.iter().sum::<f64>() / comp.len() as f64
    };
    let x: Vec<f64> = s.fnormal.iter().map(|f| f / mean_c).collect();
    let h = pdf::bin_width(&x);
    let force_pdf = pdf::linear(&x, h);
    let force_pdf_log = pdf::logarithmic(&x, 1.0);
    let (p_zero, p_zero_err) = force_pdf.at(0.0).unwrap_or((0.0, 0.0));
    let peak = (0..force_pdf.len())
        .max_by(|&a, &b| force_pdf.density(a).total_cmp(&force_pdf.density(b)))
        .map_or(f64::NAN, |k| force_pdf.centre(k));
    let xc: Vec<f64> = x.iter().copied().filter(|&v| v > 0.0).collect();
    let forces = Forces {
        contacts: s.fnormal.len(),
        mean_compressive: mean_c,
        compressive: comp.len(),
        zero: s.fnormal.iter().filter(|&&f| f == 0.0).count(),
        tensile: s.fnormal.iter().filter(|&&f| f < 0.0).count(),
        bin_width: h,
        below_mean_fraction: xc.iter().filter(|&&v| v < 1.0).count() as f64
            / xc.len().max(1) as f64,
        pdf_at_zero: p_zero,
        pdf_at_zero_error: p_zero_err,
        peak,
        max: x.iter().copied().fold(f64::NAN, f64::max),
        beta: pdf::exponential_fit(&x, STRONG_FROM, f64::INFINITY, Some(&force_pdf)),
        weak_power: pdf::power_fit(&force_pdf_log, WEAK_RANGE.0, WEAK_RANGE.1),
        touch: s.polyhedra.then(|| {
            let mut k = [0usize; 3];
            for (t, f) in s.touch.iter().zip(&s.fnormal) {
                if *f > 0.0 && (1..=3).contains(t) {
                    k[*t as usize - 1] += 1;
                }
            }
            k
        }),
    };
    // wet: over f0
    let (wet_forces, force_pdf_f0) = match &s.meta.wet {
        Some(w) => {
            let y: Vec<f64> = s.fnormal.iter().map(|f| f / w.f0).collect();
            let hy = pdf::bin_width(&y);
            let p = pdf::linear(&y, hy);
            // the fits see each side alone; their fractions are of that side
            let wf = WetForces {
                f0: w.f0,
                p0: w.p0,
                bin_width: hy,
                min: y.iter().copied().fold(f64::NAN, f64::min),
                max: y.iter().copied().fold(f64::NAN, f64::max),
                pdf_at_zero: [
                    p.at(-0.5 * hy).map_or(0.0, |v| v.0),
                    p.at(0.0).map_or(0.0, |v| v.0),
                ],
                alpha_compressive: side_fit(&y, 1.0),
                alpha_tensile: side_fit(&y, -1.0),
            };
            (Some(wf), Some(p))
        }
        None => (None, None),
    };
    let coordination = network::coordination(n, &s.edges, &s.fnormal, &s.wall_particle);
    // stresses
    let volume = s.volume();
    let nu = s.meta.solid_fraction;
    let mut sum = [0.0f64; 9];
    for (st, v) in s.stress.iter().zip(&s.volume_of) {
        // each particle's volume share V_i / ν, the one its stress was divided by (a
        // polyhedron's volume from its shape: its radius is the circumscribed one)
        let vi = v / nu;
        for k in 0..9 {
            sum[k] += vi * st[k] / volume;
        }
    }
    let sum_p = (sum[0] + sum[4] + sum[8]) / 3.0;
    let (ev, _) = fabric::eigen(&mat(&sum));
    let mean_abs_p = s.pressure.iter().map(|p| p.abs()).sum::<f64>() / n as f64;
    let mut wall_force = [[0.0f64; 2]; 3];
    for (w, f) in s.wall.iter().zip(&s.wall_fn) {
        wall_force[w / 2][w % 2] += f;
    }
    let len: [f64; 3] = std::array::from_fn(|a| s.meta.box_hi[a] - s.meta.box_lo[a]);
    let wall_stress: [Option<f64>; 3] = std::array::from_fn(|a| {
        (!s.meta.periodic[a]).then(|| {
            let area = volume / len[a];
            0.5 * (wall_force[a][0] + wall_force[a][1]) / area
        })
    });
    let relative_difference: [Option<f64>; 3] = std::array::from_fn(|a| {
        wall_stress[a].map(|w| (sum[4 * a] - w) / w.abs().max(mean_abs_p).max(f64::MIN_POSITIVE))
    });
    let recomputed = if s.polyhedra {
        stress::particle_stress_points(
            &s.id,
            &s.position,
            &s.volume_of,
            &s.rows,
            nu,
            s.meta.periodic,
            len,
        )
    } else {
        stress::particle_stress(&s.id, &s.radius, &s.rows, nu)
    };
    let smax = s
        .stress
        .iter()
        .flat_map(|v| v.iter())
        .fold(0.0f64, |a, b| a.max(b.abs()));
    let dmax = s
        .stress
        .iter()
        .zip(&recomputed)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0f64, f64::max);
    let stress_check = StressCheck {
        volume,
        particle_sum: sum,
        particle_sum_pressure: sum_p,
        q_over_p: (ev[0] - ev[2]) / sum_p,
        wall_stress,
        relative_difference,
        file_vs_contacts: if smax > 0.0 { dmax / smax } else { 0.0 },
    };
    // particle pressures
    let mean_p = s.pressure.iter().sum::<f64>() / n as f64;
    let std_p = (s.pressure.iter().map(|p| (p - mean_p).powi(2)).sum::<f64>() / n as f64).sqrt();
    let (scale_name, scale) = match &s.meta.wet {
        Some(w) => ("p0", w.p0),
        None => ("<p>", mean_p),
    };
    let q: Vec<f64> = s.pressure.iter().map(|p| p / scale).collect();
    let hq = pdf::bin_width(&q);
    let pressure_pdf = pdf::linear(&q, hq);
    let frac =
        |f: &dyn Fn(f64) -> bool| s.pressure.iter().filter(|&&p| f(p)).count() as f64 / n as f64;
    let pressure = Pressures {
        scale_name: scale_name.into(),
        scale,
        mean: mean_p,
        std: std_p,
        positive_fraction: frac(&|p| p > 0.0),
        negative_fraction: frac(&|p| p < 0.0),
        zero_fraction: frac(&|p| p == 0.0),
        bin_width: hq,
    };
    let (lo, hi) = s.extent();
    let span = Span {
        periodic: s.meta.periodic,
        lo,
        hi,
        reach: mean_d,
    };
    let percolation =
        network::percolation(&s.pressure, &s.position, &s.radius, &s.edges, &span, scale);
    let subset = |keep: &dyn Fn(f64) -> bool| {
        let k: Vec<usize> = (0..s.fnormal.len())
            .filter(|&c| keep(s.fnormal[c]))
            .collect();
        (
            k.iter().map(|&c| s.normal[c]).collect::<Vec<_>>(),
            k.iter().map(|&c| s.fnormal[c]).collect::<Vec<_>>(),
            k.iter().map(|&c| s.ft[c]).collect::<Vec<_>>(),
        )
    };
    let (cn, cf, ct) = subset(&|f| f > 0.0);
    let anisotropy = fabric::anisotropy(&cn, &cf, &ct);
    let anisotropy_tensile = s.wet().then(|| {
        let (tn, tf, tt) = subset(&|f| f < 0.0);
        fabric::anisotropy(&tn, &tf, &tt)
    });
    let (_, major) = fabric::eigen(&mat(&sum));
    let direction = fabric::by_direction(&cn, &cf, major, DIRECTION_BINS);
    let summary = Summary {
        label: s.label.clone(),
        file: s.path.display().to_string(),
        method: s.meta.method.clone(),
        stage: s.meta.stage.clone(),
        step: s.meta.step,
        converged: s.meta.converged,
        wet: s.wet(),
        particles: n,
        solid_fraction: nu,
        mean_diameter: mean_d,
        periodic: s.meta.periodic,
        forces,
        wet_forces,
        coordination,
        stress: stress_check,
        pressure,
        percolation,
        anisotropy,
        anisotropy_tensile,
        direction,
        input: s.meta.input.clone(),
    };
    Analysis {
        summary,
        force_pdf,
        force_pdf_log,
        force_pdf_f0,
        pressure_pdf,
        sample,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::h5::{ContactRows, Meta, ParticleRows, State};

    /// A periodic simple-cubic lattice of n³ equal spheres (radius r, overlap δ), every
    /// contact pressed with the same force f: each particle's stress is known,
    /// `σ_aa = 2 f (r − δ/2) / V_i`, `V_i = π d³ / (6ν)`.
    fn lattice(n: usize, r: f64, delta: f64, f: f64) -> State {
        let a = 2.0 * r - delta;
        let l = n as f64 * a;
        let nu = (n * n * n) as f64 * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3) / l.powi(3);
        let vi = std::f64::consts::PI * (2.0 * r).powi(3) / (6.0 * nu);
        let s_aa = 2.0 * f * (r - 0.5 * delta) / vi;
        let idx = |x: usize, y: usize, z: usize| (x + n * (y + n * z)) as u64 + 1;
        let mut p = ParticleRows::default();
        let mut c = ContactRows::default();
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    let centre = [x, y, z].map(|i| (i as f64 + 0.5) * a);
                    push_at_rest(&mut p, idx(x, y, z), r, centre, s_aa);
                    for ax in 0..3 {
                        let mut d = [x, y, z];
                        d[ax] = (d[ax] + 1) % n;
                        let mut nrm = [0.0; 3];
                        nrm[ax] = 1.0;
                        c.i.push(idx(x, y, z));
                        c.j.push(idx(d[0], d[1], d[2]));
                        c.point.push([0.0; 3]);
                        c.normal.push(nrm);
                        c.fnormal.push(f);
                        c.ft.push([0.0; 3]);
                        c.gap.push(-delta);
                        c.history.push([0.0; 3]);
                    }
                }
            }
        }
        periodic_state("md", nu, l, p, c, None)
    }

    /// A converged state of `p` and `c` in the periodic cube [0, l]³ at solid fraction `nu`.
    fn periodic_state(
        method: &str,
        nu: f64,
        l: f64,
        particles: ParticleRows,
        contacts: ContactRows,
        shapes: Option<crate::io::h5::ShapeTable>,
    ) -> State {
        State {
            meta: Meta {
                method: method.into(),
                solid_fraction: nu,
                box_lo: [0.0; 3],
                box_hi: [l; 3],
                periodic: [true; 3],
                converged: true,
                ..Default::default()
            },
            particles,
            contacts,
            shapes,
            ..Default::default()
        }
    }

    /// Adds a particle at rest of density 1 with the isotropic stress `s_aa`.
    fn push_at_rest(p: &mut ParticleRows, id: u64, radius: f64, x: [f64; 3], s_aa: f64) {
        p.id.push(id);
        p.radius.push(radius);
        p.density.push(1.0);
        p.position.push(x);
        p.velocity.push([0.0; 3]);
        p.angular_velocity.push([0.0; 3]);
        p.stress
            .push([s_aa, 0.0, 0.0, 0.0, s_aa, 0.0, 0.0, 0.0, s_aa]);
        p.pressure.push(s_aa);
    }

    /// A periodic simple-cubic lattice of n³ cubes of side a filling the box (ν = 1), each
    /// face contact 4 points at the face's corners carrying f/4 each: each cube's stress is
    /// `σ_aa = f a / a³` (two faces of lever a/2 per axis), its radius the circumscribed one.
    fn cube_lattice(n: usize, a: f64, f: f64) -> State {
        let l = n as f64 * a;
        let idx = |x: usize, y: usize, z: usize| ((x * n + y) * n + z) as u64 + 1;
        let s_aa = f / (a * a);
        let mut p = ParticleRows::default();
        let mut c = ContactRows::default();
        for x in 0..n {
            for y in 0..n {
                for z in 0..n {
                    let centre = [x, y, z].map(|i| (i as f64 + 0.5) * a);
                    push_at_rest(&mut p, idx(x, y, z), 0.5 * 3f64.sqrt() * a, centre, s_aa);
                    p.orientation.push([1.0, 0.0, 0.0, 0.0]);
                    p.shape.push(0);
                    for ax in 0..3 {
                        let mut d = [x, y, z];
                        d[ax] = (d[ax] + 1) % n;
                        let mut nrm = [0.0; 3];
                        nrm[ax] = 1.0;
                        let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
                        for corner in 0..4 {
                            let mut pt = centre;
                            pt[ax] += 0.5 * a;
                            pt[u] += if corner & 1 == 0 { -0.5 * a } else { 0.5 * a };
                            pt[v] += if corner & 2 == 0 { -0.5 * a } else { 0.5 * a };
                            c.i.push(idx(x, y, z));
                            c.j.push(idx(d[0], d[1], d[2]));
                            c.point.push(pt);
                            c.normal.push(nrm);
                            c.fnormal.push(0.25 * f);
                            c.ft.push([0.0; 3]);
                            c.gap.push(0.0);
                            c.history.push([0.0; 3]);
                            c.touch.push(3);
                        }
                    }
                }
            }
        }
        // the cube of circumscribed radius 1 (side 2/√3)
        let h = 1.0 / 3f64.sqrt();
        let vertices: Vec<[f64; 3]> = (0..8)
            .map(|k| [0, 1, 2].map(|b| if k >> b & 1 == 0 { -h } else { h }))
            .collect();
        let faces = vec![
            vec![0, 2, 3, 1],
            vec![4, 5, 7, 6],
            vec![0, 1, 5, 4],
            vec![2, 6, 7, 3],
            vec![0, 4, 6, 2],
            vec![1, 3, 7, 5],
        ];
        let shapes = crate::io::h5::ShapeTable {
            vertices: vec![vertices],
            faces: vec![faces],
        };
        periodic_state("cd", 1.0, l, p, c, Some(shapes))
    }

    #[test]
    fn the_particle_sum_of_polyhedra_weighs_each_stress_by_its_shape_s_volume() {
        let (n, a, f) = (3, 1e-3, 2f64.powi(-9));
        let st = cube_lattice(n, a, f);
        assert!(
            (st.shapes.as_ref().unwrap().volume(0) - (2.0 / 3f64.sqrt()).powi(3)).abs() < 1e-12
        );
        let an = analyze(Sample::from_state(st, std::path::Path::new("cubes.h5"), "C").unwrap());
        let s = &an.summary;
        // the stresses recomputed from the points are the ones in the file
        assert!(
            s.stress.file_vs_contacts < 1e-12,
            "{}",
            s.stress.file_vs_contacts
        );
        // Σ V_i σ_i / V is the Love–Weber stress (1/V) Σ f l = f a / a³ per axis, with V_i
        // the cube's volume a³ (its circumscribed sphere's would give 2.7 times as much)
        let love = f / (a * a);
        for ax in 0..3 {
            let got = s.stress.particle_sum[4 * ax];
            assert!(
                (got - love).abs() < 1e-9 * love,
                "axis {ax}: {got:e} against {love:e}"
            );
        }
        assert_eq!(s.forces.touch, Some([0, 0, 3 * n * n * n]));
    }

    #[test]
    fn a_hand_built_lattice_has_its_known_stresses_network_and_percolation() {
        let (n, r, delta, f) = (4, 0.5e-3, 1e-6, 2f64.powi(-9));
        let st = lattice(n, r, delta, f);
        let expect = st.particles.pressure[0];
        let a = analyze(Sample::from_state(st, std::path::Path::new("lattice.h5"), "L").unwrap());
        let s = &a.summary;
        // the stresses recomputed from the contacts are the known ones
        assert!(
            s.stress.file_vs_contacts < 1e-12,
            "{}",
            s.stress.file_vs_contacts
        );
        // Σ V_i σ_i / V is the Love–Weber stress (1/V) Σ f l of the lattice: f a / a² per axis
        let love = f * (2.0 * r - delta) / (2.0 * r - delta).powi(3);
        for ax in 0..3 {
            assert!((s.stress.particle_sum[4 * ax] - love).abs() < 1e-9 * love);
            assert!((s.stress.particle_sum[4 * ax] - expect).abs() < 1e-9 * expect);
            assert_eq!(s.stress.wall_stress[ax], None);
        }
        assert!(s.stress.q_over_p.abs() < 1e-9);
        // z = 6, no rattlers, every force equal to the mean (f and the mean exact in binary)
        assert_eq!(s.coordination.z, 6.0);
        assert_eq!(s.coordination.rattlers, 0);
        assert_eq!(s.coordination.connectivity[6], n * n * n);
        assert_eq!(s.forces.below_mean_fraction, 0.0);
        // one positive cluster wrapping all three periodic axes (only through the images)
        assert_eq!(s.percolation.positive.clusters, 1);
        assert_eq!(s.percolation.positive.spans, [true; 3]);
        assert_eq!(s.percolation.negative.particles, 0);
        assert_eq!(s.percolation.interface_fraction, 0.0);
        // isotropic fabric
        assert!(s.anisotropy.a_c.abs() < 1e-12 && s.anisotropy.a_n.abs() < 1e-12);
        for k in 0..3 {
            assert!((s.anisotropy.fabric_eigenvalues[k] - 1.0 / 3.0).abs() < 1e-12);
        }
    }

    #[test]
    fn a_file_without_contacts_gives_empty_statistics_not_a_panic() {
        // a loose packing before compaction: no contact, no stress
        let mut st = lattice(3, 0.5e-3, 1e-6, 1.0);
        st.contacts = ContactRows::default();
        for (s, p) in st
            .particles
            .stress
            .iter_mut()
            .zip(&mut st.particles.pressure)
        {
            *s = [0.0; 9];
            *p = 0.0;
        }
        st.meta.periodic = [false; 3];
        let a = analyze(Sample::from_state(st, std::path::Path::new("loose.h5"), "loose").unwrap());
        let s = &a.summary;
        assert_eq!(s.coordination.z, 0.0);
        assert_eq!(s.coordination.rattlers, 27);
        assert!(s.forces.beta.is_none() && s.forces.weak_power.is_none());
        assert_eq!(s.percolation.zero, 27);
        assert_eq!(s.percolation.positive.largest, 0);
        // the JSON has nulls where a number does not exist, and parses
        let json = serde_json::to_string(s).unwrap();
        let v: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert!(v["forces"]["beta"].is_null());
        assert!(v["forces"]["mean_compressive"].is_null());
    }

    #[test]
    fn cutting_the_wrapping_bonds_stops_the_percolation_along_that_axis() {
        // remove the contacts that close the lattice through the x boundary
        let (n, r, delta, f) = (4, 0.5e-3, 1e-6, 2f64.powi(-9));
        let mut st = lattice(n, r, delta, f);
        let l = st.meta.box_hi[0];
        let keep: Vec<bool> = (0..st.contacts.i.len())
            .map(|c| {
                let xi = st.particles.position[(st.contacts.i[c] - 1) as usize][0];
                !(st.contacts.normal[c][0] == 1.0 && xi > l - 0.6 * (2.0 * r))
            })
            .collect();
        let c = &mut st.contacts;
        macro_rules! filt {
            ($($f:ident),*) => {$(
                c.$f = c.$f.iter().zip(&keep).filter(|(_, k)| **k).map(|(v, _)| *v).collect();
            )*};
        }
        filt!(i, j, point, normal, fnormal, ft, gap, history);
        let a = analyze(Sample::from_state(st, std::path::Path::new("cut.h5"), "C").unwrap());
        assert_eq!(a.summary.percolation.positive.clusters, 1);
        assert_eq!(a.summary.percolation.positive.spans, [false, true, true]);
    }
}
