//! What a CD checkpoint holds of the system, and how a system resumes from it.
//!
//! Contact dynamics is the same bits run after run on a given number of ranks, not across
//! rank counts (the ranks' sweeps are coupled Jacobi-wise), so a checkpoint keeps each
//! rank's particles in that rank's order, the domains, the warm-start impulses of every
//! contact by ids, the walls, the last step's report and the balance state: resumed on the
//! same number of ranks, every rank starts from what it had. On another number of ranks the
//! particles are distributed anew and the impulses still warm-start their contacts (same
//! physics, other bits).

use super::contact::Key;
use super::step::{Cd, StepReport};
use crate::domain::decomp::Decomp;
use crate::domain::{Comm, SimBox};
use crate::io::h5::{
    bits3, fbits, from_bits3 as v3, particle_table, read_particle_table, scalar, scalar_table,
    Column, Table,
};

/// Particles (with the rank that owned each).
pub const PARTICLES: &str = "checkpoint/cd_particles";
/// Contact impulses.
pub const CONTACTS: &str = "checkpoint/cd_contacts";
/// Scalars (one row).
pub const SCALARS: &str = "checkpoint/cd_scalars";

fn opt(o: Option<f64>) -> [u64; 2] {
    [o.is_some() as u64, o.unwrap_or(0.0).to_bits()]
}

fn unopt(w: &[u64]) -> Option<f64> {
    (w[0] != 0).then(|| f64::from_bits(w[1]))
}

impl Cd {
    /// This rank's share of the checkpoint tables.
    pub fn checkpoint_tables(&self, comm: &dyn Comm) -> Vec<Table> {
        let root = comm.rank() == 0;
        let n = self.n_own();
        let p = &self.p;
        let mut t = particle_table(PARTICLES, p, n, false);
        t.col("rank", 1, Column::U64(vec![comm.rank() as u64; n]));
        // (what the next step's balance weighs each particle by: it counts the contacts,
        // and those with no impulse are not in the checkpoint)
        t.col("work", 1, Column::U64(self.work()));
        let mut tables = vec![t];
        let (mut keys, mut features, mut r) = (Vec::new(), Vec::new(), Vec::new());
        for (k, x) in self.warm_start() {
            keys.extend([k.0, k.1]);
            features.push(k.2 as u64);
            r.extend(x.map(f64::to_bits));
        }
        let m = features.len();
        let mut t = Table::new(CONTACTS, m);
        t.col("ids", 2, Column::U64(keys))
            .col("feature", 1, Column::U64(features))
            .col("rank", 1, Column::U64(vec![comm.rank() as u64; m]))
            .col("impulse", 3, Column::U64(r));
        tables.push(t);
        let w = &self.walls;
        let f6 = |a: &[f64; 6]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let l = &self.last;
        tables.push(scalar_table(
            SCALARS,
            root,
            &[
                ("ranks", vec![comm.size() as u64]),
                ("step", vec![self.step]),
                ("time", fbits(self.time)),
                ("dt", fbits(self.params.dt)),
                ("box_lo", bits3(&self.sbox.lo).to_vec()),
                ("box_hi", bits3(&self.sbox.hi).to_vec()),
                (
                    "periodic",
                    self.sbox.periodic.iter().map(|&b| b as u64).collect(),
                ),
                ("wall_pressure", opt(w.target).to_vec()),
                (
                    "wall_imposed",
                    w.imposed.iter().flat_map(|&o| opt(o)).collect(),
                ),
                ("wall_mass", fbits(self.wall_mass)),
                ("wall_vel", f6(&w.vel)),
                ("wall_force", f6(&w.force)),
                ("decomp", self.decomp.encode()),
                (
                    "balance",
                    vec![
                        self.balances,
                        self.balanced_at().to_bits(),
                        self.imbalance.to_bits(),
                    ],
                ),
                (
                    "last",
                    vec![
                        l.solve.sweeps as u64,
                        l.solve.converged as u64,
                        l.solve.residual.to_bits(),
                        l.solve.change.to_bits(),
                        l.contacts,
                        l.active,
                        l.active_pairs,
                        l.max_overlap.to_bits(),
                        l.unbalanced.to_bits(),
                    ],
                ),
            ],
        ));
        tables
    }

    /// Resumes from a checkpoint's tables (collective). On the checkpoint's number of ranks,
    /// each rank takes back its own particles in its own order and the domains; on another,
    /// the particles are distributed anew. Returns whether the rank count was the same.
    pub fn resume(
        &mut self,
        particles: &Table,
        contacts: &Table,
        scalars: &Table,
        comm: &dyn Comm,
    ) -> Result<bool, String> {
        let s = |k: &str, n: usize| scalar(scalars, k, n);
        let f = |k: &str| -> Result<f64, String> { Ok(f64::from_bits(s(k, 1)?[0])) };
        let f6 = |k: &str| -> Result<[f64; 6], String> {
            let v = s(k, 6)?;
            Ok(std::array::from_fn(|i| f64::from_bits(v[i])))
        };
        let dt = f("dt")?;
        if dt.to_bits() != self.params.dt.to_bits() {
            return Err(format!(
                "the checkpoint's dt is {dt:e}, this input's {:e}: the physics differs",
                self.params.dt
            ));
        }
        self.step = s("step", 1)?[0];
        self.time = f("time")?;
        let per = s("periodic", 3)?;
        self.sbox = SimBox {
            lo: v3(s("box_lo", 3)?),
            hi: v3(s("box_hi", 3)?),
            periodic: [per[0] != 0, per[1] != 0, per[2] != 0],
        };
        let imp = s("wall_imposed", 12)?;
        self.walls = crate::walls::Walls {
            target: unopt(s("wall_pressure", 2)?),
            imposed: std::array::from_fn(|i| unopt(&imp[2 * i..])),
            vel: f6("wall_vel")?,
            force: f6("wall_force")?,
            ..crate::walls::Walls::fixed(&self.sbox)
        };
        self.wall_mass = f("wall_mass")?;
        let l = s("last", 9)?;
        self.last = StepReport {
            solve: super::nlgs::Report {
                sweeps: l[0] as usize,
                converged: l[1] != 0,
                residual: f64::from_bits(l[2]),
                change: f64::from_bits(l[3]),
            },
            contacts: l[4],
            active: l[5],
            active_pairs: l[6],
            max_overlap: f64::from_bits(l[7]),
            // (the step's row in the stage record has its substeps)
            substeps: 1,
            detections: 1,
            turned: 0,
            unbalanced: f64::from_bits(l[8]),
        };
        let same = s("ranks", 1)?[0] == comm.size() as u64;
        let me = comm.rank() as u64;
        let mine = |t: &Table, k: usize| -> Result<bool, String> {
            Ok(!same || t.u64s("rank", 1)?[k] == me)
        };
        // the particles (this rank's, in its order, or every one)
        let p = read_particle_table(particles, false, |k| mine(particles, k))?;
        let work = particles.u64s("work", 1)?;
        let work: Vec<u64> = (0..particles.rows)
            .filter(|&k| mine(particles, k).unwrap_or(false))
            .map(|k| work[k])
            .collect();
        if let Some(k) = work.iter().position(|&w| w == 0) {
            return Err(format!(
                "row {k} of /{} has work 0 (at least 1: the particle itself)",
                particles.name
            ));
        }
        let ids = contacts.u64s("ids", 2)?;
        let features = contacts.u64s("feature", 1)?;
        let imp = contacts.u64s("impulse", 3)?;
        let mut carried: Vec<(Key, [f64; 3])> = Vec::new();
        for k in 0..contacts.rows {
            if mine(contacts, k)? {
                carried.push((
                    (ids[2 * k], ids[2 * k + 1], features[k] as u32),
                    std::array::from_fn(|q| f64::from_bits(imp[3 * k + q])),
                ));
            }
        }
        carried.sort_unstable_by_key(|e| e.0);
        carried.dedup_by_key(|e| e.0);
        self.resumed = Some(carried);
        self.contacts = Default::default();
        if let Some(shapes) = self.shapes.clone() {
            // polyhedra: the orientations and shape indices are the table's, the masses and
            // inertias the shapes' (the table derives a sphere's)
            use crate::particles::Optional;
            if !p.has(Optional::Orientation) || !p.has(Optional::Shape) {
                return Err(format!(
                    "/{} has no orientation or no shape column, and this input's particles are polyhedra",
                    particles.name
                ));
            }
            if let Some(i) = (0..p.len()).find(|&i| p.shape[i] as usize >= shapes.len()) {
                return Err(format!(
                    "particle {} of /{} has shape {}, and this input has {} shapes",
                    p.id[i],
                    particles.name,
                    p.shape[i],
                    shapes.len()
                ));
            }
            self.p = p;
            self.set_shapes(shapes);
        } else {
            self.p = p;
        }
        self.halo = Default::default();
        self.halo.n_own = self.p.len();
        if same {
            let d = Decomp::decode(decomp_words(scalars)?)?;
            if d.parts() != comm.size() {
                return Err(format!(
                    "the checkpoint's decomposition has {} domains for {} ranks",
                    d.parts(),
                    comm.size()
                ));
            }
            self.resumed_work = Some(work);
            let b = s("balance", 3)?;
            self.restore_balance(d, b[0], f64::from_bits(b[1]), f64::from_bits(b[2]), comm);
        } else {
            self.redistribute(comm);
        }
        Ok(same)
    }
}

/// The decomposition's words (a column of any width).
fn decomp_words(t: &Table) -> Result<&[u64], String> {
    let w = t
        .cols
        .iter()
        .find(|c| c.0 == "decomp")
        .map(|c| c.1)
        .ok_or_else(|| format!("dataset /{}/decomp is missing", t.name))?;
    scalar(t, "decomp", w)
}
