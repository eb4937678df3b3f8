//! Migration of owned particles and the ghost halo.
//!
//! At every neighbour rebuild (and only then):
//! 1. [`migrate`]: each owned particle whose centre now lies in another rank's domain moves
//!    there, with its full state and the histories of all its contacts (pairs as either
//!    particle, walls), in one all-to-all: a particle may cross several domains between two
//!    rebuilds, it goes straight to its new owner.
//! 2. [`Halo::build`]: each rank sends to every rank whose domain lies within the halo width
//!    of one of its particles a ghost copy of it, once per periodic image needed (images
//!    along a periodic axis only for a domain that does not span that axis: a domain that
//!    spans it wraps its own cell grid instead), edge and corner ghosts included, in one
//!    all-to-all; a rank may send ghosts to itself (its own periodic images).
//!
//! Between rebuilds the ghost lists are fixed; [`Halo::refresh`] sends every step the
//! positions, velocities and angular velocities of the ghosts' owners (9 numbers each) to
//! the ranks that hold them, point to point.
//!
//! Ghost positions are the owner's raw (unwrapped) positions, bit for bit, with the image
//! offset kept apart as integers: a pair vector is `(x_b − x_a) + m L` with an integer `m`,
//! as on one rank, so that every rank computes a boundary pair with the same bits.

use crate::domain::decomp::Decomp;
use crate::domain::{Comm, History, SimBox};
use crate::particles::{Particles, V3};

/// Words of a migrating particle: id, radius, density, mass, 1/m, 1/I, x, v, w, f, t, film.
const REC: usize = 22;
/// Words of a ghost: id, radius, density, mass, 1/m, 1/I, x, v, w, image offset.
const GHOST: usize = 18;

fn put_v(out: &mut Vec<u64>, v: &V3) {
    out.extend(v.iter().map(|c| c.to_bits()));
}
fn get_v(w: &[u64]) -> V3 {
    V3::new(
        f64::from_bits(w[0]),
        f64::from_bits(w[1]),
        f64::from_bits(w[2]),
    )
}

fn put_static(out: &mut Vec<u64>, p: &Particles, i: usize) {
    out.push(p.id[i]);
    for v in [
        p.radius[i],
        p.density[i],
        p.mass[i],
        p.inv_mass[i],
        p.inv_inertia[i],
    ] {
        out.push(v.to_bits());
    }
    put_v(out, &p.x[i]);
    put_v(out, &p.v[i]);
    put_v(out, &p.w[i]);
}

fn push_static(p: &mut Particles, w: &[u64]) {
    let f = |k: usize| f64::from_bits(w[k]);
    p.id.push(w[0]);
    p.radius.push(f(1));
    p.density.push(f(2));
    p.mass.push(f(3));
    p.inv_mass.push(f(4));
    p.inv_inertia.push(f(5));
    p.x.push(get_v(&w[6..9]));
    p.v.push(get_v(&w[9..12]));
    p.w.push(get_v(&w[12..15]));
    p.film.push(0);
}

/// A contact history carried by id: `((id, id or wall index), value)`.
pub type Carried<H> = Vec<((u64, u64), H)>;

/// Sends the owned particles whose owner `dest[i]` is another rank to that rank, with the
/// histories (`pairs` keyed by the two ids, `walls` by id and wall index) of their contacts;
/// appends what arrives (particles after the staying ones, histories to the lists).
/// Histories travel as their words, bit for bit. Collective.
pub fn migrate<H: History, W: History>(
    p: &mut Particles,
    dest: &[usize],
    pairs: &mut Carried<H>,
    walls: &mut Carried<W>,
    comm: &dyn Comm,
) -> usize {
    let (me, size) = (comm.rank(), comm.size());
    if size == 1 {
        return 0;
    }
    let mut bodies: Vec<Vec<u64>> = vec![Vec::new(); size];
    let mut n_out = vec![0u64; size];
    let mut leaving = std::collections::HashMap::new();
    for i in 0..p.len() {
        let d = dest[i];
        if d != me {
            put_static(&mut bodies[d], p, i);
            put_v(&mut bodies[d], &p.f[i]);
            put_v(&mut bodies[d], &p.t[i]);
            bodies[d].push(p.film[i]);
            n_out[d] += 1;
            leaving.insert(p.id[i], d);
        }
    }
    let moved = leaving.len();
    let mut hp: Vec<Vec<u64>> = vec![Vec::new(); size];
    let mut np = vec![0u64; size];
    for ((a, b), h) in pairs.iter() {
        let da = leaving.get(a).copied();
        let db = leaving.get(b).copied().filter(|&d| Some(d) != da);
        for d in [da, db].into_iter().flatten() {
            hp[d].extend([*a, *b]);
            h.encode(&mut hp[d]);
            np[d] += 1;
        }
    }
    let mut hw: Vec<Vec<u64>> = vec![Vec::new(); size];
    let mut nw = vec![0u64; size];
    for ((a, w), h) in walls.iter() {
        if let Some(&d) = leaving.get(a) {
            hw[d].extend([*a, *w]);
            h.encode(&mut hw[d]);
            nw[d] += 1;
        }
    }
    let send: Vec<Vec<u64>> = (0..size)
        .map(|r| {
            let mut m = vec![n_out[r], np[r], nw[r]];
            m.extend_from_slice(&bodies[r]);
            m.extend_from_slice(&hp[r]);
            m.extend_from_slice(&hw[r]);
            m
        })
        .collect();
    let recv = comm.all_to_all(&send);
    // keep the staying particles, in order
    let keep: Vec<usize> = (0..p.len()).filter(|&i| dest[i] == me).collect();
    p.permute(&keep);
    for (r, m) in recv.iter().enumerate() {
        if r == me || m.is_empty() {
            continue;
        }
        let (n, npair, nwall) = (m[0] as usize, m[1] as usize, m[2] as usize);
        let mut o = 3;
        for _ in 0..n {
            let w = &m[o..o + REC];
            push_static(p, w);
            p.f.push(get_v(&w[15..18]));
            p.t.push(get_v(&w[18..21]));
            *p.film.last_mut().expect("a particle was pushed") = w[21];
            o += REC;
        }
        for _ in 0..npair {
            pairs.push(((m[o], m[o + 1]), H::decode(&m[o + 2..o + 2 + H::WORDS])));
            o += 2 + H::WORDS;
        }
        for _ in 0..nwall {
            walls.push(((m[o], m[o + 1]), W::decode(&m[o + 2..o + 2 + W::WORDS])));
            o += 2 + W::WORDS;
        }
    }
    moved
}

/// The reduced position of `x` (wrapped on periodic axes): `(x − lo) / L`.
pub fn reduced(sbox: &SimBox, x: &V3) -> [f64; 3] {
    let y = sbox.wrap(x);
    let l = sbox.len();
    [0, 1, 2].map(|k| (y[k] - sbox.lo[k]) / l[k])
}

/// The ghost lists of this rank, fixed between two rebuilds.
#[derive(Debug, Clone, Default)]
pub struct Halo {
    /// Owned particles are `0..n_own`, ghosts `n_own..`.
    pub n_own: usize,
    /// Periodic image of each local particle, in box lengths (0 for owned particles): its
    /// cell-grid position is the wrapped position plus `offset · L`.
    pub offset: Vec<[i32; 3]>,
    /// To each other rank: the owned particles whose ghosts it holds, in its order.
    sends: Vec<(usize, Vec<u32>)>,
    /// From each other rank: (rank, first ghost, count).
    recvs: Vec<(usize, usize, usize)>,
    /// This rank's own periodic images: (owned particle, ghost).
    self_copies: Vec<(u32, u32)>,
    sbuf: Vec<Vec<f64>>,
    rbuf: Vec<Vec<f64>>,
    /// Ghosts held.
    pub ghosts: usize,
}

impl Halo {
    /// Appends to `p` (owned particles only) the ghosts this rank needs: every particle of
    /// any rank, and periodic image, within `width` (m) of this rank's domain. Collective.
    pub fn build(
        &mut self,
        p: &mut Particles,
        decomp: &Decomp,
        sbox: &SimBox,
        width: f64,
        comm: &dyn Comm,
    ) {
        let (me, size) = (comm.rank(), comm.size());
        let n_own = p.len();
        let l = sbox.len();
        let per = sbox.periodic;
        // a little wider than needed: rounding never drops a needed ghost
        let h: [f64; 3] = [0, 1, 2].map(|k| width * (1.0 + 1e-9) / l[k] + 1e-12);
        let mut lists: Vec<Vec<(u32, [i32; 3])>> = vec![Vec::new(); size];
        let mut near = Vec::new();
        for i in 0..n_own {
            let s = reduced(sbox, &p.x[i]);
            let opts: [Vec<i32>; 3] = [0, 1, 2].map(|k| {
                let mut v = vec![0];
                if per[k] {
                    if s[k] < h[k] {
                        v.push(1);
                    }
                    if s[k] > 1.0 - h[k] {
                        v.push(-1);
                    }
                }
                v
            });
            for &ox in &opts[0] {
                for &oy in &opts[1] {
                    for &oz in &opts[2] {
                        let o = [ox, oy, oz];
                        let y = [0, 1, 2].map(|k| s[k] + o[k] as f64);
                        near.clear();
                        decomp.near(&y, &h, &mut near);
                        for &r in &near {
                            if r == me && o == [0, 0, 0] {
                                continue;
                            }
                            let dom = &decomp.domains[r];
                            if (0..3).any(|k| o[k] != 0 && dom.spans(k, &per)) {
                                continue;
                            }
                            lists[r].push((i as u32, o));
                        }
                    }
                }
            }
        }
        let send: Vec<Vec<u64>> = (0..size)
            .map(|r| {
                let mut m = Vec::new();
                if r != me {
                    m.reserve(lists[r].len() * GHOST);
                    for &(i, o) in &lists[r] {
                        put_static(&mut m, p, i as usize);
                        m.extend(o.map(|c| c as i64 as u64));
                    }
                }
                m
            })
            .collect();
        let recv = comm.all_to_all(&send);
        self.offset.clear();
        self.offset.resize(n_own, [0; 3]);
        self.sends.clear();
        self.recvs.clear();
        self.self_copies.clear();
        for (r, m) in recv.iter().enumerate() {
            let first = p.len();
            if r == me {
                for &(i, o) in &lists[me] {
                    self.self_copies.push((i, p.len() as u32));
                    let mut w = Vec::with_capacity(GHOST);
                    put_static(&mut w, p, i as usize);
                    push_static(p, &w);
                    self.offset.push(o);
                }
            } else {
                for w in m.chunks_exact(GHOST) {
                    push_static(p, w);
                    self.offset
                        .push([w[15], w[16], w[17]].map(|c| c as i64 as i32));
                }
                if p.len() > first {
                    self.recvs.push((r, first, p.len() - first));
                }
            }
        }
        // ghosts have no force of their own
        p.f.resize(p.len(), V3::zeros());
        p.t.resize(p.len(), V3::zeros());
        for (r, list) in lists.into_iter().enumerate() {
            if r != me && !list.is_empty() {
                self.sends
                    .push((r, list.into_iter().map(|(i, _)| i).collect()));
            }
        }
        self.sbuf = self
            .sends
            .iter()
            .map(|(_, l)| vec![0.0; 9 * l.len()])
            .collect();
        self.rbuf = self
            .recvs
            .iter()
            .map(|&(_, _, c)| vec![0.0; 9 * c])
            .collect();
        self.n_own = n_own;
        self.ghosts = p.len() - n_own;
    }

    /// Sends the owners' positions, velocities and angular velocities to their ghosts.
    /// Collective over the neighbouring ranks.
    pub fn refresh(&mut self, p: &mut Particles, comm: &dyn Comm) {
        for (k, (_, list)) in self.sends.iter().enumerate() {
            let b = &mut self.sbuf[k];
            for (q, &i) in list.iter().enumerate() {
                let i = i as usize;
                let o = &mut b[9 * q..9 * q + 9];
                o[0..3].copy_from_slice(p.x[i].as_slice());
                o[3..6].copy_from_slice(p.v[i].as_slice());
                o[6..9].copy_from_slice(p.w[i].as_slice());
            }
        }
        if !self.sends.is_empty() || !self.recvs.is_empty() {
            let sends: Vec<(usize, &[f64])> = self
                .sends
                .iter()
                .zip(&self.sbuf)
                .map(|((r, _), b)| (*r, &b[..]))
                .collect();
            let mut recvs: Vec<(usize, &mut [f64])> = self
                .recvs
                .iter()
                .zip(self.rbuf.iter_mut())
                .map(|((r, _, _), b)| (*r, &mut b[..]))
                .collect();
            comm.exchange_f64(&sends, &mut recvs);
        }
        for (k, &(_, first, count)) in self.recvs.iter().enumerate() {
            let b = &self.rbuf[k];
            for q in 0..count {
                let g = first + q;
                let o = &b[9 * q..9 * q + 9];
                p.x[g] = V3::new(o[0], o[1], o[2]);
                p.v[g] = V3::new(o[3], o[4], o[5]);
                p.w[g] = V3::new(o[6], o[7], o[8]);
            }
        }
        for &(i, g) in &self.self_copies {
            let (i, g) = (i as usize, g as usize);
            p.x[g] = p.x[i];
            p.v[g] = p.v[i];
            p.w[g] = p.w[i];
        }
    }

    /// Copies `k` numbers per particle from the owners to their ghosts: `vals` holds `k`
    /// numbers for each local particle (owned, then ghosts); the ghosts' entries are
    /// overwritten with their owners'. For data of the rebuilds only (fresh buffers).
    /// Collective over the neighbouring ranks.
    pub fn to_ghosts(&self, vals: &mut [f64], k: usize, comm: &dyn Comm) {
        let sbuf: Vec<Vec<f64>> = self
            .sends
            .iter()
            .map(|(_, list)| {
                list.iter()
                    .flat_map(|&i| vals[k * i as usize..k * (i as usize + 1)].iter().copied())
                    .collect()
            })
            .collect();
        let mut rbuf: Vec<Vec<f64>> = self
            .recvs
            .iter()
            .map(|&(_, _, c)| vec![0.0; k * c])
            .collect();
        if !self.sends.is_empty() || !self.recvs.is_empty() {
            let sends: Vec<(usize, &[f64])> = self
                .sends
                .iter()
                .zip(&sbuf)
                .map(|((r, _), b)| (*r, &b[..]))
                .collect();
            let mut recvs: Vec<(usize, &mut [f64])> = self
                .recvs
                .iter()
                .zip(rbuf.iter_mut())
                .map(|((r, _, _), b)| (*r, &mut b[..]))
                .collect();
            comm.exchange_f64(&sends, &mut recvs);
        }
        for (q, &(_, first, count)) in self.recvs.iter().enumerate() {
            vals[k * first..k * (first + count)].copy_from_slice(&rbuf[q]);
        }
        for &(i, g) in &self.self_copies {
            let (i, g) = (i as usize, g as usize);
            vals.copy_within(k * i..k * (i + 1), k * g);
        }
    }

    /// The reverse of [`Halo::to_ghosts`]: adds each ghost's `k` numbers into its owner's
    /// entries (ghosts from other ranks in the order of their ranks, then this rank's own
    /// periodic images: the same bits on every run); the ghosts' entries are left as they
    /// were. Collective over the neighbouring ranks.
    pub fn add_to_owners(&self, vals: &mut [f64], k: usize, comm: &dyn Comm) {
        let mut rbuf: Vec<Vec<f64>> = self
            .sends
            .iter()
            .map(|(_, list)| vec![0.0; k * list.len()])
            .collect();
        if !self.sends.is_empty() || !self.recvs.is_empty() {
            let sends: Vec<(usize, &[f64])> = self
                .recvs
                .iter()
                .map(|&(r, first, count)| (r, &vals[k * first..k * (first + count)]))
                .collect();
            let mut recvs: Vec<(usize, &mut [f64])> = self
                .sends
                .iter()
                .zip(rbuf.iter_mut())
                .map(|((r, _), b)| (*r, &mut b[..]))
                .collect();
            comm.exchange_f64(&sends, &mut recvs);
        }
        for ((_, list), b) in self.sends.iter().zip(&rbuf) {
            for (q, &i) in list.iter().enumerate() {
                let i = i as usize;
                for c in 0..k {
                    vals[k * i + c] += b[k * q + c];
                }
            }
        }
        for &(i, g) in &self.self_copies {
            let (i, g) = (i as usize, g as usize);
            for c in 0..k {
                vals[k * i + c] += vals[k * g + c];
            }
        }
    }

    /// Ranks this rank exchanges ghosts with (sends to or receives from).
    pub fn neighbours(&self) -> usize {
        let mut r: Vec<usize> = self.sends.iter().map(|s| s.0).collect();
        r.extend(self.recvs.iter().map(|s| s.0));
        r.sort_unstable();
        r.dedup();
        r.len()
    }
}
