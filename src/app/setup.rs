//! What a run of either method is built from: the packing of a scene, and the parameters MD
//! derives from its laws and the packing.

use crate::config::{self, InputError, PackingSource, Scene, DT_STABILITY_FRACTION};
use crate::domain::SimBox;
use crate::io::h5;
use crate::laws::{combos, CohesionLaw, NormalLaw, Pair, TangentialLaw};
use crate::particles::{generate, Particles, V3};

/// Parameters derived from the scene and the packing.
#[derive(Debug, Clone)]
pub struct Resolved {
    /// Time step, s.
    pub dt: f64,
    /// Contact time of the lightest pair, s.
    pub tc: f64,
    /// Verlet skin, m.
    pub skin: f64,
    /// Largest wall speed, m/s.
    pub max_wall_speed: f64,
    /// Mean diameter, m.
    pub mean_d: f64,
    /// Wall servo gain.
    pub servo_gain: f64,
    /// The stiffness a servo wall feels per touching particle, N/m.
    pub wall_stiffness: f64,
}

/// Builds the particles and the box of a scene.
pub fn build_packing(scene: &Scene) -> Result<(Particles, SimBox), InputError> {
    let path = &scene.path;
    match &scene.packing {
        PackingSource::Generate {
            count,
            d_min,
            d_max,
            distribution,
            density,
            seed,
            solid_fraction,
            aspect,
        } => {
            let spec = generate::GenSpec {
                count: *count,
                d_min: *d_min,
                d_max: *d_max,
                distribution: *distribution,
                density: *density,
                seed: *seed,
                solid_fraction: *solid_fraction,
                aspect: *aspect,
            };
            let (p, lo, hi) = generate::generate(&spec)
                .map_err(|e| InputError::new(path, "particles.solid_fraction", e.0))?;
            Ok((
                p,
                SimBox {
                    lo,
                    hi,
                    periodic: scene.periodic,
                },
            ))
        }
        PackingSource::File { path: fp, .. } => {
            let is_h5 = fp.extension().is_some_and(|e| e == "h5");
            let (p, file_box) = if is_h5 {
                let st = h5::read_state(fp)
                    .map_err(|e| InputError::new(path, "particles.file", e.to_string()))?;
                let mut p = Particles::default();
                let q = &st.particles;
                for k in 0..q.id.len() {
                    p.push(q.id[k], q.radius[k], q.density[k], V3::from(q.position[k]));
                    p.v[k] = V3::from(q.velocity[k]);
                    p.w[k] = V3::from(q.angular_velocity[k]);
                }
                (
                    p,
                    Some((V3::from(st.meta.box_lo), V3::from(st.meta.box_hi))),
                )
            } else {
                let p = crate::io::csv::read(fp)
                    .map_err(|e| InputError::new(path, "particles.file", e))?;
                (p, None)
            };
            let (lo, hi) = match (scene.box_lo, scene.box_hi, file_box) {
                (Some(lo), Some(hi), _) => (V3::from(lo), V3::from(hi)),
                (_, _, Some(b)) => b,
                _ => {
                    // fit the walls to the particles
                    let mut lo = V3::repeat(f64::INFINITY);
                    let mut hi = V3::repeat(f64::NEG_INFINITY);
                    for i in 0..p.len() {
                        lo = lo.inf(&(p.x[i] - V3::repeat(p.radius[i])));
                        hi = hi.sup(&(p.x[i] + V3::repeat(p.radius[i])));
                    }
                    (lo, hi)
                }
            };
            let sbox = SimBox {
                lo,
                hi,
                periodic: scene.periodic,
            };
            for i in 0..p.len() {
                for k in 0..3 {
                    if !scene.periodic[k] && (p.x[i][k] < lo[k] || p.x[i][k] > hi[k]) {
                        return Err(InputError::new(
                            path,
                            "particles.file",
                            format!("particle {} at {:?} lies outside the walls of axis {k} [{}, {}] (see box.lo, box.hi)", p.id[i], p.x[i].as_slice(), lo[k], hi[k]),
                        ));
                    }
                }
            }
            Ok((p, sbox))
        }
    }
}

/// Derives dt, tc, skin, the wall speed and stiffness from the scene's laws and the
/// packing; refuses a dt above the stability limit.
pub fn resolve(scene: &Scene, p: &Particles) -> Result<Resolved, InputError> {
    struct Ask<'a> {
        scene: &'a Scene,
        p: &'a Particles,
    }
    impl combos::WithLaws for Ask<'_> {
        type Out = Result<Resolved, InputError>;
        fn call<N: NormalLaw, T: TangentialLaw, C: CohesionLaw>(
            self,
            normal: N,
            tangential: T,
            _: C,
        ) -> Self::Out {
            resolve_with(self.scene, self.p, &normal, &tangential)
        }
    }
    combos::dispatch(&scene.laws(), Ask { scene, p })
}

/// [`resolve`] with the scene's laws: their contact time and damping for the lightest pair
/// (two of the lightest particles; a wall contact, m* = m, is slower), their stiffness for
/// a wall touching the lightest particle.
fn resolve_with<N: NormalLaw, T: TangentialLaw>(
    scene: &Scene,
    p: &Particles,
    normal: &N,
    tangential: &T,
) -> Result<Resolved, InputError> {
    let m_min = p.min_mass();
    let (rmin, _) = p.radius_range();
    let meff = 0.5 * m_min;
    let pair = Pair {
        meff,
        reff: 0.5 * rmin,
    };
    let tc = normal.contact_time(&pair);
    let limit = DT_STABILITY_FRACTION * tc;
    let dt = match scene.dt {
        Some(dt) => {
            if dt > limit {
                return Err(InputError::new(
                    &scene.path,
                    "md.dt",
                    format!(
                        "{dt:e} s is above the stability limit tc/25 = {limit:e} s (tc = {tc:e} s for the {} law and the lightest pair, m* = {meff:e} kg); allowed: (0, {limit:e}]",
                        N::NAME
                    ),
                ));
            }
            dt
        }
        None => scene.dt_fraction * tc,
    };
    // damping must also be resolved by the step: c dt / m* < 1 for the lightest pair
    let c = normal.damping_coefficient(&pair) + tangential.damping_coefficient(&pair);
    if c * dt / meff > 1.0 {
        return Err(InputError::new(
            &scene.path,
            if matches!(scene.material.damping, config::Damping::Rate(_)) { "material.gamma_n" } else { "md.dt" },
            format!("the damping rate times dt is {:.3} (> 1): the explicit step cannot resolve it; lower the damping or dt", c * dt / meff),
        ));
    }
    let mean_d = 2.0 * p.radius.iter().sum::<f64>() / p.len().max(1) as f64;
    let skin = scene.skin.unwrap_or(0.2 * rmin);
    let max_wall_speed = scene.max_wall_speed.unwrap_or(0.02 * mean_d / tc);
    let servo_gain = scene.servo_gain.unwrap_or(0.5 * dt / tc);
    let wall_stiffness = normal.stiffness(&Pair {
        meff: m_min,
        reff: rmin,
    });
    Ok(Resolved {
        dt,
        tc,
        skin,
        max_wall_speed,
        mean_d,
        servo_gain,
        wall_stiffness,
    })
}

/// The key of the input that sets the box of a scene (a periodic box too small is refused
/// naming it).
pub(crate) fn box_key(scene: &Scene) -> &'static str {
    match (&scene.packing, scene.box_hi) {
        (_, Some(_)) => "box.hi",
        (PackingSource::File { .. }, None) => "particles.file",
        (PackingSource::Generate { .. }, None) => "particles.count",
    }
}

/// The first lines of `granmpi check`, the same for both methods.
pub(crate) fn print_check_head(
    scene: &Scene,
    method: &str,
    n: u64,
    diameters: &str,
    sbox: &SimBox,
    solid_volume: f64,
) {
    let l = sbox.len();
    println!("input            {}", scene.path.display());
    println!("method           {method}");
    println!("particles        {n}");
    println!("diameters        {diameters}");
    println!(
        "box              [{:.4e}, {:.4e}, {:.4e}] m, boundaries {:?}",
        l.x,
        l.y,
        l.z,
        scene.periodic.map(|p| if p { "periodic" } else { "walls" })
    );
    println!("solid fraction   {:.5}", solid_volume / sbox.volume());
}

/// A sum over the ranks (collective).
pub(crate) fn comm_sum(comm: &dyn crate::domain::Comm, x: u64) -> u64 {
    let mut v = [x];
    comm.sum_u64(&mut v);
    v[0]
}
