//! Nonlinear Gauss–Seidel over the contacts of one Moreau–Jean step (physics.md §2).
//!
//! The body velocities are kept equal to `v_free + M⁻¹ Σ H_α r_α` throughout: a contact
//! reads the current velocities of its two bodies, removes its own impulse to get `q`,
//! solves its local problem exactly (`local::solve`) and writes the change of its impulse
//! back into the velocities. A sweep visits the contacts in list order, so the result is
//! the same bits on every run. The impulses given on entry are the warm start.
//!
//! **Convergence** (both inputs): the natural-map residual `‖r − P_K(r − û)‖₂ / ‖q_free‖₂`
//! over all contacts (û: De Saxcé's modified velocity, q_free the local velocities of the
//! free motion), evaluated every `check_every` sweeps (it costs one pass over the contacts);
//! the step has converged when it is at most `tolerance`. The relative change of the
//! impulses over the last sweep, `Σ|Δr| / Σ|r|`, is reported beside it. LMGC90's stagnation
//! tests ([`Criterion::Quad`], [`Criterion::Maxm`]) are summed instead during the sweep
//! before each evaluation, and weigh each contact by its impulse (an open pair's anticipated
//! gap, which enters `q_free`, weighs nothing there). Reaching `max_sweeps` first is
//! reported as not converged, never accepted silently.

use super::contact::{ContactSet, Diagonal, Kind, KindId};
use super::local;
use crate::particles::V3;

/// Inverse masses and inertias of the bodies (borrowed from the particle store).
#[derive(Debug, Clone, Copy, Default)]
pub struct Bodies<'a> {
    /// 1/m.
    pub inv_mass: &'a [f64],
    /// 1/I (spheres: I = 2/5 m R²).
    pub inv_inertia: &'a [f64],
    /// The inverse inertia tensors in the lab frame, `[xx, yy, zz, xy, xz, yz]` (bodies
    /// other than spheres; empty in a sphere scene).
    pub inv_tensor: &'a [[f64; 6]],
    /// The copies of each particle whose contacts are swept, over all ranks (empty: 1
    /// each): each copy is that many times lighter (mass splitting): a contact's block
    /// counts the particle's `1/m` and `1/I` that many times, and so does the velocity
    /// change it applies; the exchange averages the copies' changes.
    pub copies: &'a [f64],
    /// 1/M of each wall (0: a fixed wall).
    pub wall_inv_mass: [f64; 6],
    /// The ranks that solve contacts on each wall (0 counts as 1). Each rank's sweep
    /// corrects a wall's velocity for its own contacts and the corrections are summed at
    /// the exchange, so a contact's block counts the wall's `1/M` that many times: each
    /// rank then takes its share of the correction instead of all of it (with light walls,
    /// taking all of it on two ranks made the sum overshoot, and some solves cycled
    /// without end). The velocities still move by the true `1/M`, and the solution the
    /// sweeps converge to is the same.
    pub wall_ranks: [f64; 6],
}

impl Bodies<'_> {
    /// Body `i`'s inverse inertia tensor in the lab frame.
    #[inline(always)]
    pub fn inv_tensor(&self, i: usize) -> nalgebra::Matrix3<f64> {
        let t = self.inv_tensor[i];
        nalgebra::Matrix3::new(t[0], t[3], t[4], t[3], t[1], t[5], t[4], t[5], t[2])
    }

    /// How many times particle `i`'s inverse mass and inertia count in a block (see
    /// [`Bodies::copies`]).
    #[inline(always)]
    pub fn share(&self, i: usize) -> f64 {
        share(self.copies, i)
    }
}

/// Particle `i`'s share among `copies` ([`Bodies::copies`]; 1 where there are none).
#[inline(always)]
pub fn share(copies: &[f64], i: usize) -> f64 {
    copies.get(i).map_or(1.0, |k| k.max(1.0))
}

/// Body velocities, updated in place by the solver.
#[derive(Debug, Clone, Default)]
pub struct Velocities {
    /// Translational.
    pub v: Vec<V3>,
    /// Angular.
    pub w: Vec<V3>,
    /// Each wall's velocity along its outward normal (positive: the box grows).
    pub wall: [f64; 6],
}

/// How a sweep reads and changes the body velocities: [`Velocities`] itself, or the view
/// the slabs of one parity share when they are swept at once.
pub trait Access {
    /// Particle `i`'s translational velocity.
    fn v(&self, i: usize) -> V3;
    /// Its angular velocity.
    fn w(&self, i: usize) -> V3;
    /// Wall `k`'s velocity along its outward normal.
    fn wall(&self, k: usize) -> f64;
    /// Takes `dv` and `dw` from particle `i`'s velocities.
    fn sub(&mut self, i: usize, dv: V3, dw: V3);
    /// Adds `dv` and `dw` to them.
    fn add(&mut self, i: usize, dv: V3, dw: V3);
    /// Adds `d` to wall `k`'s velocity.
    fn add_wall(&mut self, k: usize, d: f64);
}

impl Access for Velocities {
    #[inline(always)]
    fn v(&self, i: usize) -> V3 {
        self.v[i]
    }
    #[inline(always)]
    fn w(&self, i: usize) -> V3 {
        self.w[i]
    }
    #[inline(always)]
    fn wall(&self, k: usize) -> f64 {
        self.wall[k]
    }
    #[inline(always)]
    fn sub(&mut self, i: usize, dv: V3, dw: V3) {
        self.v[i] -= dv;
        self.w[i] -= dw;
    }
    #[inline(always)]
    fn add(&mut self, i: usize, dv: V3, dw: V3) {
        self.v[i] += dv;
        self.w[i] += dw;
    }
    #[inline(always)]
    fn add_wall(&mut self, k: usize, d: f64) {
        self.wall[k] += d;
    }
}

/// How a sweep reads and writes the contacts' impulses, by index.
trait Impulses {
    fn get(&self, k: usize) -> [f64; 3];
    fn set(&mut self, k: usize, r: [f64; 3]);
}

impl Impulses for [[f64; 3]] {
    #[inline(always)]
    fn get(&self, k: usize) -> [f64; 3] {
        self[k]
    }
    #[inline(always)]
    fn set(&mut self, k: usize, r: [f64; 3]) {
        self[k] = r;
    }
}

/// The particles' velocities and the sphere pairs' impulses as the slabs of one parity
/// share them while they are swept at once ([`crate::cd::contact::Slabs`]): raw pointers,
/// every access bounds-checked. No wall: the walls' contacts are swept after the slabs.
#[derive(Clone, Copy)]
struct Shared {
    v: *mut V3,
    w: *mut V3,
    n: usize,
    r: *mut [f64; 3],
    nr: usize,
}

// SAFETY: the slabs swept at once touch disjoint sets of bodies and of pairs (each pair is
// in one slab; `Slabs::new` checks that a body is touched by at most two neighbouring
// slabs, and slabs of one parity are never neighbours), so no element is read by one
// thread while another writes it; the pointed-to Vecs are borrowed mutably for as long as
// a `Shared` lives (`sweep_slabs`), and are not resized.
unsafe impl Send for Shared {}
unsafe impl Sync for Shared {}

impl Access for Shared {
    #[inline(always)]
    fn v(&self, i: usize) -> V3 {
        assert!(i < self.n);
        // SAFETY: in bounds; see `Shared`'s Send
        unsafe { *self.v.add(i) }
    }
    #[inline(always)]
    fn w(&self, i: usize) -> V3 {
        assert!(i < self.n);
        // SAFETY: as `v`
        unsafe { *self.w.add(i) }
    }
    fn wall(&self, _: usize) -> f64 {
        unreachable!("the slabs hold sphere pairs only")
    }
    #[inline(always)]
    fn sub(&mut self, i: usize, dv: V3, dw: V3) {
        assert!(i < self.n);
        // SAFETY: as `v`
        unsafe {
            *self.v.add(i) -= dv;
            *self.w.add(i) -= dw;
        }
    }
    #[inline(always)]
    fn add(&mut self, i: usize, dv: V3, dw: V3) {
        assert!(i < self.n);
        // SAFETY: as `v`
        unsafe {
            *self.v.add(i) += dv;
            *self.w.add(i) += dw;
        }
    }
    fn add_wall(&mut self, _: usize, _: f64) {
        unreachable!("the slabs hold sphere pairs only")
    }
}

impl Impulses for Shared {
    #[inline(always)]
    fn get(&self, k: usize) -> [f64; 3] {
        assert!(k < self.nr);
        // SAFETY: as `v`
        unsafe { *self.r.add(k) }
    }
    #[inline(always)]
    fn set(&mut self, k: usize, r: [f64; 3]) {
        assert!(k < self.nr);
        // SAFETY: as `v`
        unsafe { *self.r.add(k) = r }
    }
}

/// The order of a sweep (`cd.sweep`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Order {
    /// Every contact in key order, on one thread.
    #[default]
    List,
    /// The slab order of [`crate::cd::contact::Slabs`]: the slabs of one parity at once,
    /// on the rank's threads, the same bits for any number of them.
    Slabs,
}

/// What must fall below the tolerance for a step to have converged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Criterion {
    /// The natural-map residual of the complementarity conditions (relative).
    #[default]
    Residual,
    /// The relative change of the impulses over a sweep, `Σ|Δr| / Σ|r|`.
    Change,
    /// Both.
    Both,
    /// The largest natural-map residual of one contact over the root-mean-square free
    /// velocity of a contact: a bound on every contact's error, where `Residual` bounds
    /// their mean (with N contacts, one contact may carry up to √N times the mean error).
    Max,
    /// LMGC90's "Quad" stagnation test over a check sweep: the quadratic mean of the
    /// velocity changes the contacts' impulse changes cause, `‖W Δr‖₂`, relative to that of
    /// the velocities their impulses cause, `‖W r‖₂`, and the mean power of the changes
    /// `|Σ (W Δr)·r| / Σ (W r)·r`, both at most the tolerance (W: each contact's diagonal
    /// block). Contacts without impulse weigh nothing, so the test does not depend on how
    /// many open pairs the alert distance lets in.
    Quad,
    /// LMGC90's "Maxm": as `Quad`, with the largest contact's `|W Δr|` over the quadratic
    /// mean of `|W r|` per contact carrying an impulse in place of the quadratic means'
    /// ratio.
    Maxm,
}

/// Convergence settings of a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Largest value of the criterion accepted.
    pub tolerance: f64,
    /// Sweep cap.
    pub max_sweeps: usize,
    /// Sweeps between evaluations of the criterion.
    pub check_every: usize,
    /// The criterion.
    pub criterion: Criterion,
    /// Sweeps between two exchanges of the shared bodies' velocities (distributed solve).
    pub exchange_every: usize,
    /// The order of the sweep.
    pub order: Order,
    /// The largest Signorini violation `−(u_n + bias)` a contact may keep, m/s (the
    /// overlap it leaves at the end of the step, over θ dt): a step whose criterion is met
    /// sweeps on while a contact exceeds it (infinite: no such check).
    pub max_violation: f64,
}

impl Settings {
    /// Residual criterion, exchanging every sweep.
    pub fn residual(tolerance: f64, max_sweeps: usize, check_every: usize) -> Self {
        Settings {
            tolerance,
            max_sweeps,
            check_every,
            criterion: Criterion::Residual,
            exchange_every: 1,
            order: Order::List,
            max_violation: f64::INFINITY,
        }
    }
}

/// How a solve on one rank is coupled to the solves of the other ranks: the bodies it
/// shares with them and the global sums of the convergence test. [`Alone`] on one rank.
pub trait Coupling {
    /// Makes every copy of a shared body (and the walls) carry the contributions of all
    /// ranks' contacts since the last exchange (collective).
    fn exchange(&mut self, vel: &mut Velocities);
    /// Sums `x` over the ranks, the same bits on every rank (collective).
    fn sum(&mut self, x: &mut [f64]);
    /// The largest `x` over the ranks (collective).
    fn max(&mut self, x: f64) -> f64;
}

/// One rank, nothing shared.
pub struct Alone;

impl Coupling for Alone {
    fn exchange(&mut self, _: &mut Velocities) {}
    fn sum(&mut self, _: &mut [f64]) {}
    fn max(&mut self, x: f64) -> f64 {
        x
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Sweeps done.
    pub sweeps: usize,
    /// Residual reached the tolerance.
    pub converged: bool,
    /// Last natural-map residual (relative); with [`Criterion::Quad`] or
    /// [`Criterion::Maxm`], the criterion's last value.
    pub residual: f64,
    /// Relative change of the impulses over the last sweep.
    pub change: f64,
}

/// The Delassus blocks of the contacts, kind by kind.
#[derive(Debug, Clone, Default)]
pub struct Blocks {
    /// Of the sphere–sphere contacts.
    pub spheres: Vec<Diagonal>,
    /// Of the sphere–wall contacts.
    pub walls: Vec<Diagonal>,
    /// Of the general contact points.
    pub points: Vec<local::Full>,
}

impl Blocks {
    /// The blocks of `set` on `bodies`.
    pub fn new(bodies: &Bodies<'_>, set: &ContactSet) -> Self {
        Blocks {
            spheres: set.spheres.c.iter().map(|c| c.block(bodies)).collect(),
            walls: set.walls.c.iter().map(|c| c.block(bodies)).collect(),
            points: set.points.c.iter().map(|c| c.block(bodies)).collect(),
        }
    }
}

/// Sets the velocities to `free + M⁻¹ Σ H r` (the warm start's velocities).
pub fn apply_all(bodies: &Bodies<'_>, vel: &mut Velocities, set: &ContactSet) {
    for run in &set.runs {
        let k = run.range();
        match run.kind {
            KindId::Spheres => {
                apply_kind(bodies, vel, &set.spheres.c[k.clone()], &set.spheres.r[k])
            }
            KindId::Walls => apply_kind(bodies, vel, &set.walls.c[k.clone()], &set.walls.r[k]),
            KindId::Points => apply_kind(bodies, vel, &set.points.c[k.clone()], &set.points.r[k]),
        }
    }
}

fn apply_kind<K: Kind>(bodies: &Bodies<'_>, vel: &mut Velocities, c: &[K], r: &[[f64; 3]]) {
    for (c, r) in c.iter().zip(r) {
        c.apply(bodies, vel, *r);
    }
}

/// What a sweep sums over its contacts: `Σ|Δr|` and `Σ|r|` (normal and tangential, 1-norm)
/// always; on a check sweep also the stagnation sums of [`Criterion::Quad`] and
/// [`Criterion::Maxm`] (with W each contact's block diagonal, r its new impulse).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sums {
    /// `Σ|Δr|`.
    pub dr: f64,
    /// `Σ|r|`.
    pub r: f64,
    /// `Σ|W Δr|²`.
    pub dv2: f64,
    /// `Σ|W r|²`.
    pub wr2: f64,
    /// `Σ (W Δr)·r`.
    pub dvr: f64,
    /// `Σ (W r)·r`.
    pub wrr: f64,
    /// The largest `|W Δr|²`.
    pub max_dv2: f64,
    /// The contacts with an impulse.
    pub active: f64,
}

impl Sums {
    /// Adds the sums of another part of the sweep.
    fn add(&mut self, o: &Sums) {
        self.dr += o.dr;
        self.r += o.r;
        self.dv2 += o.dv2;
        self.wr2 += o.wr2;
        self.dvr += o.dvr;
        self.wrr += o.wrr;
        self.max_dv2 = self.max_dv2.max(o.max_dv2);
        self.active += o.active;
    }
}

/// One Gauss–Seidel sweep over the contacts in their order (the slab order when the set
/// has one); `check`: also the stagnation sums (see [`Sums`]).
pub fn sweep(
    bodies: &Bodies<'_>,
    vel: &mut Velocities,
    set: &mut ContactSet,
    w: &Blocks,
    check: bool,
) -> Sums {
    match (check, set.slabs.is_some()) {
        (true, false) => sweep_runs::<true>(bodies, vel, set, w),
        (false, false) => sweep_runs::<false>(bodies, vel, set, w),
        (true, true) => sweep_slabs::<true>(bodies, vel, set, w),
        (false, true) => sweep_slabs::<false>(bodies, vel, set, w),
    }
}

/// The sweep in slab order: the even slabs at once, then the odd ones, then the wall
/// contacts; each slab's sums are added in slab order, so the bits do not depend on the
/// threads.
fn sweep_slabs<const CHECK: bool>(
    bodies: &Bodies<'_>,
    vel: &mut Velocities,
    set: &mut ContactSet,
    w: &Blocks,
) -> Sums {
    use rayon::prelude::*;
    let slabs = set.slabs.as_ref().expect("a slab order");
    let shared = Shared {
        v: vel.v.as_mut_ptr(),
        w: vel.w.as_mut_ptr(),
        n: vel.v.len().min(vel.w.len()),
        r: set.spheres.r.as_mut_ptr(),
        nr: set.spheres.r.len(),
    };
    let c = &set.spheres.c;
    let mut sums = Sums::default();
    for parity in 0..2 {
        // (slabs parity, parity + 2, …)
        let parts: Vec<Sums> = (0..(slabs.count() + 1 - parity) / 2)
            .into_par_iter()
            .map(|j| {
                let s = parity + 2 * j;
                let (mut v, mut r, mut part) = (shared, shared, Sums::default());
                let ks = slabs.of(s).iter().map(|&k| k as usize);
                sweep_kind::<_, _, _, CHECK>(bodies, &mut v, c, &w.spheres, &mut r, ks, &mut part);
                part
            })
            .collect();
        for p in &parts {
            sums.add(p);
        }
    }
    let n = set.walls.len();
    sweep_kind::<_, _, _, CHECK>(
        bodies,
        vel,
        &set.walls.c,
        &w.walls,
        &mut set.walls.r[..],
        0..n,
        &mut sums,
    );
    let n = set.points.len();
    sweep_kind::<_, _, _, CHECK>(
        bodies,
        vel,
        &set.points.c,
        &w.points,
        &mut set.points.r[..],
        0..n,
        &mut sums,
    );
    sums
}

fn sweep_runs<const CHECK: bool>(
    bodies: &Bodies<'_>,
    vel: &mut Velocities,
    set: &mut ContactSet,
    w: &Blocks,
) -> Sums {
    let mut sums = Sums::default();
    for run in &set.runs {
        let k = run.range();
        match run.kind {
            KindId::Spheres => sweep_kind::<_, _, _, CHECK>(
                bodies,
                vel,
                &set.spheres.c[k.clone()],
                &w.spheres[k.clone()],
                &mut set.spheres.r[k.clone()],
                0..k.len(),
                &mut sums,
            ),
            KindId::Walls => sweep_kind::<_, _, _, CHECK>(
                bodies,
                vel,
                &set.walls.c[k.clone()],
                &w.walls[k.clone()],
                &mut set.walls.r[k.clone()],
                0..k.len(),
                &mut sums,
            ),
            KindId::Points => sweep_kind::<_, _, _, CHECK>(
                bodies,
                vel,
                &set.points.c[k.clone()],
                &w.points[k.clone()],
                &mut set.points.r[k.clone()],
                0..k.len(),
                &mut sums,
            ),
        }
    }
    sums
}

/// The sweep over the contacts `ks` of one kind, in that order, adding to `sums`.
#[inline]
fn sweep_kind<K: Kind, A: Access, R: Impulses + ?Sized, const CHECK: bool>(
    bodies: &Bodies<'_>,
    vel: &mut A,
    contacts: &[K],
    w: &[K::Block],
    r: &mut R,
    ks: impl Iterator<Item = usize>,
    sums: &mut Sums,
) {
    let (mut dsum, mut rsum) = (sums.dr, sums.r);
    for k in ks {
        let c = &contacts[k];
        let u = c.local_velocity(vel);
        let old = r.get(k);
        let new = c.solve(c.without(u, old, &w[k]), &w[k], old);
        let dr = [new[0] - old[0], new[1] - old[1], new[2] - old[2]];
        if dr != [0.0; 3] {
            c.apply(bodies, vel, dr);
            r.set(k, new);
        }
        dsum += dr[0].abs() + dr[1].abs() + dr[2].abs();
        rsum += new[0].abs() + new[1].abs() + new[2].abs();
        if CHECK && (new != [0.0; 3] || dr != [0.0; 3]) {
            // (a contact whose impulse left zero or fell to it counts its change; only one
            // carrying an impulse counts as active)
            let d = K::velocity_per_impulse(&w[k]);
            let dv = [d[0] * dr[0], d[1] * dr[1], d[2] * dr[2]];
            let wr = [d[0] * new[0], d[1] * new[1], d[2] * new[2]];
            let dv2 = dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2];
            sums.dv2 += dv2;
            sums.wr2 += wr[0] * wr[0] + wr[1] * wr[1] + wr[2] * wr[2];
            sums.dvr += dv[0] * new[0] + dv[1] * new[1] + dv[2] * new[2];
            sums.wrr += wr[0] * new[0] + wr[1] * new[1] + wr[2] * new[2];
            sums.max_dv2 = sums.max_dv2.max(dv2);
            if new != [0.0; 3] {
                sums.active += 1.0;
            }
        }
    }
    (sums.dr, sums.r) = (dsum, rsum);
}

/// `‖r − P_K(r − û)‖₂²` over the contacts (absolute, squared).
pub fn residual2(set: &ContactSet, vel: &Velocities) -> f64 {
    residual2_and_max(set, vel).0
}

/// `‖r − P_K(r − û)‖₂²` over the contacts, and the largest contact's squared residual.
pub fn residual2_and_max(set: &ContactSet, vel: &Velocities) -> (f64, f64) {
    let mut acc = (0.0, 0.0f64);
    for run in &set.runs {
        let k = run.range();
        match run.kind {
            KindId::Spheres => {
                residual_kind(&set.spheres.c[k.clone()], &set.spheres.r[k], vel, &mut acc)
            }
            KindId::Walls => residual_kind(&set.walls.c[k.clone()], &set.walls.r[k], vel, &mut acc),
            KindId::Points => {
                residual_kind(&set.points.c[k.clone()], &set.points.r[k], vel, &mut acc)
            }
        }
    }
    acc
}

fn residual_kind<K: Kind>(c: &[K], r: &[[f64; 3]], vel: &Velocities, acc: &mut (f64, f64)) {
    for (c, r) in c.iter().zip(r) {
        let x = local::residual2(*r, c.local_velocity(vel), c.mu());
        *acc = (acc.0 + x, acc.1.max(x));
    }
}

/// `‖q‖₂²` of the local velocities `vel` gives (call it on the free velocities).
pub fn velocity_norm2(set: &ContactSet, vel: &Velocities) -> f64 {
    let mut s = 0.0;
    for run in &set.runs {
        let k = run.range();
        match run.kind {
            KindId::Spheres => norm_kind(&set.spheres.c[k], vel, &mut s),
            KindId::Walls => norm_kind(&set.walls.c[k], vel, &mut s),
            KindId::Points => norm_kind(&set.points.c[k], vel, &mut s),
        }
    }
    s
}

fn norm_kind<K: Kind>(c: &[K], vel: &Velocities, s: &mut f64) {
    for c in c {
        let u = c.local_velocity(vel);
        *s += u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    }
}

/// Solves the step on one rank: `vel` holds the free velocities on entry and the
/// end-of-step velocities on return; the set's impulses the warm start on entry and the
/// impulses on return.
pub fn solve(
    bodies: &Bodies<'_>,
    vel: &mut Velocities,
    set: &mut ContactSet,
    s: &Settings,
) -> Report {
    solve_coupled(bodies, vel, set, s, &mut Alone)
}

/// Solves the step with the contacts of this rank, coupled to the other ranks' solves by
/// `coupling` (Shojaaee et al., J. Comput. Phys. 231 (2012) 612): each rank sweeps its own
/// contacts in Gauss–Seidel order; every `exchange_every` sweeps, and before every
/// evaluation of the criterion, the velocity changes of the shared bodies are summed over
/// the ranks (between exchanges a rank sees the others' contributions as they were at the
/// last one: Gauss–Seidel within a rank, Jacobi between ranks). The criterion is global
/// (sums over all ranks), so every rank stops after the same sweep. On return the
/// velocities of every copy of a body agree.
pub fn solve_coupled(
    bodies: &Bodies<'_>,
    vel: &mut Velocities,
    set: &mut ContactSet,
    s: &Settings,
    coupling: &mut dyn Coupling,
) -> Report {
    if set.slabs.as_ref().is_some_and(|s| !s.in_place()) {
        // (the slab order, on pairs laid out slab after slab: see `in_slab_order`)
        let mut work = set.in_slab_order();
        let rep = solve_coupled(bodies, vel, &mut work, s, coupling);
        set.put_back(work);
        return rep;
    }
    let w = Blocks::new(bodies, set);
    let stagnation = matches!(s.criterion, Criterion::Quad | Criterion::Maxm);
    // (the stagnation tests need no free velocities)
    let q2 = if stagnation {
        0.0
    } else {
        velocity_norm2(set, vel)
    };
    let mut g = [q2, set.len() as f64];
    coupling.sum(&mut g);
    let (qn, total) = (g[0].sqrt().max(f64::MIN_POSITIVE), g[1]);
    apply_all(bodies, vel, set);
    coupling.exchange(vel);
    let mut rep = Report {
        sweeps: 0,
        converged: false,
        residual: f64::INFINITY,
        change: f64::INFINITY,
    };
    if total == 0.0 {
        rep.converged = true;
        rep.residual = 0.0;
        rep.change = 0.0;
        return rep;
    }
    let every = s.check_every.max(1);
    let exchange = s.exchange_every.max(1);
    let mut fresh = true;
    while rep.sweeps < s.max_sweeps {
        let checked = (rep.sweeps + 1) % every == 0 || rep.sweeps + 1 == s.max_sweeps;
        let sums = sweep(bodies, vel, set, &w, stagnation && checked);
        rep.sweeps += 1;
        fresh = false;
        if rep.sweeps % exchange == 0 {
            coupling.exchange(vel);
            fresh = true;
        }
        if checked {
            if !fresh {
                coupling.exchange(vel);
                fresh = true;
            }
            if stagnation {
                let mut g = [
                    sums.dv2,
                    sums.wr2,
                    sums.dvr,
                    sums.wrr,
                    sums.active,
                    sums.dr,
                    sums.r,
                ];
                coupling.sum(&mut g);
                let [dv2, wr2, dvr, wrr, active, d, t] = g;
                let max_dv2 = if s.criterion == Criterion::Maxm {
                    coupling.max(sums.max_dv2)
                } else {
                    0.0
                };
                rep.change = if t > 0.0 { d / t } else { 0.0 };
                rep.residual = if wr2 > 0.0 && wrr > 0.0 {
                    let spread = if s.criterion == Criterion::Maxm {
                        (max_dv2 * active / wr2).sqrt()
                    } else {
                        (dv2 / wr2).sqrt()
                    };
                    spread.max((dvr / wrr).abs())
                } else if dv2 == 0.0 {
                    0.0
                } else {
                    f64::INFINITY
                };
                if rep.residual <= s.tolerance && within_violation(set, vel, s, coupling) {
                    rep.converged = true;
                    break;
                }
                continue;
            }
            let (sum2, max2) = residual2_and_max(set, vel);
            let mut g = [sum2, sums.dr, sums.r];
            coupling.sum(&mut g);
            // Max: the largest contact's residual over the RMS free velocity per contact
            rep.residual = if s.criterion == Criterion::Max {
                coupling.max(max2).sqrt() / (qn / total.sqrt())
            } else {
                g[0].sqrt() / qn
            };
            rep.change = if g[2] > 0.0 { g[1] / g[2] } else { 0.0 };
            let ok = match s.criterion {
                Criterion::Residual => rep.residual <= s.tolerance,
                Criterion::Change => rep.change <= s.tolerance,
                Criterion::Both => rep.residual <= s.tolerance && rep.change <= s.tolerance,
                Criterion::Max => rep.residual <= s.tolerance,
                Criterion::Quad | Criterion::Maxm => unreachable!("tested above"),
            };
            if ok && within_violation(set, vel, s, coupling) {
                rep.converged = true;
                break;
            }
        }
    }
    if !fresh {
        coupling.exchange(vel);
    }
    rep
}

/// Whether no contact's Signorini violation exceeds [`Settings::max_violation`], over all
/// ranks (collective when the check is on).
fn within_violation(
    set: &ContactSet,
    vel: &Velocities,
    s: &Settings,
    coupling: &mut dyn Coupling,
) -> bool {
    if s.max_violation == f64::INFINITY {
        return true;
    }
    coupling.max(largest_violation(set, vel)) <= s.max_violation
}

/// The largest Signorini violation `−(u_n + bias)` over the contacts on `vel`, m/s (0 when
/// none closes beyond its anticipated gap).
fn largest_violation(set: &ContactSet, vel: &Velocities) -> f64 {
    let mut worst = 0.0f64;
    for run in &set.runs {
        let k = run.range();
        match run.kind {
            KindId::Spheres => violation_kind(&set.spheres.c[k], vel, &mut worst),
            KindId::Walls => violation_kind(&set.walls.c[k], vel, &mut worst),
            KindId::Points => violation_kind(&set.points.c[k], vel, &mut worst),
        }
    }
    worst
}

fn violation_kind<K: Kind>(c: &[K], vel: &Velocities, worst: &mut f64) {
    for c in c {
        *worst = worst.max(-c.local_velocity(vel)[0]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cd::contact::{Of, SphereSphere, SphereWall};

    /// A contact of a test's list.
    #[derive(Clone, Copy)]
    enum C {
        S(SphereSphere),
        W(SphereWall),
    }

    impl C {
        fn pair(a: u32, b: u32, n: V3, arm_a: f64, arm_b: f64, mu: f64, bias: f64) -> Self {
            C::S(SphereSphere::new(a, b, n, arm_a, arm_b, mu, bias))
        }
        fn wall(a: u32, w: usize, n: V3, arm: f64, mu: f64, bias: f64) -> Self {
            C::W(SphereWall::new(a, w, n, arm, mu, bias))
        }
        fn mu(&self) -> f64 {
            match self {
                C::S(c) => c.mu,
                C::W(c) => c.mu,
            }
        }
    }

    /// The set of a list, visited in the list's order (keys by position), with impulses `r`.
    fn set_of(list: &[C], r: &[[f64; 3]]) -> ContactSet {
        let (mut s, mut w) = (Vec::new(), Vec::new());
        for (k, c) in list.iter().enumerate() {
            match c {
                C::S(c) => s.push(((k as u64, 0, 0), *c)),
                C::W(c) => w.push(((k as u64, 0, 0), *c)),
            }
        }
        let mut set = ContactSet::new(Of::sorted(s), Of::sorted(w));
        let warm: Vec<_> = (0..list.len()).map(|k| ((k as u64, 0, 0), r[k])).collect();
        set.warm_start(&warm);
        set
    }

    /// Solves a list's contacts in its order; `r`: the warm start on entry, the impulses on
    /// return.
    fn solve_list(
        b: &Bodies<'_>,
        vel: &mut Velocities,
        list: &[C],
        r: &mut [[f64; 3]],
        s: &Settings,
    ) -> Report {
        let mut set = set_of(list, r);
        let rep = solve(b, vel, &mut set, s);
        for (k, (_, _, x)) in set.iter().enumerate() {
            r[k] = x;
        }
        rep
    }

    fn norm_list(list: &[C], vel: &Velocities) -> f64 {
        velocity_norm2(&set_of(list, &vec![[0.0; 3]; list.len()]), vel)
    }

    fn residual_list(list: &[C], vel: &Velocities, r: &[[f64; 3]]) -> (f64, f64) {
        residual2_and_max(&set_of(list, r), vel)
    }

    fn sphere(m: f64, r: f64) -> (f64, f64) {
        (1.0 / m, 1.0 / (0.4 * m * r * r))
    }

    fn settings() -> Settings {
        Settings::residual(1e-12, 10_000, 1)
    }

    /// One sphere (mass m, radius 1/2) with free velocity v on a fixed floor below it,
    /// friction mu: solved; returns the end velocities and the impulse.
    fn on_the_floor(m: f64, v: V3, mu: f64) -> (Velocities, [f64; 3]) {
        let (im, ii) = sphere(m, 0.5);
        let b = Bodies {
            inv_mass: &[im],
            inv_inertia: &[ii],
            ..Default::default()
        };
        let mut vel = Velocities {
            v: vec![v],
            w: vec![V3::zeros()],
            ..Default::default()
        };
        let down = V3::new(0.0, 0.0, -1.0);
        let c = [C::wall(0, 4, down, 0.5, mu, 0.0)];
        let mut r = [[0.0; 3]];
        let rep = solve_list(&b, &mut vel, &c, &mut r, &settings());
        assert!(rep.converged, "{rep:?}");
        (vel, r[0])
    }

    #[test]
    fn a_sphere_falling_on_the_floor_stops_and_keeps_its_spin_consistent() {
        let (vel, r) = on_the_floor(2.0, V3::new(0.1, 0.0, -1.0), 0.4);
        // the normal velocity is gone: r_n = m v_n
        assert!(vel.v[0].z.abs() < 1e-14);
        assert!((r[0] - 2.0).abs() < 1e-12);
        // sticking: the contact point stops (v + w × arm), since 0.1 needs a small impulse
        let point = vel.v[0] + vel.w[0].cross(&V3::new(0.0, 0.0, -0.5));
        assert!(point.norm() < 1e-12, "{point:?}");
        // rolling: v_x = 5/7 of its initial value for a sphere that sticks
        assert!((vel.v[0].x - 0.1 * 5.0 / 7.0).abs() < 1e-12);
    }

    #[test]
    fn a_sliding_sphere_loses_mu_times_its_normal_impulse() {
        let (vel, _) = on_the_floor(1.0, V3::new(10.0, 0.0, -1.0), 0.3);
        assert!((vel.v[0].x - (10.0 - 0.3 * 1.0)).abs() < 1e-12);
    }

    #[test]
    fn a_free_wall_pushed_onto_a_sphere_on_a_fixed_floor_is_stopped() {
        // a sphere between the fixed floor (wall 4) and a lid (wall 5, mass 3) coming down
        // at 1 m/s: the lid stops (perfectly inelastic), the sphere stays, r_n = M v
        let (im, ii) = sphere(1.0, 0.5);
        let mut b = Bodies {
            inv_mass: &[im],
            inv_inertia: &[ii],
            ..Default::default()
        };
        b.wall_inv_mass[5] = 1.0 / 3.0;
        let mut vel = Velocities {
            v: vec![V3::zeros()],
            w: vec![V3::zeros()],
            wall: [0.0, 0.0, 0.0, 0.0, 0.0, -1.0],
        };
        let c = [
            C::wall(0, 4, V3::new(0.0, 0.0, -1.0), 0.5, 0.4, 0.0),
            C::wall(0, 5, V3::new(0.0, 0.0, 1.0), 0.5, 0.4, 0.0),
        ];
        let mut r = [[0.0; 3]; 2];
        let rep = solve_list(&b, &mut vel, &c, &mut r, &settings());
        assert!(rep.converged, "{rep:?}");
        assert!(vel.wall[5].abs() < 1e-12 && vel.v[0].norm() < 1e-12);
        assert!(
            (r[1][0] - 3.0).abs() < 1e-10 && (r[0][0] - 3.0).abs() < 1e-10,
            "{r:?}"
        );
    }

    /// A column of n equal spheres (mass 1, radius 1/2) on a fixed floor, each with free
    /// velocity −g_dt along z: bodies, velocities, contacts (sphere k on k − 1, n downwards).
    fn column(n: usize, g_dt: f64) -> (Column, Velocities, Vec<C>) {
        let (im, ii) = sphere(1.0, 0.5);
        let b = Column(vec![im; n], vec![ii; n]);
        let vel = Velocities {
            v: vec![V3::new(0.0, 0.0, -g_dt); n],
            w: vec![V3::zeros(); n],
            ..Default::default()
        };
        let down = V3::new(0.0, 0.0, -1.0);
        let mut c = vec![C::wall(0, 4, down, 0.5, 0.4, 0.0)];
        for k in 1..n {
            c.push(C::pair(k as u32, (k - 1) as u32, down, 0.5, 0.5, 0.4, 0.0));
        }
        (b, vel, c)
    }

    /// The inverse masses and inertias of a column.
    struct Column(Vec<f64>, Vec<f64>);

    impl Column {
        fn bodies(&self) -> Bodies<'_> {
            Bodies {
                inv_mass: &self.0,
                inv_inertia: &self.1,
                ..Default::default()
            }
        }
    }

    #[test]
    fn a_stack_of_equal_spheres_on_the_floor_carries_its_weight() {
        // 5 spheres in a column: the impulse of the contact below sphere k carries the
        // (5 − k) spheres above it, exactly
        let (n, g_dt) = (5, 0.01);
        let (col, mut vel, c) = column(n, g_dt);
        let b = col.bodies();
        let mut r = vec![[0.0; 3]; n];
        let rep = solve_list(&b, &mut vel, &c, &mut r, &settings());
        assert!(rep.converged, "{rep:?}");
        for (k, rk) in r.iter().enumerate() {
            let expect = (n - k) as f64 * g_dt;
            assert!(
                (rk[0] - expect).abs() < 1e-10,
                "contact {k}: {} vs {expect}",
                rk[0]
            );
        }
        for v in &vel.v {
            assert!(v.norm() < 1e-10);
        }
        // warm started from the solution, it converges at once
        let (_, mut vel, _) = column(n, g_dt);
        let rep = solve_list(&b, &mut vel, &c, &mut r, &settings());
        assert_eq!(rep.sweeps, 1, "{rep:?}");
    }

    #[test]
    fn the_violation_check_sweeps_on_until_no_contact_closes_beyond_it() {
        // a column of 30 spheres falling on the floor, solved to a loose stagnation test:
        // the test is met while the contacts far from where the sweep starts still close;
        // with the check, the solve goes on until none closes faster than the limit
        let (n, g_dt) = (30, 0.01);
        let worst = |vel: &Velocities, c: &[C]| {
            largest_violation(&set_of(c, &vec![[0.0; 3]; c.len()]), vel)
        };
        let limit = 1e-3 * g_dt;
        let mut out = Vec::new();
        for check in [f64::INFINITY, limit] {
            let (col, mut vel, c) = column(n, g_dt);
            let mut r = vec![[0.0; 3]; n];
            let s = Settings {
                criterion: Criterion::Quad,
                tolerance: 0.05,
                max_violation: check,
                ..Settings::residual(0.05, 100_000, 1)
            };
            let rep = solve_list(&col.bodies(), &mut vel, &c, &mut r, &s);
            assert!(rep.converged, "{rep:?}");
            out.push((rep.sweeps, worst(&vel, &c)));
        }
        let [(s0, w0), (s1, w1)] = out[..] else {
            unreachable!()
        };
        assert!(w0 > limit, "without the check: {w0:.3e} in {s0} sweeps");
        assert!(
            w1 <= limit && s1 > s0,
            "with it: {w1:.3e} in {s1} sweeps (without: {s0})"
        );
    }

    #[test]
    fn the_iteration_cap_is_reported_as_not_converged() {
        let n = 40;
        let (col, mut vel, c) = column(n, 1.0);
        let b = col.bodies();
        let mut r = vec![[0.0; 3]; n];
        let s = Settings::residual(1e-12, 3, 10);
        let rep = solve_list(&b, &mut vel, &c, &mut r, &s);
        assert!(
            !rep.converged && rep.sweeps == 3 && rep.residual > 1e-12,
            "{rep:?}"
        );
    }

    #[test]
    fn the_max_criterion_bounds_every_contact() {
        // a column of 40 spheres: at the same tolerance the max criterion is stricter than
        // the mean one, and on return no contact's residual exceeds it
        let n = 40;
        let (col, vel0, c) = column(n, 1.0);
        let b = col.bodies();
        let qrms = (norm_list(&c, &vel0) / n as f64).sqrt();
        let mut runs = Vec::new();
        for criterion in [Criterion::Residual, Criterion::Max] {
            let mut vel = vel0.clone();
            let mut r = vec![[0.0; 3]; n];
            let s = Settings {
                criterion,
                ..Settings::residual(1e-4, 100_000, 1)
            };
            let rep = solve_list(&b, &mut vel, &c, &mut r, &s);
            assert!(rep.converged, "{criterion:?}: {rep:?}");
            let (_, max2) = residual_list(&c, &vel, &r);
            runs.push((rep.sweeps, max2.sqrt() / qrms));
        }
        assert!(runs[1].1 <= 1e-4, "{runs:?}");
        assert!(runs[1].0 >= runs[0].0, "{runs:?}");
    }

    #[test]
    fn the_quad_criterion_ignores_open_pairs_and_tightens_with_its_tolerance() {
        // a column of 40 spheres, then the same with an open pair (far apart: a gap of
        // 100 per dt) between each sphere and the one two below it
        let n = 40;
        let (col, vel0, c) = column(n, 1.0);
        let b = col.bodies();
        let mut open = c.clone();
        let down = V3::new(0.0, 0.0, -1.0);
        for k in 2..n {
            open.push(C::pair(
                k as u32,
                (k - 2) as u32,
                down,
                0.5,
                0.5,
                0.4,
                100.0,
            ));
        }
        let run = |list: &[C], criterion, tolerance| {
            let mut vel = vel0.clone();
            let mut r = vec![[0.0; 3]; list.len()];
            let s = Settings {
                criterion,
                ..Settings::residual(tolerance, 1_000_000, 10)
            };
            let rep = solve_list(&b, &mut vel, list, &mut r, &s);
            assert!(rep.converged, "{criterion:?} {tolerance}: {rep:?}");
            (rep, r)
        };
        // the residual's scale, the free velocities, takes in the open pairs' gaps: it
        // stops earlier with them; quad and maxm weigh contacts by their impulses only
        let (res, _) = run(&c, Criterion::Residual, 1e-4);
        let (res_open, _) = run(&open, Criterion::Residual, 1e-4);
        assert!(res_open.sweeps < res.sweeps, "{res:?} vs {res_open:?}");
        for criterion in [Criterion::Quad, Criterion::Maxm] {
            let (a, _) = run(&c, criterion, 1e-4);
            let (b, r) = run(&open, criterion, 1e-4);
            assert_eq!(a, b, "{criterion:?}");
            assert!(r[n..].iter().all(|r| *r == [0.0; 3]), "{criterion:?}");
        }
        // a tighter tolerance costs sweeps and brings the impulses to the exact ones
        // (contact k carries the n − k spheres above it)
        let mut last = (0, f64::INFINITY);
        for tolerance in [1e-2, 1e-4, 1e-6] {
            let (rep, r) = run(&c, Criterion::Quad, tolerance);
            let err = (0..n)
                .map(|k| (r[k][0] - (n - k) as f64).abs() / (n - k) as f64)
                .fold(0.0, f64::max);
            assert!(
                rep.sweeps >= last.0 && err < last.1,
                "{tolerance}: {rep:?} {err}"
            );
            last = (rep.sweeps, err);
        }
        assert!(last.1 < 1e-3, "{last:?}");
    }

    #[test]
    fn a_heavy_sphere_on_light_ones_converges_without_nan() {
        // mass ratio 1000: a heavy sphere on a layer of 4 light ones on the floor
        let (ih, iih) = sphere(1000.0, 0.5);
        let (il, iil) = sphere(1.0, 0.5);
        let b = Bodies {
            inv_mass: &[ih, il, il, il, il],
            inv_inertia: &[iih, iil, iil, iil, iil],
            ..Default::default()
        };
        let g_dt = 0.01;
        let mut vel = Velocities {
            v: vec![V3::new(0.0, 0.0, -g_dt); 5],
            w: vec![V3::zeros(); 5],
            ..Default::default()
        };
        // the light ones at (±0.5, ±0.5, 0.5), the heavy one above at height 0.5 + √0.5
        let mut c = Vec::new();
        for (k, (x, y)) in [(0.5, 0.5), (-0.5, 0.5), (0.5, -0.5), (-0.5, -0.5)]
            .iter()
            .enumerate()
        {
            let below = V3::new(*x, *y, -(0.5f64).sqrt()).normalize();
            c.push(C::pair(0, (k + 1) as u32, below, 0.5, 0.5, 0.4, 0.0));
            c.push(C::wall(
                (k + 1) as u32,
                4,
                V3::new(0.0, 0.0, -1.0),
                0.5,
                0.4,
                0.0,
            ));
        }
        let mut r = vec![[0.0; 3]; c.len()];
        let s = Settings::residual(1e-8, 100_000, 10);
        let rep = solve_list(&b, &mut vel, &c, &mut r, &s);
        assert!(rep.converged, "{rep:?}");
        assert!(r.iter().flatten().all(|v| v.is_finite()));
        // vertical momentum: what the floor gave is what the bodies gained
        let floor: f64 = r.iter().skip(1).step_by(2).map(|r| r[0]).sum();
        let gained: f64 = (0..5).map(|i| (vel.v[i].z + g_dt) / b.inv_mass[i]).sum();
        assert!((floor - gained).abs() < 1e-9 * floor, "{floor} vs {gained}");
        assert!(floor > 0.0);
        // the light spheres do not sink into the floor, the heavy one not into them
        for k in 1..5 {
            assert!(vel.v[k].z > -1e-9 * g_dt);
        }
        for (k, rk) in r.iter().enumerate() {
            assert!((rk[1].hypot(rk[2])) <= c[k].mu() * rk[0] * (1.0 + 1e-12) + 1e-15);
        }
    }
}
