//! Molecular dynamics: explicit velocity-Verlet stepping of soft frictional spheres.
//!
//! One step, LAMMPS `verlet.cpp` style, one function and one timer each:
//! 1. [`Md::initial_integrate`]: half kick, drift, largest displacement since the last build;
//! 2. walls move (servo velocity of the previous step);
//! 3. [`Md::rebuild`] when the displacement calls for it (sort by cell, pairs, histories);
//! 4. [`Md::pair_forces`] and [`Md::wall_forces`]: each contact once, into the contact lists;
//! 5. [`Md::gather_and_kick`]: each particle sums its contacts in partner-id order, then the
//!    second half kick;
//! 6. [`Md::wall_reduce`]: exact global wall forces, servo update.

pub mod checkpoint;
pub mod kernel;
pub mod liquid;

use std::time::{Duration, Instant};

use rayon::prelude::*;

use crate::domain::decomp::{self, Decomp};
use crate::domain::halo::{self, Halo};
use crate::domain::{Comm, SimBox};
use crate::exact::ExactSum;
use crate::geometry::{sphere_sphere, sphere_wall, ContactPoint};
use crate::laws::{CohesionLaw, LiquidLaw, NormalLaw, Off, Pair, PairHist, TangentialLaw, Touch};
use crate::neighbor::{self, CellGrid, Gather, PairList, PairOut, WallList, AS_B};
use crate::particles::{Particles, V3};
use crate::walls::Walls;

/// Position and radius of a particle, packed for the pair kernel (half a cache line).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(32))]
pub struct Xr {
    /// Position, m.
    pub x: V3,
    /// Radius, m.
    pub r: f64,
}

/// Velocity, mass and angular velocity of a particle, packed (one cache line).
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub struct Vm {
    /// Velocity, m/s.
    pub v: V3,
    /// Mass, kg.
    pub m: f64,
    /// Angular velocity, rad/s.
    pub w: V3,
    _pad: f64,
}

/// Items per parallel task: about eight tasks per thread, between 64 and 4096 items. The
/// results do not depend on it (each item is computed alone, sums are in a fixed order).
fn chunk(n: usize) -> usize {
    (n / (8 * rayon::current_num_threads())).clamp(64, MAX_CHUNK)
}

/// Largest chunk of a parallel pass.
const MAX_CHUNK: usize = 4096;
/// Pairs per block of the two-pass pair kernel (its touching list lives on the stack).
const SUB_BLOCK: usize = 256;

/// Seconds spent per stage of the step.
#[derive(Debug, Clone, Default)]
pub struct Timers {
    /// Integration (both halves' particle passes except the gather).
    pub integrate: Duration,
    /// Neighbour rebuilds.
    pub neighbor: Duration,
    /// Pair forces.
    pub pairs: Duration,
    /// Wall forces and servo.
    pub walls: Duration,
    /// Gather and second half kick.
    pub gather: Duration,
    /// Statistics (local part).
    pub stats: Duration,
    /// Global reductions (displacement, wall forces, statistics).
    pub reduce: Duration,
    /// Ghost refresh of every step (halo exchange).
    pub halo: Duration,
    /// Migration and ghost creation at rebuilds.
    pub migrate: Duration,
    /// Load balance (imbalance measure and bisection).
    pub balance: Duration,
    /// Output files.
    pub output: Duration,
}

impl Timers {
    /// (name, seconds) rows.
    pub fn rows(&self) -> Vec<(&'static str, f64)> {
        vec![
            ("integrate", self.integrate.as_secs_f64()),
            ("neighbor", self.neighbor.as_secs_f64()),
            ("pair forces", self.pairs.as_secs_f64()),
            ("walls", self.walls.as_secs_f64()),
            ("gather+kick", self.gather.as_secs_f64()),
            ("stats", self.stats.as_secs_f64()),
            ("reductions", self.reduce.as_secs_f64()),
            ("halo", self.halo.as_secs_f64()),
            ("migration", self.migrate.as_secs_f64()),
            ("balance", self.balance.as_secs_f64()),
            ("output", self.output.as_secs_f64()),
        ]
    }
}

/// How the domains are balanced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Balance {
    /// Re-balance at a rebuild when the work of the busiest rank over the mean exceeds it.
    pub threshold: f64,
    /// Work of a particle: 1 plus its pair candidates (`true`), or 1 (`false`).
    pub by_pairs: bool,
}

impl Default for Balance {
    fn default() -> Self {
        Self {
            threshold: 1.1,
            by_pairs: true,
        }
    }
}

pub use crate::system::{Stats, StepError};

/// The history of a pair: tangential spring and liquid bridge (each `()` when its slot is off).
pub type PairHistory<T, C> = PairHist<<T as TangentialLaw>::History, <C as CohesionLaw>::History>;

/// What a rebuild carries of a pair, by id: its history and whether it touched (so that a
/// pair that separates at the rebuild step loses its history, as at any other step).
pub type Carry<T, C> = PairHist<PairHistory<T, C>, bool>;

crate::system::engine_state! {
    /// The state of an MD system ([`Md::save_state`]): what a last-good snapshot holds, and
    /// all that the state file and the statistics read.
    impl[N: NormalLaw, T: TangentialLaw, C: CohesionLaw] Md<N, T, C> => MdState<T, C>
    where [T: TangentialLaw, C: CohesionLaw] {
        /// Particles (owned and ghosts).
        p: Particles,
        /// Box.
        sbox: SimBox,
        /// Walls.
        walls: Walls,
        /// Pair list with the histories.
        pairs: PairList<PairHistory<T, C>>,
        /// Wall list with the histories.
        wl: WallList<T::History>,
        /// Gather lists (the order of a particle's contacts).
        gather: Gather,
        /// Ghost lists (and the number of owned particles).
        halo: Halo,
        /// Liquid bookkeeping.
        liquid: liquid::Liquid,
        /// Cohesion law (its liquid's state).
        cohesion: C,
        /// Steps done.
        step: u64,
        /// Simulated time, s.
        time: f64,
    }
}

/// The MD system: state plus scratch memory. `C` is the cohesion slot ([`Off`]: dry).
#[derive(Debug, Clone)]
pub struct Md<N: NormalLaw, T: TangentialLaw, C: CohesionLaw = Off> {
    /// Particles.
    pub p: Particles,
    /// Box.
    pub sbox: SimBox,
    /// Walls.
    pub walls: Walls,
    /// Normal law.
    pub normal: N,
    /// Tangential law.
    pub tangential: T,
    /// Tangential law of wall contacts (its own friction coefficient).
    pub wall_tangential: T,
    /// Cohesion law of pairs (walls are dry).
    pub cohesion: C,
    /// Liquid bookkeeping (cohesion on).
    pub liquid: liquid::Liquid,
    /// Gravity, m/s² (None: off).
    pub gravity: Option<V3>,
    /// Time step, s.
    pub dt: f64,
    /// Verlet skin, m.
    pub skin: f64,
    /// Steps done.
    pub step: u64,
    /// Simulated time, s.
    pub time: f64,
    /// Pair list.
    pub pairs: PairList<PairHistory<T, C>>,
    /// Wall list.
    pub wl: WallList<T::History>,
    /// Gather lists.
    pub gather: Gather,
    /// Timers.
    pub timers: Timers,
    /// Number of rebuilds.
    pub rebuilds: u64,
    /// Load-balance settings.
    pub balance: Balance,
    /// The domains of the ranks.
    pub decomp: Decomp,
    /// Ghost lists (and the number of owned particles).
    pub halo: Halo,
    /// Work imbalance measured at the last rebuild (busiest rank over the mean).
    pub imbalance: f64,
    /// Number of load balances done.
    pub balances: u64,
    /// Particles that changed rank.
    pub migrated: u64,
    /// The mean diameter of all ranks' particles, m (the wet scenes' reference pressure).
    pub mean_d: f64,
    balanced_at: f64,
    distributed: bool,
    rmax: f64,
    frame_g: Vec<[i32; 3]>,
    frame_y: Vec<V3>,
    grid: CellGrid,
    xr: Vec<Xr>,
    vm: Vec<Vm>,
    x_build: Vec<V3>,
    wall_disp: f64,
    old_pairs: Vec<((u64, u64), Carry<T, C>)>,
    old_walls: Vec<((u64, u64), T::History)>,
    wall_acc: Vec<ExactSum>,
}

impl<N: NormalLaw, T: TangentialLaw> Md<N, T, Off> {
    /// A dry system (call [`Md::setup`] before stepping).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        p: Particles,
        sbox: SimBox,
        walls: Walls,
        normal: N,
        tangential: T,
        gravity: Option<V3>,
        dt: f64,
        skin: f64,
    ) -> Self {
        Md::with_cohesion(p, sbox, walls, normal, tangential, Off, gravity, dt, skin)
    }
}

impl<N: NormalLaw, T: TangentialLaw, C: CohesionLaw> Md<N, T, C> {
    /// A system with a cohesion law (call [`Md::setup`] before stepping). A law whose bonds
    /// hold liquid enables the particles' optional `film` column.
    #[allow(clippy::too_many_arguments)]
    pub fn with_cohesion(
        p: Particles,
        sbox: SimBox,
        walls: Walls,
        normal: N,
        tangential: T,
        cohesion: C,
        gravity: Option<V3>,
        dt: f64,
        skin: f64,
    ) -> Self {
        let mut p = p;
        if <C::Liquid as LiquidLaw<C::History>>::ACTIVE {
            // the liquid the particles hold (liquid.rs)
            p.enable(crate::particles::Optional::Film);
        }
        Self {
            p,
            sbox,
            walls,
            normal,
            tangential,
            wall_tangential: tangential,
            cohesion,
            liquid: liquid::Liquid::default(),
            gravity,
            dt,
            skin,
            step: 0,
            time: 0.0,
            pairs: PairList::default(),
            wl: WallList::default(),
            gather: Gather::default(),
            timers: Timers::default(),
            rebuilds: 0,
            balance: Balance::default(),
            decomp: Decomp::single(sbox.periodic),
            halo: Halo::default(),
            imbalance: 1.0,
            balances: 0,
            migrated: 0,
            mean_d: 0.0,
            balanced_at: f64::INFINITY,
            distributed: false,
            rmax: 0.0,
            frame_g: Vec::new(),
            frame_y: Vec::new(),
            grid: CellGrid::default(),
            xr: Vec::new(),
            vm: Vec::new(),
            x_build: Vec::new(),
            wall_disp: 0.0,
            old_pairs: Vec::new(),
            old_walls: Vec::new(),
            wall_acc: vec![ExactSum::new(); 6],
        }
    }

    /// Largest particle radius of all ranks, m (known after [`Md::setup`]).
    pub fn rmax(&self) -> f64 {
        self.rmax
    }

    /// Number of particles this rank owns (they come first; ghosts follow).
    pub fn n_own(&self) -> usize {
        self.halo.n_own
    }

    /// Builds the lists and computes the forces of the current state (LAMMPS `setup`).
    /// The first call distributes the particles: every rank may hold the whole packing, it
    /// keeps every `size`-th one and the first balance sends them to their domains.
    pub fn setup(&mut self, comm: &dyn Comm) -> Result<(), StepError> {
        self.distribute(comm);
        self.rebuild(comm)?;
        self.pair_forces();
        self.wall_forces();
        self.gather_and_kick(false);
        self.wall_reduce(comm);
        Ok(())
    }

    /// The first distribution of the particles (once): every rank may hold the whole
    /// packing; it keeps every `size`-th one, and the first balance sends them to their
    /// domains.
    fn distribute(&mut self, comm: &dyn Comm) {
        if !self.distributed {
            let (me, size) = (comm.rank(), comm.size());
            self.rmax = comm.max_f64(self.p.radius_range().1);
            let keep: Vec<usize> = (0..self.p.len()).filter(|i| i % size == me).collect();
            self.p.permute(&keep);
            self.halo.n_own = self.p.len();
            self.pairs = PairList::default();
            self.wl = WallList::default();
            self.distributed = true;
            self.balanced_at = f64::NAN;
        }
    }

    /// One time step.
    pub fn step(&mut self, comm: &dyn Comm) -> Result<(), StepError> {
        let t = Instant::now();
        let d2 = self.initial_integrate();
        self.timers.integrate += t.elapsed();
        let wd = self.walls.advance(&mut self.sbox, self.dt);
        self.wall_disp += wd;
        let t = Instant::now();
        let dmax2 = comm.max_f64(d2);
        self.timers.reduce += t.elapsed();
        if !dmax2.is_finite() {
            let first = comm.first_rank_with(!d2.is_finite());
            return Err(if first == Some(comm.rank()) {
                self.non_finite_error()
            } else {
                StepError::Remote
            });
        }
        let dmax = dmax2.sqrt();
        self.step += 1;
        self.time += self.dt;
        if 2.0 * dmax > self.skin || dmax + self.wall_disp > self.skin {
            self.rebuild(comm)?;
        } else {
            self.refresh_ghosts(comm);
        }
        self.pair_forces();
        self.wall_forces();
        self.gather_and_kick(true);
        self.wall_reduce(comm);
        Ok(())
    }

    /// Brings the ghosts' positions and velocities up to date (every step without a rebuild).
    fn refresh_ghosts(&mut self, comm: &dyn Comm) {
        let t = Instant::now();
        self.halo.refresh(&mut self.p, comm);
        let p = &self.p;
        for g in self.halo.n_own..p.len() {
            self.xr[g].x = p.x[g];
            self.vm[g].v = p.v[g];
            self.vm[g].w = p.w[g];
        }
        self.timers.halo += t.elapsed();
    }

    fn non_finite_error(&self) -> StepError {
        let i = (0..self.n_own())
            .find(|&i| {
                !(self.p.x[i].iter().all(|c| c.is_finite())
                    && self.p.v[i].iter().all(|c| c.is_finite())
                    && self.p.f[i].iter().all(|c| c.is_finite()))
            })
            .unwrap_or(0);
        StepError::NonFinite {
            id: self.p.id[i],
            step: self.step,
            position: self.p.x[i],
        }
    }

    /// First half kick and drift; returns the largest squared displacement since the last
    /// build (infinite if any state is non-finite).
    pub fn initial_integrate(&mut self) -> f64 {
        let dt = self.dt;
        let h = 0.5 * dt;
        let p = &mut self.p;
        let (f, t, im, ii, rad, mass, xb) = (
            &p.f,
            &p.t,
            &p.inv_mass,
            &p.inv_inertia,
            &p.radius,
            &p.mass,
            &self.x_build,
        );
        let n = self.halo.n_own;
        let ch = chunk(n);
        p.x[..n]
            .par_chunks_mut(ch)
            .zip(p.v[..n].par_chunks_mut(ch))
            .zip(p.w[..n].par_chunks_mut(ch))
            .zip(self.xr[..n].par_chunks_mut(ch))
            .zip(self.vm[..n].par_chunks_mut(ch))
            .enumerate()
            .map(|(c, ((((x, v), w), xr), vm))| {
                let base = c * ch;
                let mut dmax = 0.0f64;
                for q in 0..x.len() {
                    let i = base + q;
                    v[q] += f[i] * (h * im[i]);
                    x[q] += v[q] * dt;
                    w[q] += t[i] * (h * ii[i]);
                    xr[q] = Xr { x: x[q], r: rad[i] };
                    vm[q] = Vm {
                        v: v[q],
                        m: mass[i],
                        w: w[q],
                        _pad: 0.0,
                    };
                    let d2 = (x[q] - xb[i]).norm_squared();
                    let ok = d2.is_finite()
                        && v[q].iter().all(|c| c.is_finite())
                        && w[q].iter().all(|c| c.is_finite());
                    dmax = if ok { dmax.max(d2) } else { f64::INFINITY };
                    if !ok {
                        break;
                    }
                }
                dmax
            })
            .reduce(|| 0.0, f64::max)
    }

    /// Copies positions, radii, velocities and masses into the packed kernel arrays.
    fn refresh_kin(&mut self) {
        let p = &self.p;
        self.xr.clear();
        self.xr.extend((0..p.len()).map(|i| Xr {
            x: p.x[i],
            r: p.radius[i],
        }));
        self.vm.clear();
        self.vm.extend((0..p.len()).map(|i| Vm {
            v: p.v[i],
            m: p.mass[i],
            w: p.w[i],
            _pad: 0.0,
        }));
    }

    /// The neighbour rebuild: checks that no particle escaped, measures the imbalance and
    /// re-balances the domains when it passes the threshold, migrates the particles that
    /// left this rank's domain (with their contact histories), sorts the owned particles by
    /// cell, creates the ghosts, rebuilds the pair and wall lists and carries the contact
    /// histories over by id. Collective.
    pub fn rebuild(&mut self, comm: &dyn Comm) -> Result<(), StepError> {
        self.rebuild_inner(comm, None)
    }

    /// The rebuild; with `restore`, the one that resumes a checkpoint: no liquid pass (it
    /// ran before the checkpoint), the histories, touch flags and last forces from the
    /// checkpoint, the lists reaching further by the displacement since the checkpoint's
    /// last build, and that build's reference positions kept, so that the next rebuild
    /// comes at the step it would have come without the checkpoint.
    pub(crate) fn rebuild_inner(
        &mut self,
        comm: &dyn Comm,
        restore: Option<&checkpoint::Restore<T, C>>,
    ) -> Result<(), StepError> {
        let t = Instant::now();
        let (me, size) = (comm.rank(), comm.size());
        let local = self.check_escape().err();
        if let Some(r) = comm.first_rank_with(local.is_some()) {
            return Err(match local {
                Some(e) if r == me => e,
                _ => StepError::Remote,
            });
        }
        if <C::Liquid as LiquidLaw<C::History>>::ACTIVE && restore.is_none() {
            self.liquid_pass(comm);
        }
        // a bond acts up to its rupture distance: the pair list and the halo reach that far
        let reach = if C::ACTIVE { self.liquid.reach } else { 0.0 };
        let extra = restore.map_or(0.0, |r| r.extra);
        let cutoff = 2.0 * self.rmax + self.skin + reach + extra;
        neighbor::check_periodic_box(&self.sbox, cutoff).map_err(|e| StepError::Grid(e.0))?;
        let n_own = self.halo.n_own;
        // Save the live histories by id.
        self.old_pairs.clear();
        let mut work = vec![1u64; n_own];
        for k in 0..self.pairs.a.len() {
            let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
            if self.balance.by_pairs {
                for i in [a, b] {
                    if i < n_own {
                        work[i] += 1;
                    }
                }
            }
            let h = self.pairs.hist[k];
            if h != PairHistory::<T, C>::default() {
                let c = PairHist {
                    t: h,
                    c: self.pairs.touch[k],
                };
                self.old_pairs.push(((self.p.id[a], self.p.id[b]), c));
            }
        }
        self.old_walls.clear();
        for k in 0..self.wl.p.len() {
            let h = self.wl.hist[k];
            if h != T::History::default() {
                self.old_walls.push((
                    (self.p.id[self.wl.p[k] as usize], self.wl.wall[k] as u64),
                    h,
                ));
            }
        }
        self.p.truncate(n_own);
        self.timers.neighbor += t.elapsed();
        // Load balance.
        let t = Instant::now();
        let tr = Instant::now();
        self.imbalance = decomp::imbalance(work.iter().sum(), comm);
        self.timers.reduce += tr.elapsed();
        let first = self.balanced_at.is_nan();
        if size > 1
            && (first
                || (self.imbalance > self.balance.threshold
                    && self.imbalance > 1.02 * self.balanced_at))
        {
            // the imbalance of the new domains, before the particles move
            (self.decomp, self.balanced_at) =
                decomp::rebalance(&self.p.x, &self.sbox, &work, size, comm);
            self.imbalance = self.balanced_at;
            self.balances += 1;
        } else if first {
            self.balanced_at = 1.0;
        }
        self.timers.balance += t.elapsed();
        // Migration, then ghosts.
        let t = Instant::now();
        let dest: Vec<usize> = self
            .p
            .x
            .iter()
            .map(|x| self.decomp.owner(&halo::reduced(&self.sbox, x)))
            .collect();
        self.migrated += halo::migrate(
            &mut self.p,
            &dest,
            &mut self.old_pairs,
            &mut self.old_walls,
            comm,
        ) as u64;
        let span = [0, 1, 2].map(|k| self.decomp.domains[me].spans(k, &self.sbox.periodic));
        // owned particles in cell order (memory locality; results do not depend on it)
        let n_own = self.p.len();
        self.frame_y.clear();
        self.frame_y.extend(
            self.p
                .x
                .iter()
                .map(|x| neighbor::frame(&self.sbox, x, &[0; 3]).0),
        );
        self.grid
            .setup(&self.sbox, span, cutoff, &self.frame_y)
            .map_err(|e| StepError::Grid(e.0))?;
        self.grid.bin(&self.frame_y);
        let perm: Vec<usize> = self.grid.items.iter().map(|&i| i as usize).collect();
        self.p.permute(&perm);
        self.halo
            .build(&mut self.p, &self.decomp, &self.sbox, cutoff, comm);
        self.timers.migrate += t.elapsed();
        let t = Instant::now();
        self.frame_y.clear();
        self.frame_g.clear();
        for i in 0..self.p.len() {
            let (y, g) = neighbor::frame(&self.sbox, &self.p.x[i], &self.halo.offset[i]);
            self.frame_y.push(y);
            self.frame_g.push(g);
        }
        self.grid
            .setup(&self.sbox, span, cutoff, &self.frame_y)
            .map_err(|e| StepError::Grid(e.0))?;
        self.grid.bin(&self.frame_y);
        neighbor::build_pairs(
            &self.grid,
            &self.p,
            &self.frame_g,
            &self.sbox,
            self.skin + reach + extra,
            n_own,
            &mut self.pairs,
        );
        let (id, pairs) = (&self.p.id, &mut self.pairs);
        let (a, b) = (&pairs.a, &pairs.b);
        let mut carried = vec![Carry::<T, C>::default(); a.len()];
        neighbor::carry_history(
            &mut self.old_pairs,
            |k| (id[a[k] as usize], id[b[k] as usize]),
            &mut carried,
        );
        for (k, c) in carried.iter().enumerate() {
            pairs.hist[k] = c.t;
            pairs.touch[k] = c.c;
        }
        neighbor::build_walls(&self.p, n_own, &self.sbox, self.skin + extra, &mut self.wl);
        let wl = &mut self.wl;
        let (pw, ww) = (&wl.p, &wl.wall);
        neighbor::carry_history(
            &mut self.old_walls,
            |k| (id[pw[k] as usize], ww[k] as u64),
            &mut wl.hist,
        );
        neighbor::build_gather(&self.p, n_own, &self.pairs, &self.wl, &mut self.gather);
        self.refresh_kin();
        self.x_build.clear();
        self.x_build.extend_from_slice(&self.p.x[..n_own]);
        self.wall_disp = 0.0;
        if let Some(r) = restore {
            self.apply_restore(r);
        }
        self.rebuilds += 1;
        self.timers.neighbor += t.elapsed();
        Ok(())
    }

    fn check_escape(&self) -> Result<(), StepError> {
        for i in 0..self.n_own() {
            let x = self.p.x[i];
            if !x.iter().all(|c| c.is_finite()) {
                return Err(StepError::NonFinite {
                    id: self.p.id[i],
                    step: self.step,
                    position: x,
                });
            }
            for k in 0..3 {
                if self.sbox.periodic[k] {
                    continue;
                }
                if x[k] < self.sbox.lo[k] || x[k] > self.sbox.hi[k] {
                    let wall = 2 * k + (x[k] > self.sbox.hi[k]) as usize;
                    return Err(StepError::Escaped {
                        id: self.p.id[i],
                        step: self.step,
                        position: x,
                        wall,
                    });
                }
            }
        }
        Ok(())
    }

    /// Every pair of the list once: force and n × ft into the list, history updated.
    pub fn pair_forces(&mut self) {
        let t = Instant::now();
        let pairs = &mut self.pairs;
        let ctx = PairCtx {
            normal: self.normal,
            tang: self.tangential,
            coh: self.cohesion,
            dt: self.dt,
            xr: &self.xr,
            vm: &self.vm,
            a: &pairs.a,
            b: &pairs.b,
            sid: &pairs.shift_id,
            shifts: &pairs.shifts,
            a_start: &pairs.a_start,
        };
        let n = self.p.len();
        let leaf = chunk(n);
        pair_range(
            &ctx,
            0,
            n,
            &mut self.p.f,
            &mut self.p.t,
            &mut pairs.out,
            &mut pairs.hist,
            &mut pairs.touch,
            leaf,
        );
        self.timers.pairs += t.elapsed();
    }

    /// Every wall contact once.
    pub fn wall_forces(&mut self) {
        let t = Instant::now();
        let (normal, tang, dt) = (self.normal, self.wall_tangential, self.dt);
        let (xr, vm) = (&self.xr, &self.vm);
        let sbox = &self.sbox;
        // the walls' velocities along their axes
        let vel: [f64; 6] = std::array::from_fn(|w| self.walls.axis_velocity(w));
        let wl = &mut self.wl;
        let (pid, wid) = (&wl.p, &wl.wall);
        let ch = chunk(pid.len());
        wl.force
            .par_chunks_mut(ch)
            .zip(wl.ntf.par_chunks_mut(ch))
            .zip(wl.fnormal.par_chunks_mut(ch))
            .zip(wl.hist.par_chunks_mut(ch))
            .enumerate()
            .for_each(|(c, (((force, ntf), fnormal), hist))| {
                for q in 0..force.len() {
                    let k = c * ch + q;
                    let i = pid[k] as usize;
                    let w = wid[k] as usize;
                    let r = xr[i].r;
                    let ov = sphere_wall::overlap(&xr[i].x, r, sbox, w);
                    if ov <= 0.0 {
                        force[q] = V3::zeros();
                        ntf[q] = V3::zeros();
                        fnormal[q] = 0.0;
                        hist[q] = T::History::default();
                        continue;
                    }
                    let n = Walls::normal(w);
                    let mut vw = V3::zeros();
                    vw[w / 2] = vel[w];
                    let vrel = vw - vm[i].v - (vm[i].w * r).cross(&n);
                    let t = Touch {
                        overlap: ov,
                        pair: Pair {
                            meff: vm[i].m,
                            reff: r,
                        },
                    };
                    let out = kernel::contact(&normal, &tang, &mut hist[q], n, &t, vrel, dt);
                    force[q] = out.force;
                    ntf[q] = out.ntf;
                    fnormal[q] = out.fnormal;
                }
            });
        self.timers.walls += t.elapsed();
    }

    /// Each particle sums its contacts in a fixed order (the pairs where it is `a`, summed by
    /// the pair pass in partner-id order; then those where it is `b`, in partner-id order;
    /// then its walls); then, if `kick`, the second half kick.
    pub fn gather_and_kick(&mut self, kick: bool) {
        let t = Instant::now();
        let h = 0.5 * self.dt;
        let g = self.gravity;
        let p = &mut self.p;
        let (start, entries) = (&self.gather.start, &self.gather.entries);
        let po = &self.pairs.out;
        let n = self.halo.n_own;
        let ch = chunk(n);
        let (wf, wn) = (&self.wl.force, &self.wl.ntf);
        let (mass, iinv, rad) = (&p.mass, &p.inv_inertia, &p.radius);
        p.f[..n]
            .par_chunks_mut(ch)
            .zip(p.t[..n].par_chunks_mut(ch))
            .zip(p.v[..n].par_chunks_mut(ch))
            .zip(p.w[..n].par_chunks_mut(ch))
            .enumerate()
            .for_each(|(c, (((f, t), v), w))| {
                for q in 0..f.len() {
                    let i = c * ch + q;
                    // the pair pass left the sum over the pairs where i is `a` in f and t
                    let mut fs = f[q];
                    let mut ts = t[q];
                    for &e in &entries[start[i] as usize..start[i + 1] as usize] {
                        let k = (e >> 2) as usize;
                        if e & 3 == AS_B {
                            fs -= po[k].f;
                            ts += po[k].ntf;
                        } else {
                            fs += wf[k];
                            ts += wn[k];
                        }
                    }
                    if let Some(g) = g {
                        fs += g * mass[i];
                    }
                    f[q] = fs;
                    t[q] = ts * rad[i];
                    if kick {
                        v[q] += fs * (h / mass[i]);
                        w[q] += t[q] * (h * iinv[i]);
                    }
                }
            });
        self.timers.gather += t.elapsed();
    }

    /// Exact global wall forces and contact counts, then the servo velocities.
    pub fn wall_reduce(&mut self, comm: &dyn Comm) {
        if !self.walls.active.iter().any(|&a| a) {
            // a fully periodic box has no wall to sum (and no message to send)
            return;
        }
        let t = Instant::now();
        for a in self.wall_acc.iter_mut() {
            *a = ExactSum::new();
        }
        let mut counts = [0u64; 6];
        for k in 0..self.wl.p.len() {
            let fnorm = self.wl.fnormal[k];
            if self.wl.force[k] != V3::zeros() || fnorm != 0.0 {
                let w = self.wl.wall[k] as usize;
                self.wall_acc[w].add(fnorm);
                counts[w] += 1;
            }
        }
        let tr = Instant::now();
        comm.sum_exact(&mut self.wall_acc);
        comm.sum_u64(&mut counts);
        self.timers.reduce += tr.elapsed();
        for w in 0..6 {
            self.walls.force[w] = self.wall_acc[w].value();
        }
        self.walls.contacts = counts;
        self.walls.update_servo(&self.sbox, self.dt);
        self.timers.walls += t.elapsed();
    }

    /// The contact of pair k, and the distance of its centres.
    #[inline]
    pub fn pair_contact(&self, k: usize) -> (ContactPoint, f64) {
        let (ia, ib) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
        let d = (self.p.x[ib] - self.p.x[ia]) + self.pairs.shift(k);
        let r = d.norm();
        let (ra, rb) = (self.p.radius[ia], self.p.radius[ib]);
        (sphere_sphere::contact_at(&self.p.x[ia], ra, d, r, rb), r)
    }

    /// Geometry of pair k: (unit normal a → b, distance, gap δn).
    #[inline]
    pub fn pair_geometry(&self, k: usize) -> (V3, f64, f64) {
        let (c, r) = self.pair_contact(k);
        (c.normal, r, c.gap)
    }

    /// Pair k touching with `overlap`, as the laws see it.
    fn pair_touch(&self, k: usize, overlap: f64) -> Touch {
        let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
        let (ma, mb) = (self.p.mass[a], self.p.mass[b]);
        Touch {
            overlap,
            pair: Pair {
                meff: ma * mb / (ma + mb),
                reff: kernel::effective_radius::<N, T>(self.p.radius[a], self.p.radius[b]),
            },
        }
    }

    /// The contact of wall contact k.
    pub fn wall_contact(&self, k: usize) -> ContactPoint {
        let i = self.wl.p[k] as usize;
        let w = self.wl.wall[k] as usize;
        sphere_wall::contact(&self.p.x[i], self.p.radius[i], &self.sbox, w)
    }

    /// Gap of wall contact k.
    pub fn wall_gap(&self, k: usize) -> f64 {
        let i = self.wl.p[k] as usize;
        sphere_wall::gap(
            &self.p.x[i],
            self.p.radius[i],
            &self.sbox,
            self.wl.wall[k] as usize,
        )
    }

    /// Global statistics (collective).
    pub fn stats(&mut self, comm: &dyn Comm) -> Stats {
        let t = Instant::now();
        // 0 ke, 1 elastic, 2 Σ|F_i|, 3 Σ|f_c|, 4 solid volume, 5..14 virial (9), 14 ke trans
        let mut acc = vec![ExactSum::new(); 15];
        let n_own = self.n_own();
        for i in 0..n_own {
            let (m, v, w) = (self.p.mass[i], self.p.v[i], self.p.w[i]);
            let inertia = 1.0 / self.p.inv_inertia[i];
            acc[0].add(0.5 * m * v.norm_squared());
            acc[14].add(0.5 * m * v.norm_squared());
            acc[0].add(0.5 * inertia * w.norm_squared());
            // net force, gravity included: zero in static equilibrium
            let f = self.p.f[i];
            acc[2].add(f.norm());
            let r = self.p.radius[i];
            acc[4].add(4.0 / 3.0 * std::f64::consts::PI * r * r * r);
        }
        // n, contacts, wall contacts, compressive bonds, tensile bonds, liquid on pairs, held
        let mut counts = [n_own as u64, 0, 0, 0, 0, 0, 0];
        if C::ACTIVE {
            counts[6] = self.p.film[..n_own].iter().sum();
        }
        for k in 0..self.pairs.a.len() {
            // a pair is counted by the owner of its lower-id particle
            if self.pairs.a[k] as usize >= n_own {
                continue;
            }
            let (n, r, gap) = self.pair_geometry(k);
            if C::ACTIVE {
                counts[5] += liquid::quanta::<C>(&self.pairs.hist[k].c);
                // every interacting pair is a bond: a contact or a bridge across a gap
                if !self.pairs.touch[k] {
                    continue;
                }
                // compressive fn > 0, tensile fn < 0 (a pair at exactly zero force is neither)
                let fnm = -self.pairs.out[k].f.dot(&n);
                if fnm > 0.0 {
                    counts[3] += 1;
                } else if fnm < 0.0 {
                    counts[4] += 1;
                }
            } else if gap >= 0.0 {
                continue;
            }
            if gap < 0.0 {
                counts[1] += 1;
                let t = self.pair_touch(k, -gap);
                acc[1].add(self.normal.energy(&t));
                acc[1].add(self.tangential.energy(&self.pairs.hist[k].t, &t));
            }
            let f = self.pairs.out[k].f;
            acc[3].add(f.norm());
            // force on b is −f, branch vector a → b is r n: σ += (−f) ⊗ (r n)
            let l = n * r;
            for (q, (i, j)) in (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).enumerate() {
                acc[5 + q].add(-f[i] * l[j]);
            }
        }
        for k in 0..self.wl.p.len() {
            let gap = self.wall_gap(k);
            if gap >= 0.0 {
                continue;
            }
            counts[2] += 1;
            let i = self.wl.p[k] as usize;
            let t = Touch {
                overlap: -gap,
                pair: Pair {
                    meff: self.p.mass[i],
                    reff: self.p.radius[i],
                },
            };
            acc[1].add(self.normal.energy(&t));
            acc[1].add(self.wall_tangential.energy(&self.wl.hist[k], &t));
            let f = self.wl.force[k];
            acc[3].add(f.norm());
            // σ += −f ⊗ r_c, r_c = (R + δn/2) n from the centre to the contact point
            let l = Walls::normal(self.wl.wall[k] as usize)
                * (self.p.radius[self.wl.p[k] as usize] + 0.5 * gap);
            for (q, (i, j)) in (0..3).flat_map(|i| (0..3).map(move |j| (i, j))).enumerate() {
                acc[5 + q].add(-f[i] * l[j]);
            }
        }
        self.timers.stats += t.elapsed();
        let t = Instant::now();
        comm.sum_exact(&mut acc);
        comm.sum_u64(&mut counts);
        self.timers.reduce += t.elapsed();
        let n = counts[0].max(1) as f64;
        let nc = if C::ACTIVE {
            counts[3] + counts[4] + counts[2]
        } else {
            counts[1] + counts[2]
        };
        let mean_f = acc[2].value() / n;
        let mean_c = if nc > 0 {
            acc[3].value() / nc as f64
        } else {
            0.0
        };
        let vol = self.sbox.volume();
        let virial = (acc[5].value() + acc[9].value() + acc[13].value()) / (3.0 * vol);
        Stats {
            n: counts[0],
            pair_contacts: counts[1],
            wall_contacts: counts[2],
            ke: acc[0].value(),
            ke_trans: acc[14].value(),
            elastic: acc[1].value(),
            unbalanced: if mean_c > 0.0 {
                mean_f / mean_c
            } else {
                f64::INFINITY
            },
            coordination: 2.0 * counts[1] as f64 / n,
            solid_fraction: acc[4].value() / vol,
            wall_pressure: self.walls.mean_stress(&self.sbox),
            virial_pressure: virial,
            bonds_compressive: counts[3],
            bonds_tensile: counts[4],
            liquid_bridges: counts[5],
            liquid_held: counts[6],
            quantum: self.cohesion.liquid().quantum(),
        }
    }
}

/// What the pair pass reads.
struct PairCtx<'a, N, T, C> {
    normal: N,
    tang: T,
    coh: C,
    dt: f64,
    xr: &'a [Xr],
    vm: &'a [Vm],
    a: &'a [u32],
    b: &'a [u32],
    sid: &'a [u16],
    shifts: &'a [V3],
    a_start: &'a [u32],
}

/// The pairs whose `a` lies in particles `p0..p1` (their slices of the pair arrays, and the
/// particles' force and torque slices), split in halves in parallel down to `leaf` particles.
#[allow(clippy::too_many_arguments)]
fn pair_range<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    ctx: &PairCtx<N, T, C>,
    p0: usize,
    p1: usize,
    f: &mut [V3],
    t: &mut [V3],
    out: &mut [PairOut],
    hist: &mut [PairHistory<T, C>],
    touch: &mut [bool],
    leaf: usize,
) {
    if p1 - p0 > leaf {
        let mid = (p0 + p1) / 2;
        let cut = (ctx.a_start[mid] - ctx.a_start[p0]) as usize;
        let (f1, f2) = f.split_at_mut(mid - p0);
        let (t1, t2) = t.split_at_mut(mid - p0);
        let (o1, o2) = out.split_at_mut(cut);
        let (h1, h2) = hist.split_at_mut(cut);
        let (c1, c2) = touch.split_at_mut(cut);
        rayon::join(
            || pair_range(ctx, p0, mid, f1, t1, o1, h1, c1, leaf),
            || pair_range(ctx, mid, p1, f2, t2, o2, h2, c2, leaf),
        );
        return;
    }
    let (a, b, sid, shifts, xr, vm) = (ctx.a, ctx.b, ctx.sid, ctx.shifts, ctx.xr, ctx.vm);
    let base = ctx.a_start[p0] as usize;
    // The pairs of each particle as `a` are summed here, in list order (by partner id).
    f.fill(V3::zeros());
    t.fill(V3::zeros());
    for s0 in (0..out.len()).step_by(SUB_BLOCK) {
        let s1 = (s0 + SUB_BLOCK).min(out.len());
        // Pass 1: distance test, branch-free collection of the touching pairs; a pair
        // that stopped touching loses its force and history.
        let mut idx = [0u32; SUB_BLOCK];
        let mut nt = 0usize;
        for q in s0..s1 {
            let k = base + q;
            prefetch(xr, b.get(k + PREFETCH).map(|&j| j as usize));
            let (pa, pb) = (&xr[a[k] as usize], &xr[b[k] as usize]);
            let d = (pb.x - pa.x) + shifts[sid[k] as usize];
            // a bonded pair interacts up to its rupture distance, any other pair in contact
            let rs = if C::ACTIVE {
                pa.r + pb.r + C::reach(&hist[q].c)
            } else {
                pa.r + pb.r
            };
            let now = sphere_sphere::touching(&d, rs);
            idx[nt] = q as u32;
            nt += now as usize;
            if now != touch[q] {
                touch[q] = now;
                if !now {
                    out[q] = PairOut::default();
                    hist[q].t = T::History::default();
                    C::release(&mut hist[q].c);
                }
            }
        }
        // Pass 2: the contact law on the touching pairs only (block sub-lists small enough
        // that it finds in L1 what pass 1 loaded).
        for (u, &q) in idx[..nt].iter().enumerate() {
            let q = q as usize;
            let k = base + q;
            prefetch(
                vm,
                idx.get(u + PREFETCH)
                    .filter(|_| u + PREFETCH < nt)
                    .map(|&q2| b[base + q2 as usize] as usize),
            );
            let (ia, ib) = (a[k] as usize, b[k] as usize);
            let (pa, pb) = (&xr[ia], &xr[ib]);
            let d = (pb.x - pa.x) + shifts[sid[k] as usize];
            let (n, overlap) = sphere_sphere::normal_and_overlap(&d, pa.r + pb.r);
            let (va, vb) = (&vm[ia], &vm[ib]);
            let meff = va.m * vb.m / (va.m + vb.m);
            let wsum = va.w * pa.r + vb.w * pb.r;
            let vrel = vb.v - va.v - wsum.cross(&n);
            let touch = Touch {
                overlap,
                pair: Pair {
                    meff,
                    reff: kernel::effective_radius::<N, T>(pa.r, pb.r),
                },
            };
            let o = if C::ACTIVE {
                kernel::bonded_contact(
                    &ctx.normal,
                    &ctx.tang,
                    &ctx.coh,
                    &mut hist[q],
                    n,
                    &touch,
                    vrel,
                    ctx.dt,
                    (pa.r, pb.r),
                )
            } else {
                kernel::contact(
                    &ctx.normal,
                    &ctx.tang,
                    &mut hist[q].t,
                    n,
                    &touch,
                    vrel,
                    ctx.dt,
                )
            };
            out[q] = PairOut {
                f: o.force,
                ntf: o.ntf,
            };
            f[ia - p0] += o.force;
            t[ia - p0] += o.ntf;
        }
    }
}

/// How many items ahead the pair pass asks for a particle's data.
const PREFETCH: usize = 8;

/// Hints the cache that `v[i]` will be read soon (no effect on results).
#[inline(always)]
fn prefetch<X>(v: &[X], i: Option<usize>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = i.and_then(|i| v.get(i)) {
        // SAFETY: a prefetch of a valid address; it reads nothing and writes nothing.
        unsafe {
            std::arch::x86_64::_mm_prefetch(
                x as *const X as *const i8,
                std::arch::x86_64::_MM_HINT_T0,
            )
        };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (v, i);
}
