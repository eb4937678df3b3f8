//! The contact/bond network: coordination, connectivity, and the bi-percolation of
//! positive and negative particle pressures (union–find).
//!
//! **Clusters.** Two particles of the same pressure sign that share a force-carrying
//! contact or bond are in the same cluster. A particle of zero pressure (a rattler) belongs
//! to neither phase.
//!
//! **Spanning.** Along a wall-bounded (or open) axis, a cluster spans when its particles
//! reach within one mean diameter of both faces of the sample's bounding box (the extent
//! of all particles, `min(x − R)` and `max(x + R)`), so a packing that has left its walls is
//! judged by its own extent. Along a periodic axis, a cluster spans when it wraps: the
//! union–find carries each particle's integer image shift relative to its root, and an
//! edge that closes a loop with a non-zero total shift along the axis proves a path that
//! crosses the whole period (the standard test for percolation on a torus).
//!
//! **Interface.** A particle is at the interface when one of its contacts or bonds joins it
//! to a particle of the other sign.

use serde::Serialize;

/// Union–find with path halving, union by size and, per node, its image shift (in box
/// periods) relative to the root.
#[derive(Debug, Clone)]
pub struct UnionFind {
    parent: Vec<usize>,
    size: Vec<usize>,
    shift: Vec<[i32; 3]>,
    /// Per root: the axes along which the cluster wraps.
    wraps: Vec<[bool; 3]>,
}

impl UnionFind {
    /// n singletons.
    pub fn new(n: usize) -> Self {
        UnionFind {
            parent: (0..n).collect(),
            size: vec![1; n],
            shift: vec![[0; 3]; n],
            wraps: vec![[false; 3]; n],
        }
    }

    /// Root of x and the shift of x relative to it.
    pub fn find(&mut self, x: usize) -> (usize, [i32; 3]) {
        // first pass: the root and the total shift; second pass: compress
        let mut r = x;
        let mut s = [0i32; 3];
        while self.parent[r] != r {
            for a in 0..3 {
                s[a] += self.shift[r][a];
            }
            r = self.parent[r];
        }
        let mut y = x;
        let mut sy = s;
        while self.parent[y] != y {
            let next = self.parent[y];
            let own = self.shift[y];
            self.parent[y] = r;
            self.shift[y] = sy;
            for a in 0..3 {
                sy[a] -= own[a];
            }
            y = next;
        }
        (r, s)
    }

    /// Joins a and b, where b sits at image shift `m` from a (b's image seen from a is
    /// `x_b + m L`). Returns the root.
    pub fn union(&mut self, a: usize, b: usize, m: [i32; 3]) -> usize {
        let (ra, sa) = self.find(a);
        let (rb, sb) = self.find(b);
        // position of b's root in a's root frame: sa + m − sb
        let d = [
            sa[0] + m[0] - sb[0],
            sa[1] + m[1] - sb[1],
            sa[2] + m[2] - sb[2],
        ];
        if ra == rb {
            for a in 0..3 {
                if d[a] != 0 {
                    self.wraps[ra][a] = true;
                }
            }
            return ra;
        }
        let (big, small, ds) = if self.size[ra] >= self.size[rb] {
            (ra, rb, d)
        } else {
            (rb, ra, [-d[0], -d[1], -d[2]])
        };
        self.parent[small] = big;
        self.shift[small] = ds;
        self.size[big] += self.size[small];
        for a in 0..3 {
            self.wraps[big][a] |= self.wraps[small][a];
        }
        big
    }

    /// Size of x's cluster.
    pub fn size_of(&mut self, x: usize) -> usize {
        let r = self.find(x).0;
        self.size[r]
    }

    /// Axes along which x's cluster wraps.
    pub fn wraps(&mut self, x: usize) -> [bool; 3] {
        let r = self.find(x).0;
        self.wraps[r]
    }
}

/// One edge of the network: particles a and b, b at image shift `m` from a.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Edge {
    /// First particle (index).
    pub a: usize,
    /// Second particle (index).
    pub b: usize,
    /// Image shift of b seen from a, in periods.
    pub m: [i32; 3],
}

/// Coordination of the network.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Coordination {
    /// Particles.
    pub particles: usize,
    /// Force-carrying particle–particle contacts and bonds.
    pub contacts: usize,
    /// `z = 2 contacts / particles`.
    pub z: f64,
    /// From compressive contacts (fn > 0).
    pub z_compressive: f64,
    /// From tensile bonds (fn < 0).
    pub z_tensile: f64,
    /// Particles with fewer than two force-carrying contacts (walls counted).
    pub rattlers: usize,
    /// rattlers / particles.
    pub rattler_fraction: f64,
    /// `2 contacts / (particles − rattlers)`, the contacts of rattlers left out.
    pub z_without_rattlers: f64,
    /// Particles with k particle–particle contacts, k = 0, 1, ...
    pub connectivity: Vec<usize>,
    /// Contacts with walls.
    pub wall_contacts: usize,
}

/// Coordination from the edges' signed normal forces.
pub fn coordination(n: usize, edges: &[Edge], fnormal: &[f64], wall_of: &[usize]) -> Coordination {
    let mut k = vec![0usize; n];
    for e in edges {
        k[e.a] += 1;
        k[e.b] += 1;
    }
    let wall_contacts = wall_of.len();
    let mut with_walls = k.clone();
    for &i in wall_of {
        with_walls[i] += 1;
    }
    let kmax = k.iter().copied().max().unwrap_or(0);
    let mut connectivity = vec![0usize; kmax + 1];
    for &c in &k {
        connectivity[c] += 1;
    }
    let rattler: Vec<bool> = with_walls.iter().map(|&c| c < 2).collect();
    let rattlers = rattler.iter().filter(|&&r| r).count();
    let kept = edges
        .iter()
        .filter(|e| !rattler[e.a] && !rattler[e.b])
        .count();
    let nf = n.max(1) as f64;
    Coordination {
        particles: n,
        contacts: edges.len(),
        z: 2.0 * edges.len() as f64 / nf,
        z_compressive: 2.0 * fnormal.iter().filter(|&&f| f > 0.0).count() as f64 / nf,
        z_tensile: 2.0 * fnormal.iter().filter(|&&f| f < 0.0).count() as f64 / nf,
        rattlers,
        rattler_fraction: rattlers as f64 / nf,
        z_without_rattlers: 2.0 * kept as f64 / (n - rattlers).max(1) as f64,
        connectivity,
        wall_contacts,
    }
}

/// One phase (sign of the pressure) of the bi-percolation.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Phase {
    /// Particles of this sign.
    pub particles: usize,
    /// Their fraction of all particles.
    pub fraction: f64,
    /// Clusters.
    pub clusters: usize,
    /// Particles in the largest cluster.
    pub largest: usize,
    /// largest / particles of this sign.
    pub largest_fraction: f64,
    /// Whether the largest cluster spans along x, y, z.
    pub spans: [bool; 3],
    /// Whether any cluster spans along x, y, z.
    pub any_spans: [bool; 3],
    /// Particles of this sign at the interface.
    pub interface: usize,
    /// Mean pressure of its interface particles.
    pub mean_pressure_interface: f64,
    /// Mean pressure of its other (bulk) particles.
    pub mean_pressure_bulk: f64,
}

/// Particles grouped by the share of their contacts that lead to the other sign.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MixRow {
    /// Share of opposite-sign neighbours, lower end (the first row is exactly 0).
    pub from: f64,
    /// Upper end.
    pub to: f64,
    /// Particles (of either sign, with at least one contact).
    pub particles: usize,
    /// Their mean |p| over the pressure scale.
    pub mean_abs_pressure: f64,
}

/// The bi-percolation of the two signs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Percolation {
    /// p > 0.
    pub positive: Phase,
    /// p < 0.
    pub negative: Phase,
    /// Particles with p = 0 (in no phase).
    pub zero: usize,
    /// Fraction of particles at the interface (both signs).
    pub interface_fraction: f64,
    /// Pressure scale the means are divided by (p0 wet, mean pressure dry).
    pub pressure_scale: f64,
    /// Mean |p| against the share of opposite-sign neighbours: 0, then quarters.
    pub by_mixing: Vec<MixRow>,
}

/// Geometry the spanning test needs.
#[derive(Debug, Clone, Copy)]
pub struct Span {
    /// Periodic axes.
    pub periodic: [bool; 3],
    /// Lower face of the sample's extent, per axis.
    pub lo: [f64; 3],
    /// Upper face.
    pub hi: [f64; 3],
    /// How close to a face a particle must reach (one mean diameter).
    pub reach: f64,
}

/// Bi-percolation of the signs of `pressure` over `edges` (particle positions and radii for
/// the spanning test; `scale` divides the reported mean pressures).
pub fn percolation(
    pressure: &[f64],
    position: &[[f64; 3]],
    radius: &[f64],
    edges: &[Edge],
    span: &Span,
    scale: f64,
) -> Percolation {
    let n = pressure.len();
    let sign: Vec<i8> = pressure
        .iter()
        .map(|&p| {
            if p > 0.0 {
                1
            } else if p < 0.0 {
                -1
            } else {
                0
            }
        })
        .collect();
    let mut uf = UnionFind::new(n);
    let mut interface = vec![false; n];
    let mut degree = vec![0u32; n];
    let mut opposite = vec![0u32; n];
    for e in edges {
        let (sa, sb) = (sign[e.a], sign[e.b]);
        degree[e.a] += 1;
        degree[e.b] += 1;
        if sa * sb < 0 {
            opposite[e.a] += 1;
            opposite[e.b] += 1;
        }
        if sa != 0 && sa == sb {
            uf.union(e.a, e.b, e.m);
        } else if sa != 0 && sb != 0 {
            interface[e.a] = true;
            interface[e.b] = true;
        }
    }
    let phase = |s: i8, uf: &mut UnionFind| -> Phase {
        let members: Vec<usize> = (0..n).filter(|&i| sign[i] == s).collect();
        // per root: size, reach of the faces
        let mut lo_hit: std::collections::HashMap<usize, ([bool; 3], [bool; 3])> =
            Default::default();
        for &i in &members {
            let r = uf.find(i).0;
            let e = lo_hit.entry(r).or_insert(([false; 3], [false; 3]));
            for a in 0..3 {
                if position[i][a] - radius[i] <= span.lo[a] + span.reach {
                    e.0[a] = true;
                }
                if position[i][a] + radius[i] >= span.hi[a] - span.reach {
                    e.1[a] = true;
                }
            }
        }
        let spans_of = |r: usize, uf: &mut UnionFind| -> [bool; 3] {
            let w = uf.wraps(r);
            let (l, h) = lo_hit[&r];
            std::array::from_fn(|a| if span.periodic[a] { w[a] } else { l[a] && h[a] })
        };
        let mut roots: Vec<usize> = lo_hit.keys().copied().collect();
        roots.sort_unstable();
        let largest_root = roots
            .iter()
            .copied()
            .max_by_key(|&r| (uf.size_of(r), std::cmp::Reverse(r)));
        let largest = largest_root.map_or(0, |r| uf.size_of(r));
        let spans = largest_root.map_or([false; 3], |r| spans_of(r, uf));
        let mut any_spans = [false; 3];
        for &r in &roots {
            let s = spans_of(r, uf);
            for a in 0..3 {
                any_spans[a] |= s[a];
            }
        }
        let (mut si, mut ni, mut sb, mut nb) = (0.0, 0usize, 0.0, 0usize);
        for &i in &members {
            if interface[i] {
                si += pressure[i];
                ni += 1;
            } else {
                sb += pressure[i];
                nb += 1;
            }
        }
        let mean = |s: f64, k: usize| {
            if k == 0 {
                f64::NAN
            } else {
                s / k as f64 / scale
            }
        };
        Phase {
            particles: members.len(),
            fraction: members.len() as f64 / n.max(1) as f64,
            clusters: roots.len(),
            largest,
            largest_fraction: largest as f64 / members.len().max(1) as f64,
            spans,
            any_spans,
            interface: ni,
            mean_pressure_interface: mean(si, ni),
            mean_pressure_bulk: mean(sb, nb),
        }
    };
    let positive = phase(1, &mut uf);
    let negative = phase(-1, &mut uf);
    let bounds = [
        (0.0, 0.0),
        (0.0, 0.25),
        (0.25, 0.5),
        (0.5, 0.75),
        (0.75, 1.0),
    ];
    let mut mix_n = [0usize; 5];
    let mut mix_p = [0.0f64; 5];
    for i in 0..n {
        if sign[i] == 0 || degree[i] == 0 {
            continue;
        }
        let share = opposite[i] as f64 / degree[i] as f64;
        let k = if opposite[i] == 0 {
            0
        } else {
            1 + ((share * 4.0).ceil() as usize - 1).min(3)
        };
        mix_n[k] += 1;
        mix_p[k] += pressure[i].abs();
    }
    let by_mixing = (0..5)
        .map(|k| MixRow {
            from: bounds[k].0,
            to: bounds[k].1,
            particles: mix_n[k],
            mean_abs_pressure: if mix_n[k] == 0 {
                f64::NAN
            } else {
                mix_p[k] / mix_n[k] as f64 / scale
            },
        })
        .collect();
    Percolation {
        by_mixing,
        zero: sign.iter().filter(|&&s| s == 0).count(),
        interface_fraction: interface.iter().filter(|&&b| b).count() as f64 / n.max(1) as f64,
        positive,
        negative,
        pressure_scale: scale,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    /// Components by brute force (repeated relaxation of labels).
    fn brute(n: usize, edges: &[(usize, usize)]) -> Vec<usize> {
        let mut label: Vec<usize> = (0..n).collect();
        loop {
            let mut changed = false;
            for &(a, b) in edges {
                let m = label[a].min(label[b]);
                if label[a] != m || label[b] != m {
                    label[a] = m;
                    label[b] = m;
                    changed = true;
                }
            }
            if !changed {
                return label;
            }
        }
    }

    #[test]
    fn union_find_agrees_with_brute_force() {
        let mut rng = Pcg64::seed_from_u64(3);
        for trial in 0..20 {
            let n = 50 + trial * 10;
            let m = rng.random_range(0..2 * n);
            let edges: Vec<(usize, usize)> = (0..m)
                .map(|_| (rng.random_range(0..n), rng.random_range(0..n)))
                .collect();
            let mut uf = UnionFind::new(n);
            for &(a, b) in &edges {
                uf.union(a, b, [0; 3]);
            }
            let lab = brute(n, &edges);
            for i in 0..n {
                for j in 0..n {
                    assert_eq!(uf.find(i).0 == uf.find(j).0, lab[i] == lab[j]);
                }
                let size = lab.iter().filter(|&&l| l == lab[i]).count();
                assert_eq!(uf.size_of(i), size);
                assert_eq!(uf.wraps(i), [false; 3]);
            }
        }
    }

    #[test]
    fn a_ring_around_a_periodic_axis_wraps_and_an_open_chain_does_not() {
        // 4 nodes on a ring of period 1 along x: 0-1-2-3 then 3 to 0's image (shift +1)
        let mut uf = UnionFind::new(4);
        for a in 0..3 {
            uf.union(a, a + 1, [0; 3]);
        }
        assert_eq!(uf.wraps(0), [false; 3]);
        uf.union(3, 0, [1, 0, 0]);
        assert_eq!(uf.wraps(2), [true, false, false]);
        // a closed loop with no net shift (a triangle) does not wrap
        let mut uf = UnionFind::new(3);
        uf.union(0, 1, [1, 0, 0]);
        uf.union(1, 2, [0, 0, 0]);
        uf.union(2, 0, [-1, 0, 0]);
        assert_eq!(uf.wraps(0), [false; 3]);
    }

    /// A cubic lattice of n³ sites (spacing 1) with nearest-neighbour edges, periodic or not.
    fn lattice(n: usize, periodic: bool) -> (Vec<[f64; 3]>, Vec<Edge>) {
        let idx = |x: usize, y: usize, z: usize| x + n * (y + n * z);
        let mut pos = vec![[0.0; 3]; n * n * n];
        let mut edges = Vec::new();
        for z in 0..n {
            for y in 0..n {
                for x in 0..n {
                    pos[idx(x, y, z)] = [x as f64 + 0.5, y as f64 + 0.5, z as f64 + 0.5];
                    let c = [x, y, z];
                    for a in 0..3 {
                        let mut d = c;
                        d[a] += 1;
                        let mut m = [0; 3];
                        if d[a] == n {
                            if !periodic {
                                continue;
                            }
                            d[a] = 0;
                            m[a] = 1;
                        }
                        edges.push(Edge {
                            a: idx(x, y, z),
                            b: idx(d[0], d[1], d[2]),
                            m,
                        });
                    }
                }
            }
        }
        (pos, edges)
    }

    #[test]
    fn one_phase_percolates_and_the_other_does_not() {
        // negative sites: the plane z = 0 only (spans x and y, not z); positive: the rest
        for periodic in [false, true] {
            let n = 6;
            let (pos, edges) = lattice(n, periodic);
            let p: Vec<f64> = pos
                .iter()
                .map(|x| if x[2] < 1.0 { -1.0 } else { 2.0 })
                .collect();
            let span = Span {
                periodic: [periodic; 3],
                lo: [0.0; 3],
                hi: [n as f64; 3],
                reach: 1.0,
            };
            let r = vec![0.5; pos.len()];
            let res = percolation(&p, &pos, &r, &edges, &span, 1.0);
            assert_eq!(res.positive.particles, n * n * (n - 1));
            assert_eq!(res.positive.clusters, 1);
            // the positive phase reaches both z faces, but on a torus it does not close
            // around z (the negative plane cuts it)
            assert_eq!(
                res.positive.spans,
                [true, true, !periodic],
                "periodic {periodic}"
            );
            assert_eq!(res.negative.clusters, 1);
            assert_eq!(
                res.negative.spans,
                [true, true, false],
                "periodic {periodic}"
            );
            // the interface: the negative plane and the positive plane z = 1 (and, on a
            // torus, z = n − 1 too)
            let expect = if periodic { 3 } else { 2 } * n * n;
            assert_eq!(
                (res.interface_fraction * pos.len() as f64).round() as usize,
                expect
            );
            assert_eq!(res.negative.mean_pressure_interface, -1.0);
            // the negative plane: 1 of its 6 (4 open) neighbours is positive
            let mixed: usize = res.by_mixing[1..].iter().map(|r| r.particles).sum();
            assert_eq!(mixed, expect);
            assert_eq!(res.by_mixing[0].particles, pos.len() - expect);
            assert!(res.negative.mean_pressure_bulk.is_nan());
            assert_eq!(res.positive.mean_pressure_bulk, 2.0);
        }
    }

    #[test]
    fn isolated_sites_do_not_percolate() {
        // a checkerboard: every site's neighbours have the other sign
        let n = 4;
        let (pos, edges) = lattice(n, true);
        let p: Vec<f64> = pos
            .iter()
            .map(|x| {
                let s = (x[0].floor() + x[1].floor() + x[2].floor()) as i64;
                if s % 2 == 0 {
                    1.0
                } else {
                    -1.0
                }
            })
            .collect();
        let span = Span {
            periodic: [true; 3],
            lo: [0.0; 3],
            hi: [n as f64; 3],
            reach: 1.0,
        };
        let res = percolation(&p, &pos, &vec![0.5; pos.len()], &edges, &span, 1.0);
        assert_eq!(res.positive.largest, 1);
        assert_eq!(res.positive.spans, [false; 3]);
        assert_eq!(res.negative.any_spans, [false; 3]);
        assert_eq!(res.interface_fraction, 1.0);
    }

    #[test]
    fn coordination_counts() {
        // a triangle 0-1-2 and a lone particle 3 touching one wall; 1 tensile bond
        let e = |a, b| Edge { a, b, m: [0; 3] };
        let edges = [e(0, 1), e(1, 2), e(2, 0)];
        let c = coordination(4, &edges, &[1.0, 2.0, -0.5], &[3]);
        assert_eq!(c.z, 1.5);
        assert_eq!(c.z_compressive, 1.0);
        assert_eq!(c.z_tensile, 0.5);
        assert_eq!(c.rattlers, 1);
        assert_eq!(c.z_without_rattlers, 2.0);
        assert_eq!(c.connectivity, vec![1, 0, 3]);
    }
}
