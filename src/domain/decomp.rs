//! Recursive coordinate bisection (RCB) of the box into one domain per rank.
//!
//! Domains are boxes in *reduced* coordinates `s = (x_wrapped − lo) / L`, so they follow the
//! box as the walls move: a compaction shrinks every domain with the box. The set of ranks
//! is halved recursively (`n → ⌊n/2⌋ + ⌈n/2⌉`); each half gets the share of the work that
//! matches its rank count, by a cut across the longest side (in metres) of the particles'
//! extent in that part, placed by bisection on the global weight to the left of it (an
//! integer sum over ranks, so every rank finds the same cut). A domain's outer faces on a
//! wall axis reach to ±∞ (a particle pressed against a wall stays inside its domain);
//! on a periodic axis they are the box faces 0 and 1.
//!
//! The decomposition only decides who computes what: the physics does not depend on it
//! (design.md), so a cut may be anywhere, a domain may be empty, and re-balancing is free
//! to move the cuts at any rebuild.

use crate::domain::Comm;
use crate::particles::V3;

/// A node of the bisection tree.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Node {
    /// The domain of this rank.
    Leaf(usize),
    /// Points with `s[axis] < cut` go to `left`, the others to `right` (node indices).
    Split {
        axis: usize,
        cut: f64,
        left: usize,
        right: usize,
    },
}

/// One domain: a box in reduced coordinates (infinite outer faces on wall axes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Domain {
    /// Lower corner (reduced).
    pub lo: [f64; 3],
    /// Upper corner (reduced).
    pub hi: [f64; 3],
}

impl Domain {
    /// Whether the domain covers a whole periodic axis (no cut across it): it then handles
    /// that axis's periodicity by itself, without ghost images along it.
    pub fn spans(&self, axis: usize, periodic: &[bool; 3]) -> bool {
        periodic[axis] && self.lo[axis] <= 0.0 && self.hi[axis] >= 1.0
    }
    /// Whether `y` lies within `h` (reduced, per axis) of the domain.
    fn near(&self, y: &[f64; 3], h: &[f64; 3]) -> bool {
        (0..3).all(|k| y[k] >= self.lo[k] - h[k] && y[k] < self.hi[k] + h[k])
    }
}

/// The decomposition: the tree and every rank's domain (every rank holds the whole of it).
#[derive(Debug, Clone, PartialEq)]
pub struct Decomp {
    nodes: Vec<Node>,
    /// Domain of each rank.
    pub domains: Vec<Domain>,
    /// Periodic axes of the box.
    pub periodic: [bool; 3],
}

impl Decomp {
    /// One domain for everything (before the first balance, or on one rank).
    pub fn single(periodic: [bool; 3]) -> Self {
        Self {
            nodes: vec![Node::Leaf(0)],
            domains: vec![outer(&periodic)],
            periodic,
        }
    }

    /// The decomposition as words (checkpoints): periodic axes, the tree, the domains.
    pub fn encode(&self) -> Vec<u64> {
        let mut w: Vec<u64> = self.periodic.iter().map(|&b| b as u64).collect();
        w.push(self.nodes.len() as u64);
        for n in &self.nodes {
            w.extend(match *n {
                Node::Leaf(r) => [0, r as u64, 0, 0, 0],
                Node::Split {
                    axis,
                    cut,
                    left,
                    right,
                } => [1, axis as u64, cut.to_bits(), left as u64, right as u64],
            });
        }
        w.push(self.domains.len() as u64);
        for d in &self.domains {
            w.extend(d.lo.iter().chain(&d.hi).map(|x| x.to_bits()));
        }
        w
    }

    /// The decomposition of [`Decomp::encode`]'s words, checked (a tree whose every path
    /// ends in a leaf of one of the domains).
    pub fn decode(w: &[u64]) -> Result<Self, String> {
        let bad = || "a damaged domain decomposition".to_string();
        let get = |k: usize| w.get(k).copied().ok_or_else(bad);
        let periodic = [get(0)? != 0, get(1)? != 0, get(2)? != 0];
        let nn = get(3)? as usize;
        let mut k = 4;
        let mut nodes = Vec::new();
        for _ in 0..nn.min(w.len()) {
            let v: Vec<u64> = (0..5).map(|q| get(k + q)).collect::<Result<_, _>>()?;
            k += 5;
            nodes.push(if v[0] == 0 {
                Node::Leaf(v[1] as usize)
            } else {
                Node::Split {
                    axis: v[1] as usize,
                    cut: f64::from_bits(v[2]),
                    left: v[3] as usize,
                    right: v[4] as usize,
                }
            });
        }
        let nd = get(k)? as usize;
        k += 1;
        let mut domains = Vec::new();
        for _ in 0..nd.min(w.len()) {
            let v: Vec<f64> = (0..6)
                .map(|q| get(k + q).map(f64::from_bits))
                .collect::<Result<_, _>>()?;
            k += 6;
            domains.push(Domain {
                lo: [v[0], v[1], v[2]],
                hi: [v[3], v[4], v[5]],
            });
        }
        if nodes.len() != nn || domains.len() != nd || k != w.len() || nodes.is_empty() {
            return Err(bad());
        }
        // every child index points forward (no cycle), every leaf names a domain
        for (i, n) in nodes.iter().enumerate() {
            match *n {
                Node::Leaf(r) if r < nd => {}
                Node::Split {
                    axis, left, right, ..
                } if axis < 3 && left > i && right > i && left < nn && right < nn => {}
                _ => return Err(bad()),
            }
        }
        Ok(Decomp {
            nodes,
            domains,
            periodic,
        })
    }

    /// Number of domains.
    pub fn parts(&self) -> usize {
        self.domains.len()
    }

    /// The rank that owns reduced position `s`.
    pub fn owner(&self, s: &[f64; 3]) -> usize {
        let mut k = 0;
        loop {
            match self.nodes[k] {
                Node::Leaf(r) => return r,
                Node::Split {
                    axis,
                    cut,
                    left,
                    right,
                } => k = if s[axis] < cut { left } else { right },
            }
        }
    }

    /// The ranks whose domain lies within `h` (reduced, per axis) of reduced position `y`
    /// (an image position may lie outside [0, 1) on a periodic axis), appended to `out`.
    pub fn near(&self, y: &[f64; 3], h: &[f64; 3], out: &mut Vec<usize>) {
        let mut stack = [0usize; 64];
        let mut top = 1;
        while top > 0 {
            top -= 1;
            match self.nodes[stack[top]] {
                Node::Leaf(r) => {
                    if self.domains[r].near(y, h) {
                        out.push(r);
                    }
                }
                Node::Split {
                    axis,
                    cut,
                    left,
                    right,
                } => {
                    if y[axis] >= cut - h[axis] {
                        stack[top] = right;
                        top += 1;
                    }
                    if y[axis] < cut + h[axis] {
                        stack[top] = left;
                        top += 1;
                    }
                }
            }
        }
    }

    /// Recursive coordinate bisection of the points `s` (reduced coordinates of this rank's
    /// particles) with integer weights `w` into `parts` domains. Collective: every rank
    /// calls it with its own points; all get the same decomposition. `len` is the box size
    /// (m), used to cut across the longest side.
    pub fn bisect(
        s: &[[f64; 3]],
        w: &[u64],
        parts: usize,
        periodic: [bool; 3],
        len: &V3,
        comm: &dyn Comm,
    ) -> Self {
        let mut d = Self {
            nodes: Vec::new(),
            domains: vec![outer(&periodic); parts.max(1)],
            periodic,
        };
        let all: Vec<usize> = (0..s.len()).collect();
        d.build(s, w, all, 0, parts.max(1), outer(&periodic), len, comm);
        d
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        &mut self,
        s: &[[f64; 3]],
        w: &[u64],
        members: Vec<usize>,
        first: usize,
        parts: usize,
        region: Domain,
        len: &V3,
        comm: &dyn Comm,
    ) -> usize {
        let me = self.nodes.len();
        if parts == 1 {
            self.nodes.push(Node::Leaf(first));
            self.domains[first] = region;
            return me;
        }
        self.nodes.push(Node::Leaf(usize::MAX));
        // global extent of the points of this part
        let mut ext = [f64::NEG_INFINITY; 6];
        for &i in &members {
            for k in 0..3 {
                ext[k] = ext[k].max(s[i][k]);
                ext[3 + k] = ext[3 + k].max(-s[i][k]);
            }
        }
        comm.max_f64s(&mut ext);
        let mut lo = [0.0; 3];
        let mut hi = [0.0; 3];
        for k in 0..3 {
            if ext[k] >= -ext[3 + k] {
                lo[k] = -ext[3 + k];
                hi[k] = ext[k];
            } else {
                // no point: the region, clamped to the box
                lo[k] = region.lo[k].max(0.0);
                hi[k] = region.hi[k].min(1.0);
            }
        }
        let axis = (0..3)
            .max_by(|&a, &b| {
                ((hi[a] - lo[a]) * len[a])
                    .total_cmp(&((hi[b] - lo[b]) * len[b]))
                    .then(b.cmp(&a))
            })
            .unwrap_or(0);
        let left_parts = parts / 2;
        let weight_left = |c: f64| -> u64 {
            let mut v = [members
                .iter()
                .filter(|&&i| s[i][axis] < c)
                .map(|&i| w[i])
                .sum::<u64>()];
            comm.sum_u64(&mut v);
            v[0]
        };
        let mut tot = [members.iter().map(|&i| w[i]).sum::<u64>()];
        comm.sum_u64(&mut tot);
        let total = tot[0];
        let cut = if total == 0 || hi[axis] <= lo[axis] {
            0.5 * (lo[axis] + hi[axis])
        } else {
            // smallest cut with at least the target weight on the left, then the closer of
            // the two bracketing cuts
            let target = (total as u128 * left_parts as u128).div_ceil(parts as u128) as u64;
            let (mut a, mut b) = (
                lo[axis],
                hi[axis] + 1e-9 * (hi[axis] - lo[axis]).max(1e-300),
            );
            let (mut wa, mut wb) = (0u64, total);
            for _ in 0..60 {
                let m = 0.5 * (a + b);
                if m <= a || m >= b {
                    break;
                }
                let wm = weight_left(m);
                if wm >= target {
                    b = m;
                    wb = wm;
                } else {
                    a = m;
                    wa = wm;
                }
            }
            if target - wa < wb - target {
                a
            } else {
                b
            }
        };
        let (mut lr, mut rr) = (region, region);
        lr.hi[axis] = cut;
        rr.lo[axis] = cut;
        let (lm, rm): (Vec<usize>, Vec<usize>) =
            members.into_iter().partition(|&i| s[i][axis] < cut);
        let left = self.build(s, w, lm, first, left_parts, lr, len, comm);
        let right = self.build(
            s,
            w,
            rm,
            first + left_parts,
            parts - left_parts,
            rr,
            len,
            comm,
        );
        self.nodes[me] = Node::Split {
            axis,
            cut,
            left,
            right,
        };
        me
    }
}

/// The whole space: the box faces on periodic axes, ±∞ on wall axes.
fn outer(periodic: &[bool; 3]) -> Domain {
    let mut d = Domain {
        lo: [f64::NEG_INFINITY; 3],
        hi: [f64::INFINITY; 3],
    };
    for k in 0..3 {
        if periodic[k] {
            d.lo[k] = 0.0;
            d.hi[k] = 1.0;
        }
    }
    d
}

/// Work imbalance: the largest rank's work over the mean (1 when there is no work).
/// New domains for the particles at `x` in `sbox` with weights `work`, by recursive
/// bisection, and the imbalance they give (busiest part over the mean) before any particle
/// moves. Collective.
pub fn rebalance(
    x: &[V3],
    sbox: &crate::domain::SimBox,
    work: &[u64],
    parts: usize,
    comm: &dyn Comm,
) -> (Decomp, f64) {
    let s: Vec<[f64; 3]> = x
        .iter()
        .map(|x| crate::domain::halo::reduced(sbox, x))
        .collect();
    let d = Decomp::bisect(&s, work, parts, sbox.periodic, &sbox.len(), comm);
    let mut per = vec![0u64; parts];
    for (i, si) in s.iter().enumerate() {
        per[d.owner(si)] += work[i];
    }
    comm.sum_u64(&mut per);
    let tot: u64 = per.iter().sum();
    let mx = per.iter().copied().max().unwrap_or(0);
    let imbalance = if tot == 0 {
        1.0
    } else {
        mx as f64 * parts as f64 / tot as f64
    };
    (d, imbalance)
}

/// The busiest rank's work over the mean (collective).
pub fn imbalance(work: u64, comm: &dyn Comm) -> f64 {
    let mx = comm.max_f64(work as f64);
    let mut tot = [work];
    comm.sum_u64(&mut tot);
    if tot[0] == 0 {
        1.0
    } else {
        mx * comm.size() as f64 / tot[0] as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::Serial;
    use rand::{RngExt, SeedableRng};

    fn points(n: usize, seed: u64, half: bool) -> Vec<[f64; 3]> {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let x: f64 = rng.random();
                [if half { 0.5 * x } else { x }, rng.random(), rng.random()]
            })
            .collect()
    }

    fn counts(d: &Decomp, s: &[[f64; 3]]) -> Vec<usize> {
        let mut c = vec![0; d.parts()];
        for p in s {
            c[d.owner(p)] += 1;
        }
        c
    }

    #[test]
    fn balances_uniform_and_one_sided_points() {
        for half in [false, true] {
            let s = points(10_000, 3, half);
            let w = vec![1u64; s.len()];
            for parts in [2, 3, 4, 7] {
                let d = Decomp::bisect(&s, &w, parts, [false; 3], &V3::new(2.0, 1.0, 1.0), &Serial);
                let c = counts(&d, &s);
                let mean = s.len() as f64 / parts as f64;
                let worst = *c.iter().max().unwrap() as f64 / mean;
                assert!(worst < 1.001, "parts {parts} half {half}: {c:?}");
            }
        }
    }

    #[test]
    fn owner_lies_in_its_domain_and_near_finds_it() {
        let s = points(2000, 4, false);
        let w = vec![1u64; s.len()];
        let per = [true, false, true];
        let d = Decomp::bisect(&s, &w, 5, per, &V3::new(1.0, 1.0, 1.0), &Serial);
        let h = [0.05; 3];
        for p in &s {
            let r = d.owner(p);
            let dom = d.domains[r];
            assert!((0..3).all(|k| p[k] >= dom.lo[k] && p[k] < dom.hi[k]));
            let mut near = Vec::new();
            d.near(p, &h, &mut near);
            assert!(near.contains(&r));
            // brute force: every domain within h
            let mut brute: Vec<usize> = (0..d.parts())
                .filter(|&q| d.domains[q].near(p, &h))
                .collect();
            near.sort();
            brute.sort();
            assert_eq!(near, brute);
        }
    }

    #[test]
    fn empty_parts_are_allowed() {
        let s = vec![[0.5, 0.5, 0.5]; 3];
        let w = vec![1u64; 3];
        let d = Decomp::bisect(&s, &w, 4, [false; 3], &V3::new(1.0, 1.0, 1.0), &Serial);
        let c = counts(&d, &s);
        assert_eq!(c.iter().sum::<usize>(), 3);
        assert_eq!(d.parts(), 4);
    }
}
