//! Figures with `plotters`, each written as SVG and PNG. Text in PNGs is drawn with the
//! DejaVu Sans font compiled into the binary (assets/fonts, Bitstream Vera licence), so no
//! system font is needed.

use std::path::Path;
use std::sync::Once;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::Sample;

static FONT: Once = Once::new();

fn register_font() {
    FONT.call_once(|| {
        let bytes: &'static [u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
        // the font is compiled in: a failure here is a bug of the build, not of the input
        if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_err() {
            panic!("the compiled-in font assets/fonts/DejaVuSans.ttf is not a TrueType font");
        }
    });
}

/// One data set of a pdf figure: points (x, y, error) and fitted curves.
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend.
    pub label: String,
    /// (x, density, error).
    pub points: Vec<(f64, f64, f64)>,
    /// Fitted curves with their legends.
    pub fits: Vec<(String, Vec<(f64, f64)>)>,
}

impl Series {
    /// A series without fits.
    pub fn new(label: &str, points: Vec<(f64, f64, f64)>) -> Self {
        Series {
            label: label.into(),
            points,
            fits: Vec::new(),
        }
    }
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
];

fn e2s<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// A pdf figure (points with error bars, fits as lines) on linear or log axes
/// (`log = (x, y)`), written as `stem.svg` and `stem.png`.
pub fn pdf_figure(
    stem: &Path,
    xlabel: &str,
    ylabel: &str,
    series: &[Series],
    log: (bool, bool),
) -> Result<(), String> {
    register_font();
    let pts = || series.iter().flat_map(|s| s.points.iter());
    let xs = || pts().map(|p| p.0);
    let (mut x0, mut x1) = (
        xs().fold(f64::INFINITY, f64::min),
        xs().fold(f64::NEG_INFINITY, f64::max),
    );
    if !x0.is_finite() {
        (x0, x1) = (0.0, 1.0);
    }
    let pos = || pts().filter(|p| p.1 > 0.0).map(|p| p.1);
    let (mut y0, mut y1) = (
        pos().fold(f64::INFINITY, f64::min),
        pos().fold(f64::NEG_INFINITY, f64::max),
    );
    if !y0.is_finite() {
        (y0, y1) = (1e-3, 1.0);
    }
    if log.0 {
        x0 = x0.max(1e-12) / 1.5;
        x1 *= 1.5;
    } else {
        let pad = 0.03 * (x1 - x0).max(1e-12);
        x0 = if x0 >= 0.0 { 0.0 } else { x0 - pad };
        x1 += pad;
    }
    if log.1 {
        y0 /= 2.0;
        y1 *= 2.0;
    } else {
        y0 = 0.0;
        y1 *= 1.1;
    }
    // finite ranges (values near the end of double precision, from a strange file, would
    // overflow the padding, and plotters' tick search never ends on an infinite axis)
    let fin = |v: f64| v.clamp(-f64::MAX, f64::MAX);
    (x0, x1, y0, y1) = (fin(x0), fin(x1), fin(y0), fin(y1));
    if !(x1 > x0) {
        (x0, x1) = if log.0 { (1e-3, 1.0) } else { (0.0, 1.0) };
    }
    if !(y1 > y0) || (log.1 && !(y0 > 0.0)) {
        (y0, y1) = (1e-3, 1.0);
    }
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let size = (900u32, 620u32);
    macro_rules! go {
        ($xr:expr, $yr:expr) => {{
            draw_pdf(
                &SVGBackend::new(&svg, size).into_drawing_area(),
                $xr,
                $yr,
                (xlabel, ylabel),
                series,
                y0,
            )?;
            draw_pdf(
                &BitMapBackend::new(&png, size).into_drawing_area(),
                $xr,
                $yr,
                (xlabel, ylabel),
                series,
                y0,
            )?;
        }};
    }
    match log {
        (false, false) => go!(x0..x1, y0..y1),
        (false, true) => go!(x0..x1, (y0..y1).log_scale()),
        (true, false) => go!((x0..x1).log_scale(), y0..y1),
        (true, true) => go!((x0..x1).log_scale(), (y0..y1).log_scale()),
    }
    Ok(())
}

/// An axis label with at most 4 significant digits (log axes put ticks at values such as
/// 9.999999999999999e-6), in exponent form outside [1e-3, 1e4).
fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e4).contains(&a) {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        s.to_string()
    } else {
        let s = format!("{v:.3e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = m.trim_end_matches('0').trim_end_matches('.');
        format!("{m}e{e}")
    }
}

fn draw_pdf<DB, X, Y>(
    root: &DrawingArea<DB, Shift>,
    xr: X,
    yr: Y,
    labels: (&str, &str),
    series: &[Series],
    y_floor: f64,
) -> Result<(), String>
where
    DB: DrawingBackend,
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    root.fill(&WHITE).map_err(e2s)?;
    let mut chart = ChartBuilder::on(root)
        .margin(18)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(xr, yr)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .x_desc(labels.0)
        .y_desc(labels.1)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(WHITE)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .draw()
        .map_err(e2s)?;
    for (k, s) in series.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        chart
            .draw_series(s.points.iter().filter(|p| p.1 > 0.0 || y_floor <= 0.0).map(
                |&(x, y, e)| {
                    ErrorBar::new_vertical(x, (y - e).max(y_floor), y, y + e, c.stroke_width(1), 5)
                },
            ))
            .map_err(e2s)?;
        chart
            .draw_series(
                s.points
                    .iter()
                    .filter(|p| p.1 > 0.0 || y_floor <= 0.0)
                    .map(|&(x, y, _)| Circle::new((x, y), 4, c.filled())),
            )
            .map_err(e2s)?
            .label(s.label.as_str())
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, c.filled()));
        for (name, curve) in &s.fits {
            chart
                .draw_series(LineSeries::new(
                    curve.iter().copied().filter(|p| p.1 > 0.0),
                    c.stroke_width(2),
                ))
                .map_err(e2s)?
                .label(format!("{}: {name}", s.label))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(e2s)?;
    root.present().map_err(e2s)?;
    Ok(())
}

/// The slab of a sample drawn in the maps: centre and half-thickness along y.
fn slab(s: &Sample) -> (f64, f64) {
    let (lo, hi) = s.extent();
    (0.5 * (lo[1] + hi[1]), 1.5 * s.mean_diameter())
}

/// Plot window (x and z ranges) and image size for a map.
fn window(s: &Sample) -> ((f64, f64), (f64, f64), (u32, u32)) {
    let (lo, hi) = s.extent();
    let pad = 0.5 * s.mean_diameter();
    let (mut x0, mut x1, mut z0, mut z1) = (lo[0] - pad, hi[0] + pad, lo[2] - pad, hi[2] + pad);
    // a window beyond double precision (a sphere of a strange file): the box instead (the
    // reader checks that it is finite)
    let ok = |a: f64, b: f64| b > a && (b - a).is_finite();
    if !(ok(x0, x1) && ok(z0, z1)) {
        (x0, x1) = (s.meta.box_lo[0], s.meta.box_hi[0]);
        (z0, z1) = (s.meta.box_lo[2], s.meta.box_hi[2]);
    }
    let w = 900u32;
    // clamped before the conversion (an extreme aspect would overflow the u32)
    let h = ((w - 100) as f64 * (z1 - z0) / (x1 - x0)).floor() + 100.0;
    let h = if h.is_nan() {
        300
    } else {
        h.clamp(300.0, 2000.0) as u32
    };
    ((x0, x1), (z0, z1), (w, h))
}

/// Fig. 5: the force network in a slab 3 <d> thick about the middle of y, projected on
/// x–z; segments between particle centres, compressive red, tensile green, width ∝ |fn|.
pub fn force_network(stem: &Path, s: &Sample) -> Result<(), String> {
    register_font();
    let (yc, half) = slab(s);
    let fmax = s.fnormal.iter().fold(0.0f64, |a, f| a.max(f.abs()));
    let mut segs: Vec<Segment> = Vec::new();
    for (k, e) in s.edges.iter().enumerate() {
        let xa = s.position[e.a];
        let n = s.normal[k];
        let l = s.radius[e.a] + s.radius[e.b] + s.gap[k];
        let ym = xa[1] + 0.5 * l * n[1];
        if (ym - yc).abs() > half || s.fnormal[k] == 0.0 {
            continue;
        }
        let xb = [xa[0] + l * n[0], xa[2] + l * n[2]];
        segs.push(((xa[0], xa[2]), (xb[0], xb[1]), s.fnormal[k]));
    }
    // only the part inside the window: a far end (a long contact of a strange file) would
    // overflow the pixel coordinates
    let (xr, zr, _) = window(s);
    let mut segs: Vec<Segment> = segs
        .into_iter()
        .filter_map(|(a, b, f)| clip_segment(a, b, xr, zr).map(|(a, b)| (a, b, f)))
        .collect();
    // weak forces first, so the strong ones are on top
    segs.sort_by(|a, b| a.2.abs().total_cmp(&b.2.abs()));
    map_files(stem, s, &Segments { segs, fmax })
}

/// The part of segment a–b inside the rectangle xr × zr (Liang–Barsky), if any.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    xr: (f64, f64),
    zr: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dz) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - xr.0),
        (dx, xr.1 - a.0),
        (-dz, a.1 - zr.0),
        (dz, zr.1 - a.1),
    ] {
        if !(p.is_finite() && q.is_finite()) {
            return None;
        }
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    (t0 <= t1).then(|| {
        (
            (a.0 + t0 * dx, a.1 + t0 * dz),
            (a.0 + t1 * dx, a.1 + t1 * dz),
        )
    })
}

/// What a map draws inside its axes, on any backend.
trait MapBody {
    fn draw<DB: DrawingBackend>(
        &self,
        chart: &mut Map<'_, DB>,
        xr: (f64, f64),
    ) -> Result<(), String>;
}

/// Writes a map of the sample's x–z window as `stem.svg` and `stem.png`.
fn map_files(stem: &Path, s: &Sample, body: &impl MapBody) -> Result<(), String> {
    let (xr, zr, size) = window(s);
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    map_draw(
        &SVGBackend::new(&svg, size).into_drawing_area(),
        xr,
        zr,
        |c| body.draw(c, xr),
    )?;
    map_draw(
        &BitMapBackend::new(&png, size).into_drawing_area(),
        xr,
        zr,
        |c| body.draw(c, xr),
    )?;
    Ok(())
}

type Map<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn map_draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    xr: (f64, f64),
    zr: (f64, f64),
    body: impl FnOnce(&mut Map<'_, DB>) -> Result<(), String>,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(e2s)?;
    let mut chart = ChartBuilder::on(root)
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(xr.0..xr.1, zr.0..zr.1)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("z (m)")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .x_label_formatter(&|v| format!("{v:.3}"))
        .y_label_formatter(&|v| format!("{v:.3}"))
        .draw()
        .map_err(e2s)?;
    body(&mut chart)?;
    root.present().map_err(e2s)?;
    Ok(())
}

/// A segment of the force network: from, to (x, z) and fn.
type Segment = ((f64, f64), (f64, f64), f64);

/// Segments over the largest |fn|.
struct Segments {
    segs: Vec<Segment>,
    fmax: f64,
}

impl MapBody for Segments {
    fn draw<DB: DrawingBackend>(
        &self,
        chart: &mut Map<'_, DB>,
        _: (f64, f64),
    ) -> Result<(), String> {
        let red = RGBColor(200, 30, 30);
        let green = RGBColor(20, 150, 50);
        chart
            .draw_series(self.segs.iter().map(|&(a, b, f)| {
                let w = 1
                    + (5.0 * (f.abs() / self.fmax.max(f64::MIN_POSITIVE)).min(1.0)).round() as u32;
                let c = if f > 0.0 { red } else { green };
                PathElement::new(vec![a, b], c.stroke_width(w))
            }))
            .map_err(e2s)?;
        Ok(())
    }
}

/// Fig. 9: the cross-section of the packing by the plane y = middle of the sample: each
/// particle the plane cuts is drawn as its section disc, coloured by the sign of its
/// pressure (positive red, negative blue, zero grey).
pub fn pressure_slice(stem: &Path, s: &Sample) -> Result<(), String> {
    register_font();
    let (yc, _) = slab(s);
    let (xr, zr, _) = window(s);
    let parts: Vec<(f64, f64, f64, f64)> = (0..s.n())
        .filter_map(|i| {
            let dy = s.position[i][1] - yc;
            let r = s.radius[i];
            // centres outside the window (when it is the box: a strange file) are left out:
            // they would overflow the pixel coordinates
            let (x, z) = (s.position[i][0], s.position[i][2]);
            let inside = x >= xr.0 && x <= xr.1 && z >= zr.0 && z <= zr.1;
            (inside && dy.abs() < r).then(|| {
                (
                    s.position[i][0],
                    s.position[i][2],
                    (r * r - dy * dy).sqrt(),
                    s.pressure[i],
                )
            })
        })
        .collect();
    map_files(stem, s, &Discs { parts })
}

/// Section discs (x, z, radius, pressure).
struct Discs {
    parts: Vec<(f64, f64, f64, f64)>,
}

impl MapBody for Discs {
    fn draw<DB: DrawingBackend>(
        &self,
        chart: &mut Map<'_, DB>,
        xr: (f64, f64),
    ) -> Result<(), String> {
        let (w, _) = chart.plotting_area().dim_in_pixel();
        let px = w as f64 / (xr.1 - xr.0);
        let red = RGBColor(205, 40, 40);
        let blue = RGBColor(40, 80, 200);
        let grey = RGBColor(170, 170, 170);
        // at most a few image widths (a huge sphere of a strange file)
        let radius = |r: f64| ((r * px).round().min(4.0 * w as f64) as i32).max(1);
        chart
            .draw_series(self.parts.iter().map(|&(x, z, r, p)| {
                let c = if p > 0.0 {
                    red
                } else if p < 0.0 {
                    blue
                } else {
                    grey
                };
                Circle::new((x, z), radius(r), c.filled())
            }))
            .map_err(e2s)?;
        chart
            .draw_series(self.parts.iter().map(|&(x, z, r, _)| {
                Circle::new((x, z), radius(r), BLACK.mix(0.5).stroke_width(1))
            }))
            .map_err(e2s)?;
        Ok(())
    }
}

#[cfg(test)]
mod clip_tests {
    use super::clip_segment;

    #[test]
    fn a_segment_is_clipped_to_the_window() {
        let w = ((0.0, 1.0), (0.0, 1.0));
        assert_eq!(
            clip_segment((0.5, 0.5), (0.6, 0.5), w.0, w.1),
            Some(((0.5, 0.5), (0.6, 0.5)))
        );
        // far out: cut at the border
        let (a, b) = clip_segment((0.5, 0.5), (1e9, 0.5), w.0, w.1).unwrap();
        assert_eq!(a, (0.5, 0.5));
        assert!((b.0 - 1.0).abs() < 1e-12 && b.1 == 0.5);
        // outside entirely
        assert_eq!(clip_segment((2.0, 2.0), (3.0, 2.0), w.0, w.1), None);
    }
}

#[cfg(test)]
mod tick_tests {
    #[test]
    fn ticks_are_short() {
        assert_eq!(super::tick(9.999999999999999e-6), "1e-5");
        assert_eq!(super::tick(0.001), "0.001");
        assert_eq!(super::tick(2.5), "2.5");
        assert_eq!(super::tick(100.0), "100");
        assert_eq!(super::tick(0.0), "0");
    }
}
