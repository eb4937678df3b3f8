//! Moreau–Jean time stepping of rigid spheres (physics.md §2) in a box: periodic axes, or
//! frictional walls at the box faces, fixed, stress-controlled or moving at an imposed
//! speed; distributed over the ranks (docs/parallel.md).
//!
//! **Stress-controlled walls** are rigid bodies that move along their normal only, with a
//! mass M and the external force `−p A` (A the wall's current area): they take part in the
//! Gauss–Seidel sweep like any body, so at rest the contact forces on a wall balance `p A`
//! to the solver's tolerance, with no gain to tune. M is set with the walls (the inputs'
//! default is a layer of particles), and the pressure's push is capped where it would take
//! a wall beyond `Cd::wall_overshoot` pushes or `Cd::wall_max_speed`.
//!
//! A step, with θ ∈ [1/2, 1]:
//! 1. free velocities `v_free = v + dt g` (gravity is the only external force);
//! 2. detection on the current positions, sharing MD's cell grid and pair builder: every
//!    sphere pair and sphere–wall pair whose gap is below the alert distance plus what two
//!    spheres can close in one step at the largest speed (`2 v_max dt`) is a contact;
//! 3. Signorini on the anticipated gap: a contact may close within the step but not
//!    overlap more at its end, `g⁺ + dt (θ u_n⁺ + (1 − θ) u_n⁻) ≥ 0`, i.e. the local
//!    problem's normal bias is `(g⁺ + dt (1 − θ) u_n⁻) / (θ dt)`. `g⁺ = g` for an open
//!    contact. For an overlap, only what exceeds the allowed overlap δ_a
//!    (`Params::slop`) is pushed out, a share c (`Params::push_out`) of it per step, at
//!    most at the recovery velocity v_rec (`Params::recovery`):
//!    `g⁺ = max(c min(g + δ_a, 0), −v_rec θ dt)`. With c = 0 an overlap left by an
//!    inexact solve stays, and the next ones add to it (S1's overlaps grew so). With
//!    δ_a = 0 and no cap it is LMGC90's anticipated gap, which keeps disturbing a static
//!    packing. The inputs' defaults are c = 1, δ_a and v_rec from the bound on the
//!    overlaps (docs/accuracy.md). With θ = 1 (the default) an
//!    impact ends with `u_n⁺ = 0`, a perfectly inelastic collision; with θ < 1 the bias
//!    asks for a rebound of `(1 − θ)/θ` of the impact velocity, the price of not
//!    penetrating with the θ-averaged positions;
//! 4. Gauss–Seidel (`nlgs`), warm-started with the impulses the same contacts (same ids)
//!    had at the end of the last step; on several ranks each of a shared body's k swept
//!    copies is k times lighter, and the exchange averages their changes (`Bodies::copies`,
//!    `Bodies::wall_ranks`); a solve that reaches the sweep cap is redone as two steps of
//!    dt/2, up to `Cd::max_halvings` times, before anything moves;
//! 5. `x += dt (θ v⁺ + (1 − θ) v⁻)`, wrapped into the box on periodic axes.
//!
//! Mean contact forces over the step are `r / dt`.

use std::time::{Duration, Instant};

use super::contact::{AnyContact, ContactSet, Impulse, Key, Point, SphereSphere, SphereWall};
use super::nlgs::{self, Bodies, Coupling, Report, Settings, Velocities};
use crate::domain::decomp::{self, Decomp};
use crate::domain::halo::{self, Halo};
use crate::domain::{Comm, SimBox};
use crate::exact::ExactSum;
use crate::geometry::poly_poly::{self, Placed};
use crate::geometry::polyhedron::Shape;
use crate::geometry::{poly_wall, sphere_sphere, sphere_wall};
use crate::neighbor::{self, CellGrid, PairList, WallList};
use crate::particles::{Particles, V3};
use crate::system::StepError;
use crate::walls::Walls;

/// Parameters of the CD stepping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Time step, s.
    pub dt: f64,
    /// θ of the scheme, in [1/2, 1].
    pub theta: f64,
    /// Alert distance: pairs with a smaller gap are contacts, m.
    pub alert: f64,
    /// Share of an existing overlap removed per step, in [0, 1].
    pub push_out: f64,
    /// Largest velocity at which an overlap is pushed out, m/s (infinite: no cap).
    pub recovery: f64,
    /// Overlap left alone, m: only what exceeds it is pushed out.
    pub slop: f64,
    /// Friction between particles.
    pub mu: f64,
    /// Friction with the walls.
    pub mu_wall: f64,
    /// Gravity, m/s².
    pub gravity: V3,
    /// Gauss–Seidel convergence.
    pub solver: Settings,
}

/// What one step did (global figures: every rank gets the same).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepReport {
    /// The solver's report.
    pub solve: Report,
    /// Contacts (pairs and walls).
    pub contacts: u64,
    /// Contacts carrying an impulse.
    pub active: u64,
    /// Pair contacts carrying an impulse.
    pub active_pairs: u64,
    /// Largest overlap at the end of the step, m.
    pub max_overlap: f64,
    /// Steps of the scheme the step was made of: 1, or more when a solve that reached the
    /// sweep cap was redone as two steps of half the time step ([`Cd::max_halvings`]).
    pub substeps: u32,
    /// Detections the step took: 1, or more when a solve moved a body faster than the
    /// detection's alert assumed and the step was detected again ([`Cd::max_redetections`]).
    pub detections: u32,
    /// Solves rejected because their rotations left more out of a contact's gap than
    /// [`Cd::max_turn`] allows (each split its step in two, as a capped solve does).
    pub turned: u32,
    /// Mean |net force| on a particle over the step, `m |v⁺ − v⁻| / dt` (contact forces and
    /// gravity together: zero for a particle at rest), over the mean |contact force|.
    pub unbalanced: f64,
}

impl Default for StepReport {
    fn default() -> Self {
        StepReport {
            solve: Report {
                sweeps: 0,
                converged: true,
                residual: 0.0,
                change: 0.0,
            },
            contacts: 0,
            active: 0,
            active_pairs: 0,
            max_overlap: 0.0,
            substeps: 1,
            detections: 1,
            turned: 0,
            unbalanced: 0.0,
        }
    }
}

/// Where the time of the CD steps went, s.
#[derive(Debug, Clone, Copy, Default)]
pub struct CdTimers {
    /// Migration, halo and contact detection.
    pub detect: Duration,
    /// Gauss–Seidel sweeps and criteria.
    pub solve: Duration,
    /// Of which: the exchanges between ranks.
    pub exchange: Duration,
    /// Sweeps done, summed over the steps.
    pub sweeps: u64,
    /// Contact-iterations done on this rank (contacts × sweeps, summed over the steps).
    pub contact_iterations: u64,
    /// Solves rejected because they moved a body faster than their detection allowed for.
    pub redetections: u64,
    /// Solves rejected because their rotations left more out of a contact's gap than
    /// `max_turn`.
    pub turn_halvings: u64,
}

/// What became of one Moreau–Jean step ([`Cd::substep`]).
enum Outcome {
    /// The bodies moved: the step is done.
    Moved,
    /// The solve reached the sweep cap; nothing moved.
    Capped,
    /// The solve moved a body at this speed (m/s), faster than the detection allowed for;
    /// nothing moved.
    TooFast(f64),
    /// The solve's rotations left more out of a contact's gap than [`Cd::max_turn`];
    /// nothing moved.
    Turned,
}

crate::system::engine_state! {
    /// The state of a CD system ([`Cd::save_state`]): what a last-good snapshot holds, and
    /// all that the state file reads.
    impl[] Cd => CdState {
        /// Particles (owned and ghosts).
        p: Particles,
        /// Box.
        sbox: SimBox,
        /// Walls.
        walls: Walls,
        /// Contacts with their impulses.
        contacts: ContactSet,
        /// Ghost lists (and the number of owned particles).
        halo: Halo,
        /// Steps done.
        step: u64,
        /// Simulated time, s.
        time: f64,
    }
}

/// A CD system: particles in a box, the contacts of the last step and their impulses,
/// distributed over the ranks like MD's particles (each rank owns the particles of its
/// domain and holds ghosts of its neighbours'; a contact belongs to the rank that owns its
/// lower-id particle).
#[derive(Debug, Clone)]
pub struct Cd {
    /// The particles: owned `0..n_own()`, then ghosts.
    pub p: Particles,
    /// The box.
    pub sbox: SimBox,
    /// Parameters.
    pub params: Params,
    /// Contacts of the last step (this rank's), with their keys and impulses.
    pub contacts: ContactSet,
    /// The impulses a resumed checkpoint gives the first step's warm start, by key.
    pub(crate) resumed: Option<Vec<(Key, [f64; 3])>>,
    /// The work of each owned particle a resumed checkpoint gives the first step's balance
    /// ([`Cd::work`]; the contacts it is counted on are not in the checkpoint).
    pub(crate) resumed_work: Option<Vec<u64>>,
    /// The walls.
    pub walls: Walls,
    /// Mass of a stress-controlled wall, kg.
    pub wall_mass: f64,
    /// Largest speed the pressure gives a stress-controlled wall, m/s (its free velocity is
    /// capped; contacts may push it faster).
    pub wall_max_speed: f64,
    /// The same cap in steps of the pressure's push `p A dt / M` (the lower of the two caps
    /// applies): when the packing jams and stops a wall within a step, the wall's stress
    /// overshoots p by at most this factor.
    pub wall_overshoot: f64,
    /// Times a step whose solve reaches the sweep cap is redone as two steps of half its
    /// time step (0: the step is kept, not converged).
    pub max_halvings: u32,
    /// Times a step is detected again when its solve moved a body faster than the speed
    /// its alert distance allowed for (0: the step is kept as it is).
    pub max_redetections: u32,
    /// The largest overlap a contact may gain in a step beyond what its anticipated gap
    /// allows, m: a solve sweeps on after its criterion is met while a contact's normal
    /// velocity leaves more (infinite: no such check).
    pub max_violation: f64,
    /// The largest second-order term of a contact point's gap that the step's rotations
    /// leave out of its linearised gap ([`Cd::turn_error`]), m: a step beyond it is redone
    /// as two half steps, up to `max_halvings` times (infinite: none).
    pub max_turn: f64,
    /// The speed this step's detection allowed for, m/s: the largest over the bodies
    /// (translation plus rotation times the circumscribed radius) and the walls.
    speed_bound: f64,
    /// The least speed the next detection allows for, m/s: what the rejected solve of the
    /// step reached (0 otherwise).
    speed_floor: f64,
    /// The smallest diameter of all ranks' particles, m (the log's unit of overlaps).
    pub d_min: f64,
    /// Largest interpenetration a stage may reach at any step, over `d_min`.
    pub max_interpenetration: f64,
    /// Steps done.
    pub step: u64,
    /// Time, s.
    pub time: f64,
    /// The domains of the ranks.
    pub decomp: Decomp,
    /// Ghost lists (and the number of owned particles).
    pub halo: Halo,
    /// Re-balance when the busiest rank's work exceeds this over the mean.
    pub balance_threshold: f64,
    /// Work imbalance at the last detection.
    pub imbalance: f64,
    /// Load balances done.
    pub balances: u64,
    /// The imbalance the last balance reached.
    balanced_at: f64,
    /// The last step's report.
    pub last: StepReport,
    /// Timers.
    pub timers: CdTimers,
    distributed: bool,
    rmax: f64,
    grid: CellGrid,
    pairs: PairList<()>,
    wall_list: WallList<()>,
    /// The contacts a detection finds, before they are sorted (memory kept between steps).
    found_spheres: Vec<(Key, SphereSphere)>,
    found_walls: Vec<(Key, SphereWall)>,
    found_points: Vec<(Key, Point)>,
    /// The scene's shapes, by the particles' `shape` column (None: spheres). Every rank
    /// holds the whole table; particles carry their shape's index.
    pub(super) shapes: Option<std::sync::Arc<Vec<Shape>>>,
    /// Each particle's shape placed for the step (polyhedra; owned and ghosts).
    placed: Vec<Placed>,
    /// Each particle's inverse inertia tensor in the lab frame for the step (polyhedra).
    inv_tensor: Vec<[f64; 6]>,
    scratch: poly_poly::Scratch,
    /// The manifolds of one pair (the best axis's and the guarded ones).
    manifolds: Vec<poly_poly::Manifold>,
}

/// The velocity changes of shared bodies averaged over their swept copies through the halo
/// (ghost → owner, then owner → ghosts), and the walls' summed over all ranks.
struct HaloCoupling<'a> {
    halo: &'a Halo,
    comm: &'a dyn Comm,
    /// Each body's copies (`Bodies::copies`): the copies' changes are averaged.
    copies: &'a [f64],
    base_v: Vec<V3>,
    base_w: Vec<V3>,
    base_wall: [f64; 6],
    buf: Vec<f64>,
    time: Duration,
}

impl<'a> HaloCoupling<'a> {
    fn new(halo: &'a Halo, comm: &'a dyn Comm, vel: &Velocities, copies: &'a [f64]) -> Self {
        // on one rank nothing is shared: no copies, no buffer
        let shared = comm.size() > 1;
        HaloCoupling {
            halo,
            comm,
            copies,
            base_v: if shared { vel.v.clone() } else { Vec::new() },
            base_w: if shared { vel.w.clone() } else { Vec::new() },
            base_wall: vel.wall,
            buf: vec![0.0; if shared { 6 * vel.v.len() } else { 0 }],
            time: Duration::ZERO,
        }
    }
}

impl Coupling for HaloCoupling<'_> {
    fn exchange(&mut self, vel: &mut Velocities) {
        if self.comm.size() == 1 {
            return;
        }
        let t = Instant::now();
        let n_own = self.halo.n_own;
        let n = vel.v.len();
        let b = &mut self.buf;
        // every copy's change since the last exchange, owners' and ghosts' alike
        for g in 0..n {
            let dv = vel.v[g] - self.base_v[g];
            let dw = vel.w[g] - self.base_w[g];
            b[6 * g..6 * g + 3].copy_from_slice(dv.as_slice());
            b[6 * g + 3..6 * g + 6].copy_from_slice(dw.as_slice());
        }
        self.halo.add_to_owners(b, 6, self.comm);
        for i in 0..n_own {
            let k = nlgs::share(self.copies, i);
            vel.v[i] = self.base_v[i] + V3::new(b[6 * i], b[6 * i + 1], b[6 * i + 2]) / k;
            vel.w[i] = self.base_w[i] + V3::new(b[6 * i + 3], b[6 * i + 4], b[6 * i + 5]) / k;
            b[6 * i..6 * i + 3].copy_from_slice(vel.v[i].as_slice());
            b[6 * i + 3..6 * i + 6].copy_from_slice(vel.w[i].as_slice());
        }
        self.halo.to_ghosts(b, 6, self.comm);
        for g in n_own..n {
            vel.v[g] = V3::new(b[6 * g], b[6 * g + 1], b[6 * g + 2]);
            vel.w[g] = V3::new(b[6 * g + 3], b[6 * g + 4], b[6 * g + 5]);
        }
        self.base_v.copy_from_slice(&vel.v);
        self.base_w.copy_from_slice(&vel.w);
        let mut d: Vec<ExactSum> = (0..6)
            .map(|w| {
                let mut e = ExactSum::new();
                e.add(vel.wall[w] - self.base_wall[w]);
                e
            })
            .collect();
        self.comm.sum_exact(&mut d);
        for w in 0..6 {
            vel.wall[w] = self.base_wall[w] + d[w].value();
        }
        self.base_wall = vel.wall;
        self.time += t.elapsed();
    }

    fn sum(&mut self, x: &mut [f64]) {
        if self.comm.size() == 1 {
            return;
        }
        let t = Instant::now();
        global_sums(x, self.comm);
        self.time += t.elapsed();
    }

    fn max(&mut self, x: f64) -> f64 {
        if self.comm.size() == 1 {
            return x;
        }
        let t = Instant::now();
        let m = self.comm.max_f64(x);
        self.time += t.elapsed();
        m
    }
}

/// Sums over the ranks, exactly (the same bits on every rank and every run).
pub fn global_sums(x: &mut [f64], comm: &dyn Comm) {
    let mut e: Vec<ExactSum> = x
        .iter()
        .map(|&v| {
            let mut s = ExactSum::new();
            s.add(v);
            s
        })
        .collect();
    comm.sum_exact(&mut e);
    for (v, s) in x.iter_mut().zip(&e) {
        *v = s.value();
    }
}

impl Cd {
    /// A system of `p` in `sbox`. Every rank may hold the whole packing: the first step
    /// keeps every `size`-th particle and the first balance sends them to their domains.
    pub fn new(p: Particles, sbox: SimBox, params: Params) -> Self {
        let mut halo = Halo::default();
        halo.n_own = p.len();
        Cd {
            p,
            sbox,
            params,
            contacts: ContactSet::default(),
            resumed: None,
            resumed_work: None,
            walls: Walls::fixed(&sbox),
            wall_mass: 0.0,
            wall_max_speed: f64::INFINITY,
            wall_overshoot: f64::INFINITY,
            max_halvings: 0,
            max_redetections: 0,
            max_violation: f64::INFINITY,
            max_turn: f64::INFINITY,
            speed_bound: 0.0,
            speed_floor: 0.0,
            d_min: 0.0,
            max_interpenetration: f64::INFINITY,
            step: 0,
            time: 0.0,
            decomp: Decomp::single(sbox.periodic),
            halo,
            balance_threshold: 1.1,
            imbalance: 1.0,
            balances: 0,
            balanced_at: 1.0,
            last: StepReport::default(),
            timers: CdTimers::default(),
            distributed: false,
            rmax: 0.0,
            grid: CellGrid::default(),
            pairs: PairList::default(),
            wall_list: WallList::default(),
            found_spheres: Vec::new(),
            found_walls: Vec::new(),
            found_points: Vec::new(),
            shapes: None,
            placed: Vec::new(),
            inv_tensor: Vec::new(),
            scratch: poly_poly::Scratch::default(),
            manifolds: Vec::new(),
        }
    }

    /// Makes the particles polyhedra: `shapes` the scene's table, each particle's `shape`
    /// and `orientation` columns enabled (its radius the circumscribed radius), and its mass
    /// and inertia those of its shape ([`Particles::derive`] gives a sphere's).
    pub fn set_shapes(&mut self, shapes: std::sync::Arc<Vec<Shape>>) {
        use crate::particles::Optional;
        self.p.enable(Optional::Shape);
        self.p.enable(Optional::Orientation);
        for i in 0..self.p.len() {
            let s = &shapes[self.p.shape[i] as usize];
            let (m, _) = shape_mass(s, self.p.density[i], self.p.radius[i]);
            self.p.mass[i] = m;
            self.p.inv_mass[i] = 1.0 / m;
            // (a scalar for what reads one: the mean principal moment)
            let j = s.inertia * (self.p.density[i] * self.p.radius[i].powi(5));
            self.p.inv_inertia[i] = 3.0 / j.sum();
        }
        self.shapes = Some(shapes);
    }

    /// The scene's shapes (None: spheres).
    pub fn shapes(&self) -> Option<&[Shape]> {
        self.shapes.as_deref().map(|v| v.as_slice())
    }

    /// Particle `i`'s volume, m³.
    pub fn volume_of(&self, i: usize) -> f64 {
        let r = self.p.radius[i];
        match &self.shapes {
            Some(s) => s[self.p.shape[i] as usize].volume * r.powi(3),
            None => 4.0 / 3.0 * std::f64::consts::PI * r.powi(3),
        }
    }

    /// Particle `i`'s principal moments of inertia (polyhedra), kg m².
    fn principal(&self, shapes: &[Shape], i: usize) -> V3 {
        let p = &self.p;
        shapes[p.shape[i] as usize].inertia * (p.density[i] * p.radius[i].powi(5))
    }

    /// The work of each owned particle, what the balance weighs it by: 1 plus the contacts
    /// of the last step it is the first body of.
    pub fn work(&self) -> Vec<u64> {
        let mut work = vec![1u64; self.n_own()];
        for (_, c, _) in self.contacts.iter() {
            work[c.a() as usize] += 1;
        }
        work
    }

    /// Number of particles this rank owns (they come first; ghosts follow).
    pub fn n_own(&self) -> usize {
        self.halo.n_own
    }

    /// The impulses the next step's warm start takes, by key: the last step's, or those of a
    /// resumed checkpoint before the first step.
    pub fn warm_start(&self) -> Vec<(Key, [f64; 3])> {
        match &self.resumed {
            Some(w) => w.clone(),
            None => self.contacts.impulses(),
        }
    }

    /// The imbalance the last balance reached.
    pub fn balanced_at(&self) -> f64 {
        self.balanced_at
    }

    /// Takes back a checkpoint's domains and balance state: this rank's particles are the
    /// ones it owned (collective).
    pub(crate) fn restore_balance(
        &mut self,
        decomp: Decomp,
        balances: u64,
        balanced_at: f64,
        imbalance: f64,
        comm: &dyn Comm,
    ) {
        self.decomp = decomp;
        self.balances = balances;
        self.balanced_at = balanced_at;
        self.imbalance = imbalance;
        self.rmax = comm.max_f64(self.p.radius_range().1);
        self.distributed = true;
    }

    /// Distributes every particle anew (a checkpoint resumed on another number of ranks).
    pub(crate) fn redistribute(&mut self, comm: &dyn Comm) {
        self.distributed = false;
        self.balances = 0;
        self.decomp = Decomp::single(self.sbox.periodic);
        self.distribute(comm);
    }

    /// Puts the walls under `pressure` (None: fixed), each with mass `mass`.
    pub fn set_walls(&mut self, pressure: Option<f64>, mass: f64) {
        self.walls.target = pressure;
        self.wall_mass = mass;
        let inv = self.wall_inv_mass();
        for w in 0..6 {
            if inv[w] == 0.0 {
                self.walls.vel[w] = self.walls.imposed[w].unwrap_or(0.0);
            }
        }
    }

    /// Inverse mass of each wall: 1/M for a wall under the pressure, 0 for a fixed one (no
    /// pressure, or a periodic axis) or one at an imposed speed.
    fn wall_inv_mass(&self) -> [f64; 6] {
        std::array::from_fn(|w| {
            let moving = self.walls.target.is_some()
                && !self.sbox.periodic[w / 2]
                && self.walls.imposed[w].is_none();
            if moving {
                1.0 / self.wall_mass
            } else {
                0.0
            }
        })
    }

    /// Largest relative difference between a wall stress and `p` over the walls that are
    /// not periodic.
    pub fn stress_error(&self, p: f64) -> f64 {
        self.walls.stress_error(&self.sbox, p)
    }

    /// Shares the particles out at the first call (every rank holds the whole packing until
    /// then; each keeps every `size`-th one, and the first step's balance sends them to their
    /// domains); does nothing afterwards. Collective.
    pub fn distribute(&mut self, comm: &dyn Comm) {
        if self.distributed {
            return;
        }
        let (me, size) = (comm.rank(), comm.size());
        self.rmax = comm.max_f64(self.p.radius_range().1);
        let keep: Vec<usize> = (0..self.p.len()).filter(|i| i % size == me).collect();
        self.p.permute(&keep);
        self.halo.n_own = self.p.len();
        self.distributed = true;
    }

    /// Distributes the particles at the first call (see [`Cd::distribute`]), then (every step): migration with the
    /// impulses of the contacts (their warm start), load balance when needed, ghosts,
    /// contacts on the current positions with their gap terms, sorted by key. Collective.
    fn detect(&mut self, comm: &dyn Comm) -> Result<(), StepError> {
        let (me, size) = (comm.rank(), comm.size());
        self.distribute(comm);
        let n_own = self.halo.n_own;
        self.p.truncate(n_own);
        // the impulses, carried by id to the particles' new owners
        let warm = self
            .resumed
            .take()
            .unwrap_or_else(|| self.contacts.impulses());
        let mut carried: halo::Carried<Impulse> = warm
            .iter()
            .map(|(k, r)| ((k.0, k.1), Impulse::new(k.2, r)))
            .collect();
        if size > 1 {
            let work = match self.resumed_work.take() {
                Some(w) => w,
                None => self.work(),
            };
            self.imbalance = decomp::imbalance(work.iter().sum(), comm);
            // (and only when it has grown 2% beyond what the last balance reached: an
            // imbalance the bisection cannot beat does not re-balance every step)
            if self.balances == 0
                || (self.imbalance > self.balance_threshold
                    && self.imbalance > 1.02 * self.balanced_at)
            {
                (self.decomp, self.balanced_at) =
                    decomp::rebalance(&self.p.x, &self.sbox, &work, size, comm);
                self.balances += 1;
            }
            let dest: Vec<usize> = self
                .p
                .x
                .iter()
                .map(|x| self.decomp.owner(&halo::reduced(&self.sbox, x)))
                .collect();
            halo::migrate(
                &mut self.p,
                &dest,
                &mut carried,
                &mut halo::Carried::<()>::new(),
                comm,
            );
            carried.sort_unstable_by_key(|e| (e.0, e.1.feature));
            carried.dedup_by_key(|e| (e.0, e.1.feature));
        }
        let n_own = self.p.len();
        let slabs = self.params.solver.order == nlgs::Order::Slabs;
        let p = &self.p;
        let (dt, theta) = (self.params.dt, self.params.theta);
        // a pair is a contact when it could touch within the step: the input's alert
        // distance plus what two spheres can close in one step at the largest speed; a
        // wall's speed is the one it has after this step's pressure impulse (a light wall
        // starting from rest would otherwise meet, unseen, a sphere within v dt of it)
        let inv = self.wall_inv_mass();
        let wall_speed = (0..6)
            .map(|w| {
                let push = if inv[w] > 0.0 { self.push(w) } else { 0.0 };
                self.walls.vel[w].abs() + push.min(self.wall_speed_cap(w))
            })
            .fold(0.0f64, f64::max);
        let vmax = p.v[..n_own]
            .iter()
            .zip(&p.w)
            .zip(&p.radius)
            .map(|((v, w), r)| v.norm() + w.norm() * r)
            .fold(0.0f64, f64::max)
            .max(wall_speed)
            + self.params.gravity.norm() * dt;
        let vmax = comm.max_f64(vmax).max(self.speed_floor);
        self.speed_bound = vmax;
        let alert = self.params.alert + 2.0 * vmax * dt;
        let cutoff = 2.0 * self.rmax + alert;
        neighbor::check_periodic_box(&self.sbox, cutoff).map_err(|e| StepError::Grid(e.0))?;
        self.halo
            .build(&mut self.p, &self.decomp, &self.sbox, cutoff, comm);
        let p = &self.p;
        let span = [0, 1, 2].map(|k| self.decomp.domains[me].spans(k, &self.sbox.periodic));
        let (y, g): (Vec<V3>, Vec<[i32; 3]>) = (0..p.len())
            .map(|i| neighbor::frame(&self.sbox, &p.x[i], &self.halo.offset[i]))
            .unzip();
        let local = self
            .grid
            .setup(&self.sbox, span, cutoff, &y)
            .map_err(|e| e.0)
            .err();
        if let Some(r) = comm.first_rank_with(local.is_some()) {
            return Err(match local {
                Some(e) if r == me => StepError::Grid(e),
                _ => StepError::Remote,
            });
        }
        self.grid.bin(&y);
        neighbor::build_pairs(&self.grid, p, &g, &self.sbox, alert, n_own, &mut self.pairs);
        neighbor::build_walls(p, n_own, &self.sbox, alert, &mut self.wall_list);
        let (c, cap) = (self.params.push_out, -self.params.recovery * theta * dt);
        let slop = self.params.slop;
        let bias = |gap: f64, un: f64| {
            let g = if gap >= 0.0 {
                gap
            } else {
                (c * (gap + slop).min(0.0)).max(cap)
            };
            (g + dt * (1.0 - theta) * un) / (theta * dt)
        };
        let mut spheres = std::mem::take(&mut self.found_spheres);
        let mut walls = std::mem::take(&mut self.found_walls);
        let mut points = std::mem::take(&mut self.found_points);
        if let Some(shapes) = self.shapes.clone() {
            self.detect_points(&shapes, alert, &bias, &mut points);
        } else {
            for k in 0..self.pairs.a.len() {
                let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
                // the rank of the lower id solves the contact
                if a >= n_own {
                    continue;
                }
                let d = p.x[b] + self.pairs.shift(k) - p.x[a];
                let (ra, rb) = (p.radius[a], p.radius[b]);
                let c = sphere_sphere::contact(&p.x[a], ra, d, rb);
                if c.gap >= alert {
                    continue;
                }
                let (n, gap) = (c.normal, c.gap);
                let (arm_a, arm_b) = (sphere_sphere::lever(ra, gap), sphere_sphere::lever(rb, gap));
                let ua = p.v[a] + p.w[a].cross(&(n * arm_a));
                let ub = p.v[b] + p.w[b].cross(&(n * -arm_b));
                let un = (ub - ua).dot(&n);
                spheres.push((
                    (p.id[a], p.id[b], c.feature),
                    SphereSphere::new(
                        a as u32,
                        b as u32,
                        n,
                        arm_a,
                        arm_b,
                        self.params.mu,
                        bias(gap, un),
                    ),
                ));
            }
            for k in 0..self.wall_list.p.len() {
                let i = self.wall_list.p[k] as usize;
                let w = self.wall_list.wall[k] as usize;
                let c = sphere_wall::contact(&p.x[i], p.radius[i], &self.sbox, w);
                if c.gap >= alert {
                    continue;
                }
                let n = c.normal;
                // the contact point is on the wall's surface
                let arm = p.radius[i] + c.gap;
                let un = self.walls.vel[w] - (p.v[i] + p.w[i].cross(&(n * arm))).dot(&n);
                walls.push((
                    (p.id[i], crate::domain::wall_id(w), c.feature),
                    SphereWall::new(i as u32, w, n, arm, self.params.mu_wall, bias(c.gap, un)),
                ));
            }
        }
        let p = &self.p;
        self.contacts.refill(&mut spheres, &mut walls, &mut points);
        if slabs {
            let b = &self.sbox;
            let periodic = [0, 1, 2].map(|k| b.periodic[k].then(|| (b.lo[k], b.len()[k])));
            self.contacts.cut_into_slabs(&p.x, periodic);
        }
        (self.found_spheres, self.found_walls, self.found_points) = (spheres, walls, points);
        // warm start: the impulse the same contact had at the end of the last step
        // (the tangents are a fixed function of n, so a contact's frame turns only as much
        // as its normal does in one step)
        if size == 1 {
            carried.sort_unstable_by_key(|e| (e.0, e.1.feature));
        }
        let warm: Vec<(Key, [f64; 3])> = carried
            .iter()
            .map(|(k, i)| ((k.0, k.1, i.feature), i.impulse()))
            .collect();
        self.contacts.warm_start(&warm);
        Ok(())
    }

    /// The contact points of the polyhedra (pairs and walls) on the current positions: each
    /// particle's shape placed and its inverse inertia tensor, then `poly_poly` on each
    /// pair of the neighbour list (the narrow phase with the lower id as its first body,
    /// so that a pair's features do not depend on the list's order) and `poly_wall` on
    /// each particle near a wall.
    fn detect_points(
        &mut self,
        shapes: &[Shape],
        alert: f64,
        bias: &dyn Fn(f64, f64) -> f64,
        points: &mut Vec<(Key, Point)>,
    ) {
        let n_own = self.halo.n_own;
        let n = self.p.len();
        self.placed.resize_with(n, Placed::default);
        self.inv_tensor.resize(n, [0.0; 6]);
        for i in 0..n {
            let p = &self.p;
            let s = &shapes[p.shape[i] as usize];
            self.placed[i].set(s, p.radius[i], &p.orientation[i]);
            self.inv_tensor[i] = lab_inverse(&self.principal(shapes, i), &p.orientation[i]);
        }
        let p = &self.p;
        let zero = V3::zeros();
        for k in 0..self.pairs.a.len() {
            let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
            if a >= n_own {
                continue;
            }
            let d = p.x[b] + self.pairs.shift(k) - p.x[a];
            // (lo, hi) by id; xa the lower one's centre, dd to the other's
            let (lo, hi, xl, dd) = if p.id[a] < p.id[b] {
                (a, b, p.x[a], d)
            } else {
                (b, a, p.x[a] + d, -d)
            };
            // what the two bodies can move relative to each other in the step: twice it
            // is the margin of the axes guarded besides the best one (poly_poly); a pair at
            // rest keeps its guards too, since an approach too slow to count in one step
            // adds up over many (docs/models.md, "Convex polyhedra", item 5)
            let margin = 2.0 * self.pair_motion(a, b);
            poly_poly::contact_guarded(
                &shapes[p.shape[lo] as usize],
                &self.placed[lo],
                &xl,
                p.radius[lo],
                &shapes[p.shape[hi] as usize],
                &self.placed[hi],
                dd,
                p.radius[hi],
                alert,
                margin,
                &mut self.scratch,
                &mut self.manifolds,
            );
            let flip = if lo == a { 1.0 } else { -1.0 };
            for (k, m) in self.manifolds.iter().enumerate() {
                let guard = k > 0;
                for c in m.points() {
                    if c.gap >= alert {
                        continue;
                    }
                    let normal = c.normal * flip;
                    let la = c.point - p.x[a];
                    let lb = c.point - (p.x[a] + d);
                    let ua = p.v[a] + p.w[a].cross(&la);
                    let ub = p.v[b] + p.w[b].cross(&lb);
                    let un = (ub - ua).dot(&normal);
                    let mut pt = Point::new(
                        a as u32,
                        b as u32,
                        false,
                        m.touch.code(),
                        normal,
                        la,
                        lb,
                        self.params.mu,
                    );
                    let g = if guard { c.gap.max(0.0) } else { c.gap };
                    (pt.bias, pt.gap, pt.un, pt.guard) = (bias(g, un), c.gap, un, guard);
                    points.push(((p.id[lo], p.id[hi], c.feature), pt));
                }
            }
        }
        for k in 0..self.wall_list.p.len() {
            let i = self.wall_list.p[k] as usize;
            let w = self.wall_list.wall[k] as usize;
            let Some(m) =
                poly_wall::contact(&self.placed[i], &p.x[i], p.radius[i], &self.sbox, w, alert)
            else {
                continue;
            };
            for c in m.points() {
                if c.gap >= alert {
                    continue;
                }
                let la = c.point - p.x[i];
                let un = self.walls.vel[w] - (p.v[i] + p.w[i].cross(&la)).dot(&c.normal);
                let mut pt = Point::new(
                    i as u32,
                    w as u32,
                    true,
                    m.touch.code(),
                    c.normal,
                    la,
                    zero,
                    self.params.mu_wall,
                );
                (pt.bias, pt.gap, pt.un) = (bias(c.gap, un), c.gap, un);
                points.push(((p.id[i], crate::domain::wall_id(w), c.feature), pt));
            }
        }
    }

    /// What bodies `a` and `b` (polyhedra) can move relative to each other in the step on
    /// the velocities at its start, m: `dt (|v_b − v_a| + |ω_a| r_a + |ω_b| r_b + |g| dt)`.
    fn pair_motion(&self, a: usize, b: usize) -> f64 {
        let p = &self.p;
        let dt = self.params.dt;
        ((p.v[b] - p.v[a]).norm()
            + p.w[a].norm() * p.radius[a]
            + p.w[b].norm() * p.radius[b]
            + self.params.gravity.norm() * dt)
            * dt
    }

    /// The largest second-order term of a contact point's gap over the step that its
    /// linearised gap leaves out, m: the points move on arcs, `φ² |l| / 2` for each body
    /// turned by φ = |ω| dt (θ-mean) with its lever arm l, and a point sliding a distance s
    /// over a face that turns by φ changes its gap by up to `s φ` (a bound per point, from
    /// the velocities `vel` after the solve and `v_old`, `w_old` before it).
    fn turn_error(&self, vel: &Velocities, v_old: &[V3], w_old: &[V3]) -> f64 {
        let (dt, theta) = (self.params.dt, self.params.theta);
        let mean = |a: V3, b: V3| a * theta + b * (1.0 - theta);
        let mut e = 0.0f64;
        for (_, c, _) in self.contacts.iter() {
            let AnyContact::Point(q) = c else { continue };
            if q.guard {
                continue;
            }
            let a = q.a as usize;
            let wa = mean(vel.w[a], w_old[a]);
            let ua = mean(vel.v[a], v_old[a]) + wa.cross(&q.la);
            // (a wall does not turn: a point sliding on it keeps its gap)
            let (wb, ub, lb) = if q.wall {
                (V3::zeros(), ua, 0.0)
            } else {
                let b = q.b as usize;
                let wb = mean(vel.w[b], w_old[b]);
                (wb, mean(vel.v[b], v_old[b]) + wb.cross(&q.lb), q.lb.norm())
            };
            let (pa, pb) = (wa.norm() * dt, wb.norm() * dt);
            let du = ub - ua;
            let slide = (du - q.n * du.dot(&q.n)).norm() * dt;
            e = e.max(pa.max(pb) * slide + 0.5 * (pa * pa * q.la.norm() + pb * pb * lb));
        }
        e
    }

    /// Who sweeps each body this step: for each particle here (owned and ghosts), the
    /// number of its copies over all ranks whose contacts the sweeps visit
    /// ([`Bodies::copies`]), and for each wall the number of ranks that have contacts on it
    /// ([`Bodies::wall_ranks`]); empty and zeros on one rank. Collective.
    fn swept_copies(&self, comm: &dyn Comm) -> (Vec<f64>, [f64; 6]) {
        if comm.size() == 1 {
            return (Vec::new(), [0.0; 6]);
        }
        let mut on = [0u64; 6];
        let mut k = vec![0.0; self.p.len()];
        for (_, c, _) in self.contacts.iter() {
            k[c.a() as usize] = 1.0;
            match (c.b(), c.wall()) {
                (Some(b), _) => k[b as usize] = 1.0,
                (None, Some(w)) => on[w] = 1,
                (None, None) => {}
            }
        }
        comm.sum_u64(&mut on);
        // the ghosts' marks are added to their owners', whose sums go back to the ghosts
        self.halo.add_to_owners(&mut k, 1, comm);
        self.halo.to_ghosts(&mut k, 1, comm);
        (k, on.map(|n| n as f64))
    }

    /// The speed one step of the pressure gives a free wall `w` of the walls' mass,
    /// `dt p A / M`, m/s (0 with no pressure).
    fn push(&self, w: usize) -> f64 {
        match self.walls.target {
            Some(p) => self.params.dt * p.abs() * Walls::area(&self.sbox, w) / self.wall_mass,
            None => 0.0,
        }
    }

    /// The largest speed the pressure may give wall `w` (see [`Cd::wall_overshoot`]), m/s.
    fn wall_speed_cap(&self, w: usize) -> f64 {
        self.wall_max_speed.min(self.wall_overshoot * self.push(w))
    }

    /// One step of `params.dt`: one Moreau–Jean step, or, when its solve reaches the sweep
    /// cap, two of half the time step, each halved again in the same case, up to
    /// `max_halvings` times (LMGC90 shortens the step in the same case). The step then
    /// counts once, its sweeps summed, its report the last half's. Collective.
    pub fn step(&mut self, comm: &dyn Comm) -> Result<StepReport, StepError> {
        let dt = self.params.dt;
        let r = self.advance(comm, dt, self.max_halvings);
        self.params.dt = dt;
        let rep = r?;
        self.step += 1;
        self.time += dt;
        self.last = rep;
        Ok(rep)
    }

    /// Advances by `dt` (see [`Cd::step`]); on return the impulses are those of a step of
    /// `dt` (the forces times `dt`), whatever the steps it took. Collective.
    fn advance(
        &mut self,
        comm: &dyn Comm,
        dt: f64,
        halvings: u32,
    ) -> Result<StepReport, StepError> {
        self.params.dt = dt;
        let mut sweeps = 0;
        let mut detections = 1;
        let first = loop {
            let left = self.max_redetections + 1 - detections;
            let (rep, outcome) = self.substep(comm, halvings > 0, left > 0)?;
            sweeps += rep.solve.sweeps;
            match outcome {
                Outcome::TooFast(v) => {
                    // detected again on the same positions, with the alert the solve's
                    // speeds call for, warm-started by the rejected solve's impulses
                    self.speed_floor = v;
                    detections += 1;
                }
                _ => {
                    self.speed_floor = 0.0;
                    break (rep, outcome);
                }
            }
        };
        let (first, outcome) = first;
        if let Outcome::Moved = outcome {
            return Ok(StepReport {
                solve: Report {
                    sweeps,
                    ..first.solve
                },
                detections,
                ..first
            });
        }
        // the solve reached the cap, or turned too far: nothing has moved; its impulses, for
        // half the step, are the warm start of the first half
        let turned = u32::from(matches!(outcome, Outcome::Turned));
        self.contacts.scale_impulses(0.5);
        let a = self.advance(comm, 0.5 * dt, halvings - 1)?;
        let b = self.advance(comm, 0.5 * dt, halvings - 1)?;
        self.params.dt = dt;
        self.contacts.scale_impulses(2.0);
        Ok(StepReport {
            solve: Report {
                sweeps: sweeps + a.solve.sweeps + b.solve.sweeps,
                converged: a.solve.converged && b.solve.converged,
                ..b.solve
            },
            max_overlap: a.max_overlap.max(b.max_overlap),
            substeps: a.substeps + b.substeps,
            detections: detections + a.detections + b.detections,
            turned: turned + a.turned + b.turned,
            ..b
        })
    }

    /// One Moreau–Jean step of `params.dt`; nothing moves when `may_reject` and the solve
    /// reaches the sweep cap, or when `may_redetect` and the solve moved a body faster than
    /// the detection allowed for (a pair beyond the alert distance could then have met
    /// unseen); the report says how far the solve got. Collective: every rank takes the
    /// same branch (the criteria are global).
    fn substep(
        &mut self,
        comm: &dyn Comm,
        may_reject: bool,
        may_redetect: bool,
    ) -> Result<(StepReport, Outcome), StepError> {
        let t = Instant::now();
        let (dt, theta) = (self.params.dt, self.params.theta);
        self.detect(comm)?;
        self.timers.detect += t.elapsed();
        let t = Instant::now();
        let n_own = self.n_own();
        let v_old = self.p.v.clone();
        let g = self.params.gravity;
        let mut vel = Velocities {
            v: self.p.v.iter().map(|v| v + g * dt).collect(),
            w: self.p.w.clone(),
            wall: self.walls.vel,
        };
        let w_old = self.shapes.is_some().then(|| self.p.w.clone());
        if let Some(shapes) = self.shapes.clone() {
            // Euler's equations in the body frame, the gyroscopic torque −ω × Iω explicit;
            // it does no work, so the rotational energy is restored after the explicit step
            // (which would add to it each step, O((ω dt)²), and spin a body up)
            for i in 0..self.p.len() {
                let inertia = self.principal(&shapes, i);
                let q = self.p.orientation[i];
                let wb = q.inverse_transform_vector(&vel.w[i]);
                let torque = -wb.cross(&inertia.component_mul(&wb));
                let mut w1 = wb + torque.component_div(&inertia) * dt;
                let (e0, e1) = (
                    wb.dot(&inertia.component_mul(&wb)),
                    w1.dot(&inertia.component_mul(&w1)),
                );
                if e1 > 0.0 {
                    w1 *= (e0 / e1).sqrt();
                }
                vel.w[i] = q.transform_vector(&w1);
            }
        }
        for w in 0..6 {
            if let Some(u) = self.walls.imposed[w] {
                vel.wall[w] = u;
            }
        }
        let (copies, wall_ranks) = self.swept_copies(comm);
        let bodies = Bodies {
            inv_mass: &self.p.inv_mass,
            inv_inertia: &self.p.inv_inertia,
            inv_tensor: &self.inv_tensor,
            copies: &copies,
            wall_inv_mass: self.wall_inv_mass(),
            wall_ranks,
        };
        // the pressure on the moving walls: the same impulse on the two walls of an axis
        // (the sample's momentum is kept), capped where it would take either beyond the
        // largest speed
        if let Some(p) = self.walls.target {
            let inv = bodies.wall_inv_mass;
            for k in 0..3 {
                let mut j = dt * p * Walls::area(&self.sbox, 2 * k);
                for w in [2 * k, 2 * k + 1] {
                    if inv[w] > 0.0 {
                        let cap = self.wall_speed_cap(w);
                        j = j.min(((vel.wall[w] + cap) / inv[w]).max(0.0));
                    }
                }
                for w in [2 * k, 2 * k + 1] {
                    vel.wall[w] -= j * inv[w];
                }
            }
        }
        let mut coupling = HaloCoupling::new(&self.halo, comm, &vel, &copies);
        let mut settings = self.params.solver;
        settings.max_violation = self.max_violation / (theta * dt);
        let solve = nlgs::solve_coupled(
            &bodies,
            &mut vel,
            &mut self.contacts,
            &settings,
            &mut coupling,
        );
        self.timers.exchange += coupling.time;
        self.timers.sweeps += solve.sweeps as u64;
        self.timers.contact_iterations += (solve.sweeps * self.contacts.len()) as u64;
        if comm
            .first_rank_with(!solve.residual.is_finite() || !solve.change.is_finite())
            .is_some()
        {
            return Err(StepError::Solver { step: self.step });
        }
        if may_reject && !solve.converged {
            self.timers.solve += t.elapsed();
            let rep = StepReport {
                solve,
                ..StepReport::default()
            };
            return Ok((rep, Outcome::Capped));
        }
        if may_reject && self.max_turn < f64::INFINITY {
            if let Some(w_old) = &w_old {
                let e = self.turn_error(&vel, &v_old, w_old);
                if comm.max_f64(e) > self.max_turn {
                    self.timers.turn_halvings += 1;
                    self.timers.solve += t.elapsed();
                    let rep = StepReport {
                        solve,
                        ..StepReport::default()
                    };
                    return Ok((rep, Outcome::Turned));
                }
            }
        }
        if may_redetect {
            // how far a body's points move in the step: the θ-mean translation, plus, for a
            // polyhedron, the θ-mean rotation times its circumscribed radius (a sphere's
            // gaps do not turn with it); a wall's θ-mean speed
            let mut v = 0.0f64;
            for i in 0..n_own {
                let mut s = (vel.v[i] * theta + v_old[i] * (1.0 - theta)).norm();
                if let Some(w_old) = &w_old {
                    s += (vel.w[i] * theta + w_old[i] * (1.0 - theta)).norm() * self.p.radius[i];
                }
                v = v.max(s);
            }
            for w in 0..6 {
                v = v.max((vel.wall[w] * theta + self.walls.vel[w] * (1.0 - theta)).abs());
            }
            // a pair that is no contact is at least `alert + 2 speed_bound dt` apart, and
            // closes by at most `2 v dt`: it can have met unseen only when v exceeds the
            // bound by more than `alert / 2dt`
            let v = comm.max_f64(v);
            if v > self.speed_bound + 0.5 * self.params.alert / dt {
                self.timers.solve += t.elapsed();
                self.timers.redetections += 1;
                let rep = StepReport {
                    solve,
                    ..StepReport::default()
                };
                return Ok((rep, Outcome::TooFast(v)));
            }
        }
        // global sums: [0] net forces m (v⁺ − v⁻) / dt (contacts and gravity together: zero
        // at rest), [1] contact forces |r| / dt, [2] active contacts, [3] of which pairs,
        // [4] particles, [5] contacts, [6..12] the walls' normal forces
        let mut all = [0.0; 12];
        for i in 0..n_own {
            all[0] += self.p.mass[i] * (vel.v[i] - v_old[i]).norm() / dt;
        }
        for (_, c, r) in self.contacts.iter() {
            let wall = c.wall();
            if r[0] > 0.0 {
                all[1] += (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]).sqrt() / dt;
                all[2] += 1.0;
                if wall.is_none() {
                    all[3] += 1.0;
                }
            }
            if let Some(w) = wall {
                all[6 + w] += r[0] / dt;
            }
        }
        all[4] = n_own as f64;
        all[5] = self.contacts.len() as f64;
        global_sums(&mut all, comm);
        self.walls.force.copy_from_slice(&all[6..12]);
        // every copy moves (the solve ended with an exchange, so a ghost has its owner's
        // velocities and moves by the same bits): the gaps of this rank's contacts are then
        // those of the end of the step; owned particles are wrapped into the box, ghosts keep
        // their image
        for i in 0..self.p.len() {
            self.p.x[i] += (vel.v[i] * theta + v_old[i] * (1.0 - theta)) * dt;
            if i < n_own {
                self.p.x[i] = self.sbox.wrap(&self.p.x[i]);
            }
        }
        if let Some(w_old) = &w_old {
            // the orientations turn by the θ-mean angular velocity, renormalised
            for i in 0..self.p.len() {
                let w = vel.w[i] * theta + w_old[i] * (1.0 - theta);
                let q = crate::particles::Quat::from_scaled_axis(w * dt) * self.p.orientation[i];
                self.p.orientation[i] = crate::particles::Quat::new_normalize(q.into_inner());
            }
        }
        for w in 0..6 {
            let d = (vel.wall[w] * theta + self.walls.vel[w] * (1.0 - theta)) * dt;
            if w % 2 == 0 {
                self.sbox.lo[w / 2] -= d;
            } else {
                self.sbox.hi[w / 2] += d;
            }
        }
        self.walls.vel = vel.wall;
        self.p.v = vel.v;
        self.p.w = vel.w;
        let (n, nc) = (all[4].max(1.0), all[2]);
        let mean_f = if nc > 0.0 { all[1] / nc } else { 0.0 };
        let rep = StepReport {
            solve,
            contacts: all[5] as u64,
            active: all[2] as u64,
            active_pairs: all[3] as u64,
            max_overlap: comm.max_f64(self.max_overlap()),
            substeps: 1,
            detections: 1,
            turned: 0,
            unbalanced: if mean_f > 0.0 {
                all[0] / n / mean_f
            } else if all[0] == 0.0 {
                0.0
            } else {
                f64::INFINITY
            },
        };
        self.timers.solve += t.elapsed();
        Ok((rep, Outcome::Moved))
    }

    /// Largest overlap now over this rank's contacts (they include every pair that could
    /// touch; a polyhedron pair's guards are separations along other axes than its best
    /// one, not overlaps).
    pub fn max_overlap(&self) -> f64 {
        self.contacts
            .iter()
            .filter(|(_, c, _)| !matches!(c, AnyContact::Point(q) if q.guard))
            .map(|(_, c, _)| -self.gap(&c))
            .fold(0.0f64, f64::max)
    }

    /// The gap of a contact on the current positions (negative: overlap), m.
    pub fn gap(&self, c: &AnyContact) -> f64 {
        if let AnyContact::Point(c) = c {
            return self.point_gap(c);
        }
        let p = &self.p;
        let a = c.a() as usize;
        match (c.b(), c.wall()) {
            (Some(b), _) => {
                let b = b as usize;
                let l = self.sbox.len();
                let mut d = p.x[b] - p.x[a];
                for k in 0..3 {
                    if self.sbox.periodic[k] {
                        d[k] -= (d[k] / l[k]).round() * l[k];
                    }
                }
                d.norm() - p.radius[a] - p.radius[b]
            }
            (None, Some(w)) => sphere_wall::gap(&p.x[a], p.radius[a], &self.sbox, w),
            (None, None) => unreachable!("a contact's second body is a particle or a wall"),
        }
    }

    /// The gap of a polyhedron contact point at the end of the step, to first order: its
    /// gap at detection plus the step's θ-mean normal velocity times dt (the narrow phase is
    /// not run again), m.
    fn point_gap(&self, c: &Point) -> f64 {
        let p = &self.p;
        let a = c.a as usize;
        let pa = p.v[a] + p.w[a].cross(&c.la);
        let pb = if c.wall {
            c.n * self.walls.vel[c.b as usize]
        } else {
            let b = c.b as usize;
            p.v[b] + p.w[b].cross(&c.lb)
        };
        let theta = self.params.theta;
        let un = (pb - pa).dot(&c.n);
        c.gap + self.params.dt * (theta * un + (1.0 - theta) * c.un)
    }

    /// Global statistics of the current state, in MD's terms where they apply: the
    /// contacts are those carrying an impulse, `elastic` is 0 (rigid), `unbalanced` is the
    /// last step's, and the virial pressure is `Σ f·l / 3V` over the contacts (l: from a
    /// centre to the contact point and on to the other centre, or the wall). Collective.
    pub fn stats(&self, comm: &dyn Comm) -> crate::system::Stats {
        let n_own = self.n_own();
        let p = &self.p;
        let dt = self.params.dt;
        let mut x = [0.0; 5];
        for i in 0..n_own {
            let (m, v, w) = (p.mass[i], p.v[i], p.w[i]);
            x[0] += 0.5 * m * v.norm_squared();
            if let Some(shapes) = self.shapes() {
                let wb = p.orientation[i].inverse_transform_vector(&w);
                x[1] += 0.5 * wb.dot(&self.principal(shapes, i).component_mul(&wb));
                x[2] += self.volume_of(i);
                continue;
            }
            let inertia = if p.inv_inertia[i] > 0.0 {
                1.0 / p.inv_inertia[i]
            } else {
                0.0
            };
            x[1] += 0.5 * inertia * w.norm_squared();
            x[2] += 4.0 / 3.0 * std::f64::consts::PI * p.radius[i].powi(3);
        }
        let mut walls = 0.0;
        for (_, c, r) in self.contacts.iter() {
            if r[0] <= 0.0 {
                continue;
            }
            let (t1, t2) = c.tangents();
            let f = (c.normal() * r[0] + t1 * r[1] + t2 * r[2]) / dt;
            x[3] += f.dot(&c.branch());
            if c.wall().is_some() {
                walls += 1.0;
            }
        }
        x[4] = walls;
        global_sums(&mut x, comm);
        let mut n = [n_own as u64];
        comm.sum_u64(&mut n);
        let n = n[0];
        let vol = self.sbox.volume();
        let pairs = self.last.active_pairs;
        crate::system::Stats {
            n,
            pair_contacts: pairs,
            wall_contacts: x[4] as u64,
            ke: x[0] + x[1],
            ke_trans: x[0],
            elastic: 0.0,
            unbalanced: self.last.unbalanced,
            coordination: 2.0 * pairs as f64 / n.max(1) as f64,
            solid_fraction: x[2] / vol,
            wall_pressure: self.walls.mean_stress(&self.sbox),
            virial_pressure: x[3] / (3.0 * vol),
            ..Default::default()
        }
    }

    /// Mean normal contact forces of the last step, `r_n / dt`, N.
    pub fn normal_forces(&self) -> Vec<f64> {
        self.contacts
            .iter()
            .map(|(_, _, r)| r[0] / self.params.dt)
            .collect()
    }
}

/// The mass of a particle of shape `s`, density `rho` and circumscribed radius `r`, and its
/// volume.
pub fn shape_mass(s: &Shape, rho: f64, r: f64) -> (f64, f64) {
    let v = s.volume * r.powi(3);
    (rho * v, v)
}

/// The inverse inertia tensor in the lab frame, `R diag(1/I) Rᵀ`, of a body of principal
/// moments `i` turned by `q`, packed `[xx, yy, zz, xy, xz, yz]`.
pub fn lab_inverse(i: &V3, q: &crate::particles::Quat) -> [f64; 6] {
    let r = q.to_rotation_matrix();
    let m =
        r.matrix() * nalgebra::Matrix3::from_diagonal(&i.map(|x| 1.0 / x)) * r.matrix().transpose();
    [
        m[(0, 0)],
        m[(1, 1)],
        m[(2, 2)],
        m[(0, 1)],
        m[(0, 2)],
        m[(1, 2)],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64;

    fn params(dt: f64) -> Params {
        Params {
            dt,
            theta: 1.0,
            alert: 1e-5,
            push_out: 0.0,
            recovery: f64::INFINITY,
            slop: 0.0,
            mu: 0.4,
            mu_wall: 0.4,
            gravity: V3::new(0.0, 0.0, -9.81),
            solver: Settings::residual(1e-8, 20_000, 5),
        }
    }

    fn walled(l: [f64; 3]) -> SimBox {
        SimBox {
            lo: V3::zeros(),
            hi: V3::new(l[0], l[1], l[2]),
            periodic: [false; 3],
        }
    }

    /// Weight below each particle of a resting configuration: Σ r_n/dt on the floor.
    fn floor_force(cd: &Cd) -> f64 {
        cd.contacts
            .iter()
            .filter(|(k, _, _)| k.1 == crate::domain::wall_id(4))
            .map(|(_, _, r)| r[0] / cd.params.dt)
            .sum()
    }

    #[test]
    fn a_column_at_rest_carries_its_weight_and_does_not_drift() {
        let (n, r, rho) = (8, 1e-3, 2600.0);
        let mut p = Particles::default();
        for k in 0..n {
            p.push(
                k as u64 + 1,
                r,
                rho,
                V3::new(5e-3, 5e-3, r + 2.0 * r * k as f64),
            );
        }
        let m = p.mass[0];
        let x0 = p.x.clone();
        let mut cd = Cd::new(p, walled([1e-2, 1e-2, 3e-2]), params(1e-4));
        for _ in 0..50 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
            // at rest under gravity: no net force (the contacts carry the weight)
            assert!(rep.unbalanced < 1e-6, "{rep:?}");
        }
        let f = cd.normal_forces();
        // the contact under sphere k carries the n − k spheres above it (k = 0: the floor)
        let keys: Vec<Key> = cd.contacts.iter().map(|e| e.0).collect();
        for (key, fk) in keys.iter().zip(&f) {
            let below = if key.1 == crate::domain::wall_id(4) {
                0
            } else {
                key.0
            };
            let expect = (n as u64 - below) as f64 * m * 9.81;
            assert!(
                (fk - expect).abs() < 1e-6 * expect,
                "{key:?}: {fk} vs {expect}"
            );
        }
        for (x, y) in cd.p.x.iter().zip(&x0) {
            assert!((x - y).norm() < 1e-12, "drift {}", (x - y).norm());
        }
        assert!(cd.max_overlap() < 1e-12);
    }

    #[test]
    fn a_sphere_the_solve_makes_faster_than_the_alert_allowed_for_is_detected_again() {
        // spheres 1 and 2 at rest overlap by δ and are pushed apart within the step (no
        // cap): each leaves at δ / 2dt, and sphere 3, at rest 3 alert distances from sphere
        // 2 on the same line, is no contact at detection; kept as it is, the step takes 2
        // into 3 by about δ/2 − 3 alert; detected again with the solve's speed, 3 is a contact
        let (r, alert) = (1e-3, 1e-6);
        let delta = 2e-5;
        let sbox = walled([1e-2, 1e-2, 1e-2]);
        let y = 5e-3;
        let x = [
            V3::new(3e-3, y, y),
            V3::new(3e-3 + 2.0 * r - delta, y, y),
            V3::new(3e-3 + 4.0 * r - delta + 3.0 * alert, y, y),
        ];
        let run = |redetections: u32| {
            let mut p = Particles::default();
            for (k, x) in x.iter().enumerate() {
                p.push(k as u64 + 1, r, 2600.0, *x);
            }
            let mut pa = params(1e-4);
            (pa.alert, pa.push_out, pa.gravity) = (alert, 1.0, V3::zeros());
            let mut cd = Cd::new(p, sbox, pa);
            cd.max_redetections = redetections;
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
            let gap = (cd.p.x[2] - cd.p.x[1]).norm() - 2.0 * r;
            (rep, gap, cd.timers.redetections)
        };
        let (kept, gap0, n0) = run(0);
        assert_eq!((kept.detections, n0), (1, 0));
        assert!(
            gap0 < -0.5 * (0.5 * delta - 3.0 * alert),
            "kept: gap {gap0:e}"
        );
        // (with 3 in the chain, 1 leaves at 2δ/3dt, faster than the first solve's δ/2dt: a
        // third detection)
        let (again, gap1, n1) = run(3);
        assert!((2..=4).contains(&again.detections), "{again:?}");
        assert_eq!(n1, again.detections as u64 - 1);
        assert!(gap1 > -1e-12, "detected again: gap {gap1:e}");
    }

    /// Polyhedra of the one shape `s` at `x` (ids from 1), radius r, density 2600, turned
    /// by `q`, in `sbox`.
    fn polyhedra(s: Shape, r: f64, x: &[V3], q: &[crate::particles::Quat], sbox: SimBox) -> Cd {
        let mut p = Particles::default();
        for (k, x) in x.iter().enumerate() {
            p.push(k as u64 + 1, r, 2600.0, *x);
        }
        let mut pa = params(1e-4);
        // (LMGC90's stagnation criterion, as the samples use: the redundant points of a face
        // pair slow the natural-map residual's last digits)
        pa.solver = Settings {
            criterion: nlgs::Criterion::Quad,
            ..Settings::residual(1e-5, 20_000, 5)
        };
        let mut cd = Cd::new(p, sbox, pa);
        cd.set_shapes(std::sync::Arc::new(vec![s]));
        for (i, q) in q.iter().enumerate() {
            cd.p.orientation[i] = *q;
        }
        cd
    }

    fn admissible(cd: &Cd) {
        for (_, c, r) in cd.contacts.iter() {
            assert!(r.iter().all(|v| v.is_finite()), "{r:?}");
            assert!(r[0] >= 0.0 && r[1].hypot(r[2]) <= c.mu() * r[0] * (1.0 + 1e-9) + 1e-18);
        }
    }

    #[test]
    fn a_cube_on_the_floor_carries_its_weight_equally_over_its_four_corners() {
        let (r, h) = (1e-3, 1e-3 / 3f64.sqrt());
        let id = crate::particles::Quat::identity();
        let x0 = V3::new(5e-3, 4e-3, h);
        let mut cd = polyhedra(Shape::cube(), r, &[x0], &[id], walled([1e-2, 1e-2, 1e-2]));
        let m = cd.p.mass[0];
        assert!((m - 2600.0 * (2.0 * h).powi(3)).abs() < 1e-12 * m);
        for _ in 0..50 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
            assert!(rep.unbalanced < 1e-6, "{rep:?}");
        }
        // four points on a plane are one more than the equilibrium fixes: the resultant is
        // the weight, with no moment about the centre, and the diagonal corners carry equal
        // forces; how much each diagonal carries is not determined (nor are tangential
        // forces that cancel), and leaves the resultant, the moment and the particle's
        // stress unchanged
        let floor: Vec<_> = cd
            .contacts
            .iter()
            .filter(|(_, c, _)| c.wall() == Some(4))
            .map(|(_, c, r)| {
                let (t1, t2) = c.tangents();
                (
                    c.branch(),
                    (c.normal() * r[0] + t1 * r[1] + t2 * r[2]) / cd.params.dt,
                )
            })
            .collect();
        assert_eq!(floor.len(), 4);
        let w = m * 9.81;
        let total: V3 = floor.iter().map(|e| e.1).sum();
        let moment: V3 = floor.iter().map(|(l, f)| l.cross(f)).sum();
        assert!((total - V3::new(0.0, 0.0, -w)).norm() < 1e-6 * w, "{total}");
        assert!(moment.norm() < 1e-6 * w * r, "{moment}");
        for (l, f) in &floor {
            let (_, g) = floor
                .iter()
                .find(|(k, _)| (k.xy() + l.xy()).norm() < 1e-9 * r)
                .expect("the opposite corner");
            assert!(f.z < 0.0 && (f.z - g.z).abs() < 1e-6 * w, "{f} vs {g}");
        }
        assert!(
            (cd.p.x[0] - x0).norm() < 1e-12,
            "drift {}",
            (cd.p.x[0] - x0).norm()
        );
        assert!(cd.p.orientation[0].angle() < 1e-12);
        assert!(cd.max_overlap() < 1e-12);
    }

    #[test]
    fn cubes_stacked_face_to_face_converge_with_admissible_forces() {
        // coplanar faces: each interface a degenerate manifold of 4 points, more impulses
        // than the equilibrium fixes; offset by a tenth of a side, then turned by 30° about z
        let (r, h) = (1e-3, 1e-3 / 3f64.sqrt());
        let x: Vec<V3> = (0..3)
            .map(|k| V3::new(5e-3 + 0.2 * h * k as f64, 5e-3, h + 2.0 * h * k as f64))
            .collect();
        let turn = crate::particles::Quat::from_axis_angle(&V3::z_axis(), 0.5);
        let q = [
            crate::particles::Quat::identity(),
            turn,
            crate::particles::Quat::identity(),
        ];
        let mut cd = polyhedra(Shape::cube(), r, &x, &q, walled([1e-2, 1e-2, 1e-2]));
        let weight: f64 = cd.p.mass.iter().sum::<f64>() * 9.81;
        for _ in 0..30 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
        }
        admissible(&cd);
        let floor = floor_force(&cd);
        // (to the criterion's 1e-5 on the impulses' changes, and some)
        assert!(
            (floor - weight).abs() < 1e-4 * weight,
            "{floor} vs {weight}"
        );
        // each interface carries the cubes above it
        let m = cd.p.mass[0] * 9.81;
        for (lo, above) in [(1u64, 2.0), (2, 1.0)] {
            let f: f64 = cd
                .contacts
                .iter()
                .filter(|(k, c, _)| k.0 == lo && c.wall().is_none())
                .map(|(_, _, r)| r[0] / cd.params.dt)
                .sum();
            assert!((f - above * m).abs() < 1e-4 * m, "{lo}: {f}");
        }
        // (what an inexact solve lets close per step, 30 steps)
        assert!(cd.max_overlap() < 1e-6 * r, "{}", cd.max_overlap());
        for (x, y) in cd.p.x.iter().zip(&x) {
            assert!((x - y).norm() < 1e-6 * r, "{}", (x - y).norm());
        }
    }

    #[test]
    fn a_cube_balanced_edge_on_edge_on_a_cube_stays_with_a_vertical_force() {
        // both turned by 45° about x: the lower one stands on an edge on the floor, the upper
        // one on the lower one's top edge, parallel to it; both edges touch along a line, a
        // contact whose normal no face and no edge pair's cross product gives: the pair
        // carries the upper cube's weight straight down, and nothing moves (an unstable
        // equilibrium, held by its symmetry)
        let (r, h) = (1e-3, 1e-3 / 3f64.sqrt());
        let q = crate::particles::Quat::from_axis_angle(&V3::x_axis(), std::f64::consts::FRAC_PI_4);
        let e = 2f64.sqrt() * h; // from the centre to an edge
        let x = [V3::new(5e-3, 5e-3, e), V3::new(5e-3, 5e-3, 3.0 * e)];
        let mut cd = polyhedra(Shape::cube(), r, &x, &[q, q], walled([1e-2, 1e-2, 1e-2]));
        let w = cd.p.mass[0] * 9.81;
        for _ in 0..20 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
        }
        admissible(&cd);
        let mut pair = V3::zeros();
        for (k, c, r) in cd.contacts.iter() {
            if c.wall().is_none() {
                assert_eq!((k.0, k.1), (1, 2));
                let (t1, t2) = c.tangents();
                pair += (c.normal() * r[0] + t1 * r[1] + t2 * r[2]) / cd.params.dt;
            }
        }
        // (the force on the upper body: its weight, held up)
        assert!((pair - V3::new(0.0, 0.0, w)).norm() < 1e-4 * w, "{pair}");
        assert!((floor_force(&cd) - 2.0 * w).abs() < 1e-4 * w);
        // (what a solve to 1e-5 lets move in 20 steps; with the faces' normal, the upper cube
        // slides down the lower one's face by 1e-2 r)
        for (a, b) in cd.p.x.iter().zip(&x) {
            assert!((a - b).norm() < 1e-6 * r, "{}", (a - b).norm());
        }
        for i in 0..2 {
            let turn = cd.p.orientation[i].angle_to(&q);
            assert!(turn < 1e-6, "{turn}");
        }
    }

    #[test]
    fn a_step_that_turns_a_fast_sliding_contact_is_halved_and_a_slow_one_is_not() {
        // a cube stands on a vertex on the top face of another and slides along y at 2 m/s
        // (s = 0.2 r in a step): with the lower one spinning about x at 200 rad/s (φ = 0.02
        // rad a step), the face rises under the vertex by about s φ (2e-3 d, twice the
        // bound) where the linearised gap sees nothing (unchecked, the pair's guard along an
        // edge axis holds the cube off by lifting it 1e-2 d); the check halves the step
        // until what it leaves out is within a fifth of the bound, and the pair ends within
        // the bound.
        // Sliding 100 times slower with no spin leaves nothing out, and the check halves
        // nothing.
        let (r, h) = (1e-3, 1e-3 / 3f64.sqrt());
        let diag = V3::new(-1.0, -1.0, -1.0).normalize();
        let q = crate::particles::Quat::rotation_between(&diag, &-V3::z()).unwrap();
        let id = crate::particles::Quat::identity();
        let c = V3::new(5e-3, 5e-3, 5e-3);
        let x = [c, c + V3::new(0.0, 0.0, h + r * (1.0 + 1e-9))];
        let bound = 1e-3 * 2.0 * r;
        let mut out = Vec::new();
        for (spin, slide) in [(200.0, 2.0), (0.0, 0.02)] {
            let mut cd = polyhedra(Shape::cube(), r, &x, &[id, q], walled([1e-2, 1e-2, 1e-2]));
            (cd.d_min, cd.max_interpenetration) = (2.0 * r, 1e-3);
            (cd.max_turn, cd.max_halvings) = (0.2 * bound, 3);
            (cd.params.mu, cd.params.gravity) = (0.0, V3::zeros());
            cd.p.w[0] = V3::new(spin, 0.0, 0.0);
            cd.p.v[1] = V3::new(0.0, slide, 0.0);
            let first = cd.step(&crate::domain::Serial).unwrap();
            assert!(first.solve.converged, "{first:?}");
            // (the next step's detection finds the overlap the first one left)
            let next = cd.step(&crate::domain::Serial).unwrap();
            admissible(&cd);
            out.push((first.substeps, first.turned, next.max_overlap));
        }
        let [(s0, t0, o0), (s1, t1, o1)] = out[..] else {
            unreachable!()
        };
        assert!(
            t0 > 0 && s0 > 1 && o0 < bound,
            "spinning: {o0:.3e} m in {s0} steps"
        );
        // (a step the sweep cap halves is not this check's)
        assert!(
            t1 == 0 && o1 < bound,
            "still: {o1:.3e} m, {t1} halved for turning of {s1}"
        );
    }

    #[test]
    fn a_tilted_cube_falls_onto_a_face_and_comes_to_rest() {
        let (r, h) = (1e-3, 1e-3 / 3f64.sqrt());
        // on one edge, 0.3 rad from its face: it tips over onto the face
        let q = crate::particles::Quat::from_axis_angle(&V3::x_axis(), 0.3);
        let low = Shape::cube()
            .vertices
            .iter()
            .map(|v| (q * v).z * r)
            .fold(f64::INFINITY, f64::min);
        let x0 = V3::new(5e-3, 5e-3, -low + 1e-6);
        let mut cd = polyhedra(Shape::cube(), r, &[x0], &[q], walled([1e-2, 1e-2, 1e-2]));
        for _ in 0..1500 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
            assert!(rep.max_overlap < 1e-3 * r, "{rep:?}");
        }
        admissible(&cd);
        // at rest on a face: centre at h, the face normal down
        assert!((cd.p.x[0].z - h).abs() < 1e-3 * h, "{}", cd.p.x[0].z);
        let down = cd.p.orientation[0].inverse_transform_vector(&-V3::z());
        assert!((down.amax() - 1.0).abs() < 1e-4, "{down}");
        assert!(
            cd.p.v[0].norm() < 1e-6 && cd.p.w[0].norm() < 1e-3,
            "{} {}",
            cd.p.v[0],
            cd.p.w[0]
        );
    }

    #[test]
    fn very_flat_and_very_elongated_polyhedra_fall_and_come_to_rest_on_the_floor() {
        // the flattest and the most elongated random hulls the input allows (a semi-axis
        // 0.05 of the largest), dropped tilted from 1e-5 m: every step converges with
        // admissible, finite forces, overlaps within the bound, and at rest the floor
        // carries the weight
        let r = 1e-3;
        for (axes, seed) in [([1.0, 1.0, 0.05], 3), ([1.0, 0.05, 0.05], 4)] {
            let s = Shape::random(20, axes, seed).unwrap();
            let q = crate::particles::Quat::from_axis_angle(&V3::x_axis(), 0.4)
                * crate::particles::Quat::from_axis_angle(&V3::y_axis(), 0.3);
            let low = s
                .vertices
                .iter()
                .map(|v| (q * v).z * r)
                .fold(f64::INFINITY, f64::min);
            let x0 = V3::new(5e-3, 5e-3, -low + 1e-5);
            let mut cd = polyhedra(s, r, &[x0], &[q], walled([1e-2, 1e-2, 1e-2]));
            let weight = cd.p.mass[0] * 9.81;
            let mut worst = 0.0f64;
            for _ in 0..3000 {
                let rep = cd.step(&crate::domain::Serial).unwrap();
                assert!(rep.solve.converged, "{axes:?}: {rep:?}");
                worst = worst.max(rep.max_overlap);
                admissible(&cd);
            }
            assert!(worst < 1e-3 * r, "{axes:?}: overlap {worst}");
            assert!(
                cd.p.v[0].norm() < 1e-5 && cd.p.w[0].norm() < 1e-2,
                "{axes:?}: {} {}",
                cd.p.v[0],
                cd.p.w[0]
            );
            let floor = floor_force(&cd);
            assert!(
                (floor - weight).abs() < 1e-3 * weight,
                "{axes:?}: {floor} vs {weight}"
            );
            // down on the floor, on at least three loaded points (a stable rest)
            let (qn, xn) = (cd.p.orientation[0], cd.p.x[0]);
            let shape = &cd.shapes().unwrap()[0];
            let low = shape
                .vertices
                .iter()
                .map(|v| xn.z + (qn * v).z * r)
                .fold(f64::INFINITY, f64::min);
            assert!(low.abs() < 1e-3 * r, "{axes:?}: lowest vertex at {low}");
            let loaded = cd
                .contacts
                .iter()
                .filter(|(k, _, r)| {
                    k.1 == crate::domain::wall_id(4) && r[0] > 1e-3 * weight * cd.params.dt
                })
                .count();
            assert!(loaded >= 3, "{axes:?}: {loaded} loaded points");
            assert!((xn - x0).norm() > 1e-5, "{axes:?}: it fell");
        }
    }

    #[test]
    fn a_regular_stacked_lattice_converges_with_admissible_forces() {
        // 3 × 3 × 3 equal spheres stacked on a square lattice, touching each other and the
        // walls: redundant constraints, non-unique forces
        let (r, rho) = (1e-3, 2600.0);
        let mut p = Particles::default();
        let mut id = 1;
        for z in 0..3 {
            for y in 0..3 {
                for x in 0..3 {
                    let c = |i: usize| r + 2.0 * r * i as f64;
                    p.push(id, r, rho, V3::new(c(x), c(y), c(z)));
                    id += 1;
                }
            }
        }
        let weight: f64 = p.mass.iter().sum::<f64>() * 9.81;
        let mut cd = Cd::new(p, walled([6e-3, 6e-3, 1e-2]), params(1e-4));
        for _ in 0..20 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
        }
        for (_, c, r) in cd.contacts.iter() {
            assert!(r.iter().all(|v| v.is_finite()));
            assert!(r[0] >= 0.0 && r[1].hypot(r[2]) <= c.mu() * r[0] * (1.0 + 1e-9) + 1e-18);
        }
        let floor = floor_force(&cd);
        assert!(
            (floor - weight).abs() < 1e-6 * weight,
            "{floor} vs {weight}"
        );
        assert!(cd.max_overlap() < 1e-9 * r);
    }

    /// `n[0] × n[1] × n[2]` spheres of radii 1 mm less up to 1 µm on a cubic lattice of 2
    /// mm in a walled box (gaps below 2 µm), squeezed towards the centre at a strain rate
    /// of 10/s (every gap would close within a step of 1e-4 s), each with up to 5 mm/s more
    /// in a random direction (seeded).
    fn shaken(seed: u64, n: [usize; 3]) -> (Particles, SimBox) {
        let c = |i: usize| 1e-3 + 2e-3 * i as f64;
        let p = on_lattice(seed, n, |rng, i| {
            let r = 1e-3 - 1e-6 * rng.random::<f64>();
            let mut u = || 5e-3 * (2.0 * rng.random::<f64>() - 1.0) / 3f64.sqrt();
            let squeeze = |k: usize| -10.0 * (c(i[k]) - 1e-3 * n[k] as f64);
            let v = V3::new(squeeze(0) + u(), squeeze(1) + u(), squeeze(2) + u());
            (r, V3::new(c(i[0]), c(i[1]), c(i[2])), v)
        });
        let l = |k: usize| 2e-3 * n[k] as f64;
        (p, walled([l(0), l(1), l(2)]))
    }

    fn slab_params(order: nlgs::Order, mu: f64, tolerance: f64) -> Params {
        let mut pr = params(1e-4);
        pr.alert = 1e-4;
        (pr.mu, pr.mu_wall) = (mu, mu);
        pr.solver.order = order;
        pr.solver.tolerance = tolerance;
        pr
    }

    #[test]
    fn the_slab_sweep_gives_the_same_bits_on_any_number_of_threads() {
        // a shaken lattice 4 × 4 × 12 under gravity, frictional: 5 steps swept in slabs on
        // 1, 2 and 3 threads give the same positions, velocities and impulses, bit for bit;
        // the pairs were cut into slabs across z, enough of them to sweep several at once
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let (p, b) = shaken(7, [4, 4, 12]);
                // (a frictional lattice stalls the residual near 3e-6: the stagnation test)
                let mut pr = slab_params(nlgs::Order::Slabs, 0.4, 1e-4);
                pr.solver.criterion = nlgs::Criterion::Quad;
                let mut cd = Cd::new(p, b, pr);
                for _ in 0..5 {
                    let rep = cd.step(&crate::domain::Serial).unwrap();
                    assert!(rep.solve.converged, "{rep:?}");
                }
                let slabs = cd.contacts.slabs.clone().expect("a slab order");
                let r: Vec<[f64; 3]> = cd.contacts.iter().map(|e| e.2).collect();
                (cd.p.x.clone(), cd.p.v.clone(), cd.p.w.clone(), r, slabs)
            })
        };
        let one = run(1);
        assert_eq!(one.4.axis, Some(2));
        assert!(one.4.count() >= 8, "{} slabs", one.4.count());
        assert!(one.3.iter().filter(|r| r[0] > 0.0).count() > 100);
        for threads in [2, 3] {
            assert!(run(threads) == one, "{threads} threads gave other bits");
        }
    }

    #[test]
    fn the_slab_order_converges_to_the_velocities_of_the_list_order() {
        // frictionless (the end-of-step velocities are then unique: the minimum of a
        // strictly convex kinetic energy): one step of the shaken lattice solved to 1e-10
        // in either order ends with the same velocities, to 1e-9 of the largest speed
        let run = |order| {
            let (p, b) = shaken(3, [5, 5, 10]);
            let mut cd = Cd::new(p, b, slab_params(order, 0.0, 1e-10));
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
            (cd.p.v.clone(), rep.solve.sweeps)
        };
        let (list, n_list) = run(nlgs::Order::List);
        let (slabs, n_slabs) = run(nlgs::Order::Slabs);
        let vmax = list.iter().map(|v| v.norm()).fold(0.0, f64::max);
        let dmax = list
            .iter()
            .zip(&slabs)
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(vmax > 1e-3, "nothing moved");
        assert!(dmax < 1e-9 * vmax, "{dmax} against {vmax}");
        assert!(list != slabs, "the orders should differ in the last bits");
        // neither order takes more than twice the other's sweeps
        assert!(
            n_slabs < 2 * n_list && n_list < 2 * n_slabs,
            "{n_list} vs {n_slabs}"
        );
    }

    #[test]
    fn a_tall_column_and_a_size_ratio_of_ten_stay_stable() {
        // a column of 30 spheres on the floor, then a big sphere (radius 10 ×) resting on a
        // layer of 9 small ones: finite, admissible, carrying their weights
        let r = 0.5e-3;
        let mut p = Particles::default();
        for k in 0..30 {
            p.push(
                k + 1,
                r,
                2600.0,
                V3::new(3e-3, 3e-3, r + 2.0 * r * k as f64),
            );
        }
        let m = p.mass[0];
        let mut pr = params(1e-4);
        pr.solver.tolerance = 1e-6;
        pr.solver.max_sweeps = 100_000;
        let mut cd = Cd::new(p, walled([6e-3, 6e-3, 4e-2]), pr);
        for _ in 0..20 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "{rep:?}");
        }
        let floor = floor_force(&cd);
        assert!((floor - 30.0 * m * 9.81).abs() < 1e-4 * floor, "{floor}");
        assert!(cd.max_overlap() < 1e-9 * r);
        // size ratio 10: 9 small spheres in a square on the floor, the big one above the
        // middle one, touching it
        let (rs, rb) = (0.5e-3, 5e-3);
        let mut p = Particles::default();
        let mut id = 1;
        for y in 0..3 {
            for x in 0..3 {
                let c = |i: usize| 10e-3 + 2.0 * rs * (i as f64 - 1.0);
                p.push(id, rs, 2600.0, V3::new(c(x), c(y), rs));
                id += 1;
            }
        }
        p.push(id, rb, 2600.0, V3::new(10e-3, 10e-3, 2.0 * rs + rb));
        let weight: f64 = p.mass.iter().sum::<f64>() * 9.81;
        let mut cd = Cd::new(p, walled([2e-2, 2e-2, 3e-2]), pr);
        for _ in 0..200 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.residual.is_finite(), "{rep:?}");
            assert!(rep.max_overlap < 1e-3 * rs, "{rep:?}");
        }
        for (_, c, r) in cd.contacts.iter() {
            assert!(r.iter().all(|v| v.is_finite()));
            assert!(r[0] >= 0.0 && r[1].hypot(r[2]) <= c.mu() * r[0] * (1.0 + 1e-9) + 1e-18);
        }
        // the big sphere may roll off its small support; whatever it does, the floor never
        // carries more than the weight plus the impact of the fall
        let floor = floor_force(&cd);
        assert!(
            floor.is_finite() && floor > 0.0 && floor < 10.0 * weight,
            "{floor} vs {weight}"
        );
    }

    /// 64 spheres of radii 0.5 to 1 mm (size ratio 2) jittered on a loose lattice in a
    /// 9.6 mm cube (seeded).
    fn loose(seed: u64) -> Particles {
        jittered(seed, [4, 4, 4])
    }

    /// `n[0] × n[1] × n[2]` spheres of radii 0.5 to 1 mm jittered on a lattice of 2.4 mm
    /// (seeded).
    fn jittered(seed: u64, n: [usize; 3]) -> Particles {
        on_lattice(seed, n, |rng, i| {
            let r = 0.5e-3 + 0.5e-3 * rng.random::<f64>();
            let mut j =
                |k: usize| 1.2e-3 + 2.4e-3 * i[k] as f64 + 0.1e-3 * (rng.random::<f64>() - 0.5);
            (r, V3::new(j(0), j(1), j(2)), V3::zeros())
        })
    }

    /// One sphere (density 2600) per site of an `n[0] × n[1] × n[2]` lattice, ids in the
    /// order x fastest, then y, then z; `site` gives its radius, centre and velocity from the
    /// lattice index and the generator (seeded).
    fn on_lattice(
        seed: u64,
        n: [usize; 3],
        mut site: impl FnMut(&mut Pcg64, [usize; 3]) -> (f64, V3, V3),
    ) -> Particles {
        let mut rng = Pcg64::seed_from_u64(seed);
        let mut p = Particles::default();
        let mut id = 1;
        for z in 0..n[2] {
            for y in 0..n[1] {
                for x in 0..n[0] {
                    let (r, c, v) = site(&mut rng, [x, y, z]);
                    p.push(id, r, 2600.0, c);
                    *p.v.last_mut().unwrap() = v;
                    id += 1;
                }
            }
        }
        p
    }

    /// The overlap correction of the inputs' defaults for spheres of smallest diameter `d`:
    /// what exceeds 2e-4 d is pushed out, at most at the bound 1e-3 d per 50 steps.
    fn corrected(mut pr: Params, d: f64) -> Params {
        pr.push_out = 1.0;
        pr.slop = 2e-4 * d;
        pr.recovery = 1e-3 * d / (50.0 * pr.dt);
        pr
    }

    #[test]
    fn a_wall_contact_at_rest_does_not_oscillate_and_an_overlap_leaves_at_the_capped_speed() {
        // one sphere between the floor and a stress-controlled lid (x, y periodic, no
        // gravity), both overlapping it by 1e-3 d: the correction pushes them apart at the
        // capped speed until the overlaps are the allowed one, then nothing moves and the
        // lid's force is p A at every step
        let (r, d) = (1e-3, 2e-3);
        let mut p = Particles::default();
        p.push(1, r, 2600.0, V3::new(4e-3, 4e-3, r - 1e-3 * d));
        let mut pr = corrected(params(1e-4), d);
        pr.gravity = V3::zeros();
        pr.mu_wall = 0.0;
        pr.solver.tolerance = 1e-10;
        let sbox = SimBox {
            lo: V3::zeros(),
            hi: V3::new(8e-3, 8e-3, 2.0 * r - 2e-3 * d),
            periodic: [true, true, false],
        };
        let mut cd = Cd::new(p, sbox, pr);
        cd.set_walls(Some(100.0), 10.0 * cd.p.mass[0]);
        let mut height = cd.sbox.len()[2];
        let mut speeds = Vec::new();
        for step in 0..2000 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "step {step}: {rep:?}");
            let h = cd.sbox.len()[2];
            let rate = (h - height) / pr.dt;
            height = h;
            // the two overlaps leave at most at the capped speed each
            assert!(
                rate >= -1e-12 && rate <= 2.0 * pr.recovery * (1.0 + 1e-9),
                "step {step}: the box grows at {rate} m/s, cap {}",
                pr.recovery
            );
            speeds.push(rate);
            assert!(
                rep.max_overlap < 1e-3 * d * (1.0 + 1e-9),
                "step {step}: {rep:?}"
            );
        }
        // at rest: the overlaps are the allowed one, the lid carries p A at every one of the
        // last 1000 steps and does not move
        assert!(
            (cd.max_overlap() - pr.slop).abs() < 1e-6 * pr.slop,
            "{}",
            cd.max_overlap()
        );
        assert!(
            speeds[1000..].iter().all(|v| v.abs() < 1e-12),
            "{:?}",
            &speeds[1000..1010]
        );
        let lid = cd.walls.stress(&cd.sbox, 5);
        assert!((lid - 100.0).abs() < 1e-6, "lid stress {lid}");
        assert!(
            cd.walls.vel.iter().all(|v| v.abs() < 1e-12),
            "{:?}",
            cd.walls.vel
        );
    }

    #[test]
    fn a_wall_reaches_the_sphere_at_the_capped_speed_and_its_stress_overshoots_by_the_cap() {
        // one sphere between two stress-controlled walls (x, y periodic, no gravity), far
        // from both: the walls accelerate under 100 Pa up to K steps of the pressure's push
        // p A dt / M and no faster, then stop on the sphere: the momentum M v and the push
        // bound the stress of the impact by (K + 1) p (the anticipated gap may spread it over
        // two steps), and it is p once at rest
        let (r, k) = (1e-3, 5.0);
        let mut p = Particles::default();
        p.push(1, r, 2600.0, V3::new(4e-3, 4e-3, 3e-3));
        let mut pr = corrected(params(2e-4), 2.0 * r);
        pr.gravity = V3::zeros();
        pr.mu_wall = 0.0;
        pr.solver.tolerance = 1e-10;
        let sbox = SimBox {
            lo: V3::zeros(),
            hi: V3::new(8e-3, 8e-3, 6e-3),
            periodic: [true, true, false],
        };
        let mut cd = Cd::new(p, sbox, pr);
        let mass = 20.0 * cd.p.mass[0];
        cd.set_walls(Some(100.0), mass);
        cd.wall_overshoot = k;
        let cap = k * pr.dt * 100.0 * Walls::area(&cd.sbox, 4) / mass;
        let (mut peak, mut fastest) = (0.0f64, 0.0f64);
        for step in 0..1000 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.converged, "step {step}: {rep:?}");
            fastest = fastest
                .max(cd.walls.vel[4].abs())
                .max(cd.walls.vel[5].abs());
            peak = peak.max(cd.walls.stress(&cd.sbox, 4));
        }
        assert!(fastest <= cap * (1.0 + 1e-12), "{fastest} > cap {cap}");
        assert!(
            fastest >= cap * (1.0 - 1e-12),
            "the walls never reached the cap: {fastest}"
        );
        assert!(
            peak <= (k + 1.0) * 100.0 * (1.0 + 1e-6) && peak >= 0.5 * k * 100.0,
            "peak wall stress {peak} Pa, expected about {} Pa",
            (k + 1.0) * 100.0
        );
        assert!((cd.walls.stress(&cd.sbox, 4) - 100.0).abs() < 1e-6);
        assert!(
            cd.walls.vel.iter().all(|v| v.abs() < 1e-12),
            "{:?}",
            cd.walls.vel
        );
    }

    #[test]
    fn a_step_whose_solve_reaches_the_cap_is_redone_in_halves_and_counts_once() {
        // a loose pile falling on the floor with one sweep per solve: a solve that has
        // contacts reaches the cap unless one sweep solves it, so such a step is redone in
        // halves, each halved again in the same case, down to dt / 4 (its sweeps summed),
        // and still counts as one step of dt; the impulses it
        // leaves are those of a step of dt (the floor's force is the same whether read with
        // the sub-step's impulses over its dt or with the step's over dt)
        let mut pr = params(2e-4);
        pr.solver = Settings::residual(1e-12, 1, 1);
        let mut a = Cd::new(loose(5), walled([9.6e-3, 9.6e-3, 20e-3]), pr);
        a.max_halvings = 2;
        let mut b = a.clone();
        b.max_halvings = 0;
        let (mut halved, mut sweeps) = (0, 0);
        for step in 1..=400u64 {
            let ra = a.step(&crate::domain::Serial).unwrap();
            let rb = b.step(&crate::domain::Serial).unwrap();
            assert_eq!(a.step, step);
            assert_eq!(a.time.to_bits(), b.time.to_bits(), "step {step}");
            assert_eq!(rb.substeps, 1);
            if a.contacts.is_empty() && ra.substeps == 1 {
                continue;
            }
            if ra.substeps > 1 {
                // the first solve, and one per sub-step and per halved half's solve:
                // 1 + 2 + 4 sweeps at most
                assert!((2..=4).contains(&ra.substeps), "step {step}: {ra:?}");
                assert!(
                    ra.solve.sweeps as u32 >= 1 + ra.substeps && ra.solve.sweeps <= 7,
                    "step {step}: {ra:?}"
                );
                halved += 1;
            }
            sweeps += ra.solve.sweeps;
            // the floor's force: the last sub-step's (its impulses over its dt) is the one
            // the step's impulses give over the step's dt
            let f = floor_force(&a);
            assert!(
                (f - a.walls.force[4]).abs() <= 1e-12 * f.abs(),
                "step {step}: {f} vs {}",
                a.walls.force[4]
            );
        }
        assert!(halved > 50, "{halved} steps halved");
        assert_eq!(a.timers.sweeps as usize, sweeps);
        assert!(floor_force(&a) > 0.0, "the pile has reached the floor");
    }

    #[test]
    fn a_tall_column_under_heavy_walls_does_not_creep_into_overlaps() {
        // 3 × 3 × 12 jittered spheres (d 1 to 2 mm) in a tall box, compacted by six walls
        // under 100 Pa, each ten times as heavy as the sample, at most 2 cm/s: the largest
        // overlap stays bounded over the whole run and does not grow once the column is
        // compacted (at this size it does not creep without the correction either: the creep
        // of the paper-size samples is measured in docs/accuracy.md)
        let p = jittered(3, [3, 3, 12]);
        let mass: f64 = p.mass.iter().sum();
        let mut pr = corrected(params(2e-4), 1e-3);
        pr.gravity = V3::zeros();
        pr.mu_wall = 0.0;
        pr.solver.tolerance = 1e-4;
        pr.solver.max_sweeps = 5_000;
        let mut cd = Cd::new(p, walled([7.2e-3, 7.2e-3, 28.8e-3]), pr);
        cd.set_walls(Some(100.0), 10.0 * mass);
        // a slow compaction: the pressure moves a wall at 2 cm/s at most
        cd.wall_max_speed = 0.02;
        let v0 = cd.sbox.volume();
        let mut worst = [0.0f64; 2];
        for step in 0..2000 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            assert!(rep.solve.residual.is_finite(), "step {step}: {rep:?}");
            let half = (step >= 1000) as usize;
            worst[half] = worst[half].max(rep.max_overlap);
        }
        assert!(cd.sbox.volume() < 0.6 * v0, "the box did not shrink");
        // bounded, and not growing: the impacts of the first half leave overlaps of the order
        // of the solver's tolerance, which are pushed out; the second half's largest overlap
        // is no larger than the allowed one plus what one step adds
        assert!(worst[0] < 2e-3 * 1e-3, "first half: {worst:?}");
        assert!(
            worst[1] < 1.5 * pr.slop,
            "second half: {worst:?}, allowed {}",
            pr.slop
        );
    }

    #[test]
    fn stress_controlled_walls_compact_a_loose_assembly_to_their_pressure() {
        // no gravity; six frictionless walls under 100 Pa (so that the wall stress is the
        // sample's), each as heavy as the particles together
        let p = loose(5);
        let mass: f64 = p.mass.iter().sum();
        let mut pr = params(1e-4);
        pr.gravity = V3::zeros();
        pr.mu_wall = 0.0;
        pr.solver.tolerance = 1e-6;
        pr.solver.max_sweeps = 5_000;
        let mut cd = Cd::new(p, walled([9.6e-3; 3]), pr);
        cd.set_walls(Some(100.0), mass);
        let v0 = cd.sbox.volume();
        let mut steps = 0;
        let settled = loop {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            steps += 1;
            let err = (0..6)
                .map(|w| (cd.walls.stress(&cd.sbox, w) - 100.0).abs() / 100.0)
                .fold(0.0, f64::max);
            // the box no longer deforms (the rate of change of its lengths: a rigid drift of
            // the whole sample between frictionless walls never dies out, nor does a free
            // rattler without gravity, so neither speeds nor kinetic energy are criteria);
            // a solve to a tolerance leaves a creep of about 1e-6 m/s at 1e-6 (ε̇ ~ 1e-4 1/s,
            // an inertial number ε̇ <d> √(ρ/p) ~ 5e-7)
            let v = cd.walls.vel;
            let rate = (0..3)
                .map(|k| (v[2 * k] + v[2 * k + 1]).abs())
                .fold(0.0, f64::max);
            if rep.solve.converged && err < 1e-4 && rate < 2e-6 {
                break true;
            }
            if steps >= 20_000 {
                break false;
            }
        };
        assert!(settled, "not static after {steps} steps");
        assert!(cd.sbox.volume() < 0.8 * v0, "the box did not shrink");
        assert!(cd.max_overlap() < 1e-3 * 0.5e-3);
        let vs: f64 =
            cd.p.radius
                .iter()
                .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
                .sum();
        let nu = vs / cd.sbox.volume();
        assert!(nu > 0.45 && nu < 0.7, "solid fraction {nu}");
        // the state file's view, analysed: static, so the particle stresses add up to the
        // wall stress, and every force is compressive
        let st = cd.state("", "compaction", true, &crate::domain::Serial);
        assert_eq!(st.meta.method, "cd");
        let a = crate::analysis::analyze(
            crate::analysis::Sample::from_state(st, std::path::Path::new("cd.h5"), "CD").unwrap(),
        );
        let s = &a.summary;
        for ax in 0..3 {
            let w = s.stress.wall_stress[ax].unwrap();
            assert!((w - 100.0).abs() < 0.2, "axis {ax}: wall stress {w}");
            let d = s.stress.relative_difference[ax].unwrap();
            assert!(d.abs() < 1e-3, "axis {ax}: Σ V σ / V off by {d}");
        }
        assert_eq!(s.forces.tensile, 0);
        assert!(
            s.coordination.z > 1.0 && s.coordination.wall_contacts > 0,
            "z = {}",
            s.coordination.z
        );
    }

    #[test]
    fn a_loose_polydisperse_assembly_falls_and_settles_without_overlap() {
        // the loose assembly, 1 mm higher, falling into a box under gravity
        let mut p = loose(11);
        for x in p.x.iter_mut() {
            x.z += 1e-3;
        }
        let weight: f64 = p.mass.iter().sum::<f64>() * 9.81;
        let mut pr = params(2e-4);
        pr.solver.tolerance = 1e-5;
        pr.solver.max_sweeps = 2_000;
        pr.alert = 5e-5;
        let mut cd = Cd::new(p, walled([9.6e-3, 9.6e-3, 2e-2]), pr);
        let mut worst = 0.0f64;
        for _ in 0..1500 {
            let rep = cd.step(&crate::domain::Serial).unwrap();
            worst = worst.max(rep.max_overlap);
            assert!(cd.p.v.iter().all(|v| v.iter().all(|c| c.is_finite())));
        }
        // no sphere left the box, overlaps stay within a tiny fraction of a radius
        for (x, r) in cd.p.x.iter().zip(&cd.p.radius) {
            for k in 0..3 {
                assert!(
                    x[k] >= r - 1e-6 && x[k] <= cd.sbox.hi[k] - r + 1e-6,
                    "{x:?}"
                );
            }
        }
        assert!(worst < 1e-2 * 0.5e-3, "largest overlap {worst}");
        // at rest: the floor carries the weight, the kinetic energy is gone
        let ke: f64 = (0..cd.p.len())
            .map(|i| 0.5 * cd.p.mass[i] * cd.p.v[i].norm_squared())
            .sum();
        // (against the potential energy of lifting the assembly by one mean diameter)
        assert!(ke < 1e-4 * weight * 1.5e-3, "kinetic energy {ke}");
        let floor = floor_force(&cd);
        assert!(
            (floor - weight).abs() < 0.02 * weight,
            "{floor} vs {weight}"
        );
    }
}
