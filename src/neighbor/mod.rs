//! Neighbour search: a cell grid binned on wrapped positions, a Verlet list of candidate
//! pairs within `2 R_max + skin`… precisely, within `R_a + R_b + skin` of each other, each
//! pair once with `a` the lower id, and per-pair history carried across rebuilds by the
//! pair's ids. Wall candidates (particles within `R + skin` of a wall) are listed alongside.
//!
//! Periodic images are handled by a per-pair shift vector `s`, so that the vector from a to
//! b is `(x_b − x_a) + s` for unwrapped positions: the same bits whatever the rank layout,
//! the rebuild times or the storage order (design.md, determinism).

use crate::domain::SimBox;
use crate::particles::{Particles, V3};

/// Per-pair data of the Verlet list.
#[derive(Debug, Clone, Default)]
pub struct PairList<H> {
    /// Index of a (lower id).
    pub a: Vec<u32>,
    /// Index of b (higher id).
    pub b: Vec<u32>,
    /// Index of the periodic shift of b in `shifts`.
    pub shift_id: Vec<u16>,
    /// The distinct shift vectors of this build, m; `shifts[0]` is zero.
    pub shifts: Vec<V3>,
    /// Contact history.
    pub hist: Vec<H>,
    /// Force and torque factor of the last step (zero if not touching).
    pub out: Vec<PairOut>,
    /// Whether the pair touched at the last step.
    pub touch: Vec<bool>,
    /// Pairs are sorted by a: those of particle i are `a_start[i]..a_start[i + 1]`.
    pub a_start: Vec<u32>,
}

impl<H> PairList<H> {
    /// The periodic shift of pair k.
    #[inline(always)]
    pub fn shift(&self, k: usize) -> V3 {
        self.shifts[self.shift_id[k] as usize]
    }
}

/// Index of a shift vector in the table, added when new (a few distinct ones per build).
fn shift_index(shifts: &mut Vec<V3>, s: V3) -> u16 {
    if s == V3::zeros() {
        return 0;
    }
    match shifts.iter().position(|t| *t == s) {
        Some(i) => i as u16,
        None => {
            shifts.push(s);
            assert!(
                shifts.len() <= u16::MAX as usize,
                "too many distinct periodic shifts"
            );
            (shifts.len() - 1) as u16
        }
    }
}

/// What a pair contributes to its two particles: the force on a (b gets −f) and `n × ft`
/// (the torques on a and b are `R_a` and `R_b` times it). One cache line holds it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[repr(C)]
pub struct PairOut {
    /// Force on a from b, N.
    pub f: V3,
    /// n × ft, N.
    pub ntf: V3,
}

/// Wall candidates.
#[derive(Debug, Clone, Default)]
pub struct WallList<H> {
    /// Particle index.
    pub p: Vec<u32>,
    /// Wall index (0..6).
    pub wall: Vec<u8>,
    /// Contact history.
    pub hist: Vec<H>,
    /// Force on the particle, N.
    pub force: Vec<V3>,
    /// n × ft.
    pub ntf: Vec<V3>,
    /// Compressive normal force on the wall, N.
    pub fnormal: Vec<f64>,
}

/// For each particle, the contacts summed by the gather pass, in a fixed order (by partner
/// id, walls last): entries are `index << 2 | kind`, kind 1 = pair as b, 2 = wall.
#[derive(Debug, Clone, Default)]
pub struct Gather {
    /// Offsets, len N + 1.
    pub start: Vec<u32>,
    /// Entries.
    pub entries: Vec<u32>,
}

/// Entry kind: the particle is `b` of pair k.
pub const AS_B: u32 = 1;
/// Entry kind: wall contact k.
pub const WALL: u32 = 2;

/// The cell grid (scratch memory, reused across rebuilds).
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    n: [usize; 3],
    lo: V3,
    inv: V3,
    /// Axes along which the grid wraps around (a periodic axis the domain spans).
    wrap: [bool; 3],
    /// Start of each cell in `items`, len cells + 1.
    pub cell_start: Vec<u32>,
    /// Particle indices sorted by cell (by index within a cell).
    pub items: Vec<u32>,
}

/// Why the grid could not be built.
#[derive(Debug, Clone, PartialEq)]
pub struct GridError(pub String);

/// Refuses a periodic box shorter than three cut-offs along a periodic axis (the grid needs
/// three cells there, and a particle then meets at most one image of another).
pub fn check_periodic_box(sbox: &SimBox, cutoff: f64) -> Result<(), GridError> {
    let l = sbox.len();
    for k in 0..3 {
        // the same test as the grid's own (three whole cells), so that no rank's grid can
        // fail where this check passed
        if sbox.periodic[k] && (l[k].max(cutoff) / cutoff).floor() < 3.0 {
            return Err(GridError(format!(
                "the periodic box is too small along axis {k}: {:.4e} m, it must be at least 3 × the pair cutoff (largest diameter + skin in MD, + alert distance in CD) = {:.4e} m",
                l[k],
                3.0 * cutoff
            )));
        }
    }
    Ok(())
}

impl CellGrid {
    /// Sets up a grid of cells no smaller than `cutoff`: along the `wrap` axes over the box
    /// (`y` there lies in it), along the others over the extent of the positions `y`.
    pub fn setup(
        &mut self,
        sbox: &SimBox,
        wrap: [bool; 3],
        cutoff: f64,
        y: &[V3],
    ) -> Result<(), GridError> {
        let (mn, mx) = y.iter().fold(
            (V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)),
            |(a, b), x| (a.inf(x), b.sup(x)),
        );
        let mut exts = [0.0f64; 3];
        for k in 0..3 {
            let (lo, hi) = if wrap[k] {
                (sbox.lo[k], sbox.hi[k])
            } else if y.is_empty() {
                (0.0, cutoff)
            } else {
                (mn[k], mx[k])
            };
            let ext = (hi - lo).max(cutoff);
            let mut n = ((ext / cutoff).floor() as usize).max(1);
            if wrap[k] && n < 3 {
                return Err(GridError(format!(
                    "the periodic box is too small along axis {k}: {:.4e} m, it must be at least 3 × the pair cutoff (largest diameter + skin in MD, + alert distance in CD) = {:.4e} m",
                    hi - lo,
                    3.0 * cutoff
                )));
            }
            if !wrap[k] {
                n = n.min(1 << 10);
            } else if n > 1 << 10 {
                // a wrapping axis keeps cells that tile the box exactly
                n = 1 << 10;
            }
            self.n[k] = n;
            self.lo[k] = lo;
            self.inv[k] = n as f64 / ext;
            exts[k] = ext;
        }
        // At most about four cells per position: a few particles spread over a huge box
        // would get up to 1024³ cells (gigabytes, and a sweep over them at each rebuild).
        // Coarser cells find the same pairs (and the pair list is sorted); a wrapping axis
        // keeps three cells. A dense packing has fewer cells than particles: no change.
        let cap = (4 * y.len()).max(64);
        while self.n[0] * self.n[1] * self.n[2] > cap {
            let min = |k: usize| if wrap[k] { 3 } else { 1 };
            let Some(k) = (0..3)
                .filter(|&k| self.n[k] > min(k))
                .max_by_key(|&k| self.n[k])
            else {
                break;
            };
            self.n[k] = (self.n[k] / 2).max(min(k));
            self.inv[k] = self.n[k] as f64 / exts[k];
        }
        self.wrap = wrap;
        Ok(())
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.n[0] * self.n[1] * self.n[2]
    }

    #[inline]
    fn coord(&self, y: &V3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for k in 0..3 {
            let v = ((y[k] - self.lo[k]) * self.inv[k]).floor();
            c[k] = if v < 0.0 {
                0
            } else {
                (v as usize).min(self.n[k] - 1)
            };
        }
        c
    }

    #[inline]
    fn flat(&self, c: [usize; 3]) -> usize {
        (c[0] * self.n[1] + c[1]) * self.n[2] + c[2]
    }

    /// Bins the positions `y`: fills `items` (indices sorted by cell) and `cell_start`.
    pub fn bin(&mut self, y: &[V3]) {
        let cells = self.cells();
        let cell_of: Vec<u32> = y.iter().map(|x| self.flat(self.coord(x)) as u32).collect();
        let mut count = vec![0u32; cells + 1];
        for &c in &cell_of {
            count[c as usize + 1] += 1;
        }
        for c in 0..cells {
            count[c + 1] += count[c];
        }
        let mut next = count.clone();
        self.items.clear();
        self.items.resize(y.len(), 0);
        for (i, &c) in cell_of.iter().enumerate() {
            self.items[next[c as usize] as usize] = i as u32;
            next[c as usize] += 1;
        }
        self.cell_start = count;
    }
}

/// The position of a particle in the cell grid of its rank (the frame): wrapped into the
/// box on periodic axes, then moved by its image `offset` (box lengths); returns it and the
/// integer `g` with frame = x + g L.
#[inline]
pub fn frame(sbox: &SimBox, x: &V3, offset: &[i32; 3]) -> (V3, [i32; 3]) {
    let img = sbox.image(x);
    let l = sbox.len();
    let g = [0, 1, 2].map(|k| offset[k] - img[k]);
    let y = V3::new(
        x.x + g[0] as f64 * l.x,
        x.y + g[1] as f64 * l.y,
        x.z + g[2] as f64 * l.z,
    );
    (y, g)
}

/// Builds the pair list from a grid binned on the frame positions: every pair with
/// `|x_b − x_a + s| < R_a + R_b + skin`, `a` the lower id, except pairs of two ghosts
/// (indices `n_own..`). The shift `s = m L` has the integer `m = c + g_b − g_a`, `c` the
/// wrap-around of the cell stencil, `g` the frame integers: the same bits on any rank.
pub fn build_pairs<H: Copy + Default>(
    grid: &CellGrid,
    p: &Particles,
    g: &[[i32; 3]],
    sbox: &SimBox,
    skin: f64,
    n_own: usize,
    out: &mut PairList<H>,
) {
    out.a.clear();
    out.b.clear();
    out.shift_id.clear();
    out.shifts.clear();
    out.shifts.push(V3::zeros());
    let l = sbox.len();
    let n = grid.n;
    let items = &grid.items;
    for cx in 0..n[0] {
        for cy in 0..n[1] {
            for cz in 0..n[2] {
                let c = grid.flat([cx, cy, cz]);
                let (s0, s1) = (grid.cell_start[c] as usize, grid.cell_start[c + 1] as usize);
                if s0 == s1 {
                    continue;
                }
                for (ox, oy, oz) in HALF_STENCIL {
                    let mut cs = [0i32; 3];
                    let mut q = [0usize; 3];
                    let mut skip = false;
                    for (k, (cc, o)) in [(cx, ox), (cy, oy), (cz, oz)].into_iter().enumerate() {
                        let v = cc as i64 + o as i64;
                        if v < 0 || v >= n[k] as i64 {
                            if !grid.wrap[k] {
                                skip = true;
                                break;
                            }
                            cs[k] = if v < 0 { -1 } else { 1 };
                            q[k] = v.rem_euclid(n[k] as i64) as usize;
                        } else {
                            q[k] = v as usize;
                        }
                    }
                    if skip {
                        continue;
                    }
                    let d = grid.flat(q);
                    let (t0, t1) = (grid.cell_start[d] as usize, grid.cell_start[d + 1] as usize);
                    let same = ox == 0 && oy == 0 && oz == 0;
                    for u in s0..s1 {
                        let i = items[u] as usize;
                        let jstart = if same { u + 1 } else { t0 };
                        for &j in &items[jstart..t1] {
                            let j = j as usize;
                            if i >= n_own && j >= n_own {
                                continue;
                            }
                            let m = [0, 1, 2].map(|k| cs[k] + g[j][k] - g[i][k]);
                            let sv =
                                V3::new(m[0] as f64 * l.x, m[1] as f64 * l.y, m[2] as f64 * l.z);
                            let dvec = (p.x[j] - p.x[i]) + sv;
                            let rc = p.radius[i] + p.radius[j] + skin;
                            if dvec.norm_squared() < rc * rc {
                                if p.id[i] < p.id[j] {
                                    out.a.push(i as u32);
                                    out.b.push(j as u32);
                                    let id = shift_index(&mut out.shifts, sv);
                                    out.shift_id.push(id);
                                } else {
                                    out.a.push(j as u32);
                                    out.b.push(i as u32);
                                    let id = shift_index(&mut out.shifts, -sv);
                                    out.shift_id.push(id);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    // Order the pairs by a, then by b's id: a particle's pairs as `a` are contiguous and in
    // partner-id order, so the pair pass reads a's data once and the gather reads them in a row.
    let mut order: Vec<u32> = (0..out.a.len() as u32).collect();
    order.sort_unstable_by_key(|&k| (out.a[k as usize], p.id[out.b[k as usize] as usize]));
    let reorder = |v: &mut Vec<u32>| {
        let old = std::mem::take(v);
        v.extend(order.iter().map(|&k| old[k as usize]));
    };
    reorder(&mut out.a);
    reorder(&mut out.b);
    let old = std::mem::take(&mut out.shift_id);
    out.shift_id.extend(order.iter().map(|&k| old[k as usize]));
    let m = out.a.len();
    out.a_start.clear();
    out.a_start.resize(p.len() + 1, 0);
    for &a in &out.a {
        out.a_start[a as usize + 1] += 1;
    }
    for i in 0..p.len() {
        out.a_start[i + 1] += out.a_start[i];
    }
    out.hist.clear();
    out.hist.resize(m, H::default());
    out.out.clear();
    out.out.resize(m, PairOut::default());
    out.touch.clear();
    out.touch.resize(m, false);
}

/// The 13 half-stencil offsets plus the cell itself.
const HALF_STENCIL: [(i32, i32, i32); 14] = [
    (0, 0, 0),
    (1, 0, 0),
    (-1, 1, 0),
    (0, 1, 0),
    (1, 1, 0),
    (-1, -1, 1),
    (0, -1, 1),
    (1, -1, 1),
    (-1, 0, 1),
    (0, 0, 1),
    (1, 0, 1),
    (-1, 1, 1),
    (0, 1, 1),
    (1, 1, 1),
];

/// Lists the owned particles (`0..n_own`) within `R + skin` of each active wall.
pub fn build_walls<H: Copy + Default>(
    p: &Particles,
    n_own: usize,
    sbox: &SimBox,
    skin: f64,
    out: &mut WallList<H>,
) {
    out.p.clear();
    out.wall.clear();
    for i in 0..n_own {
        for k in 0..3 {
            if sbox.periodic[k] {
                continue;
            }
            let r = p.radius[i] + skin;
            if p.x[i][k] - sbox.lo[k] < r {
                out.p.push(i as u32);
                out.wall.push(2 * k as u8);
            }
            if sbox.hi[k] - p.x[i][k] < r {
                out.p.push(i as u32);
                out.wall.push(2 * k as u8 + 1);
            }
        }
    }
    let m = out.p.len();
    out.hist.clear();
    out.hist.resize(m, H::default());
    out.force.clear();
    out.force.resize(m, V3::zeros());
    out.ntf.clear();
    out.ntf.resize(m, V3::zeros());
    out.fnormal.clear();
    out.fnormal.resize(m, 0.0);
}

/// Builds the per-particle gather lists: the pairs where the particle is `b`, sorted by
/// partner id, then its walls. (Its pairs as `a` are summed in the pair pass itself, in the
/// order of the list: by partner id.)
pub fn build_gather<H, W>(
    p: &Particles,
    n_own: usize,
    pairs: &PairList<H>,
    walls: &WallList<W>,
    out: &mut Gather,
) {
    let n = n_own;
    out.start.clear();
    out.start.resize(n + 1, 0);
    for k in 0..pairs.a.len() {
        if (pairs.b[k] as usize) < n {
            out.start[pairs.b[k] as usize + 1] += 1;
        }
    }
    for &i in &walls.p {
        out.start[i as usize + 1] += 1;
    }
    for i in 0..n {
        out.start[i + 1] += out.start[i];
    }
    let mut next: Vec<u32> = out.start[..n].to_vec();
    out.entries.clear();
    out.entries.resize(out.start[n] as usize, 0);
    let mut keys: Vec<u64> = vec![0; out.entries.len()];
    let mut put = |i: usize, e: u32, key: u64, next: &mut Vec<u32>| {
        let s = next[i] as usize;
        out.entries[s] = e;
        keys[s] = key;
        next[i] += 1;
    };
    for k in 0..pairs.a.len() {
        let (a, b) = (pairs.a[k] as usize, pairs.b[k] as usize);
        if b < n {
            put(b, (k as u32) << 2 | AS_B, p.id[a], &mut next);
        }
    }
    for k in 0..walls.p.len() {
        put(
            walls.p[k] as usize,
            (k as u32) << 2 | WALL,
            crate::domain::wall_id(walls.wall[k] as usize),
            &mut next,
        );
    }
    // Sort each particle's entries by partner key (walls: u64::MAX − w, so they come last in
    // descending wall index; any fixed order will do).
    let mut tmp: Vec<(u64, u32)> = Vec::new();
    for i in 0..n {
        let (s, e) = (out.start[i] as usize, out.start[i + 1] as usize);
        tmp.clear();
        tmp.extend((s..e).map(|t| (keys[t], out.entries[t])));
        tmp.sort_unstable();
        for (t, &(_, v)) in tmp.iter().enumerate() {
            out.entries[s + t] = v;
        }
    }
}

/// Carries the live histories `old` (keyed by ids) to a new list whose entry k has the key
/// `key(k)`; entries not found keep their default history.
pub fn carry_history<H: Copy>(
    old: &mut [((u64, u64), H)],
    key: impl Fn(usize) -> (u64, u64),
    hist: &mut [H],
) {
    old.sort_unstable_by_key(|e| e.0);
    for (k, h) in hist.iter_mut().enumerate() {
        if let Ok(pos) = old.binary_search_by_key(&key(k), |e| e.0) {
            *h = old[pos].1;
        }
    }
}

/// Brute-force reference: all pairs within `R_a + R_b + skin` (minimum image), as sorted id pairs.
pub fn brute_force_pairs(p: &Particles, sbox: &SimBox, skin: f64) -> Vec<(u64, u64)> {
    let l = sbox.len();
    let mut out = Vec::new();
    for i in 0..p.len() {
        for j in i + 1..p.len() {
            let mut d = p.x[j] - p.x[i];
            for k in 0..3 {
                if sbox.periodic[k] {
                    d[k] -= (d[k] / l[k]).round() * l[k];
                }
            }
            let rc = p.radius[i] + p.radius[j] + skin;
            if d.norm_squared() < rc * rc {
                let (a, b) = (p.id[i].min(p.id[j]), p.id[i].max(p.id[j]));
                out.push((a, b));
            }
        }
    }
    out.sort_unstable();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn random_particles(n: usize, seed: u64, l: f64, periodic: [bool; 3]) -> (Particles, SimBox) {
        let mut s = seed
            .wrapping_mul(2862933555777941757)
            .wrapping_add(3037000493);
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let sbox = SimBox {
            lo: V3::new(-0.3 * l, 0.1, 0.0),
            hi: V3::new(0.7 * l, 0.1 + l, l),
            periodic,
        };
        let mut p = Particles::default();
        let mut ids: Vec<u64> = (1..=n as u64).collect();
        // scramble ids so that storage order and id order differ
        for i in (1..n).rev() {
            let j = (rnd() * (i + 1) as f64) as usize;
            ids.swap(i, j);
        }
        for id in ids {
            let r = 0.05 + 0.05 * rnd();
            // positions may lie outside the box by a few box lengths on periodic axes (unwrapped)
            let mut x = V3::new(
                sbox.lo.x + rnd() * l,
                sbox.lo.y + rnd() * l,
                sbox.lo.z + rnd() * l,
            );
            for k in 0..3 {
                if periodic[k] {
                    x[k] += ((rnd() * 5.0).floor() - 2.0) * l;
                }
            }
            p.push(id, r, 1.0, x);
        }
        (p, sbox)
    }

    #[test]
    fn a_few_particles_far_apart_get_a_small_grid() {
        // two spheres 1e10 m apart: the grid once had 1024³ cells (8 GB, a minute per
        // rebuild); it has at most 64 now, and finds the same (no) pairs
        let mut p = Particles::default();
        p.push(1, 1e-3, 2600.0, V3::zeros());
        p.push(2, 1e-3, 2600.0, V3::repeat(1e10));
        p.push(3, 1e-3, 2600.0, V3::new(1.5e-3, 0.0, 0.0));
        let sbox = SimBox {
            lo: V3::repeat(-1.0),
            hi: V3::repeat(1e10 + 1.0),
            periodic: [false; 3],
        };
        let mut grid = CellGrid::default();
        grid.setup(&sbox, [false; 3], 2.2e-3, &p.x).unwrap();
        assert!(grid.cells() <= 64, "{} cells", grid.cells());
        assert_eq!(cell_list(p, &sbox, 2e-4), vec![(1, 3)]);
        // a wrapping axis keeps at least three cells
        let sbox = SimBox {
            lo: V3::zeros(),
            hi: V3::new(1e6, 1e6, 3.5),
            periodic: [true; 3],
        };
        grid.setup(&sbox, [true; 3], 1.0, &[V3::zeros()]).unwrap();
        assert!(grid.cells() <= 64 && grid.n[2] == 3, "{:?}", grid.n);
    }

    fn cell_list(p: Particles, sbox: &SimBox, skin: f64) -> Vec<(u64, u64)> {
        let mut grid = CellGrid::default();
        let rmax = p.radius_range().1;
        let (y, g): (Vec<V3>, Vec<[i32; 3]>) = p.x.iter().map(|x| frame(sbox, x, &[0; 3])).unzip();
        grid.setup(sbox, sbox.periodic, 2.0 * rmax + skin, &y)
            .unwrap();
        grid.bin(&y);
        let mut pairs = PairList::<()>::default();
        build_pairs(&grid, &p, &g, sbox, skin, p.len(), &mut pairs);
        let mut v: Vec<(u64, u64)> = (0..pairs.a.len())
            .map(|k| {
                let (a, b) = (pairs.a[k] as usize, pairs.b[k] as usize);
                assert!(p.id[a] < p.id[b]);
                // the shift gives the nearest image
                let d = p.x[b] - p.x[a] + pairs.shift(k);
                assert!(d.norm() < p.radius[a] + p.radius[b] + skin);
                (p.id[a], p.id[b])
            })
            .collect();
        v.sort_unstable();
        v
    }

    proptest! {
        #[test]
        fn cell_list_equals_brute_force(n in 2usize..250, seed in 0u64..10_000, px: bool, py: bool, pz: bool, skin in 0.0f64..0.05) {
            let (p, sbox) = random_particles(n, seed, 1.0, [px, py, pz]);
            let brute = brute_force_pairs(&p, &sbox, skin);
            let cells = cell_list(p, &sbox, skin);
            prop_assert_eq!(cells, brute);
        }
    }
}
