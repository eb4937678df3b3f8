//! Writing the analysis: `report.md` (numbers, fit ranges, figures), `summary.json` (every
//! number), CSV tables of each pdf, figures (SVG and PNG).
//!
//! The output directory is written whole or not at all: everything goes into a temporary
//! sibling directory, which replaces the target only when complete.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::pdf::{ExpFit, Pdf};
use super::plot::{self, Series};
use super::{analyze, Analysis, AnalysisError, Sample};

/// What `granmpi analyze` was asked.
#[derive(Debug, Clone)]
pub struct Request {
    /// Result files.
    pub files: Vec<PathBuf>,
    /// Labels, one per file (default: the file stems, or the parent directory's name for
    /// `final.h5` / `stage-k.h5`).
    pub labels: Option<Vec<String>>,
    /// Output directory (default: `analysis/` beside the first file).
    pub out: Option<PathBuf>,
}

/// The default label of a file: its stem, prefixed by its directory's name when the stem is
/// one granmpi always writes (final, stage-k, last_good).
pub fn default_label(path: &Path) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sample".into());
    let generic = stem == "final" || stem == "last_good" || stem.starts_with("stage-");
    match path.parent().and_then(|p| p.file_name()) {
        Some(d) if generic => format!("{}-{stem}", d.to_string_lossy()),
        _ => stem,
    }
}

/// A label made safe for a file name.
fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

/// Runs the analysis of a request; returns the output directory and one headline line per
/// file.
pub fn run(req: &Request) -> Result<(PathBuf, Vec<String>), AnalysisError> {
    if req.files.is_empty() {
        return Err(AnalysisError::input(
            "granmpi analyze",
            "no result file given",
        ));
    }
    let labels: Vec<String> = match &req.labels {
        Some(l) => {
            if l.len() != req.files.len() {
                return Err(AnalysisError::input(
                    "--labels",
                    format!(
                        "{} labels for {} files: give one label per file, comma-separated",
                        l.len(),
                        req.files.len()
                    ),
                ));
            }
            if let Some(x) = l.iter().find(|x| x.trim().is_empty()) {
                return Err(AnalysisError::input(
                    "--labels",
                    format!("empty label {x:?}"),
                ));
            }
            l.clone()
        }
        None => req.files.iter().map(|f| default_label(f)).collect(),
    };
    let mut seen = std::collections::HashSet::new();
    for l in &labels {
        if !seen.insert(slug(l)) {
            return Err(AnalysisError::input(
                "--labels",
                format!("label {l:?} is used twice (labels name the tables, so they must differ)"),
            ));
        }
    }
    let mut analyses = Vec::new();
    for (f, l) in req.files.iter().zip(&labels) {
        analyses.push(analyze(Sample::read(f, l)?));
    }
    let out = req.out.clone().unwrap_or_else(|| {
        req.files[0]
            .parent()
            .unwrap_or(Path::new("."))
            .join("analysis")
    });
    check_out(&out, &req.files)?;
    write_all(&analyses, &out)?;
    Ok((out, analyses.iter().map(headline).collect()))
}

/// One line of the numbers a reader looks for first.
pub fn headline(a: &Analysis) -> String {
    let s = &a.summary;
    let mut l = format!(
        "{}: {} particles, {} contacts, z = {:.3} ({:.3} compressive, {:.3} tensile), {:.1}% of the forces below the mean, beta = {}",
        s.label,
        s.particles,
        s.forces.contacts,
        s.coordination.z,
        s.coordination.z_compressive,
        s.coordination.z_tensile,
        100.0 * s.forces.below_mean_fraction,
        s.forces.beta.map_or("-".into(), |f| format!("{:.3} +- {:.3}", f.rate, f.error))
    );
    if let Some([v, e, f]) = s.forces.touch {
        let all = (v + e + f).max(1) as f64;
        let _ = write!(
            l,
            ", contacts by kind {:.1}% vertex, {:.1}% edge, {:.1}% face",
            100.0 * v as f64 / all,
            100.0 * e as f64 / all,
            100.0 * f as f64 / all
        );
    }
    if let Some(w) = &s.wet_forces {
        let r = |f: &Option<ExpFit>| {
            f.map_or("-".into(), |f| format!("{:.2} +- {:.2}", f.rate, f.error))
        };
        let _ = write!(
            l,
            ", alpha_w = {} (compressive), {} (tensile)",
            r(&w.alpha_compressive),
            r(&w.alpha_tensile)
        );
    }
    let p = &s.percolation;
    let _ = write!(
        l,
        ", largest p>0 cluster spans {}, largest p<0 cluster spans {}",
        yes(p.positive.spans),
        yes(p.negative.spans)
    );
    l
}

/// The file an analysis directory carries, so that only an earlier analysis is replaced.
pub const MARKER: &str = ".granmpi-analysis";

/// Refuses an output directory that exists and is not an earlier analysis (it could be a
/// run's directory, or hold the inputs): replacing it would delete what is in it.
fn check_out(out: &Path, files: &[PathBuf]) -> Result<(), AnalysisError> {
    if !out.exists() {
        return Ok(());
    }
    let what = format!("--out {}", out.display());
    if !out.is_dir() || !out.join(MARKER).is_file() {
        return Err(AnalysisError::input(
            what,
            format!(
                "exists and is not an analysis directory (no {MARKER} in it); an analysis replaces its whole output directory, so give a new directory or an earlier analysis's"
            ),
        ));
    }
    let dir = out
        .canonicalize()
        .map_err(|e| AnalysisError::input(&what, e.to_string()))?;
    for f in files {
        if f.canonicalize().is_ok_and(|c| c.starts_with(&dir)) {
            return Err(AnalysisError::input(
                what,
                format!("holds the input {}: it would be deleted", f.display()),
            ));
        }
    }
    Ok(())
}

/// Writes every output of `analyses` into `out`, whole or not at all.
pub fn write_all(analyses: &[Analysis], out: &Path) -> Result<(), AnalysisError> {
    let name = out
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "analysis".into());
    let parent = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(parent).map_err(|e| AnalysisError::output(parent, e))?;
    let tmp = parent.join(format!(".{name}.partial-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| AnalysisError::output(&tmp, e))?;
    let result = write_into(analyses, &tmp);
    if let Err(e) = result {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    // the earlier analysis is moved aside first and deleted only once the new one is in place
    let old = parent.join(format!(".{name}.old-{}", std::process::id()));
    let had_old = out.exists();
    if had_old {
        std::fs::rename(out, &old).map_err(|e| AnalysisError::output(out, e))?;
    }
    if let Err(e) = std::fs::rename(&tmp, out) {
        if had_old {
            let _ = std::fs::rename(&old, out);
        }
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(AnalysisError::output(out, e));
    }
    if had_old {
        let _ = std::fs::remove_dir_all(&old);
    }
    Ok(())
}

fn write_file(path: &Path, text: &str) -> Result<(), AnalysisError> {
    std::fs::write(path, text).map_err(|e| AnalysisError::output(path, e))
}

/// CSV of a pdf: `x_lo,x_hi,x,count,pdf,pdf_error` (x: arithmetic centre, or geometric for
/// log bins).
pub fn pdf_csv(p: &Pdf, log: bool) -> String {
    let mut s = String::from("x_lo,x_hi,x,count,pdf,pdf_error\n");
    for k in 0..p.len() {
        let x = if log {
            p.geometric_centre(k)
        } else {
            p.centre(k)
        };
        let _ = writeln!(
            s,
            "{:e},{:e},{:e},{},{:e},{:e}",
            p.edges[k],
            p.edges[k + 1],
            x,
            p.counts[k],
            p.density(k),
            p.error(k)
        );
    }
    s
}

/// Points (x, density, error) of the non-empty bins.
fn points(p: &Pdf, log: bool) -> Vec<(f64, f64, f64)> {
    (0..p.len())
        .filter(|&k| p.counts[k] > 0)
        .map(|k| {
            let x = if log {
                p.geometric_centre(k)
            } else {
                p.centre(k)
            };
            (x, p.density(k), p.error(k))
        })
        .collect()
}

/// The fitted density `c exp(−rate (x − from))` drawn over the fit range (up to `to_max`),
/// normalised to the fraction of values in the range; `sign` −1 draws it at −x.
fn fit_curve(f: &ExpFit, to_max: f64, sign: f64) -> Vec<(f64, f64)> {
    let to = if f.to.is_finite() { f.to } else { to_max };
    let norm = if f.to.is_finite() {
        -(-f.rate * (f.to - f.from)).exp_m1()
    } else {
        1.0
    };
    let c = f.fraction * f.rate / norm;
    (0..=60)
        .map(|k| {
            let x = f.from + (to - f.from) * k as f64 / 60.0;
            (sign * x, c * (-f.rate * (x - f.from)).exp())
        })
        .collect()
}

fn opt(f: &Option<ExpFit>) -> String {
    match f {
        Some(f) => format!(
            "{:.3} ± {:.3} (range [{}, {}], {} values, χ²/dof {})",
            f.rate,
            f.error,
            f.from,
            if f.to.is_finite() {
                format!("{}", f.to)
            } else {
                "∞".into()
            },
            f.count,
            if f.chi2_dof.is_finite() {
                format!("{:.2}", f.chi2_dof)
            } else {
                "–".into()
            }
        ),
        None => "– (no fit: fewer than 3 values, or a density that rises over the range)".into(),
    }
}

fn yes(b: [bool; 3]) -> String {
    let s: Vec<&str> = ["x", "y", "z"]
        .iter()
        .zip(b)
        .filter(|(_, b)| *b)
        .map(|(a, _)| *a)
        .collect();
    if s.is_empty() {
        "none".into()
    } else {
        s.join(", ")
    }
}

/// The forces of every file over the f0 of the first wet one (Fig. 7 puts a dry sample on
/// the scale of a wet one).
#[derive(Debug, Clone, Serialize)]
pub struct Overlay {
    /// Label of the wet file whose f0 is used.
    pub reference: String,
    /// Its f0, N.
    pub f0: f64,
    /// Per file.
    pub over_f0: Vec<OverF0>,
}

/// One file over the reference f0.
#[derive(Debug, Clone, Serialize)]
pub struct OverF0 {
    /// Label.
    pub label: String,
    /// Fit `exp(−α fn/f0)` of the compressive forces, `fn/f0 ∈ [0, ∞)`.
    pub alpha_compressive: Option<ExpFit>,
    /// Largest fn/f0.
    pub max: f64,
    /// The pdf of fn/f0.
    #[serde(skip)]
    pub pdf: Pdf,
}

/// The overlay of `all` on the f0 of its first wet file (None without a wet file).
pub fn overlay(all: &[Analysis]) -> Option<Overlay> {
    let wet = all.iter().find(|a| a.summary.wet)?;
    let f0 = wet.summary.wet_forces.as_ref()?.f0;
    let over_f0 = all
        .iter()
        .map(|a| {
            let label = a.summary.label.clone();
            // a wet file on its own f0 has all of it already
            if let (Some(w), Some(pdf)) = (&a.summary.wet_forces, &a.force_pdf_f0) {
                if w.f0 == f0 {
                    return OverF0 {
                        label,
                        alpha_compressive: w.alpha_compressive,
                        max: w.max,
                        pdf: pdf.clone(),
                    };
                }
            }
            let y: Vec<f64> = a.sample.fnormal.iter().map(|f| f / f0).collect();
            OverF0 {
                label,
                alpha_compressive: super::side_fit(&y, 1.0),
                max: y.iter().copied().fold(f64::NAN, f64::max),
                pdf: super::pdf::linear(&y, super::pdf::bin_width(&y)),
            }
        })
        .collect();
    Some(Overlay {
        reference: wet.summary.label.clone(),
        f0,
        over_f0,
    })
}

/// The layout of summary.json.
#[derive(Serialize)]
struct Json<'a> {
    samples: Vec<&'a super::Summary>,
    overlay: &'a Option<Overlay>,
}

fn write_into(all: &[Analysis], dir: &Path) -> Result<(), AnalysisError> {
    write_file(
        &dir.join(MARKER),
        "written by granmpi analyze: the next analysis into this directory replaces it whole\n",
    )?;
    let over = overlay(all);
    let json = serde_json::to_string_pretty(&Json {
        samples: all.iter().map(|a| &a.summary).collect(),
        overlay: &over,
    })
    .map_err(|e| AnalysisError::output(&dir.join("summary.json"), e))?;
    write_file(&dir.join("summary.json"), &json)?;
    let mut tables = Vec::new();
    for a in all {
        let l = slug(&a.summary.label);
        let mut put = |name: String, text: String| -> Result<(), AnalysisError> {
            write_file(&dir.join(&name), &text)?;
            tables.push(name);
            Ok(())
        };
        put(format!("{l}_force_pdf.csv"), pdf_csv(&a.force_pdf, false))?;
        put(
            format!("{l}_force_pdf_log.csv"),
            pdf_csv(&a.force_pdf_log, true),
        )?;
        if let Some(p) = &a.force_pdf_f0 {
            put(format!("{l}_force_pdf_f0.csv"), pdf_csv(p, false))?;
        }
        put(
            format!("{l}_pressure_pdf.csv"),
            pdf_csv(&a.pressure_pdf, false),
        )?;
        let c = &a.summary.coordination;
        let mut s = String::from("k,particles,fraction\n");
        for (k, &m) in c.connectivity.iter().enumerate() {
            let _ = writeln!(s, "{k},{m},{:e}", m as f64 / c.particles as f64);
        }
        put(format!("{l}_connectivity.csv"), s)?;
        let mut s =
            String::from("theta_from_deg,theta_to_deg,contacts,density,mean_fn_over_mean\n");
        for r in &a.summary.direction {
            let _ = writeln!(
                s,
                "{:.3},{:.3},{},{:e},{:e}",
                r.theta_from, r.theta_to, r.contacts, r.density, r.mean_fn
            );
        }
        put(format!("{l}_direction.csv"), s)?;
    }
    let figures = figures(all, &over, dir)?;
    write_file(
        &dir.join("report.md"),
        &markdown(all, &over, &figures, &tables),
    )?;
    Ok(())
}

/// A written figure: file stem (with .svg and .png beside it) and caption.
struct Figure {
    stem: String,
    caption: String,
}

fn figures(
    all: &[Analysis],
    over: &Option<Overlay>,
    dir: &Path,
) -> Result<Vec<Figure>, AnalysisError> {
    let mut figs = Vec::new();
    let names: Vec<&str> = all.iter().map(|a| a.summary.label.as_str()).collect();
    let who = names.join(", ");
    let mut add = |stem: &str, caption: String, r: Result<(), String>| {
        r.map_err(|e| AnalysisError::output(&dir.join(stem), e))?;
        figs.push(Figure {
            stem: stem.into(),
            caption,
        });
        Ok::<(), AnalysisError>(())
    };
    // Figs. 2, 3: pdf of fn/<fn>, linear
    let lin: Vec<Series> = all
        .iter()
        .map(|a| Series::new(&a.summary.label, points(&a.force_pdf, false)))
        .collect();
    add(
        "force_pdf",
        format!("pdf of fn/<fn> ({who}), linear scales (the paper's Figs. 2 and 3)"),
        plot::pdf_figure(
            &dir.join("force_pdf"),
            "fn / <fn>",
            "P(fn/<fn>)",
            &lin,
            (false, false),
        ),
    )?;
    // log-linear with the β fits
    let logl: Vec<Series> = all
        .iter()
        .map(|a| {
            let mut s = Series::new(&a.summary.label, points(&a.force_pdf, false));
            if let Some(f) = &a.summary.forces.beta {
                s.fits.push((
                    format!("β = {:.2}", f.rate),
                    fit_curve(f, a.summary.forces.max, 1.0),
                ));
            }
            s
        })
        .collect();
    add(
        "force_pdf_log",
        format!("pdf of fn/<fn> ({who}), log-linear, with the exponential fit of the strong forces (Figs. 2–4)"),
        plot::pdf_figure(&dir.join("force_pdf_log"), "fn / <fn>", "P(fn/<fn>)", &logl, (false, true)),
    )?;
    // log-log of the weak forces
    let loglog: Vec<Series> = all
        .iter()
        .map(|a| Series::new(&a.summary.label, points(&a.force_pdf_log, true)))
        .collect();
    add(
        "force_pdf_loglog",
        format!("pdf of fn/<fn> below the mean ({who}), log-log (Fig. 4b)"),
        plot::pdf_figure(
            &dir.join("force_pdf_loglog"),
            "fn / <fn>",
            "P(fn/<fn>)",
            &loglog,
            (true, true),
        ),
    )?;
    // Figs. 6, 7: over f0 of the first wet file (dry files are put on the same scale)
    if let Some(o) = over {
        let series: Vec<Series> = all
            .iter()
            .zip(&o.over_f0)
            .map(|(a, of)| {
                let mut s = Series::new(&a.summary.label, points(&of.pdf, false));
                let all_n = a.summary.forces.contacts.max(1) as f64;
                let side = |f: &ExpFit| ExpFit {
                    fraction: f.count as f64 / all_n,
                    ..*f
                };
                if let Some(f) = &of.alpha_compressive {
                    s.fits.push((
                        format!("α = {:.2}", f.rate),
                        fit_curve(&side(f), of.max, 1.0),
                    ));
                }
                if let Some(f) = a
                    .summary
                    .wet_forces
                    .as_ref()
                    .and_then(|w| w.alpha_tensile.as_ref())
                {
                    if a.summary.label == o.reference
                        || a.summary.wet_forces.as_ref().is_some_and(|w| w.f0 == o.f0)
                    {
                        s.fits
                            .push((format!("α = {:.2}", f.rate), fit_curve(&side(f), 1.0, -1.0)));
                    }
                }
                s
            })
            .collect();
        add(
            "force_pdf_f0",
            format!(
                "pdf of fn/f0 ({who}; f0 = {:.4e} N of {}), log-linear, with the exponential fit of each side (Figs. 6, 7)",
                o.f0, o.reference
            ),
            plot::pdf_figure(&dir.join("force_pdf_f0"), "fn / f0", "P(fn/f0)", &series, (false, true)),
        )?;
    }
    // Fig. 8: particle pressures
    let pr: Vec<Series> = all
        .iter()
        .map(|a| {
            Series::new(
                &format!(
                    "{} (over {})",
                    a.summary.label, a.summary.pressure.scale_name
                ),
                points(&a.pressure_pdf, false),
            )
        })
        .collect();
    add(
        "pressure_pdf",
        format!(
            "pdf of particle pressures over p0 (wet) or <p> (dry) ({who}), log-linear (Fig. 8)"
        ),
        plot::pdf_figure(
            &dir.join("pressure_pdf"),
            "p / scale",
            "P",
            &pr,
            (false, true),
        ),
    )?;
    // Figs. 5 and 9: one per file
    for a in all {
        let l = slug(&a.summary.label);
        let stem = format!("{l}_force_network");
        add(
            &stem,
            format!(
                "{}: force network in a slice 3 <d> thick about the middle of y (x–z plane); compressive red, tensile green, width ∝ |fn| (Fig. 5)",
                a.summary.label
            ),
            plot::force_network(&dir.join(&stem), &a.sample),
        )?;
        let stem = format!("{l}_pressure_sign");
        add(
            &stem,
            format!(
                "{}: the section of the packing by the plane through the middle of y, particles coloured by the sign of their pressure; positive red, negative blue, zero grey (Fig. 9)",
                a.summary.label
            ),
            plot::pressure_slice(&dir.join(&stem), &a.sample),
        )?;
    }
    Ok(figs)
}

/// Writes a table's header row and its separator.
fn header(m: &mut String, cols: &[&str]) {
    let _ = writeln!(m, "| {} |", cols.join(" | "));
    let _ = writeln!(m, "|{}", "---|".repeat(cols.len()));
}

fn markdown(
    all: &[Analysis],
    over: &Option<Overlay>,
    figs: &[Figure],
    tables: &[String],
) -> String {
    let mut m = String::new();
    let _ = writeln!(m, "# granmpi analysis\n");
    header(
        &mut m,
        &[
            "label",
            "file",
            "method",
            "stage",
            "converged",
            "particles",
            "ν",
            "wet",
            "periodic",
        ],
    );
    for a in all {
        let s = &a.summary;
        let _ = writeln!(
            m,
            "| {} | `{}` | {} | {} (step {}) | {} | {} | {:.4} | {} | {} |",
            s.label,
            s.file,
            s.method,
            s.stage,
            s.step,
            s.converged,
            s.particles,
            s.solid_fraction,
            if s.wet { "yes" } else { "no" },
            yes(s.periodic)
        );
    }
    let _ = writeln!(m, "\n## Contact forces\n");
    header(
        &mut m,
        &[
            "label",
            "contacts",
            "<fn> (N)",
            "fn>0 / =0 / <0",
            "below the mean",
            "P(0)",
            "peak at",
            "max",
            "β (strong forces)",
            "weak forces, P ∝ x^(−a)",
        ],
    );
    for a in all {
        let f = &a.summary.forces;
        let weak = match &f.weak_power {
            Some(w) => format!(
                "a = {:.3} ± {:.3} on [{}, {}], {} bins{}",
                w.exponent,
                w.error,
                w.from,
                w.to,
                w.bins,
                if w.decreasing {
                    " (decreasing)"
                } else {
                    " (not decreasing)"
                }
            ),
            None => "–".into(),
        };
        let _ = writeln!(
            m,
            "| {} | {} | {:.4e} | {} / {} / {} | {:.1}% | {:.3} ± {:.3} | {:.2} | {:.2} | {} | {} |",
            a.summary.label, f.contacts, f.mean_compressive, f.compressive, f.zero, f.tensile,
            100.0 * f.below_mean_fraction, f.pdf_at_zero, f.pdf_at_zero_error, f.peak, f.max,
            opt(&f.beta), weak
        );
    }
    if all.iter().any(|a| a.summary.forces.touch.is_some()) {
        let _ = writeln!(
            m,
            "\n### Kinds of contact (polyhedra; a contact is a pair, its force the sum over its points)\n"
        );
        header(&mut m, &["label", "vertex", "edge", "face"]);
        for a in all {
            if let Some(k) = a.summary.forces.touch {
                let all = (k[0] + k[1] + k[2]).max(1) as f64;
                let share = |x: usize| format!("{x} ({:.1}%)", 100.0 * x as f64 / all);
                let _ = writeln!(
                    m,
                    "| {} | {} | {} | {} |",
                    a.summary.label,
                    share(k[0]),
                    share(k[1]),
                    share(k[2])
                );
            }
        }
    }
    if all.iter().any(|a| a.summary.wet) {
        let _ = writeln!(m, "\n### Over f0 (wet files)\n");
        header(
            &mut m,
            &[
                "label",
                "f0 (N)",
                "p0 (Pa)",
                "fn/f0 from … to",
                "P(0⁻), P(0⁺)",
                "αw compressive",
                "αw tensile",
            ],
        );
        for a in all {
            if let Some(w) = &a.summary.wet_forces {
                let _ = writeln!(
                    m,
                    "| {} | {:.4e} | {:.4} | {:.3} … {:.3} | {:.3}, {:.3} | {} | {} |",
                    a.summary.label,
                    w.f0,
                    w.p0,
                    w.min,
                    w.max,
                    w.pdf_at_zero[0],
                    w.pdf_at_zero[1],
                    opt(&w.alpha_compressive),
                    opt(&w.alpha_tensile)
                );
            }
        }
    }
    if let Some(o) = over {
        if all.len() > 1 {
            let _ = writeln!(
                m,
                "\nEvery file over the f0 of {} ({:.4e} N), compressive side (Fig. 7):\n\n| label | largest fn/f0 | α compressive |\n|---|---|---|",
                o.reference, o.f0
            );
            for f in &o.over_f0 {
                let _ = writeln!(
                    m,
                    "| {} | {:.3} | {} |",
                    f.label,
                    f.max,
                    opt(&f.alpha_compressive)
                );
            }
        }
    }
    let _ = writeln!(m, "\n## Coordination\n");
    header(
        &mut m,
        &[
            "label",
            "z",
            "compressive",
            "tensile",
            "rattlers (< 2 contacts)",
            "z without rattlers",
            "wall contacts",
        ],
    );
    for a in all {
        let c = &a.summary.coordination;
        let _ = writeln!(
            m,
            "| {} | {:.3} | {:.3} | {:.3} | {} ({:.1}%) | {:.3} | {} |",
            a.summary.label,
            c.z,
            c.z_compressive,
            c.z_tensile,
            c.rattlers,
            100.0 * c.rattler_fraction,
            c.z_without_rattlers,
            c.wall_contacts
        );
    }
    let _ = writeln!(
        m,
        "\nConnectivity (fraction of particles with k contacts):\n"
    );
    let kmax = all
        .iter()
        .map(|a| a.summary.coordination.connectivity.len())
        .max()
        .unwrap_or(0);
    let _ = write!(m, "| k |");
    for a in all {
        let _ = write!(m, " {} |", a.summary.label);
    }
    let _ = write!(m, "\n|---|");
    for _ in all {
        let _ = write!(m, "---|");
    }
    let _ = writeln!(m);
    for k in 0..kmax {
        let _ = write!(m, "| {k} |");
        for a in all {
            let c = &a.summary.coordination;
            let v = c.connectivity.get(k).copied().unwrap_or(0) as f64 / c.particles as f64;
            let _ = write!(m, " {:.4} |", v);
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(m, "\n## Particle stresses\n");
    let _ = writeln!(
        m,
        "σ_i = −(1/V_i) Σ f ⊗ r, f the force on i at a contact, r from its centre to the contact point, V_i = π d_i³/(6ν) (compression positive). The check: Σ V_i σ_i / V against the stress on the walls, per axis (relative difference over max(|wall stress|, mean |p_i|)).\n"
    );
    header(
        &mut m,
        &[
            "label",
            "Σ V_i σ_i / V: xx, yy, zz (Pa)",
            "walls: xx, yy, zz (Pa)",
            "difference",
            "q/p",
            "file vs recomputed from contacts",
        ],
    );
    for a in all {
        let s = &a.summary.stress;
        let w = |k: usize| s.wall_stress[k].map_or("periodic".into(), |v| format!("{v:.4}"));
        let d = |k: usize| s.relative_difference[k].map_or("–".into(), |v| format!("{:.2e}", v));
        let _ = writeln!(
            m,
            "| {} | {:.4}, {:.4}, {:.4} | {}, {}, {} | {}, {}, {} | {:.4} | {:.1e} |",
            a.summary.label,
            s.particle_sum[0],
            s.particle_sum[4],
            s.particle_sum[8],
            w(0),
            w(1),
            w(2),
            d(0),
            d(1),
            d(2),
            s.q_over_p,
            s.file_vs_contacts
        );
    }
    let _ = writeln!(m);
    header(
        &mut m,
        &[
            "label",
            "pressure scale",
            "mean p (Pa)",
            "std p (Pa)",
            "p > 0",
            "p < 0",
            "p = 0",
        ],
    );
    for a in all {
        let p = &a.summary.pressure;
        let _ = writeln!(
            m,
            "| {} | {} = {:.4} Pa | {:.4} | {:.4} | {:.1}% | {:.1}% | {:.1}% |",
            a.summary.label,
            p.scale_name,
            p.scale,
            p.mean,
            p.std,
            100.0 * p.positive_fraction,
            100.0 * p.negative_fraction,
            100.0 * p.zero_fraction
        );
    }
    let _ = writeln!(
        m,
        "\n## Bi-percolation of positive and negative pressures\n"
    );
    let _ = writeln!(
        m,
        "Clusters of one sign over the force-carrying contacts and bonds. A cluster spans an axis when it reaches within one mean diameter of both faces of the sample (wall or open axes) or wraps around it (periodic axes). Mean pressures over the scale above.\n"
    );
    header(
        &mut m,
        &[
            "label",
            "phase",
            "particles",
            "clusters",
            "largest (of the phase)",
            "largest spans",
            "some cluster spans",
            "at the interface",
            "mean p interface",
            "mean p bulk",
        ],
    );
    for a in all {
        let p = &a.summary.percolation;
        for (name, ph) in [("p > 0", &p.positive), ("p < 0", &p.negative)] {
            let _ = writeln!(
                m,
                "| {} | {} | {} ({:.1}%) | {} | {} ({:.1}%) | {} | {} | {} | {:.3} | {:.3} |",
                a.summary.label,
                name,
                ph.particles,
                100.0 * ph.fraction,
                ph.clusters,
                ph.largest,
                100.0 * ph.largest_fraction,
                yes(ph.spans),
                yes(ph.any_spans),
                ph.interface,
                ph.mean_pressure_interface,
                ph.mean_pressure_bulk
            );
        }
        let _ = writeln!(
            m,
            "| {} | interface | {:.1}% of all particles | | | | | | | |",
            a.summary.label,
            100.0 * p.interface_fraction
        );
    }
    let _ = writeln!(
        m,
        "\nMean |p| (over the scale) against the share of a particle's contacts that lead to the other sign (are weak pressures at the interface?):\n"
    );
    let mut cols = vec!["label".to_string()];
    if let Some(a) = all.first() {
        for r in &a.summary.percolation.by_mixing {
            cols.push(if r.to == 0.0 {
                "share 0".into()
            } else {
                format!("({}, {}]", r.from, r.to)
            });
        }
    }
    header(&mut m, &cols.iter().map(|c| c.as_str()).collect::<Vec<_>>());
    for a in all {
        let _ = write!(m, "| {} |", a.summary.label);
        for r in &a.summary.percolation.by_mixing {
            let _ = write!(m, " {:.3} ({}) |", r.mean_abs_pressure, r.particles);
        }
        let _ = writeln!(m);
    }
    let _ = writeln!(m, "\n## Anisotropy\n");
    let _ = writeln!(
        m,
        "Over the compressive contacts (and, in wet files, the tensile bonds apart), each set over its own mean force. q = σ₁ − σ₃, p = tr σ / 3.\n"
    );
    header(
        &mut m,
        &[
            "label",
            "network",
            "fabric eigenvalues",
            "a_c",
            "a_n",
            "a_t",
            "(6/5)(a_c+a_n+a_t)",
            "q/p of Σ V_i σ_i / V",
        ],
    );
    for a in all {
        let sets = [
            ("compressive", Some(&a.summary.anisotropy)),
            ("tensile", a.summary.anisotropy_tensile.as_ref()),
        ];
        for (name, f) in sets {
            let Some(f) = f else { continue };
            let _ = writeln!(
                m,
                "| {} | {name} ({} contacts) | {:.4}, {:.4}, {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
                a.summary.label,
                f.contacts,
                f.fabric_eigenvalues[0],
                f.fabric_eigenvalues[1],
                f.fabric_eigenvalues[2],
                f.a_c,
                f.a_n,
                f.a_t,
                f.q_over_p_estimate,
                a.summary.stress.q_over_p
            );
        }
    }
    let _ = writeln!(m, "\n## Figures\n");
    for f in figs {
        let _ = writeln!(
            m,
            "**{}**\n\n![{}]({}.svg)\n\n([PNG]({}.png))\n",
            f.caption, f.stem, f.stem, f.stem
        );
    }
    let _ = writeln!(m, "## How the numbers are made\n");
    let _ = writeln!(
        m,
        "- Forces: the force-carrying particle–particle contacts (overlaps, and liquid bonds across a gap); wall contacts are left out of the pdfs and z but count in the particle stresses. <fn> is the mean compressive force.\n\
         - Linear bins: Freedman–Diaconis width rounded down to 1, 2 or 5 × 10^k, zero a bin edge, tail bins merged outwards from the mode until each holds ≥ {} values. Log bins: {} per decade. Errors: Poisson.\n\
         - β, αw: maximum-likelihood fits of an exponential truncated to the stated range, standard error from the Fisher information; χ²/dof of the binned data against the fit. The weak-force exponent a: weighted least squares of ln P on ln x over the log bins in its range holding ≥ {} values; 'decreasing' when a > 2 standard errors.\n\
         - Rattlers: particles with fewer than two force-carrying contacts, walls counted.\n\
         - Tables: {}.",
        super::pdf::MIN_TAIL_COUNT,
        super::pdf::LOG_BINS_PER_DECADE,
        super::pdf::MIN_FIT_COUNT,
        tables.iter().map(|t| format!("`{t}`")).collect::<Vec<_>>().join(", ")
    );
    m
}
