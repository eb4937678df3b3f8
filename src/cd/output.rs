//! A CD state in the HDF5 schema of MD (`io::h5::State`): contact forces are the impulses
//! of the last step over the step, `f = r / dt` (physics.md §2), so `granmpi analyze` reads a
//! CD file as it reads an MD one.

use super::contact::AnyContact;
use super::step::{global_sums, Cd};
use crate::domain::Comm;
use crate::geometry::sphere_sphere;
use crate::io::h5::{ContactRows, Meta, ParticleRows, ShapeTable, State};
use crate::particles::stress::{add_point_contact, scale_by, scale_by_volume, Side};

impl Cd {
    /// This rank's part of the state: its owned particles with their stresses, and a row for
    /// every contact of its own that carries an impulse or overlaps (a contact's share of
    /// the stress of a ghost goes to the ghost's owner). `input` is the input text, `stage`
    /// the stage name. Collective.
    pub fn state(&self, input: &str, stage: &str, converged: bool, comm: &dyn Comm) -> State {
        let p = &self.p;
        let n_own = self.n_own();
        let dt = self.params.dt;
        let mut c = ContactRows::default();
        let mut side_of: Vec<Vec<(usize, Side)>> = vec![Vec::new(); p.len()];
        // (polyhedra: each row's lever arms from its two centres)
        let mut levers: Vec<[[f64; 3]; 2]> = Vec::new();
        for (key, ct, r) in self.contacts.iter() {
            let a = ct.a() as usize;
            let gap = self.gap(&ct);
            // a guard's gap is along another axis than the pair's: no overlap of the pair
            let guard = matches!(ct, AnyContact::Point(q) if q.guard);
            if r[0] == 0.0 && (gap >= 0.0 || guard) {
                continue;
            }
            let row = c.i.len();
            let n = ct.normal();
            let (t1, t2) = ct.tangents();
            c.i.push(key.0);
            c.j.push(key.1);
            let point = match ct {
                AnyContact::Point(q) => {
                    levers.push([q.la.into(), q.lb.into()]);
                    c.touch.push(q.touch);
                    p.x[a] + q.la
                }
                _ => p.x[a] + n * sphere_sphere::lever(p.radius[a], gap),
            };
            c.point.push(self.sbox.wrap(&point).into());
            c.normal.push(n.into());
            c.fnormal.push(r[0] / dt);
            // the tangential force on a: the impulse r acts on b
            c.ft.push((-(t1 * r[1] + t2 * r[2]) / dt).into());
            c.gap.push(gap);
            c.history.push([0.0; 3]);
            side_of[a].push((row, Side::I));
            if let Some(b) = ct.b() {
                side_of[b as usize].push((row, Side::J));
            }
        }
        let mut vs = [(0..n_own).map(|i| self.volume_of(i)).sum::<f64>()];
        global_sums(&mut vs, comm);
        let nu = vs[0] / self.sbox.volume();
        // Σ over contacts of the branch-force products, ghosts' shares sent to their owners
        let mut sum = vec![0.0; 9 * p.len()];
        for i in 0..p.len() {
            let mut s = [0.0; 9];
            for &(row, side) in &side_of[i] {
                if levers.is_empty() {
                    c.add_to_stress(row, &mut s, p.radius[i], side);
                } else {
                    let l = &levers[row][if side == Side::I { 0 } else { 1 }];
                    add_point_contact(&mut s, l, &c.force(row), side);
                }
            }
            sum[9 * i..9 * i + 9].copy_from_slice(&s);
        }
        if comm.size() > 1 {
            self.halo.add_to_owners(&mut sum, 9, comm);
        }
        let stress: Vec<[f64; 9]> = (0..n_own)
            .map(|i| {
                let mut s = [0.0; 9];
                s.copy_from_slice(&sum[9 * i..9 * i + 9]);
                if self.shapes().is_some() {
                    scale_by(&mut s, self.volume_of(i), nu);
                } else {
                    scale_by_volume(&mut s, p.radius[i], nu);
                }
                s
            })
            .collect();
        let mut particles = ParticleRows::owned(p, n_own, &self.sbox, stress, Vec::new());
        if self.shapes().is_some() {
            particles.orientation = p.orientation[..n_own]
                .iter()
                .map(|q| {
                    let c = q.quaternion();
                    [c.w, c.i, c.j, c.k]
                })
                .collect();
            particles.shape = p.shape[..n_own].to_vec();
        }
        State {
            meta: Meta {
                version: env!("CARGO_PKG_VERSION").to_string(),
                input: input.to_string(),
                method: "cd".into(),
                stage: stage.into(),
                step: self.step,
                time: self.time,
                solid_fraction: nu,
                box_lo: self.sbox.lo.into(),
                box_hi: self.sbox.hi.into(),
                periodic: self.sbox.periodic,
                converged,
                wet: None,
            },
            particles,
            contacts: c,
            particle_rank: Vec::new(),
            shapes: self.shapes().map(ShapeTable::of),
        }
    }
}
