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
//! positions, velocities and angular velocities of the ghosts' owners (9 numbers each; 13
//! with the orientation) to the ranks that hold them, point to point.
//!
//! What each of these carries is the particle fields' declaration
//! ([`particle_fields!`](crate::particles::fields)): a migrating particle every column it has
//! ([`Particles::put_record`]), a ghost the columns marked `ghost`
//! ([`Particles::put_ghost`]) plus its image offset, the refresh the columns marked
//! `refresh` ([`Particles::pack_refresh`]). An optional column that the scene does not
//! enable is no word of any of them.
//!
//! Ghost positions are the owner's raw (unwrapped) positions, bit for bit, with the image
//! offset kept apart as integers: a pair vector is `(x_b − x_a) + m L` with an integer `m`,
//! as on one rank, so that every rank computes a boundary pair with the same bits.

use crate::domain::decomp::Decomp;
use crate::domain::{Comm, History, SimBox};
use crate::particles::{Particles, V3};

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
            p.put_record(i, &mut bodies[d]);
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
            let mut m = vec![n_out[r], np[r], nw[r], p.optional_mask()];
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
        assert_eq!(
            m[3],
            p.optional_mask(),
            "rank {r} migrates particles with other optional columns than rank {me}'s"
        );
        let mut o = 4;
        for _ in 0..n {
            o += p.push_record(&m[o..]);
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
                    m.reserve(lists[r].len() * (p.ghost_words() + 3));
                    for &(i, o) in &lists[r] {
                        p.put_ghost(i as usize, &mut m);
                        m.extend(o.map(|c| c as i64 as u64));
                    }
                }
                m
            })
            .collect();
        let recv = comm.all_to_all(&send);
        let gw = p.ghost_words();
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
                    let mut w = Vec::with_capacity(gw);
                    p.put_ghost(i as usize, &mut w);
                    p.push_ghost(&w);
                    self.offset.push(o);
                }
            } else {
                for w in m.chunks_exact(gw + 3) {
                    p.push_ghost(w);
                    self.offset
                        .push([w[gw], w[gw + 1], w[gw + 2]].map(|c| c as i64 as i32));
                }
                if p.len() > first {
                    self.recvs.push((r, first, p.len() - first));
                }
            }
        }
        for (r, list) in lists.into_iter().enumerate() {
            if r != me && !list.is_empty() {
                self.sends
                    .push((r, list.into_iter().map(|(i, _)| i).collect()));
            }
        }
        let rw = p.refresh_words();
        self.sbuf = self
            .sends
            .iter()
            .map(|(_, l)| vec![0.0; rw * l.len()])
            .collect();
        self.rbuf = self
            .recvs
            .iter()
            .map(|&(_, _, c)| vec![0.0; rw * c])
            .collect();
        self.n_own = n_own;
        self.ghosts = p.len() - n_own;
    }

    /// Sends the owners' positions, velocities and angular velocities (the columns refreshed
    /// every step) to their ghosts. Collective over the neighbouring ranks.
    pub fn refresh(&mut self, p: &mut Particles, comm: &dyn Comm) {
        for (k, (_, list)) in self.sends.iter().enumerate() {
            p.pack_refresh(list, &mut self.sbuf[k]);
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
        for (k, &(_, first, _)) in self.recvs.iter().enumerate() {
            p.unpack_refresh(first, &self.rbuf[k]);
        }
        for &(i, g) in &self.self_copies {
            p.copy_refresh(i as usize, g as usize);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::domain::Serial;
    use crate::exact::ExactSum;
    use crate::particles::{Optional, Quat};

    /// Rank 0 of two whose messages to rank 1 come back as rank 1's: what this rank sends
    /// to rank 1 arrives here, packed and unpacked as between two ranks.
    struct Loopback;

    impl Comm for Loopback {
        fn rank(&self) -> usize {
            0
        }
        fn size(&self) -> usize {
            2
        }
        fn sum_exact(&self, _: &mut [ExactSum]) {}
        fn max_f64(&self, x: f64) -> f64 {
            x
        }
        fn sum_u64(&self, _: &mut [u64]) {}
        fn barrier(&self) {}
        fn max_f64s(&self, _: &mut [f64]) {}
        fn all_to_all(&self, send: &[Vec<u64>]) -> Vec<Vec<u64>> {
            send.to_vec()
        }
        fn exchange_f64(&self, sends: &[(usize, &[f64])], recvs: &mut [(usize, &mut [f64])]) {
            for (r, buf) in recvs.iter_mut() {
                let (_, data) = sends.iter().find(|s| s.0 == *r).expect("a send to it");
                buf.copy_from_slice(data);
            }
        }
    }

    /// Two spheres in a unit box, with every optional column.
    fn two(periodic: [bool; 3]) -> (Particles, SimBox) {
        let mut p = Particles::default();
        for &c in Optional::ALL {
            p.enable(c);
        }
        for (k, x) in [0.02, 0.7].into_iter().enumerate() {
            p.push(5 + k as u64, 0.01, 2500.0, V3::new(x, 0.5, 0.5));
            p.v[k] = V3::new(0.1, -0.2, 0.3 * k as f64);
            p.w[k] = V3::new(1.0, 2.0, -3.0);
            p.f[k] = V3::new(1e-3, 0.0, 0.0);
            p.t[k] = V3::new(0.0, 1e-6, 0.0);
            p.film[k] = 40 + k as u64;
            p.orientation[k] = Quat::from_euler_angles(0.2, k as f64, -1.0);
            p.shape[k] = 3 + k as u32;
        }
        let sbox = SimBox {
            lo: V3::zeros(),
            hi: V3::new(1.0, 1.0, 1.0),
            periodic,
        };
        (p, sbox)
    }

    /// Ghost `g` is a copy of owned particle `i` in the columns a ghost carries, at rest in
    /// the others.
    fn assert_ghost_of(p: &Particles, g: usize, i: usize) {
        assert_eq!(
            (
                p.id[g],
                p.radius[g],
                p.density[g],
                p.mass[g],
                p.inv_mass[g],
                p.inv_inertia[g]
            ),
            (
                p.id[i],
                p.radius[i],
                p.density[i],
                p.mass[i],
                p.inv_mass[i],
                p.inv_inertia[i]
            )
        );
        assert_eq!((p.x[g], p.v[g], p.w[g]), (p.x[i], p.v[i], p.w[i]));
        assert_eq!(
            (p.orientation[g], p.shape[g]),
            (p.orientation[i], p.shape[i])
        );
        assert_eq!((p.f[g], p.t[g], p.film[g]), (V3::zeros(), V3::zeros(), 0));
    }

    /// Moves, spins and turns owned particle `i`.
    fn kick(p: &mut Particles, i: usize) {
        p.x[i] += V3::new(1e-4, 0.0, -1e-4);
        p.v[i] = V3::new(-1.0, 0.5, 0.25);
        p.w[i] = V3::new(7.0, 0.0, 1.0);
        p.orientation[i] = Quat::from_euler_angles(1.0, 0.5, 0.25) * p.orientation[i];
    }

    #[test]
    fn orientation_and_shape_ride_with_the_periodic_images_of_one_rank() {
        let (mut p, sbox) = two([true, false, false]);
        // a domain cut along the periodic axis: its own images are ghosts (on Serial)
        let mut d = Decomp::single(sbox.periodic);
        d.domains[0].lo[0] = 1e-9;
        let mut halo = Halo::default();
        halo.build(&mut p, &d, &sbox, 0.05, &Serial);
        assert_eq!((halo.n_own, halo.ghosts), (2, 1));
        assert_eq!(halo.offset[2], [1, 0, 0]);
        assert_ghost_of(&p, 2, 0);
        kick(&mut p, 0);
        halo.refresh(&mut p, &Serial);
        assert_ghost_of(&p, 2, 0);
    }

    #[test]
    fn a_particle_migrates_and_is_a_ghost_with_every_column_bit_for_bit() {
        let (mut p, sbox) = two([false; 3]);
        let before = p.clone();
        // particle 5 leaves for rank 1 and comes back, with its contact histories
        let h = V3::new(1e-7, -2e-7, 3e-7);
        let mut pairs: Carried<V3> = vec![((5, 6), h)];
        let mut walls: Carried<V3> = vec![((5, 2), -h)];
        let moved = migrate(&mut p, &[1, 0], &mut pairs, &mut walls, &Loopback);
        assert_eq!(moved, 1);
        let mut want = before.clone();
        want.permute(&[1, 0]);
        assert_eq!(p, want);
        assert_eq!(pairs, vec![((5, 6), h), ((5, 6), h)]);
        assert_eq!(walls, vec![((5, 2), -h), ((5, 2), -h)]);
        // every particle is within the halo of the other domain: a ghost on "rank 1"
        let s: Vec<[f64; 3]> = p.x.iter().map(|x| reduced(&sbox, x)).collect();
        let d = Decomp::bisect(&s, &[1, 1], 2, sbox.periodic, &sbox.len(), &Serial);
        let mut halo = Halo::default();
        halo.build(&mut p, &d, &sbox, 0.9, &Loopback);
        assert_eq!((halo.n_own, halo.ghosts), (2, 2));
        assert_eq!(halo.neighbours(), 1);
        for g in 2..4 {
            let i = (0..2).find(|&i| p.id[i] == p.id[g]).unwrap();
            assert_ghost_of(&p, g, i);
        }
        kick(&mut p, 0);
        kick(&mut p, 1);
        kick(&mut p, 1);
        halo.refresh(&mut p, &Loopback);
        for g in 2..4 {
            let i = (0..2).find(|&i| p.id[i] == p.id[g]).unwrap();
            assert_ghost_of(&p, g, i);
        }
    }
}
