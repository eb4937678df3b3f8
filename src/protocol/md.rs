//! Molecular dynamics as a [`Method`] of the stage loop: its log columns, its state file
//! (the contacts and the particle stresses in the order of the forces), the liquid of a wet
//! scene.

use std::time::Duration;

use super::method::{Method, Terms};
use super::{Log, RunError};
use crate::config::{Scene, Stage, StageKind};
use crate::domain::{wall_id, Comm, SimBox};
use crate::exact::ExactSum;
use crate::io::h5::{ContactRows, Meta, ParticleRows, State, Table, WetMeta};
use crate::laws::{CohesionLaw, LiquidLaw, NormalLaw, TangentialLaw};
use crate::md::{Md, MdState};
use crate::system::{Stats, StepError};
use crate::walls::Walls;

/// The log's column header.
pub const HEADER: &str = "      step         time    solid_frac     p_wall(Pa)      z       ke(J)  ke_tr/elastic   unbalanced   Mpart-steps/s  imbalance";

/// The extra columns of a wet scene: bond coordination, compressive and tensile bonds
/// apart, and the total liquid (bridges plus held).
pub const WET_HEADER: &str = "  z_comp  z_tens      liquid(m3)";

fn log_row(md_step: u64, time: f64, s: &Stats, rate: f64, imbalance: f64, wet: bool) -> String {
    let mut row = format!(
        "{md_step:>10} {time:>12.6e} {:>13.6} {:>14.6e} {:>6.3} {:>11.4e} {:>13.4e} {:>12.4e} {:>15.3} {imbalance:>10.3}",
        s.solid_fraction,
        s.wall_pressure,
        s.coordination,
        s.ke,
        s.ke_ratio(),
        s.unbalanced,
        rate / 1e6
    );
    if wet {
        let (zc, zt) = s.bond_coordination();
        row.push_str(&format!(
            " {zc:>7.3} {zt:>7.3} {:>15.9e}",
            s.liquid_volume()
        ));
    }
    row
}

/// Reference quantities of a wet scene: (f0 = κ R_max, p0 = f0 / <d>²).
pub fn wet_references<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    mean_d: f64,
) -> (f64, f64) {
    let f0 = md.cohesion.kappa() * md.rmax();
    (f0, f0 / (mean_d * mean_d))
}

/// The mean diameter of all particles (collective).
pub fn mean_diameter<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    comm: &dyn Comm,
) -> f64 {
    let n = md.n_own();
    let mut acc = [ExactSum::new()];
    for &r in &md.p.radius[..n] {
        acc[0].add(2.0 * r);
    }
    comm.sum_exact(&mut acc);
    let mut c = [n as u64];
    comm.sum_u64(&mut c);
    acc[0].value() / c[0].max(1) as f64
}

/// The liquid volume of a wet scene: water content × solid mass / liquid density (collective).
pub fn liquid_volume<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    wet: &crate::config::Wet,
    comm: &dyn Comm,
) -> f64 {
    let mut acc = [ExactSum::new()];
    for &m in &md.p.mass[..md.n_own()] {
        acc[0].add(m);
    }
    comm.sum_exact(&mut acc);
    wet.water_content * acc[0].value() / wet.density
}

/// Builds the state-file content of this rank: its owned particles, and the contacts whose
/// first particle (the lower id) it owns, so that each contact is in one rank's rows.
pub fn state_of<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &Md<N, T, C>,
    scene: &Scene,
    stage: &str,
    converged: bool,
    stats: &Stats,
    mean_d: f64,
) -> State {
    let nu = stats.solid_fraction;
    use crate::particles::stress::{scale_by_volume, Side};
    let p = &md.p;
    let n_own = md.n_own();
    let mut c = ContactRows::default();
    // rows of the pairs whose first particle is a ghost: for the stress of the second only
    let mut ghost_rows = ContactRows::default();
    let mut pair_row: Vec<Option<(bool, usize)>> = vec![None; md.pairs.a.len()];
    let mut wall_row: Vec<Option<usize>> = vec![None; md.wl.p.len()];
    let quantum = md.cohesion.liquid().quantum();
    for k in 0..md.pairs.a.len() {
        let (contact, _) = md.pair_contact(k);
        let (n, gap) = (contact.normal, contact.gap);
        // a contact, or with cohesion any interacting pair (bridges across a gap too)
        if C::ACTIVE {
            if !md.pairs.touch[k] {
                continue;
            }
        } else if gap >= 0.0 {
            continue;
        }
        let (a, b) = (md.pairs.a[k] as usize, md.pairs.b[k] as usize);
        let f = md.pairs.out[k].f;
        let fnm = -f.dot(&n);
        let ft = f + n * fnm;
        let point = md.sbox.wrap(&contact.point);
        let rows = if a < n_own { &mut c } else { &mut ghost_rows };
        rows.i.push(p.id[a]);
        rows.j.push(p.id[b]);
        rows.point.push(point.into());
        rows.normal.push(n.into());
        rows.fnormal.push(fnm);
        rows.ft.push(ft.into());
        rows.gap.push(gap);
        rows.history
            .push(T::history_vector(&md.pairs.hist[k].t).into());
        if C::ACTIVE {
            let h = &md.pairs.hist[k].c;
            rows.volume
                .push(crate::md::liquid::quanta::<C>(h) as f64 * quantum);
            rows.bonded.push(C::bonded(h) as u8);
        }
        pair_row[k] = Some((a >= n_own, rows.i.len() - 1));
    }
    for k in 0..md.wl.p.len() {
        let contact = md.wall_contact(k);
        let (n, gap) = (contact.normal, contact.gap);
        if gap >= 0.0 {
            continue;
        }
        let i = md.wl.p[k] as usize;
        let w = md.wl.wall[k] as usize;
        let f = md.wl.force[k];
        let fnm = md.wl.fnormal[k];
        let ft = f + n * fnm;
        c.i.push(p.id[i]);
        c.j.push(wall_id(w));
        c.point.push(md.sbox.wrap(&contact.point).into());
        c.normal.push(n.into());
        c.fnormal.push(fnm);
        c.ft.push(ft.into());
        c.gap.push(gap);
        c.history.push(T::history_vector(&md.wl.hist[k]).into());
        if C::ACTIVE {
            // walls are dry
            c.volume.push(0.0);
            c.bonded.push(0);
        }
        wall_row[k] = Some(c.i.len() - 1);
    }
    // Each particle sums its contacts in the order of its forces (pairs as the lower id by
    // partner id, then as the higher id by partner id, then walls): the same bits on any
    // number of ranks.
    let mut stress = vec![[0.0f64; 9]; n_own];
    let (start, entries) = (&md.gather.start, &md.gather.entries);
    for (i, s) in stress.iter_mut().enumerate() {
        let r = p.radius[i];
        let own = &pair_row[md.pairs.a_start[i] as usize..md.pairs.a_start[i + 1] as usize];
        for (_, row) in own.iter().flatten() {
            c.add_to_stress(*row, s, r, Side::I);
        }
        for &e in &entries[start[i] as usize..start[i + 1] as usize] {
            let k = (e >> 2) as usize;
            if e & 3 == crate::neighbor::AS_B {
                if let Some((ghost, row)) = pair_row[k] {
                    (if ghost { &ghost_rows } else { &c }).add_to_stress(row, s, r, Side::J);
                }
            } else if let Some(row) = wall_row[k] {
                c.add_to_stress(row, s, r, Side::I);
            }
        }
        scale_by_volume(s, r, nu);
    }
    let liquid = if C::ACTIVE {
        p.film[..n_own]
            .iter()
            .map(|&q| q as f64 * quantum)
            .collect()
    } else {
        Vec::new()
    };
    let particles = ParticleRows::owned(p, n_own, &md.sbox, stress, liquid);
    let wet = C::ACTIVE.then(|| {
        let (f0, p0) = wet_references(md, mean_d);
        WetMeta {
            kappa: md.cohesion.kappa(),
            f0,
            p0,
            liquid_volume: md.liquid.volume,
            liquid_bridges: stats.liquid_bridges as f64 * quantum,
            liquid_held: stats.liquid_held as f64 * quantum,
            distributed: md.cohesion.liquid().started(),
        }
    });
    State {
        meta: Meta {
            version: env!("CARGO_PKG_VERSION").to_string(),
            input: scene.text.clone(),
            method: "md".into(),
            stage: stage.into(),
            step: md.step,
            time: md.time,
            solid_fraction: nu,
            box_lo: md.sbox.lo.into(),
            box_hi: md.sbox.hi.into(),
            periodic: md.sbox.periodic,
            converged,
            wet,
        },
        particles,
        contacts: c,
        particle_rank: Vec::new(),
        shapes: None,
    }
}

/// Distributes the liquid now and logs how (collective).
fn wet_now<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
    md: &mut Md<N, T, C>,
    scene: &Scene,
    comm: &dyn Comm,
    log: &mut Log,
    mean_d: f64,
) -> Result<(), RunError> {
    let Some(w) = &scene.cohesion else {
        return Ok(());
    };
    let volume = liquid_volume(md, w, comm);
    let d = md
        .distribute_liquid(volume, comm)
        .map_err(|e| RunError::step(e, None, comm))?;
    let (f0, p0) = wet_references(md, mean_d);
    log.line(&format!(
        "# liquid: {volume:.12e} m3 (water content {}, liquid density {} kg/m3) over {} bridges ({} across a gap), in proportion to the reduced diameter; fixed point of the eligible set in {} bisection iterations, residual {:.3e}; largest rupture distance {:.4e} m; {} quanta held by particles (rounding)",
        w.water_content,
        w.density,
        d.bridges,
        d.across_gaps,
        d.iterations,
        d.residual,
        d.reach,
        d.held
    ));
    log.line(&format!(
        "# capillary law: kappa = {:.6e} N/m, f0 = kappa R_max = {f0:.6e} N, p0 = f0/<d>^2 = {p0:.6e} Pa",
        md.cohesion.kappa()
    ));
    Ok(())
}

impl<N: NormalLaw, T: TangentialLaw, C: CohesionLaw> Method for Md<N, T, C> {
    const NAME: &'static str = "md";
    const POLL: u64 = 10;
    const TERMS: Terms = Terms {
        walls: "the servo walls",
        ke_ratio: "ke/elastic",
    };
    type Record = ();
    type Snapshot = MdState<T, C>;

    /// The mean diameter (for the wet reference pressure); a wet scene without a "wet" stage
    /// is wet from the start.
    fn begin(
        &mut self,
        scene: &Scene,
        comm: &dyn Comm,
        log: &mut Log,
        resumed: bool,
    ) -> Result<(), RunError> {
        self.mean_d = mean_diameter(self, comm);
        if C::ACTIVE && !resumed && !scene.stages.iter().any(|s| s.kind == StageKind::Wet) {
            wet_now(self, scene, comm, log, self.mean_d)?;
        }
        Ok(())
    }

    fn steps(&self) -> u64 {
        self.step
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn sbox(&self) -> &SimBox {
        &self.sbox
    }

    fn walls(&self) -> &Walls {
        &self.walls
    }

    fn walls_mut(&mut self) -> &mut Walls {
        &mut self.walls
    }

    /// The servo takes the target.
    fn start_walls(&mut self, target: Option<f64>) {
        self.walls.target = target;
        self.walls.update_servo(&self.sbox, self.dt);
    }

    fn step(&mut self, comm: &dyn Comm, _: &mut (), _: &mut Log) -> Result<(), StepError> {
        Md::step(self, comm)
    }

    fn stats(&mut self, comm: &dyn Comm) -> Stats {
        Md::stats(self, comm)
    }

    fn ke_ratio(&self, stats: &Stats, _: Option<f64>) -> f64 {
        stats.ke_ratio()
    }

    fn header(&self) -> String {
        if C::ACTIVE {
            format!("{HEADER}{WET_HEADER}")
        } else {
            HEADER.to_string()
        }
    }

    fn row(&self, stats: &Stats, _: Option<f64>, rate: f64) -> String {
        log_row(self.step, self.time, stats, rate, self.imbalance, C::ACTIVE)
    }

    /// Steps.
    fn work(&self) -> u64 {
        self.step
    }

    /// Particle-steps per second.
    fn rate(&self, steps: u64, stats: &Stats, seconds: f64, _: &dyn Comm) -> f64 {
        if seconds > 0.0 {
            (steps * stats.n) as f64 / seconds
        } else {
            0.0
        }
    }

    fn state(&mut self, scene: &Scene, stage: &str, converged: bool, comm: &dyn Comm) -> State {
        let stats = Md::stats(self, comm);
        state_of(self, scene, stage, converged, &stats, self.mean_d)
    }

    fn snapshot(&self) -> MdState<T, C> {
        self.save_state()
    }

    fn snapshot_into(&self, s: &mut MdState<T, C>) {
        self.save_state_into(s);
    }

    fn snapshot_state(
        &mut self,
        s: &mut MdState<T, C>,
        scene: &Scene,
        stage: &str,
        comm: &dyn Comm,
    ) -> State {
        self.swap_state(s);
        let st = Method::state(self, scene, stage, false, comm);
        self.swap_state(s);
        st
    }

    fn checkpoint_tables(&mut self, comm: &dyn Comm) -> Vec<Table> {
        Md::checkpoint_tables(self, comm.rank() == 0)
    }

    fn output_time(&mut self, d: Duration) {
        self.timers.output += d;
    }

    fn wet(&mut self, scene: &Scene, comm: &dyn Comm, log: &mut Log) -> Result<(), RunError> {
        wet_now(self, scene, comm, log, self.mean_d)
    }

    fn unconverged(&self) -> (&'static str, String) {
        (" (max_steps)", String::new())
    }

    /// A wet scene's bonds and liquid.
    fn stage_lines(&self, si: usize, stage: &Stage, stats: &Stats) -> Vec<String> {
        if !C::ACTIVE {
            return Vec::new();
        }
        let (zc, zt) = stats.bond_coordination();
        vec![format!(
            "# stage {} \"{}\": bonds per particle {:.4} compressive + {:.4} tensile = {:.4}; liquid {:.12e} m3, of which held by particles {:.3e} m3",
            si + 1,
            stage.name,
            zc,
            zt,
            zc + zt,
            stats.liquid_volume(),
            stats.liquid_held as f64 * stats.quantum
        )]
    }
}
