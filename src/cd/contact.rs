//! The contacts of a CD step, one Vec per kind (as rapier keeps its constraints): each kind
//! knows its bodies, its local frame and lever arms, its Delassus block and how to solve its
//! local problem, so that a solver loop handles one kind with no per-contact dispatch.
//!
//! - [`SphereSphere`]: two spheres; the contact point lies on the line of centres, the lever
//!   arms are along the normal, and the Delassus block is diagonal and isotropic in the
//!   tangent plane: the local problem has the exact closed-form solution of `local`;
//! - [`SphereWall`]: a sphere against a wall, a rigid plane that moves along its normal only
//!   (its inverse mass 0 when fixed): one body with a rotation, the same diagonal block.
//!
//! A general contact (two polyhedra: a full 3×3 block, lever arms off the normal) is a kind of
//! its own: an implementation of [`Kind`] with its own `Block` and local solver, a Vec in
//! [`ContactSet`], and its arms in the two `match`es over [`KindId`].
//!
//! **Keys and order.** Every contact has a key `(id a, id b or wall id, feature)`: the
//! particles' ids, so that it is the same on every rank and across steps (the warm start
//! finds last step's impulse by it), and the feature of the shape pair (0 for the pairs with
//! one contact point). The Gauss–Seidel sweep visits the contacts of all kinds in key order,
//! as runs of consecutive contacts of one kind ([`ContactSet::runs`]): the order a contact
//! list sorted by key would give, whatever the kinds.

use super::local;
use super::nlgs::{Access, Bodies};
use crate::domain::History;
use crate::particles::V3;

/// A contact's key: (id of a, id of b or the wall's id, feature).
pub type Key = (u64, u64, u32);

/// The local velocity `[u_n + bias, u_t1, u_t2]` of a contact and what changes it.
pub trait Kind: Copy + Send + Sync + std::fmt::Debug {
    /// The contact's Delassus block (or what the local solver needs of it).
    type Block: Copy + Send + Sync + Default + std::fmt::Debug;
    /// The block on `bodies`.
    fn block(&self, bodies: &Bodies<'_>) -> Self::Block;
    /// The local velocity of b relative to a at the contact point, its normal part with the
    /// anticipated gap (`u_n + bias`).
    fn local_velocity<A: Access>(&self, vel: &A) -> [f64; 3];
    /// The velocity without the contact's impulse `r`: `q = u − W r`.
    fn without(&self, u: [f64; 3], r: [f64; 3], w: &Self::Block) -> [f64; 3];
    /// The exact (or converged) solution of the local problem for `q`; `old` is the
    /// contact's current impulse (where an iterated local solve starts).
    fn solve(&self, q: [f64; 3], w: &Self::Block, old: [f64; 3]) -> [f64; 3];
    /// The local velocity a unit impulse along each local axis causes at the contact, the
    /// diagonal of its block (`[w_n, w_t, w_t]`): what the stagnation criteria weigh an
    /// impulse by.
    fn velocity_per_impulse(w: &Self::Block) -> [f64; 3];
    /// Applies the impulse change `dr` (local frame) to the bodies' velocities.
    fn apply<A: Access>(&self, bodies: &Bodies<'_>, vel: &mut A, dr: [f64; 3]);
    /// The friction coefficient.
    fn mu(&self) -> f64;
    /// The first body.
    fn a(&self) -> u32;
    /// The normal, from a to b.
    fn normal(&self) -> V3;
    /// The two tangents.
    fn tangents(&self) -> (V3, V3);
    /// The branch vector: from a's centre through the contact point to b's centre (to the
    /// wall's surface for a wall): what the virial of the contact force sums.
    fn branch(&self) -> V3;
}

/// The accessors every kind has the same way (its fields `mu`, `a`, `n`, `t1`, `t2`).
macro_rules! frame_accessors {
    () => {
        fn mu(&self) -> f64 {
            self.mu
        }
        fn a(&self) -> u32 {
            self.a
        }
        fn normal(&self) -> V3 {
            self.n
        }
        fn tangents(&self) -> (V3, V3) {
            (self.t1, self.t2)
        }
    };
}

/// The inverse diagonal of an isotropic diagonal Delassus block, `1/w_n`, `1/w_t`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Diagonal {
    /// 1/w_n.
    pub inv_wn: f64,
    /// 1/w_t.
    pub inv_wt: f64,
}

#[inline(always)]
fn diagonal_of(w: &Diagonal) -> [f64; 3] {
    let wt = 1.0 / w.inv_wt;
    [1.0 / w.inv_wn, wt, wt]
}

#[inline(always)]
fn without_diagonal(u: [f64; 3], r: [f64; 3], w: &Diagonal) -> [f64; 3] {
    [
        u[0] - r[0] / w.inv_wn,
        u[1] - r[1] / w.inv_wt,
        u[2] - r[2] / w.inv_wt,
    ]
}

/// A contact between two spheres a and b (indices into the bodies): the local frame (n from
/// a to b, t1, t2), the distances from each centre to the contact point along n, the
/// friction, and the normal-velocity bias (the anticipated gap over the step, or 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereSphere {
    /// First body.
    pub a: u32,
    /// Second body.
    pub b: u32,
    /// Normal, from a to b.
    pub n: V3,
    /// First tangent.
    pub t1: V3,
    /// Second tangent.
    pub t2: V3,
    /// Distance from a's centre to the contact point (along +n).
    pub arm_a: f64,
    /// Distance from b's centre to the contact point (along −n).
    pub arm_b: f64,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// Added to the normal velocity in the Signorini condition (`u_n + bias ≥ 0`).
    pub bias: f64,
}

impl SphereSphere {
    /// A contact with tangents built from n.
    pub fn new(a: u32, b: u32, n: V3, arm_a: f64, arm_b: f64, mu: f64, bias: f64) -> Self {
        let (t1, t2) = tangents(&n);
        SphereSphere {
            a,
            b,
            n,
            t1,
            t2,
            arm_a,
            arm_b,
            mu,
            bias,
        }
    }

    /// The lever arm from a's centre to the contact point.
    #[inline(always)]
    pub fn lever_a(&self) -> V3 {
        self.n * self.arm_a
    }

    /// The lever arm from b's centre to the contact point.
    #[inline(always)]
    pub fn lever_b(&self) -> V3 {
        self.n * -self.arm_b
    }
}

impl Kind for SphereSphere {
    type Block = Diagonal;

    #[inline(always)]
    fn block(&self, bodies: &Bodies<'_>) -> Diagonal {
        let (a, b) = (self.a as usize, self.b as usize);
        let (ka, kb) = (bodies.share(a), bodies.share(b));
        let (ma, ia) = (bodies.inv_mass[a] * ka, bodies.inv_inertia[a] * ka);
        let (mb, ib) = (bodies.inv_mass[b] * kb, bodies.inv_inertia[b] * kb);
        let wn = ma + mb;
        let wt = ma + mb + self.arm_a * self.arm_a * ia + self.arm_b * self.arm_b * ib;
        Diagonal {
            inv_wn: 1.0 / wn,
            inv_wt: 1.0 / wt,
        }
    }

    #[inline(always)]
    fn local_velocity<A: Access>(&self, vel: &A) -> [f64; 3] {
        let (a, b) = (self.a as usize, self.b as usize);
        let pa = vel.v(a) + vel.w(a).cross(&self.lever_a());
        let pb = vel.v(b) + vel.w(b).cross(&self.lever_b());
        let u = pb - pa;
        [u.dot(&self.n) + self.bias, u.dot(&self.t1), u.dot(&self.t2)]
    }

    #[inline(always)]
    fn without(&self, u: [f64; 3], r: [f64; 3], w: &Diagonal) -> [f64; 3] {
        without_diagonal(u, r, w)
    }

    #[inline(always)]
    fn velocity_per_impulse(w: &Diagonal) -> [f64; 3] {
        diagonal_of(w)
    }

    #[inline(always)]
    fn solve(&self, q: [f64; 3], w: &Diagonal, _old: [f64; 3]) -> [f64; 3] {
        local::solve(q, w.inv_wn, w.inv_wt, self.mu)
    }

    #[inline(always)]
    fn apply<A: Access>(&self, bodies: &Bodies<'_>, vel: &mut A, dr: [f64; 3]) {
        let p = self.n * dr[0] + self.t1 * dr[1] + self.t2 * dr[2]; // on b; −p on a
        let (a, b) = (self.a as usize, self.b as usize);
        vel.sub(
            a,
            p * (bodies.inv_mass[a] * bodies.share(a)),
            self.lever_a().cross(&p) * (bodies.inv_inertia[a] * bodies.share(a)),
        );
        vel.add(
            b,
            p * (bodies.inv_mass[b] * bodies.share(b)),
            self.lever_b().cross(&p) * (bodies.inv_inertia[b] * bodies.share(b)),
        );
    }

    frame_accessors!();
    fn branch(&self) -> V3 {
        self.n * (self.arm_a + self.arm_b)
    }
}

/// A contact between sphere a and wall `wall` (0 x lo, 1 x hi, ..., 5 z hi): a rigid plane
/// that moves along its normal only, with the inverse mass `Bodies::wall_inv_mass[wall]` (0:
/// fixed) and the velocity `Velocities::wall[wall]` along its outward normal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphereWall {
    /// The sphere.
    pub a: u32,
    /// The wall.
    pub wall: u32,
    /// Normal, from the sphere to the wall.
    pub n: V3,
    /// First tangent.
    pub t1: V3,
    /// Second tangent.
    pub t2: V3,
    /// Distance from the sphere's centre to the contact point on the wall (along +n).
    pub arm: f64,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// Added to the normal velocity in the Signorini condition.
    pub bias: f64,
}

impl SphereWall {
    /// A contact with tangents built from n.
    pub fn new(a: u32, wall: usize, n: V3, arm: f64, mu: f64, bias: f64) -> Self {
        let (t1, t2) = tangents(&n);
        SphereWall {
            a,
            wall: wall as u32,
            n,
            t1,
            t2,
            arm,
            mu,
            bias,
        }
    }

    /// The lever arm from the sphere's centre to the contact point.
    #[inline(always)]
    pub fn lever_a(&self) -> V3 {
        self.n * self.arm
    }
}

impl Kind for SphereWall {
    type Block = Diagonal;

    #[inline(always)]
    fn block(&self, bodies: &Bodies<'_>) -> Diagonal {
        let a = self.a as usize;
        let ka = bodies.share(a);
        let (ma, ia) = (bodies.inv_mass[a] * ka, bodies.inv_inertia[a] * ka);
        // a wall moves along its normal only: no inverse mass across it, no rotation
        let w = self.wall as usize;
        let wn = ma + bodies.wall_inv_mass[w] * bodies.wall_ranks[w].max(1.0);
        let wt = ma + self.arm * self.arm * ia;
        Diagonal {
            inv_wn: 1.0 / wn,
            inv_wt: 1.0 / wt,
        }
    }

    #[inline(always)]
    fn local_velocity<A: Access>(&self, vel: &A) -> [f64; 3] {
        let a = self.a as usize;
        let pa = vel.v(a) + vel.w(a).cross(&self.lever_a());
        let pb = self.n * vel.wall(self.wall as usize);
        let u = pb - pa;
        [u.dot(&self.n) + self.bias, u.dot(&self.t1), u.dot(&self.t2)]
    }

    #[inline(always)]
    fn without(&self, u: [f64; 3], r: [f64; 3], w: &Diagonal) -> [f64; 3] {
        without_diagonal(u, r, w)
    }

    #[inline(always)]
    fn velocity_per_impulse(w: &Diagonal) -> [f64; 3] {
        diagonal_of(w)
    }

    #[inline(always)]
    fn solve(&self, q: [f64; 3], w: &Diagonal, _old: [f64; 3]) -> [f64; 3] {
        local::solve(q, w.inv_wn, w.inv_wt, self.mu)
    }

    #[inline(always)]
    fn apply<A: Access>(&self, bodies: &Bodies<'_>, vel: &mut A, dr: [f64; 3]) {
        let p = self.n * dr[0] + self.t1 * dr[1] + self.t2 * dr[2]; // on the wall; −p on a
        let a = self.a as usize;
        vel.sub(
            a,
            p * (bodies.inv_mass[a] * bodies.share(a)),
            self.lever_a().cross(&p) * (bodies.inv_inertia[a] * bodies.share(a)),
        );
        let w = self.wall as usize;
        vel.add_wall(w, dr[0] * bodies.wall_inv_mass[w]);
    }

    frame_accessors!();
    fn branch(&self) -> V3 {
        self.n * self.arm
    }
}

/// A general contact point (a polyhedron with a polyhedron or a wall): lever arms off the
/// normal, so a normal impulse turns the bodies and the Delassus block is full
/// ([`local::Full`], solved by [`local::solve_full`]). The second body is a particle, or
/// a wall (`wall`: then `b` is the wall's number, a plane moving along its normal only, as
/// for [`SphereWall`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    /// First body.
    pub a: u32,
    /// Second body: a particle, or the wall's number when `wall`.
    pub b: u32,
    /// Whether the second body is a wall.
    pub wall: bool,
    /// What the two bodies touch by (the manifold's kind: 1 vertex, 2 edge, 3 face).
    pub touch: u8,
    /// Normal, from a to b.
    pub n: V3,
    /// First tangent.
    pub t1: V3,
    /// Second tangent.
    pub t2: V3,
    /// From a's centre to the point.
    pub la: V3,
    /// From b's centre to the point (0 for a wall).
    pub lb: V3,
    /// Coulomb friction coefficient.
    pub mu: f64,
    /// Added to the normal velocity in the Signorini condition.
    pub bias: f64,
    /// The gap at detection, m.
    pub gap: f64,
    /// The normal relative velocity at detection (start of the step), m/s.
    pub un: f64,
    /// A guard: a point of an axis other than the pair's best one (`poly_poly::
    /// contact_guarded`). Its gap is a separation along that axis, not the pair's: it is not
    /// pushed out (a negative gap counts as 0: the axis may not close further) and is not
    /// an overlap of the pair.
    pub guard: bool,
}

impl Point {
    /// A contact with tangents built from n.
    #[allow(clippy::too_many_arguments)]
    pub fn new(a: u32, b: u32, wall: bool, touch: u8, n: V3, la: V3, lb: V3, mu: f64) -> Self {
        let (t1, t2) = tangents(&n);
        Point {
            a,
            b,
            wall,
            touch,
            n,
            t1,
            t2,
            la,
            lb,
            mu,
            bias: 0.0,
            gap: 0.0,
            un: 0.0,
            guard: false,
        }
    }

    /// The body-to-point part of a block in the lab frame, `(1/m) 1 − [l]× J⁻¹ [l]×`, times
    /// the body's share.
    #[inline(always)]
    fn body_part(bodies: &Bodies<'_>, i: usize, l: &V3) -> nalgebra::Matrix3<f64> {
        let k = bodies.share(i);
        let j = bodies.inv_tensor(i);
        let lx = l.cross_matrix();
        (nalgebra::Matrix3::identity() * bodies.inv_mass[i] - lx * j * lx) * k
    }
}

impl Kind for Point {
    type Block = local::Full;

    #[inline]
    fn block(&self, bodies: &Bodies<'_>) -> local::Full {
        let mut k = Self::body_part(bodies, self.a as usize, &self.la);
        let frame = nalgebra::Matrix3::from_columns(&[self.n, self.t1, self.t2]);
        if self.wall {
            let w = self.b as usize;
            let m = bodies.wall_inv_mass[w] * bodies.wall_ranks[w].max(1.0);
            k += self.n * self.n.transpose() * m;
        } else {
            k += Self::body_part(bodies, self.b as usize, &self.lb);
        }
        let w = frame.transpose() * k * frame;
        // (symmetric to round-off: made exactly so)
        let sym = |i: usize, j: usize| 0.5 * (w[(i, j)] + w[(j, i)]);
        local::Full::new(std::array::from_fn(|i| std::array::from_fn(|j| sym(i, j))))
    }

    #[inline(always)]
    fn local_velocity<A: Access>(&self, vel: &A) -> [f64; 3] {
        let a = self.a as usize;
        let pa = vel.v(a) + vel.w(a).cross(&self.la);
        let pb = if self.wall {
            self.n * vel.wall(self.b as usize)
        } else {
            let b = self.b as usize;
            vel.v(b) + vel.w(b).cross(&self.lb)
        };
        let u = pb - pa;
        [u.dot(&self.n) + self.bias, u.dot(&self.t1), u.dot(&self.t2)]
    }

    #[inline(always)]
    fn without(&self, u: [f64; 3], r: [f64; 3], w: &local::Full) -> [f64; 3] {
        let wr = w.times(r);
        [u[0] - wr[0], u[1] - wr[1], u[2] - wr[2]]
    }

    #[inline(always)]
    fn velocity_per_impulse(w: &local::Full) -> [f64; 3] {
        [w.w[0][0], w.w[1][1], w.w[2][2]]
    }

    #[inline(always)]
    fn solve(&self, q: [f64; 3], w: &local::Full, old: [f64; 3]) -> [f64; 3] {
        local::solve_full(q, w, self.mu, old)
    }

    #[inline(always)]
    fn apply<A: Access>(&self, bodies: &Bodies<'_>, vel: &mut A, dr: [f64; 3]) {
        let p = self.n * dr[0] + self.t1 * dr[1] + self.t2 * dr[2]; // on b; −p on a
        let a = self.a as usize;
        vel.sub(
            a,
            p * (bodies.inv_mass[a] * bodies.share(a)),
            bodies.inv_tensor(a) * self.la.cross(&p) * bodies.share(a),
        );
        if self.wall {
            let w = self.b as usize;
            vel.add_wall(w, dr[0] * bodies.wall_inv_mass[w]);
        } else {
            let b = self.b as usize;
            vel.add(
                b,
                p * (bodies.inv_mass[b] * bodies.share(b)),
                bodies.inv_tensor(b) * self.lb.cross(&p) * bodies.share(b),
            );
        }
    }

    frame_accessors!();
    fn branch(&self) -> V3 {
        self.la - self.lb
    }
}

pub use crate::geometry::tangents;

/// An impulse carried by its contact's ids to the particles' new owners (the warm start of
/// the next step, in halo messages and checkpoints): the feature of its key and the impulse.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Impulse {
    /// The feature of the contact's key.
    pub feature: u32,
    /// The impulse (local frame), N·s.
    pub r: V3,
}

impl Impulse {
    /// The impulse `r` of a contact with this feature.
    pub fn new(feature: u32, r: &[f64; 3]) -> Self {
        Impulse {
            feature,
            r: V3::new(r[0], r[1], r[2]),
        }
    }

    /// The impulse as the solver holds it.
    pub fn impulse(&self) -> [f64; 3] {
        [self.r.x, self.r.y, self.r.z]
    }
}

impl History for Impulse {
    const WORDS: usize = 4;
    fn encode(&self, out: &mut Vec<u64>) {
        out.push(self.feature as u64);
        self.r.encode(out);
    }
    fn decode(w: &[u64]) -> Self {
        Impulse {
            feature: w[0] as u32,
            r: V3::decode(&w[1..4]),
        }
    }
}

/// The contacts of one kind: the constraints, their keys and their impulses (local frame
/// n, t1, t2, N·s), index by index.
#[derive(Debug, Clone, PartialEq)]
pub struct Of<K> {
    /// The contacts.
    pub c: Vec<K>,
    /// Their keys, sorted.
    pub key: Vec<Key>,
    /// Their impulses.
    pub r: Vec<[f64; 3]>,
}

impl<K> Default for Of<K> {
    fn default() -> Self {
        Of {
            c: Vec::new(),
            key: Vec::new(),
            r: Vec::new(),
        }
    }
}

impl<K> Of<K> {
    /// From contacts with their keys, sorted by key, with no impulse yet.
    pub fn sorted(mut found: Vec<(Key, K)>) -> Self {
        let mut s = Of::default();
        s.refill(&mut found);
        s
    }

    /// Refills the set with `found` sorted by key (impulses 0), in the set's own memory;
    /// `found` is left empty, its memory kept for the next detection.
    pub fn refill(&mut self, found: &mut Vec<(Key, K)>) {
        found.sort_unstable_by_key(|e| e.0);
        self.key.clear();
        self.key.extend(found.iter().map(|e| e.0));
        self.r.clear();
        self.r.resize(found.len(), [0.0; 3]);
        self.c.clear();
        self.c.extend(found.drain(..).map(|e| e.1));
    }

    /// Number of contacts.
    pub fn len(&self) -> usize {
        self.c.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.c.is_empty()
    }
}

/// The kinds of contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KindId {
    /// [`SphereSphere`].
    Spheres,
    /// [`SphereWall`].
    Walls,
    /// [`Point`].
    Points,
}

/// Consecutive contacts of one kind in the sweep order: `kind`'s contacts `start..end`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// The kind.
    pub kind: KindId,
    /// First contact.
    pub start: u32,
    /// One past the last.
    pub end: u32,
}

impl Run {
    /// The run's range of contacts.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.start as usize..self.end as usize
    }
}

/// One contact of any kind, as the code that is not the solver sees it.
#[derive(Debug, Clone, Copy)]
pub enum AnyContact<'a> {
    /// Two spheres.
    Spheres(&'a SphereSphere),
    /// A sphere and a wall.
    Wall(&'a SphereWall),
    /// A general contact point (polyhedra).
    Point(&'a Point),
}

impl AnyContact<'_> {
    /// The first body.
    pub fn a(&self) -> u32 {
        match self {
            AnyContact::Spheres(c) => c.a,
            AnyContact::Wall(c) => c.a,
            AnyContact::Point(c) => c.a,
        }
    }

    /// The second body, a particle (None: a wall).
    pub fn b(&self) -> Option<u32> {
        match self {
            AnyContact::Spheres(c) => Some(c.b),
            AnyContact::Wall(_) => None,
            AnyContact::Point(c) => (!c.wall).then_some(c.b),
        }
    }

    /// The wall, if the second body is one.
    pub fn wall(&self) -> Option<usize> {
        match self {
            AnyContact::Spheres(_) => None,
            AnyContact::Wall(c) => Some(c.wall as usize),
            AnyContact::Point(c) => c.wall.then_some(c.b as usize),
        }
    }

    /// The normal, from a to b.
    pub fn normal(&self) -> V3 {
        match self {
            AnyContact::Spheres(c) => c.normal(),
            AnyContact::Wall(c) => c.normal(),
            AnyContact::Point(c) => c.normal(),
        }
    }

    /// The tangents.
    pub fn tangents(&self) -> (V3, V3) {
        match self {
            AnyContact::Spheres(c) => c.tangents(),
            AnyContact::Wall(c) => c.tangents(),
            AnyContact::Point(c) => c.tangents(),
        }
    }

    /// The friction coefficient.
    pub fn mu(&self) -> f64 {
        match self {
            AnyContact::Spheres(c) => c.mu,
            AnyContact::Wall(c) => c.mu,
            AnyContact::Point(c) => c.mu,
        }
    }

    /// The branch vector (see [`Kind::branch`]).
    pub fn branch(&self) -> V3 {
        match self {
            AnyContact::Spheres(c) => c.branch(),
            AnyContact::Wall(c) => c.branch(),
            AnyContact::Point(c) => c.branch(),
        }
    }
}

/// The contacts of a step: one Vec per kind, and the order the solver visits them in.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ContactSet {
    /// Sphere–sphere contacts.
    pub spheres: Of<SphereSphere>,
    /// Sphere–wall contacts.
    pub walls: Of<SphereWall>,
    /// General contact points (polyhedra, with each other and with walls).
    pub points: Of<Point>,
    /// The sweep's order: every contact once, in key order, as runs of one kind.
    pub runs: Vec<Run>,
    /// The slab order ([`Slabs`]), when the step asked for it (`cd.sweep = "slabs"`):
    /// then the sweep follows it instead of `runs`.
    pub slabs: Option<Slabs>,
}

/// The slab order of a sweep (`cd.sweep = "slabs"`): the sphere pairs cut into slabs across
/// one axis by their contact points, slabs `w` thick, `w` twice the longest lever arm (the
/// longest distance from a centre to one of its contact points), so that two slabs with one
/// slab between them touch no body in common. A sweep then visits the even slabs, then the
/// odd slabs, then the wall contacts (in key order); the slabs of one parity are
/// independent, and can be swept at once by as many threads as there are, giving the same
/// bits for any number of threads: each slab runs Gauss–Seidel on bodies no other slab of
/// its parity reads or writes.
///
/// Which axis: the one along which the contact points spread furthest, of those on which
/// the cut is valid (every body touched by the contacts of at most two neighbouring slabs:
/// checked, never assumed). Around a periodic axis the slabs wrap, an even number of them,
/// the first next to the last (a pair through a periodic image has its contact point
/// measured from its first body, so it would break a cut that did not wrap). With fewer
/// than three slabs, or no valid axis, every pair is in one slab (still the same order for
/// any number of threads).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Slabs {
    /// The sphere pairs (indices into [`ContactSet::spheres`]), slab by slab, each slab in
    /// key order.
    pub idx: Vec<u32>,
    /// Slab `s` holds `idx[start[s]..start[s + 1]]`.
    pub start: Vec<u32>,
    /// The axis cut (0: x), or `None` when every pair is in one slab.
    pub axis: Option<usize>,
}

impl Slabs {
    /// The slabs of the pairs `c` on bodies at `x` (every body a contact names); `periodic`:
    /// each axis's `(lo, length)` when it is periodic, the slabs then wrapping around it.
    pub fn new(c: &[SphereSphere], x: &[V3], periodic: [Option<(f64, f64)>; 3]) -> Self {
        let points: Vec<V3> = c.iter().map(|c| x[c.a as usize] + c.lever_a()).collect();
        let w = 2.0 * c.iter().fold(0.0f64, |m, c| m.max(c.arm_a).max(c.arm_b));
        let one = Slabs {
            idx: (0..c.len() as u32).collect(),
            start: vec![0, c.len() as u32],
            axis: None,
        };
        if !(w.is_finite() && w > 0.0) {
            return one;
        }
        let (mut lo, mut hi) = (V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY));
        for p in &points {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let mut axes = [0usize, 1, 2];
        axes.sort_by(|&i, &j| (hi[j] - lo[j]).total_cmp(&(hi[i] - lo[i])));
        let mut slab = vec![0u32; c.len()];
        const NONE: u32 = u32::MAX;
        let (mut first, mut second) = (Vec::new(), Vec::new());
        for axis in axes {
            // a periodic axis: an even number of slabs around it, slab 0 next to the last
            let (origin, width, n, ring) = match periodic[axis] {
                Some((o, len)) => {
                    let n = 2.0 * (len / w / 2.0).floor();
                    (o, len / n, n, true)
                }
                None => (
                    lo[axis],
                    w,
                    ((hi[axis] - lo[axis]) / w).floor() + 1.0,
                    false,
                ),
            };
            if !(n >= 3.0 && n < NONE as f64) {
                // (nothing to sweep at once)
                continue;
            }
            let n = n as u32;
            for (s, p) in slab.iter_mut().zip(&points) {
                let mut y = (p[axis] - origin) / width;
                if ring {
                    y = y.rem_euclid(n as f64);
                }
                *s = (y as u32).min(n - 1);
            }
            // valid when the contacts on each body lie in at most two neighbouring slabs
            let next = |s: u32, t: u32| s.abs_diff(t) == 1 || (ring && s.abs_diff(t) == n - 1);
            first.clear();
            first.resize(x.len(), NONE);
            second.clear();
            second.resize(x.len(), NONE);
            let valid = c.iter().zip(&slab).all(|(c, &s)| {
                [c.a as usize, c.b as usize].into_iter().all(|b| {
                    if first[b] == NONE || first[b] == s {
                        first[b] = s;
                        true
                    } else if second[b] == NONE && next(first[b], s) {
                        second[b] = s;
                        true
                    } else {
                        second[b] == s
                    }
                })
            });
            if valid {
                // a counting sort by slab keeps each slab in key order
                let mut start = vec![0u32; n as usize + 1];
                for &s in &slab {
                    start[s as usize + 1] += 1;
                }
                for s in 0..n as usize {
                    start[s + 1] += start[s];
                }
                let mut next = start.clone();
                let mut idx = vec![0u32; c.len()];
                for (k, &s) in slab.iter().enumerate() {
                    idx[next[s as usize] as usize] = k as u32;
                    next[s as usize] += 1;
                }
                return Slabs {
                    idx,
                    start,
                    axis: Some(axis),
                };
            }
        }
        one
    }

    /// True when the slabs follow the pairs' own order (`idx` is 0, 1, 2, …).
    pub fn in_place(&self) -> bool {
        self.idx.iter().enumerate().all(|(j, &k)| j == k as usize)
    }

    /// Number of slabs.
    pub fn count(&self) -> usize {
        self.start.len().saturating_sub(1)
    }

    /// The pairs of slab `s`.
    pub fn of(&self, s: usize) -> &[u32] {
        &self.idx[self.start[s] as usize..self.start[s + 1] as usize]
    }
}

impl ContactSet {
    /// The set of these contacts of each kind (each sorted by key), visited in key order.
    pub fn new(spheres: Of<SphereSphere>, walls: Of<SphereWall>) -> Self {
        let mut s = ContactSet {
            spheres,
            walls,
            points: Of::default(),
            runs: Vec::new(),
            slabs: None,
        };
        s.order();
        s
    }

    /// A set of general contact points only, each list sorted by key.
    pub fn of_points(points: Of<Point>) -> Self {
        let mut s = ContactSet {
            points,
            ..Default::default()
        };
        s.order();
        s
    }

    /// Sphere–sphere contacts only, in their order (tests and benchmarks).
    pub fn of_spheres(c: Vec<SphereSphere>) -> Self {
        let n = c.len();
        Self::new(
            Of {
                key: (0..n as u64).map(|k| (k, 0, 0)).collect(),
                r: vec![[0.0; 3]; n],
                c,
            },
            Of::default(),
        )
    }

    /// Refills the set with the contacts found of each kind (as [`ContactSet::new`]), in its
    /// own memory.
    pub fn refill(
        &mut self,
        spheres: &mut Vec<(Key, SphereSphere)>,
        walls: &mut Vec<(Key, SphereWall)>,
        points: &mut Vec<(Key, Point)>,
    ) {
        self.spheres.refill(spheres);
        self.walls.refill(walls);
        self.points.refill(points);
        self.order();
    }

    /// Sweeps in slab order from now on, until the next refill ([`Slabs`]).
    pub fn cut_into_slabs(&mut self, x: &[V3], periodic: [Option<(f64, f64)>; 3]) {
        self.slabs = Some(Slabs::new(&self.spheres.c, x, periodic));
    }

    /// The set rearranged for a sweep in slab order: its sphere pairs copied slab after
    /// slab (so that a slab's pairs are consecutive in memory, as the pairs of the key order
    /// are: gathered through [`Slabs::idx`], with their bodies' ids spread at random, the
    /// sweep ran at half the speed), then its wall contacts (moved out of `self`), visited in
    /// that order. [`ContactSet::put_back`] returns the impulses.
    pub fn in_slab_order(&mut self) -> ContactSet {
        let slabs = self.slabs.as_ref().expect("a slab order");
        let sp = &self.spheres;
        let spheres = Of {
            c: slabs.idx.iter().map(|&k| sp.c[k as usize]).collect(),
            key: slabs.idx.iter().map(|&k| sp.key[k as usize]).collect(),
            r: slabs.idx.iter().map(|&k| sp.r[k as usize]).collect(),
        };
        let walls = std::mem::take(&mut self.walls);
        let points = std::mem::take(&mut self.points);
        let (n, m, np) = (
            spheres.len() as u32,
            walls.len() as u32,
            points.len() as u32,
        );
        let runs = [
            (KindId::Spheres, n),
            (KindId::Walls, m),
            (KindId::Points, np),
        ]
        .into_iter()
        .filter(|e| e.1 > 0)
        .map(|(kind, end)| Run {
            kind,
            start: 0,
            end,
        })
        .collect();
        ContactSet {
            spheres,
            walls,
            points,
            runs,
            slabs: Some(Slabs {
                idx: (0..n).collect(),
                start: slabs.start.clone(),
                axis: slabs.axis,
            }),
        }
    }

    /// Takes back the impulses (and the wall contacts) of the set [`in_slab_order`] made.
    ///
    /// [`in_slab_order`]: ContactSet::in_slab_order
    pub fn put_back(&mut self, work: ContactSet) {
        let slabs = self.slabs.as_ref().expect("a slab order");
        for (j, &k) in slabs.idx.iter().enumerate() {
            self.spheres.r[k as usize] = work.spheres.r[j];
        }
        self.walls = work.walls;
        self.points = work.points;
    }

    /// Merges the kinds' key orders into runs.
    fn order(&mut self) {
        self.slabs = None;
        self.runs.clear();
        let keys: [&[Key]; 3] = [&self.spheres.key, &self.walls.key, &self.points.key];
        const KINDS: [KindId; 3] = [KindId::Spheres, KindId::Walls, KindId::Points];
        let mut at = [0usize; 3];
        // the next key of each kind (None: that kind is done)
        let next = |at: &[usize; 3], k: usize| keys[k].get(at[k]);
        // the kind whose next key is smallest, until all are done
        while let Some(kind) = (0..3)
            .filter(|&k| next(&at, k).is_some())
            .min_by_key(|&k| next(&at, k))
        {
            let start = at[kind];
            // its run goes on while its keys stay below every other kind's next key
            let bound = (0..3)
                .filter(|&k| k != kind)
                .filter_map(|k| next(&at, k))
                .min()
                .copied();
            while at[kind] < keys[kind].len() && bound.is_none_or(|b| keys[kind][at[kind]] < b) {
                at[kind] += 1;
            }
            self.runs.push(Run {
                kind: KINDS[kind],
                start: start as u32,
                end: at[kind] as u32,
            });
        }
    }

    /// Number of contacts.
    pub fn len(&self) -> usize {
        self.spheres.len() + self.walls.len() + self.points.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Every contact in key order: its key, the contact and its impulse.
    pub fn iter(&self) -> impl Iterator<Item = (Key, AnyContact<'_>, [f64; 3])> + '_ {
        self.runs.iter().flat_map(move |run| {
            run.range().map(move |k| match run.kind {
                KindId::Spheres => (
                    self.spheres.key[k],
                    AnyContact::Spheres(&self.spheres.c[k]),
                    self.spheres.r[k],
                ),
                KindId::Walls => (
                    self.walls.key[k],
                    AnyContact::Wall(&self.walls.c[k]),
                    self.walls.r[k],
                ),
                KindId::Points => (
                    self.points.key[k],
                    AnyContact::Point(&self.points.c[k]),
                    self.points.r[k],
                ),
            })
        })
    }

    /// The impulses that are not zero, by key, in key order (the next step's warm start).
    pub fn impulses(&self) -> Vec<(Key, [f64; 3])> {
        self.iter()
            .filter(|(_, _, r)| *r != [0.0; 3])
            .map(|(k, _, r)| (k, r))
            .collect()
    }

    /// Multiplies every impulse by `f`.
    pub fn scale_impulses(&mut self, f: f64) {
        let all = self.spheres.r.iter_mut().chain(self.walls.r.iter_mut());
        for r in all.chain(self.points.r.iter_mut()) {
            *r = r.map(|x| x * f);
        }
    }

    /// Sets each contact's impulse to the one its key has in `warm` (sorted by key), 0 when
    /// it has none.
    pub fn warm_start(&mut self, warm: &[(Key, [f64; 3])]) {
        let find = |key: &Key| {
            warm.binary_search_by_key(key, |e| e.0)
                .ok()
                .map_or([0.0; 3], |k| warm[k].1)
        };
        for (r, key) in self.spheres.r.iter_mut().zip(&self.spheres.key) {
            *r = find(key);
        }
        for (r, key) in self.walls.r.iter_mut().zip(&self.walls.key) {
            *r = find(key);
        }
        for (r, key) in self.points.r.iter_mut().zip(&self.points.key) {
            *r = find(key);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pairs closer than `alert` among spheres of radii 0.5 to 1 mm jittered on a
    /// lattice of 2 mm, `n` per axis (seeded), and their centres.
    fn pairs(seed: u64, n: [usize; 3], alert: f64) -> (Vec<SphereSphere>, Vec<V3>) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let (mut x, mut r) = (Vec::new(), Vec::new());
        for k in 0..n[0] * n[1] * n[2] {
            let i = [k % n[0], k / n[0] % n[1], k / (n[0] * n[1])];
            let mut j = |a: usize| 2e-3 * i[a] as f64 + 0.2e-3 * (rng.random::<f64>() - 0.5);
            x.push(V3::new(j(0), j(1), j(2)));
            r.push(0.5e-3 + 0.5e-3 * rng.random::<f64>());
        }
        let mut c = Vec::new();
        for a in 0..x.len() {
            for b in a + 1..x.len() {
                let d = x[b] - x[a];
                let gap = d.norm() - r[a] - r[b];
                if gap < alert {
                    let n = d / d.norm();
                    let (ra, rb) = (r[a] + gap / 2.0, r[b] + gap / 2.0);
                    c.push(SphereSphere::new(a as u32, b as u32, n, ra, rb, 0.4, 0.0));
                }
            }
        }
        (c, x)
    }

    #[test]
    fn slabs_of_one_parity_share_no_body_and_keep_the_key_order() {
        let (c, x) = pairs(4, [5, 6, 14], 0.3e-3);
        let s = Slabs::new(&c, &x, [None; 3]);
        // the longest spread is along z, cut into slabs about 2 mm thick
        assert_eq!(s.axis, Some(2));
        assert!(s.count() >= 10, "{} slabs", s.count());
        let mut seen = vec![0; c.len()];
        let mut slab_of_body = vec![Vec::new(); x.len()];
        for k in 0..s.count() {
            let of = s.of(k);
            assert!(
                of.windows(2).all(|w| w[0] < w[1]),
                "slab {k} not in key order"
            );
            for &i in of {
                seen[i as usize] += 1;
                let ci = &c[i as usize];
                for b in [ci.a, ci.b] {
                    slab_of_body[b as usize].push(k);
                }
            }
        }
        assert!(seen.iter().all(|&n| n == 1), "a pair missing or twice");
        for (b, slabs) in slab_of_body.iter().enumerate() {
            let (lo, hi) = (slabs.iter().min(), slabs.iter().max());
            if let (Some(lo), Some(hi)) = (lo, hi) {
                assert!(hi - lo <= 1, "body {b} in slabs {lo}..={hi}");
            }
        }
    }

    #[test]
    fn a_pair_across_a_periodic_boundary_puts_every_pair_in_one_slab() {
        // a row of 12 touching spheres along x, the last touching the first through a
        // periodic image: its contact point, measured from the first, lies beyond the
        // first, so the last sphere is touched at both ends of the row; no other axis
        // spreads, so no cut is valid unless the slabs wrap around the periodic axis
        let n = 12;
        let x: Vec<V3> = (0..n)
            .map(|i| V3::new(1.5e-3 + 2e-3 * i as f64, 0.0, 0.0))
            .collect();
        let mut c: Vec<SphereSphere> = (0..n - 1)
            .map(|i| SphereSphere::new(i, i + 1, V3::x(), 0.999e-3, 0.999e-3, 0.4, 0.0))
            .collect();
        // (arms a little short of the spacing: no contact point on a slab's edge)
        c.push(SphereSphere::new(
            0,
            n - 1,
            -V3::x(),
            0.999e-3,
            0.999e-3,
            0.4,
            0.0,
        ));
        let s = Slabs::new(&c, &x, [None; 3]);
        assert_eq!(s.axis, None);
        assert_eq!(s.count(), 1);
        assert_eq!(s.of(0), (0..n).collect::<Vec<u32>>().as_slice());
        // 12 slabs 2 mm thick around a periodic x of 24 mm: the first is next to the last
        let ring = Slabs::new(&c, &x, [Some((0.0, 24e-3)), None, None]);
        assert_eq!((ring.axis, ring.count()), (Some(0), 12));
        assert_eq!(ring.of(0), &[11]);
        // without the periodic pair the row is cut
        c.pop();
        assert_eq!(Slabs::new(&c, &x, [None; 3]).axis, Some(0));
    }

    #[test]
    fn the_runs_visit_every_contact_once_in_key_order() {
        let n = V3::z();
        let s = |k: Key| (k, SphereSphere::new(0, 1, n, 1.0, 1.0, 0.4, 0.0));
        let w = |k: Key| (k, SphereWall::new(0, 4, n, 1.0, 0.4, 0.0));
        let set = ContactSet::new(
            Of::sorted(vec![s((1, 2, 0)), s((1, 3, 0)), s((4, 5, 0)), s((7, 8, 0))]),
            Of::sorted(vec![w((1, u64::MAX - 4, 0)), w((9, u64::MAX, 0))]),
        );
        let keys: Vec<Key> = set.iter().map(|e| e.0).collect();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(keys, sorted);
        assert_eq!(keys.len(), 6);
        assert_eq!(set.runs.len(), 4);
        assert_eq!(
            set.runs[1],
            Run {
                kind: KindId::Walls,
                start: 0,
                end: 1
            }
        );
        // empty kinds, and no contacts at all
        assert_eq!(ContactSet::new(Of::default(), Of::default()).runs, vec![]);
        let only = ContactSet::of_spheres(vec![s((0, 0, 0)).1; 3]);
        assert_eq!(only.runs.len(), 1);
        assert_eq!(only.len(), 3);
    }
}
