//! What an MD checkpoint holds of the system, and how a system resumes from it.
//!
//! Everything the next step reads is saved bit for bit, by particle and contact ids, so
//! that a resumed run takes the same steps with the same bits as the run that was not
//! stopped, on any number of ranks:
//! - per particle: its saved columns (`io::h5::particle_table`: position, not wrapped,
//!   velocity, angular velocity, force and torque of the last step, which the first half kick
//!   reads, the held liquid of a wet scene), and its position at the last neighbour build
//!   (the next rebuild, and with it the liquid pass, comes at the same step);
//! - per pair with a history or in touch: the history words (tangential spring, bridge), the
//!   touch flag and the last force;
//! - per wall contact: history and last force;
//! - the walls (velocities, forces, contact counts, target, imposed speeds), the box, step,
//!   time, the wall travel since the last build, the liquid bookkeeping and the capillary
//!   law's state.
//!
//! The resumed lists are built from the current positions, reaching further by the largest
//! displacement since the last build (so that they hold every pair that can touch before the
//! next rebuild); pairs that do not touch add nothing to any sum, so the extra candidates
//! change no bit.

use super::{Carry, Md, PairHistory};
use crate::domain::{Comm, SimBox};
use crate::io::h5::{
    bits3, fbits, from_bits3, particle_table, read_particle_table, scalar, scalar_table, Column,
    Table,
};
use crate::laws::{CohesionLaw, History, LiquidLaw, NormalLaw, PairHist, TangentialLaw};
use crate::neighbor::PairOut;
use crate::particles::{Particles, V3};
use crate::walls::Walls;

/// The tables' group names.
pub const PARTICLES: &str = "checkpoint/md_particles";
/// Pairs.
pub const PAIRS: &str = "checkpoint/md_pairs";
/// Wall contacts.
pub const WALL_CONTACTS: &str = "checkpoint/md_walls";
/// The system's scalars (one row, written by rank 0).
pub const SCALARS: &str = "checkpoint/md_scalars";

/// The contact data a resumed rebuild puts back, by ids (every rank holds all of it).
#[derive(Debug, Clone)]
pub struct Restore<T: TangentialLaw, C: CohesionLaw> {
    /// How much further than usual the lists reach, m.
    pub extra: f64,
    /// ((id a, id b), (history and touch, last force)), sorted by ids.
    pub pairs: Vec<((u64, u64), (Carry<T, C>, PairOut))>,
    /// ((id, wall), (history, force, n × ft, normal force)), sorted.
    pub walls: Vec<((u64, u64), (T::History, V3, V3, f64))>,
    /// (id, position at the last build), sorted.
    pub x_build: Vec<(u64, V3)>,
    /// Wall travel since the last build, m.
    pub wall_disp: f64,
}

impl<T: TangentialLaw, C: CohesionLaw> Default for Restore<T, C> {
    fn default() -> Self {
        Restore {
            extra: 0.0,
            pairs: Vec::new(),
            walls: Vec::new(),
            x_build: Vec::new(),
            wall_disp: 0.0,
        }
    }
}

impl<N: NormalLaw, T: TangentialLaw, C: CohesionLaw> Md<N, T, C> {
    /// This rank's share of the checkpoint tables (collective only in that every rank
    /// lists the same tables).
    pub fn checkpoint_tables(&self, root: bool) -> Vec<Table> {
        let n = self.n_own();
        let p = &self.p;
        // the particles' saved columns, with their last forces, and the last-build positions
        let mut t = particle_table(PARTICLES, p, n, true);
        let xb = self.x_build[..n].iter().flat_map(bits3).collect();
        t.col("x_build", 3, Column::U64(xb));
        let mut tables = vec![t];
        // pairs: each once, on the rank that owns its first particle
        let hw = PairHistory::<T, C>::WORDS;
        let (mut ids, mut words, mut force) = (Vec::new(), Vec::new(), Vec::new());
        let mut rows = 0;
        for k in 0..self.pairs.a.len() {
            let (a, b) = (self.pairs.a[k] as usize, self.pairs.b[k] as usize);
            let h = self.pairs.hist[k];
            let touch = self.pairs.touch[k];
            if a >= n || (!touch && h == PairHistory::<T, C>::default()) {
                continue;
            }
            ids.extend([p.id[a], p.id[b]]);
            h.encode(&mut words);
            words.push(touch as u64);
            let o = self.pairs.out[k];
            force.extend(bits3(&o.f));
            force.extend(bits3(&o.ntf));
            rows += 1;
        }
        let mut t = Table::new(PAIRS, rows);
        t.col("ids", 2, Column::U64(ids))
            .col("history_touch", hw + 1, Column::U64(words))
            .col("force_ntf", 6, Column::U64(force));
        tables.push(t);
        let tw = T::History::WORDS;
        let (mut ids, mut words, mut force) = (Vec::new(), Vec::new(), Vec::new());
        let mut rows = 0;
        for k in 0..self.wl.p.len() {
            let h = self.wl.hist[k];
            let (f, ntf, fnm) = (self.wl.force[k], self.wl.ntf[k], self.wl.fnormal[k]);
            if h == T::History::default() && f == V3::zeros() && ntf == V3::zeros() && fnm == 0.0 {
                continue;
            }
            ids.extend([p.id[self.wl.p[k] as usize], self.wl.wall[k] as u64]);
            h.encode(&mut words);
            force.extend(bits3(&f));
            force.extend(bits3(&ntf));
            force.push(fnm.to_bits());
            rows += 1;
        }
        let mut t = Table::new(WALL_CONTACTS, rows);
        t.col("ids", 2, Column::U64(ids))
            .col("history", tw, Column::U64(words))
            .col("force_ntf_fn", 7, Column::U64(force));
        tables.push(t);
        let w = &self.walls;
        let opt = |o: Option<f64>| [o.is_some() as u64, o.unwrap_or(0.0).to_bits()];
        let f6 = |a: &[f64; 6]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let l = &self.liquid;
        let rep = l.report.unwrap_or_default();
        tables.push(scalar_table(
            SCALARS,
            root,
            &[
                ("step", vec![self.step]),
                ("time", fbits(self.time)),
                ("dt", fbits(self.dt)),
                ("skin", fbits(self.skin)),
                ("wall_disp", fbits(self.wall_disp)),
                ("rebuilds", vec![self.rebuilds]),
                ("box_lo", bits3(&self.sbox.lo).to_vec()),
                ("box_hi", bits3(&self.sbox.hi).to_vec()),
                (
                    "periodic",
                    self.sbox.periodic.iter().map(|&b| b as u64).collect(),
                ),
                ("wall_vel", f6(&w.vel)),
                ("wall_force", f6(&w.force)),
                ("wall_contacts", w.contacts.to_vec()),
                ("wall_target", opt(w.target).to_vec()),
                (
                    "wall_imposed",
                    w.imposed.iter().flat_map(|&o| opt(o)).collect(),
                ),
                ("wall_gain", fbits(w.servo.gain)),
                ("wall_max_speed", fbits(w.servo.max_speed)),
                ("wall_rate_scale", fbits(w.servo.rate_scale)),
                ("wall_stiffness", fbits(w.servo.stiffness)),
                ("wall_active", w.active.iter().map(|&b| b as u64).collect()),
                (
                    "liquid",
                    vec![
                        l.reach.to_bits(),
                        l.search.to_bits(),
                        l.volume.to_bits(),
                        l.transfers,
                        l.report.is_some() as u64,
                        rep.iterations as u64,
                        rep.residual.to_bits(),
                        rep.bridges,
                        rep.across_gaps,
                        rep.held,
                        rep.reach.to_bits(),
                    ],
                ),
                (
                    "cohesion",
                    vec![
                        self.cohesion.liquid().started() as u64,
                        self.cohesion.liquid().quantum().to_bits(),
                    ],
                ),
            ],
        ));
        tables
    }

    /// Resumes from the checkpoint's system scalars and contact data (collective): what
    /// [`Md::setup`] does for a new system, with the saved forces instead of new ones.
    /// The particles (every rank may hold all of them) must have their saved force, torque
    /// and liquid.
    pub fn resume(
        &mut self,
        scalars: &Table,
        mut restore: Restore<T, C>,
        comm: &dyn Comm,
    ) -> Result<(), String> {
        let s = |k: &str, n: usize| scalar(scalars, k, n);
        let f = |k: &str| -> Result<f64, String> { Ok(f64::from_bits(s(k, 1)?[0])) };
        let f6 = |k: &str| -> Result<[f64; 6], String> {
            let v = s(k, 6)?;
            Ok(std::array::from_fn(|i| f64::from_bits(v[i])))
        };
        let opt = |w: &[u64]| (w[0] != 0).then(|| f64::from_bits(w[1]));
        self.step = s("step", 1)?[0];
        self.time = f("time")?;
        for (name, now, saved) in [("dt", self.dt, f("dt")?), ("skin", self.skin, f("skin")?)] {
            if now.to_bits() != saved.to_bits() {
                return Err(format!(
                    "the checkpoint's {name} is {saved:e}, this input's {now:e}: the physics differs"
                ));
            }
        }
        let per = s("periodic", 3)?;
        self.sbox = SimBox {
            lo: from_bits3(s("box_lo", 3)?),
            hi: from_bits3(s("box_hi", 3)?),
            periodic: [per[0] != 0, per[1] != 0, per[2] != 0],
        };
        let act = s("wall_active", 6)?;
        let imp = s("wall_imposed", 12)?;
        let contacts = s("wall_contacts", 6)?;
        self.walls = Walls {
            vel: f6("wall_vel")?,
            force: f6("wall_force")?,
            contacts: std::array::from_fn(|i| contacts[i]),
            target: opt(s("wall_target", 2)?),
            active: std::array::from_fn(|i| act[i] != 0),
            imposed: std::array::from_fn(|i| opt(&imp[2 * i..2 * i + 2])),
            servo: crate::walls::Servo {
                gain: f("wall_gain")?,
                max_speed: f("wall_max_speed")?,
                rate_scale: f("wall_rate_scale")?,
                stiffness: f("wall_stiffness")?,
            },
        };
        let l = s("liquid", 11)?;
        self.liquid = super::liquid::Liquid {
            reach: f64::from_bits(l[0]),
            search: f64::from_bits(l[1]),
            volume: f64::from_bits(l[2]),
            transfers: l[3],
            report: (l[4] != 0).then(|| super::liquid::Distribution {
                iterations: l[5] as u32,
                residual: f64::from_bits(l[6]),
                bridges: l[7],
                across_gaps: l[8],
                held: l[9],
                reach: f64::from_bits(l[10]),
            }),
        };
        let c = s("cohesion", 2)?;
        if c[0] != 0 {
            self.cohesion.liquid_mut().start(f64::from_bits(c[1]));
        }
        self.rebuilds = s("rebuilds", 1)?[0];
        restore.wall_disp = f("wall_disp")?;
        // the lists must hold every pair that can touch before the next rebuild: each
        // particle may move skin/2 from its last-build position, which it is already away from
        let map: std::collections::HashMap<u64, V3> = restore.x_build.iter().copied().collect();
        let mut d2 = 0.0f64;
        for i in 0..self.p.len() {
            let xb = map
                .get(&self.p.id[i])
                .ok_or_else(|| format!("particle {} has no last-build position", self.p.id[i]))?;
            d2 = d2.max((self.p.x[i] - xb).norm_squared());
        }
        let dmax = comm.max_f64(d2).sqrt();
        restore.extra = 2.0 * dmax + restore.wall_disp;
        restore.pairs.sort_unstable_by_key(|e| e.0);
        restore.walls.sort_unstable_by_key(|e| e.0);
        restore.x_build.sort_unstable_by_key(|e| e.0);
        self.distribute(comm);
        self.rebuild_inner(comm, Some(&restore))
            .map_err(|e| e.to_string())
    }

    /// Puts back what a checkpoint saved, after a resumed rebuild made the lists.
    pub(super) fn apply_restore(&mut self, r: &Restore<T, C>) {
        let id = &self.p.id;
        for k in 0..self.pairs.a.len() {
            let key = (id[self.pairs.a[k] as usize], id[self.pairs.b[k] as usize]);
            if let Ok(pos) = r.pairs.binary_search_by_key(&key, |e| e.0) {
                let (c, out) = r.pairs[pos].1;
                self.pairs.hist[k] = c.t;
                self.pairs.touch[k] = c.c;
                self.pairs.out[k] = out;
            }
        }
        for k in 0..self.wl.p.len() {
            let key = (id[self.wl.p[k] as usize], self.wl.wall[k] as u64);
            if let Ok(pos) = r.walls.binary_search_by_key(&key, |e| e.0) {
                let (h, f, ntf, fnm) = r.walls[pos].1;
                self.wl.hist[k] = h;
                self.wl.force[k] = f;
                self.wl.ntf[k] = ntf;
                self.wl.fnormal[k] = fnm;
            }
        }
        for i in 0..self.n_own() {
            if let Ok(pos) = r.x_build.binary_search_by_key(&id[i], |e| e.0) {
                self.x_build[i] = r.x_build[pos].1;
            }
        }
        self.wall_disp = r.wall_disp;
    }
}

/// The particles of a checkpoint's table, with their last forces, liquid (when the table
/// has it) and last-build positions (id, position), every value checked (finite, radius and
/// density > 0, each id once).
pub fn read_particles(particles: &Table) -> Result<(Particles, Vec<(u64, V3)>), String> {
    let p = read_particle_table(particles, true, |_| Ok(true))?;
    let xb = particles.u64s("x_build", 3)?;
    let mut x_build = Vec::with_capacity(p.len());
    for i in 0..p.len() {
        let q = from_bits3(&xb[3 * i..]);
        if !q.iter().all(|c| c.is_finite()) {
            return Err(format!(
                "particle {} (row {i} of /{}) has a non-finite or non-positive value",
                p.id[i], particles.name
            ));
        }
        x_build.push((p.id[i], q));
    }
    Ok((p, x_build))
}

/// The contact data to restore, from a checkpoint's pair and wall tables (the laws `T`, `C`
/// say how many history words a contact has).
pub fn read_contacts<T: TangentialLaw, C: CohesionLaw>(
    pairs: &Table,
    walls: &Table,
    x_build: Vec<(u64, V3)>,
) -> Result<Restore<T, C>, String> {
    let mut restore = Restore::<T, C> {
        x_build,
        ..Default::default()
    };
    let hw = PairHistory::<T, C>::WORDS;
    let ids = pairs.u64s("ids", 2)?;
    let words = pairs
        .u64s("history_touch", hw + 1)
        .map_err(|e| format!("{e} (the checkpoint's contact laws differ from this input's)"))?;
    let force = pairs.u64s("force_ntf", 6)?;
    for k in 0..pairs.rows {
        let c = PairHist {
            t: PairHistory::<T, C>::decode(&words[k * (hw + 1)..]),
            c: words[k * (hw + 1) + hw] != 0,
        };
        let out = PairOut {
            f: from_bits3(&force[6 * k..]),
            ntf: from_bits3(&force[6 * k + 3..]),
        };
        restore.pairs.push(((ids[2 * k], ids[2 * k + 1]), (c, out)));
    }
    let tw = T::History::WORDS;
    let ids = walls.u64s("ids", 2)?;
    let words = walls
        .u64s("history", tw)
        .map_err(|e| format!("{e} (the checkpoint's contact laws differ from this input's)"))?;
    let force = walls.u64s("force_ntf_fn", 7)?;
    for k in 0..walls.rows {
        let h = T::History::decode(&words[k * tw..]);
        restore.walls.push((
            (ids[2 * k], ids[2 * k + 1]),
            (
                h,
                from_bits3(&force[7 * k..]),
                from_bits3(&force[7 * k + 3..]),
                f64::from_bits(force[7 * k + 6]),
            ),
        ));
    }
    Ok(restore)
}
