//! Probability densities from samples, and the fits the paper quotes.
//!
//! **Binning rule** (linear scale). The width is Freedman–Diaconis, `h = 2 IQR n^(-1/3)`,
//! rounded down to 1, 2 or 5 × 10^k so that zero is a bin edge: bins are `[k h, (k+1) h)`,
//! and the first bin on either side of zero gives the value of the pdf at zero. Going
//! outwards from the mode, a bin with fewer than [`MIN_TAIL_COUNT`] counts is merged with
//! the next ones until the merged bin has that many (or the data end), so each point of
//! the tails has a Poisson error of at most about 30% while the body keeps its resolution.
//! The density of a bin is `count / (n width)`, its error `√count / (n width)` (Poisson).
//!
//! **Log scale** (weak forces): [`LOG_BINS_PER_DECADE`] bins per decade from the decade of
//! the smallest positive value, no merging.
//!
//! **Exponential fits** are maximum-likelihood fits of an exponential truncated to the fit
//! range `[a, b]` (b may be infinite) to the values in it: the rate `β` solves
//! `mean(x − a) = 1/β − L / (e^{βL} − 1)` (L = b − a), and its standard error is
//! `1 / √(m I(β))`, `I(β) = 1/β² − L² e^{βL} / (e^{βL} − 1)²` the Fisher information of one
//! value (m values in the range). Unlike a least-squares line through log counts, this uses
//! every value, needs no bins, and is unbiased for large m. The χ²/dof of the binned data
//! against the fitted density over the same range says whether the tail is exponential.
//!
//! **Power-law fits** (weak forces, `P ∝ x^(−a)`): weighted least squares of `ln P` against
//! `ln x` on the log bins inside the fit range with at least [`MIN_FIT_COUNT`] counts,
//! weights `count` (the inverse variance of `ln P` for Poisson counts).

use serde::Serialize;

/// Most linear bins over the range of the data (before merging).
pub const MAX_BINS: usize = 100_000;
/// Counts a tail bin must reach before it stands alone.
pub const MIN_TAIL_COUNT: u64 = 10;
/// Log-scale bins per decade.
pub const LOG_BINS_PER_DECADE: usize = 5;
/// Counts a log bin needs to enter a power-law fit.
pub const MIN_FIT_COUNT: u64 = 5;

/// A binned probability density.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Pdf {
    /// Bin edges (`len + 1` values).
    pub edges: Vec<f64>,
    /// Counts per bin.
    pub counts: Vec<u64>,
    /// Number of values the density is normalised by (all of them, in range or not).
    pub n: u64,
}

impl Pdf {
    /// Number of bins.
    pub fn len(&self) -> usize {
        self.counts.len()
    }
    /// True without bins.
    pub fn is_empty(&self) -> bool {
        self.counts.is_empty()
    }
    /// Bin centre (arithmetic; geometric for log bins is [`Pdf::geometric_centre`]).
    pub fn centre(&self, k: usize) -> f64 {
        0.5 * (self.edges[k] + self.edges[k + 1])
    }
    /// Geometric centre of a bin (for log bins).
    pub fn geometric_centre(&self, k: usize) -> f64 {
        (self.edges[k] * self.edges[k + 1]).sqrt()
    }
    /// Bin width.
    pub fn width(&self, k: usize) -> f64 {
        self.edges[k + 1] - self.edges[k]
    }
    /// Density of bin k.
    pub fn density(&self, k: usize) -> f64 {
        self.counts[k] as f64 / (self.n as f64 * self.width(k))
    }
    /// Poisson error of the density of bin k.
    pub fn error(&self, k: usize) -> f64 {
        (self.counts[k] as f64).sqrt() / (self.n as f64 * self.width(k))
    }
    /// Density at x (of the bin holding it; 0 outside).
    pub fn at(&self, x: f64) -> Option<(f64, f64)> {
        (0..self.len())
            .find(|&k| self.edges[k] <= x && x < self.edges[k + 1])
            .map(|k| (self.density(k), self.error(k)))
    }
}

/// The Freedman–Diaconis width of `x`, rounded down to 1, 2 or 5 × 10^k.
pub fn bin_width(x: &[f64]) -> f64 {
    let mut s: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if s.len() < 2 {
        return 1.0;
    }
    s.sort_by(f64::total_cmp);
    let q = |p: f64| s[((s.len() - 1) as f64 * p).round() as usize];
    let range = s[s.len() - 1] - s[0];
    if range <= 0.0 {
        // all values equal: one bin a tenth of their size wide (or 1 for zeros)
        return if s[0] == 0.0 {
            1.0
        } else {
            nice_floor(0.1 * s[0].abs())
        };
    }
    let mut iqr = q(0.75) - q(0.25);
    if iqr <= 0.0 {
        iqr = range;
    }
    // at most MAX_BINS bins over the range
    nice_floor((2.0 * iqr / (s.len() as f64).cbrt()).max(range / MAX_BINS as f64))
}

/// The largest of 1, 2, 5 × 10^k not above v (v > 0).
pub fn nice_floor(v: f64) -> f64 {
    let e = v.log10().floor();
    let base = 10f64.powf(e);
    let m = v / base;
    let f = if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    };
    f * base
}

/// Linear-scale pdf of `x` with width `h` (bins on multiples of h, zero an edge) and merged
/// tails (the rule in the module doc).
pub fn linear(x: &[f64], h: f64) -> Pdf {
    let n = x.len() as u64;
    let finite: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        return Pdf {
            edges: vec![0.0, h],
            counts: vec![0],
            n,
        };
    }
    let lo = finite.iter().fold(f64::INFINITY, |a, &b| a.min(b));
    let hi = finite.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
    let k0 = (lo / h).floor() as i64;
    let k1 = (hi / h).floor() as i64 + 1;
    let nb = (k1 - k0) as usize;
    let mut counts = vec![0u64; nb];
    for &v in &finite {
        let k = ((v / h).floor() as i64 - k0).clamp(0, nb as i64 - 1) as usize;
        counts[k] += 1;
    }
    let edges_fine: Vec<f64> = (0..=nb).map(|k| (k0 + k as i64) as f64 * h).collect();
    // the index of the fine bin starting at zero: no merged bin straddles it
    let zero = (-k0).clamp(0, nb as i64) as usize;
    // merge outwards from the mode
    let mode = (0..nb)
        .max_by_key(|&k| (counts[k], std::cmp::Reverse(k)))
        .unwrap_or(0);
    let mut right: Vec<(usize, usize, u64)> = Vec::new(); // (first, last+1, count)
    let mut k = mode + 1;
    while k < nb {
        let start = k;
        let mut c = 0;
        while k < nb && c < MIN_TAIL_COUNT {
            c += counts[k];
            k += 1;
            if k == zero {
                break;
            }
        }
        right.push((start, k, c));
    }
    let mut left: Vec<(usize, usize, u64)> = Vec::new();
    let mut k = mode as i64 - 1;
    while k >= 0 {
        let end = k as usize + 1;
        let mut c = 0;
        while k >= 0 && c < MIN_TAIL_COUNT {
            c += counts[k as usize];
            k -= 1;
            if k + 1 == zero as i64 {
                break;
            }
        }
        left.push(((k + 1) as usize, end, c));
    }
    let mut edges = Vec::new();
    let mut out = Vec::new();
    for &(a, _, c) in left.iter().rev() {
        edges.push(edges_fine[a]);
        out.push(c);
    }
    edges.push(edges_fine[mode]);
    out.push(counts[mode]);
    for &(a, _, c) in &right {
        edges.push(edges_fine[a]);
        out.push(c);
    }
    edges.push(edges_fine[nb]);
    Pdf {
        edges,
        counts: out,
        n,
    }
}

/// Log-scale pdf of the positive values of `x` below `upper` (all of x normalises it).
pub fn logarithmic(x: &[f64], upper: f64) -> Pdf {
    let n = x.len() as u64;
    let pos: Vec<f64> = x
        .iter()
        .copied()
        .filter(|&v| v > 0.0 && v < upper && v.is_finite())
        .collect();
    let lo = pos.iter().fold(upper, |a, &b| a.min(b));
    let d0 = lo.log10().floor();
    let d1 = upper.log10().ceil();
    let nb = (((d1 - d0) as usize) * LOG_BINS_PER_DECADE).max(1);
    let step = 1.0 / LOG_BINS_PER_DECADE as f64;
    let edges: Vec<f64> = (0..=nb).map(|k| 10f64.powf(d0 + k as f64 * step)).collect();
    let mut counts = vec![0u64; nb];
    for &v in &pos {
        let k = (((v.log10() - d0) / step).floor() as i64).clamp(0, nb as i64 - 1) as usize;
        counts[k] += 1;
    }
    Pdf { edges, counts, n }
}

/// A fit of an exponential `P ∝ exp(−rate x)` on `[from, to]`.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct ExpFit {
    /// The rate (β or αw).
    pub rate: f64,
    /// Its standard error.
    pub error: f64,
    /// Lower end of the fit range.
    pub from: f64,
    /// Upper end (infinite: unbounded).
    #[serde(serialize_with = "finite_or_null")]
    pub to: f64,
    /// Values in the range.
    pub count: u64,
    /// Fraction of all values in the range.
    pub fraction: f64,
    /// χ² per degree of freedom of the binned data against the fit (NaN: too few bins).
    #[serde(serialize_with = "finite_or_null")]
    pub chi2_dof: f64,
}

fn finite_or_null<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else {
        s.serialize_none()
    }
}

/// Maximum-likelihood rate of an exponential truncated to `[a, b]` fitted to the values of
/// `x` in it, with its χ² against `pdf` (None with fewer than 3 values).
pub fn exponential_fit(x: &[f64], a: f64, b: f64, pdf: Option<&Pdf>) -> Option<ExpFit> {
    let inr: Vec<f64> = x.iter().copied().filter(|&v| v >= a && v <= b).collect();
    let m = inr.len();
    if m < 3 {
        return None;
    }
    let mean = inr.iter().map(|v| v - a).sum::<f64>() / m as f64;
    if mean <= 0.0 {
        return None;
    }
    let l = b - a;
    // mean of x − a under the truncated exponential of rate r
    let g = |r: f64| -> f64 {
        if !l.is_finite() {
            return 1.0 / r;
        }
        let t = r * l;
        if t.abs() < 1e-8 {
            return 0.5 * l - r * l * l / 12.0;
        }
        1.0 / r - l / t.exp_m1()
    };
    let rate = if l.is_finite() {
        // g decreases from L/2 (r → 0) ... ; r may be negative (a rising density)
        if mean >= 0.5 * l {
            return None;
        }
        let (mut lo, mut hi) = (1e-12, 1.0 / mean);
        while g(hi) > mean {
            hi *= 2.0;
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if g(mid) > mean {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    } else {
        1.0 / mean
    };
    // Fisher information of one value: the variance of x under the truncated density,
    // 1/β² − L² e^{−t} / (1 − e^{−t})², t = βL (written with e^{−t} so that a large t does
    // not overflow; its series L²/12 (1 − t²/20) for a small t, where the difference
    // cancels)
    let info = if l.is_finite() {
        let t = rate * l;
        if t < 1e-2 {
            l * l / 12.0 * (1.0 - t * t / 20.0)
        } else {
            let e = (-t).exp();
            1.0 / (rate * rate) - l * l * e / ((1.0 - e) * (1.0 - e))
        }
    } else {
        1.0 / (rate * rate)
    };
    let error = 1.0 / (m as f64 * info).sqrt();
    let chi2_dof = pdf.map_or(f64::NAN, |p| chi2(p, rate, a, b, m as f64, x.len() as f64));
    Some(ExpFit {
        rate,
        error,
        from: a,
        to: b,
        count: m as u64,
        fraction: m as f64 / x.len() as f64,
        chi2_dof,
    })
}

/// χ²/dof of the bins of `p` inside [a, b] against the truncated exponential of `rate`
/// carrying `m` of the `n` values.
fn chi2(p: &Pdf, rate: f64, a: f64, b: f64, m: f64, n: f64) -> f64 {
    let norm = if b.is_finite() {
        -(-rate * (b - a)).exp_m1()
    } else {
        1.0
    };
    let cdf = |x: f64| -> f64 { -(-rate * (x - a)).exp_m1() / norm };
    let mut s = 0.0;
    let mut bins = 0;
    for k in 0..p.len() {
        let (e0, e1) = (p.edges[k], p.edges[k + 1]);
        if e0 < a || e1 > b {
            continue;
        }
        let expected = m * (cdf(e1) - cdf(e0));
        if expected <= 0.0 {
            continue;
        }
        let d = p.counts[k] as f64 - expected;
        s += d * d / expected;
        bins += 1;
    }
    let _ = n;
    if bins < 3 {
        return f64::NAN;
    }
    // the count in the range and the rate are both taken from the data: two constraints
    s / (bins - 2) as f64
}

/// A power-law fit `P ∝ x^(−exponent)`.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct PowerFit {
    /// The exponent a of `x^(−a)` (positive: decreasing).
    pub exponent: f64,
    /// Its standard error.
    pub error: f64,
    /// Fit range.
    pub from: f64,
    /// Fit range.
    pub to: f64,
    /// Bins used.
    pub bins: usize,
    /// The pdf decreases (exponent more than two standard errors above zero).
    pub decreasing: bool,
}

/// Weighted least squares of ln P against ln x over the bins of `p` inside `[a, b]`.
pub fn power_fit(p: &Pdf, a: f64, b: f64) -> Option<PowerFit> {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let mut bins = 0;
    for k in 0..p.len() {
        if p.edges[k] < a * (1.0 - 1e-12) || p.edges[k + 1] > b * (1.0 + 1e-12) {
            continue;
        }
        if p.counts[k] < MIN_FIT_COUNT {
            continue;
        }
        let w = p.counts[k] as f64;
        let x = p.geometric_centre(k).ln();
        let y = p.density(k).ln();
        sw += w;
        sx += w * x;
        sy += w * y;
        sxx += w * x * x;
        sxy += w * x * y;
        bins += 1;
    }
    if bins < 3 {
        return None;
    }
    let det = sw * sxx - sx * sx;
    if det <= 0.0 {
        return None;
    }
    let slope = (sw * sxy - sx * sy) / det;
    let error = (sw / det).sqrt();
    Some(PowerFit {
        exponent: -slope,
        error,
        from: a,
        to: b,
        bins,
        decreasing: -slope > 2.0 * error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    fn exponential_sample(rate: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = Pcg64::seed_from_u64(seed);
        (0..n)
            .map(|_| -(1.0 - rng.random::<f64>()).ln() / rate)
            .collect()
    }

    #[test]
    fn exponential_rate_comes_back_within_its_error_bar() {
        for (rate, seed) in [(1.4, 1), (0.97, 2), (4.0, 3)] {
            let x = exponential_sample(rate, 20_000, seed);
            let p = linear(&x, bin_width(&x));
            let f = exponential_fit(&x, 0.0, f64::INFINITY, Some(&p)).unwrap();
            assert!(
                (f.rate - rate).abs() < 2.0 * f.error,
                "rate {rate}: fitted {} ± {}",
                f.rate,
                f.error
            );
            assert!((f.error / f.rate - 1.0 / (20_000f64).sqrt()).abs() < 1e-3);
            assert!(f.chi2_dof < 2.0, "chi2/dof {}", f.chi2_dof);
        }
    }

    #[test]
    fn shifted_and_truncated_ranges_fit_the_same_rate() {
        let x = exponential_sample(1.4, 50_000, 7);
        // the tail beyond 1 is again exponential of the same rate (memorylessness)
        let tail = exponential_fit(&x, 1.0, f64::INFINITY, None).unwrap();
        assert!((tail.rate - 1.4).abs() < 2.0 * tail.error, "{tail:?}");
        // truncated to [0, 1]: the truncated likelihood must still find 1.4
        let cut = exponential_fit(&x, 0.0, 1.0, None).unwrap();
        assert!((cut.rate - 1.4).abs() < 2.0 * cut.error, "{cut:?}");
        // a truncated fit of a uniform sample gives a rate near zero, not nonsense
        let u: Vec<f64> = (0..10_000).map(|k| (k as f64 + 0.5) / 10_000.0).collect();
        assert!(exponential_fit(&u, 0.0, 1.0, None).is_none_or(|f| f.rate < 0.1));
    }

    #[test]
    fn zero_is_a_bin_edge_and_the_pdf_integrates_to_one() {
        let x = exponential_sample(1.0, 5_000, 11);
        let h = bin_width(&x);
        let p = linear(&x, h);
        assert_eq!(p.edges[0], 0.0);
        let total: f64 = (0..p.len()).map(|k| p.density(k) * p.width(k)).sum();
        assert!((total - 1.0).abs() < 1e-12);
        assert_eq!(p.counts.iter().sum::<u64>(), 5_000);
        // every tail bin beyond the mode holds at least MIN_TAIL_COUNT, except the last
        for k in 1..p.len() - 1 {
            assert!(p.counts[k] >= MIN_TAIL_COUNT, "bin {k}: {}", p.counts[k]);
        }
        // the value at zero of exp(-x) is 1
        let (p0, e0) = p.at(0.0).unwrap();
        assert!((p0 - 1.0).abs() < 3.0 * e0 + 0.5 * h, "P(0) = {p0} ± {e0}");
    }

    #[test]
    fn merged_tail_bins_never_straddle_zero() {
        // h = 0.1: 4 values in [-0.1, 0), 6 in [0, 0.1), 12 in [0.1, 0.2), 30 at the mode
        // [0.2, 0.3)
        let mut x = vec![-0.05; 4];
        x.extend(vec![0.05; 6]);
        x.extend(vec![0.15; 12]);
        x.extend(vec![0.25; 30]);
        let p = linear(&x, 0.1);
        assert!(p.edges.contains(&0.0), "{:?}", p.edges);
        let (d, _) = p.at(-0.05).unwrap();
        assert!((d * 52.0 * 0.1 - 4.0).abs() < 1e-9, "{:?}", p);
        assert_eq!(p.counts.iter().sum::<u64>(), 52);
        // a wide signed sample: zero stays an edge whatever the merging
        let mut rng = Pcg64::seed_from_u64(9);
        let y: Vec<f64> = (0..3000).map(|_| rng.random::<f64>() * 3.0 - 0.3).collect();
        let p = linear(&y, bin_width(&y));
        assert!(p.edges.contains(&0.0), "{:?}", p.edges);
    }

    #[test]
    fn truncated_fits_stay_finite_at_extreme_rates() {
        // a very steep density on a long range (βL ≫ 709)
        let steep = exponential_sample(50.0, 10_000, 4);
        let f = exponential_fit(&steep, 0.0, 100.0, None).unwrap();
        assert!(
            f.error.is_finite() && (f.rate - 50.0).abs() < 3.0 * f.error,
            "{f:?}"
        );
        // a nearly flat one (βL ≪ 1): a finite, positive error
        let flat: Vec<f64> = (0..10_000)
            .map(|k| (k as f64 + 0.5) / 10_000.0 * (1.0 - 1e-4 * (k as f64 / 10_000.0)))
            .collect();
        if let Some(f) = exponential_fit(&flat, 0.0, 1.0, None) {
            assert!(f.error.is_finite() && f.error > 0.0, "{f:?}");
        }
    }

    #[test]
    fn nice_widths() {
        assert_eq!(nice_floor(0.37), 0.2);
        assert_eq!(nice_floor(0.6), 0.5);
        assert_eq!(nice_floor(0.1), 0.1);
        assert_eq!(nice_floor(13.0), 10.0);
    }

    #[test]
    fn power_law_exponent_comes_back() {
        // P(x) ∝ x^(-0.5) on (0, 1]: x = u^2
        let mut rng = Pcg64::seed_from_u64(5);
        let x: Vec<f64> = (0..50_000)
            .map(|_| {
                let u: f64 = rng.random();
                u * u
            })
            .collect();
        let p = logarithmic(&x, 1.0);
        let f = power_fit(&p, 1e-3, 1.0).unwrap();
        assert!((f.exponent - 0.5).abs() < 3.0 * f.error + 0.02, "{f:?}");
        assert!(f.decreasing);
        // a uniform density is not decreasing
        let u: Vec<f64> = (0..50_000).map(|_| rng.random::<f64>()).collect();
        let f = power_fit(&logarithmic(&u, 1.0), 1e-3, 1.0).unwrap();
        assert!(!f.decreasing && f.exponent.abs() < 0.05, "{f:?}");
    }
}
