//! The liquid of the cohesion slot: its distribution over the pairs, and its bookkeeping at
//! every neighbour rebuild (physics.md §3, with the open choices named in docs/models.md).
//!
//! Liquid is counted in integer quanta (the scene's whole volume is
//! [`TOTAL_QUANTA`](crate::laws::capillary::TOTAL_QUANTA)), held either by a pair (a bridge,
//! or a broken bridge not yet collected) or by a particle (`Particles::film`, "held back").
//! Every transfer moves whole quanta, so the total is conserved exactly.
//!
//! - **Distribution** ([`Md::distribute_liquid`]): the whole volume goes to the eligible pairs
//!   (gap below the rupture distance of the bridge they would get, contacts included), in
//!   proportion to the reduced diameter `w = 2 Ri Rj / (Ri + Rj)`: pair k gets
//!   `share(Q, w_k, W)` quanta with `W` the sum of the eligible weights. Eligibility depends on
//!   `W` and `W` on eligibility, so `W` is the fixed point of `W = g(W)`, `g(W)` the weight of
//!   the pairs eligible at `W`. `g` does not increase with `W`, so `g(W) − W` changes sign
//!   once: bisection on `W` finds it. When the eligible set stops changing the fixed point is
//!   exact (residual 0); when one pair's threshold falls inside the last interval (no exact
//!   fixed point exists), the pair is left out, so every bridge formed is stable, and the
//!   residual `(g(W) − W)/W` says by how much. The quanta not given out by rounding go to the
//!   particles (below).
//! - **Life cycle**: a bond forms when two particles touch (an empty bridge if the pair holds
//!   no liquid: adhesion in contact, rupture at zero gap); it breaks when the gap exceeds its
//!   rupture distance. A broken bridge keeps its liquid until the next neighbour rebuild (it
//!   takes it back if the particles touch again before), where this pass runs:
//!   1. each broken bridge's liquid goes to its two particles, half each;
//!   2. each particle's held liquid `F_i` goes to its bridges in proportion to their weights,
//!      `share(F_i, w_k, W_i)` each, `W_i` the weight of its bridges; what rounding leaves
//!      stays held. A particle with no bridge keeps its liquid until it has one.
//!
//!   (A particle's liquid thus moves to its remaining bridges, as in the liquid-migration
//!   models of Shi & McCarthy, Powder Technol. 184 (2008) 64, and Mani et al., PRE 85 (2012)
//!   021304, here at the rebuilds, which happen at the same steps on any number of ranks.)
//!
//! A boundary pair lives on two ranks, each computing it with the same bits; a particle's
//! held liquid is changed by its owner only, and the ghosts get `F_i` and `W_i` from it.

use super::{Md, PairHistory};
use crate::domain::Comm;
use crate::exact::ExactSum;
use crate::laws::capillary::TOTAL_QUANTA;
use crate::laws::{CohesionLaw, LiquidLaw, NormalLaw, TangentialLaw};
use crate::neighbor::AS_B;

/// Liquid state shared by the ranks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Liquid {
    /// Largest rupture distance of a bond (all ranks), m: how far beyond contact the pair
    /// list and the halo reach.
    pub reach: f64,
    /// A lower bound of `reach` (the search radius of the distribution while it runs).
    pub search: f64,
    /// The liquid volume of the scene, m³ (0 before it is distributed).
    pub volume: f64,
    /// The distribution, once done.
    pub report: Option<Distribution>,
    /// Liquid passes that moved liquid from particles to bridges.
    pub transfers: u64,
}

/// How the distribution went.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Distribution {
    /// Bisection iterations.
    pub iterations: u32,
    /// Relative residual `(g(W) − W) / W` of the fixed point (0: exact).
    pub residual: f64,
    /// Bridges formed.
    pub bridges: u64,
    /// Of which across a gap (not in contact).
    pub across_gaps: u64,
    /// Quanta held back by the particles (rounding).
    pub held: u64,
    /// Largest rupture distance, m.
    pub reach: f64,
}

/// `floor(q w / W)` in whole quanta, computed a hair (2⁻⁴⁰) below, so that the shares of
/// one total never add up to more than it: each share's rounding errors are a few ulps,
/// relative, far below 2⁻⁴⁰, whatever the number of shares.
#[inline]
pub fn share(q: u64, w: f64, total_w: f64) -> u64 {
    if q == 0 || total_w <= 0.0 {
        return 0;
    }
    let x = q as f64 * (w / total_w) * (1.0 - 2f64.powi(-40));
    if x >= q as f64 {
        q
    } else {
        x as u64
    }
}

/// The liquid of a bond's history (quanta).
#[inline]
pub fn quanta<C: CohesionLaw>(h: &C::History) -> u64 {
    <C::Liquid as LiquidLaw<C::History>>::quanta(h)
}

/// The weight of a pair of radii `ra`, `rb` in the distribution of liquid.
#[inline]
fn pair_weight<C: CohesionLaw>(ra: f64, rb: f64) -> f64 {
    <C::Liquid as LiquidLaw<C::History>>::weight(ra, rb)
}

impl<N: NormalLaw, T: TangentialLaw, C: CohesionLaw> Md<N, T, C> {
    /// Distributes `volume` m³ of liquid over the eligible pairs (module doc), starts the
    /// wet physics and computes the forces again. Returns how it went. Collective.
    pub fn distribute_liquid(
        &mut self,
        volume: f64,
        comm: &dyn Comm,
    ) -> Result<Distribution, super::StepError> {
        assert!(C::ACTIVE, "distribute_liquid needs a cohesion law");
        let quantum = volume / TOTAL_QUANTA as f64;
        let q_tot = if volume > 0.0 { TOTAL_QUANTA } else { 0 };
        self.cohesion.liquid_mut().start(quantum);
        self.liquid.volume = volume;
        // Candidates: no bridge can be wider than the one a contact-only distribution
        // gives the widest pair (the contacts are always eligible), nor than 2 R_max.
        let n_own = self.n_own();
        let mut wc = [ExactSum::new()];
        for k in 0..self.pairs.a.len() {
            if (self.pairs.a[k] as usize) < n_own && self.pair_geometry(k).2 <= 0.0 {
                wc[0].add(self.weight(k));
            }
        }
        comm.sum_exact(&mut wc);
        let w_contacts = wc[0].value();
        let wmax = pair_weight::<C>(self.rmax, self.rmax);
        let bound = if w_contacts > 0.0 {
            self.cohesion
                .liquid()
                .rupture_distance(volume * wmax / w_contacts)
                .min(2.0 * self.rmax)
        } else {
            2.0 * self.rmax
        };
        self.liquid.search = bound * (1.0 + 1e-9);
        self.setup(comm)?;
        let n_own = self.n_own();
        let cand: Vec<(usize, f64, f64)> = (0..self.pairs.a.len())
            .map(|k| (k, self.pair_geometry(k).2, self.weight(k)))
            .collect();
        let eligible = |w: f64, gap: f64, total: f64| {
            gap <= 0.0
                || (q_tot > 0
                    && gap
                        <= self
                            .cohesion
                            .liquid()
                            .rupture_distance(share(q_tot, w, total) as f64 * quantum))
        };
        // g(W): the weight and number of the pairs eligible at W (counted by a's owner)
        let g = |total: f64| -> (f64, u64) {
            let mut acc = [ExactSum::new()];
            let mut n = [0u64];
            for &(k, gap, w) in &cand {
                if (self.pairs.a[k] as usize) < n_own && eligible(w, gap, total) {
                    acc[0].add(w);
                    n[0] += 1;
                }
            }
            comm.sum_exact(&mut acc);
            comm.sum_u64(&mut n);
            (acc[0].value(), n[0])
        };
        let mut all = [ExactSum::new()];
        for &(k, _, w) in &cand {
            if (self.pairs.a[k] as usize) < n_own {
                all[0].add(w);
            }
        }
        comm.sum_exact(&mut all);
        let w_all = all[0].value();
        // Bisection with g(lo) > lo and g(hi) <= hi; it ends when the sets eligible at lo
        // and hi have the same size (then g(hi) is an exact fixed point) or at a jump.
        let mut iterations = 0u32;
        let (mut set_w, mut total, mut residual) = (0.0, 0.0, 0.0);
        if w_all > 0.0 {
            let mut lo = w_contacts.max(w_all * 1e-300);
            let mut g_lo = g(lo);
            let (mut hi, mut g_hi) = (w_all, g(w_all));
            if g_lo.0 <= lo {
                (hi, g_hi) = (lo, g_lo);
            }
            while g_lo.1 != g_hi.1 && iterations < 200 {
                let mid = 0.5 * (lo + hi);
                if !(mid > lo && mid < hi) {
                    break;
                }
                iterations += 1;
                let gm = g(mid);
                if gm.0 <= mid {
                    (hi, g_hi) = (mid, gm);
                } else {
                    (lo, g_lo) = (mid, gm);
                }
            }
            (set_w, total) = (hi, g_hi.0);
            if total > 0.0 {
                residual = (g(total).0 - total) / total;
            }
        }
        // Bridges: the pairs eligible at set_w, each with its share of the weight `total`
        // they really have (total <= set_w: every bridge is at least as wide as assumed).
        let mut given = [0u64, 0, 0];
        for &(k, gap, w) in &cand {
            if total > 0.0 && eligible(w, gap, set_w) {
                let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
                let q = share(q_tot, w, total);
                let h = &mut self.pairs.hist[k];
                self.cohesion.bond(&mut h.c);
                self.cohesion
                    .liquid()
                    .set_quanta(&mut h.c, q, self.p.radius[a], self.p.radius[b]);
                if a < n_own {
                    given[0] += q;
                    given[1] += 1;
                    given[2] += (gap > 0.0) as u64;
                }
            }
        }
        comm.sum_u64(&mut given);
        // What rounding left (or everything, when no pair is eligible) is held by the
        // particle with the lowest id; it goes to its bridges at the next rebuild.
        let rest = q_tot - given[0];
        let lowest = self.p.id[..n_own].iter().copied().min();
        let all_low = comm.all_gather(&[lowest.is_some() as u64, lowest.unwrap_or(0)]);
        let min_id = all_low.iter().filter(|v| v[0] == 1).map(|v| v[1]).min();
        if let Some(i) = (0..n_own).find(|&i| Some(self.p.id[i]) == min_id) {
            self.p.film[i] += rest;
        }
        // forces of the wet state (the rebuild's liquid pass hands the rest to bridges)
        self.setup(comm)?;
        self.liquid.search = 0.0;
        let report = Distribution {
            iterations,
            residual,
            bridges: given[1],
            across_gaps: given[2],
            held: rest,
            reach: self.liquid.reach,
        };
        self.liquid.report = Some(report);
        Ok(report)
    }

    /// Weight of pair k in the liquid distribution.
    fn weight(&self, k: usize) -> f64 {
        let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
        pair_weight::<C>(self.p.radius[a], self.p.radius[b])
    }

    /// The liquid pass of a rebuild (module doc), before the lists are rebuilt; sets
    /// `liquid.reach`. Collective.
    pub(super) fn liquid_pass(&mut self, comm: &dyn Comm) {
        let n_own = self.n_own();
        let npairs = self.pairs.a.len();
        // 1. broken bridges: their liquid to the two particles, half each
        for k in 0..npairs {
            let h = &mut self.pairs.hist[k];
            let q = quanta::<C>(&h.c);
            if q > 0 && !C::bonded(&h.c) {
                let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
                let half = q / 2;
                if a < n_own {
                    self.p.film[a] += half;
                }
                if b < n_own {
                    self.p.film[b] += q - half;
                }
                let (ra, rb) = (self.p.radius[a], self.p.radius[b]);
                self.cohesion.liquid().set_quanta(&mut h.c, 0, ra, rb);
            }
        }
        // 2. held liquid to the particles' bridges
        let mut held = [self.p.film[..n_own].iter().sum::<u64>()];
        comm.sum_u64(&mut held);
        if held[0] > 0 {
            self.give_held_liquid(comm);
        }
        // 3. the reach of the bonds
        let mut reach = 0.0f64;
        for h in &self.pairs.hist {
            reach = reach.max(C::reach(&h.c));
        }
        self.liquid.reach = comm.max_f64(reach).max(self.liquid.search);
    }

    /// Each particle's held liquid to its bridges, in proportion to their weights.
    fn give_held_liquid(&mut self, comm: &dyn Comm) {
        let n_own = self.n_own();
        let nl = self.p.len();
        // F_i and W_i of every local particle (ghosts from their owners)
        let mut vals = vec![0.0f64; 2 * nl];
        for i in 0..n_own {
            let mut w = 0.0;
            for k in self.pairs.a_start[i] as usize..self.pairs.a_start[i + 1] as usize {
                if C::bonded(&self.pairs.hist[k].c) {
                    w += self.weight(k);
                }
            }
            let (s, e) = (
                self.gather.start[i] as usize,
                self.gather.start[i + 1] as usize,
            );
            for &g in &self.gather.entries[s..e] {
                let k = (g >> 2) as usize;
                if g & 3 == AS_B && C::bonded(&self.pairs.hist[k].c) {
                    w += self.weight(k);
                }
            }
            vals[2 * i] = self.p.film[i] as f64;
            vals[2 * i + 1] = w;
        }
        self.halo.to_ghosts(&mut vals, 2, comm);
        let mut taken = vec![0u64; n_own];
        let mut changed = false;
        for k in 0..self.pairs.a.len() {
            if !C::bonded(&self.pairs.hist[k].c) {
                continue;
            }
            let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
            let w = self.weight(k);
            let sa = share(vals[2 * a] as u64, w, vals[2 * a + 1]);
            let sb = share(vals[2 * b] as u64, w, vals[2 * b + 1]);
            if sa + sb == 0 {
                continue;
            }
            if a < n_own {
                taken[a] += sa;
            }
            if b < n_own {
                taken[b] += sb;
            }
            let h: &mut PairHistory<T, C> = &mut self.pairs.hist[k];
            let q = quanta::<C>(&h.c) + sa + sb;
            self.cohesion
                .liquid()
                .set_quanta(&mut h.c, q, self.p.radius[a], self.p.radius[b]);
            changed = true;
        }
        for (i, t) in taken.into_iter().enumerate() {
            self.p.film[i] -= t;
        }
        if changed {
            self.liquid.transfers += 1;
        }
    }
}
