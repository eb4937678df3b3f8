//! A CD state in the HDF5 schema of MD (`io::h5::State`): contact forces are the impulses
//! of the last step over the step, `f = r / dt` (physics.md §2), so `granmpi analyze` reads a
//! CD file as it reads an MD one.

use super::nlgs;
use super::step::Cd;
use crate::analysis::stress::{add_contact, pressure, scale_by_volume, Side};
use crate::io::h5::{ContactRows, Meta, ParticleRows, State};

impl Cd {
    /// The state: particles with their stresses, and a contact row for every contact that
    /// carries an impulse or overlaps. `input` is the input text, `stage` the stage name.
    pub fn state(&self, input: &str, stage: &str, converged: bool) -> State {
        let p = &self.p;
        let dt = self.params.dt;
        let mut c = ContactRows::default();
        let mut side_of: Vec<Vec<(usize, Side)>> = vec![Vec::new(); p.len()];
        for (k, ((ct, key), r)) in self
            .contacts
            .iter()
            .zip(&self.keys)
            .zip(&self.r)
            .enumerate()
        {
            let a = ct.a as usize;
            let gap = self.gap(k);
            if r[0] == 0.0 && gap >= 0.0 {
                continue;
            }
            let row = c.i.len();
            c.i.push(key.0);
            c.j.push(key.1);
            c.point.push(
                self.sbox
                    .wrap(&(p.x[a] + ct.n * (p.radius[a] + 0.5 * gap)))
                    .into(),
            );
            c.normal.push(ct.n.into());
            c.fnormal.push(r[0] / dt);
            // the tangential force on a: the impulse r acts on b
            c.ft.push((-(ct.t1 * r[1] + ct.t2 * r[2]) / dt).into());
            c.gap.push(gap);
            c.history.push([0.0; 3]);
            side_of[a].push((row, Side::I));
            if nlgs::wall_of(ct.b).is_none() {
                side_of[ct.b as usize].push((row, Side::J));
            }
        }
        let vs: f64 = p
            .radius
            .iter()
            .map(|r| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
            .sum();
        let nu = vs / self.sbox.volume();
        let stress: Vec<[f64; 9]> = (0..p.len())
            .map(|i| {
                let mut s = [0.0; 9];
                for &(row, side) in &side_of[i] {
                    add_contact(&mut s, p.radius[i], &c, row, side);
                }
                scale_by_volume(&mut s, p.radius[i], nu);
                s
            })
            .collect();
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
            particles: ParticleRows {
                id: p.id.clone(),
                radius: p.radius.clone(),
                density: p.density.clone(),
                position: p.x.iter().map(|x| self.sbox.wrap(x).into()).collect(),
                velocity: p.v.iter().map(|v| (*v).into()).collect(),
                angular_velocity: p.w.iter().map(|w| (*w).into()).collect(),
                pressure: stress.iter().map(pressure).collect(),
                stress,
                liquid: Vec::new(),
            },
            contacts: c,
            particle_rank: vec![0; p.len()],
        }
    }
}
