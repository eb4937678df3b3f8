//! `--restart FILE`: reading a checkpoint, checking it against the input, and saying what
//! it holds (`granmpi check --restart FILE`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::config::{Method, Scene};
use crate::domain::SimBox;
use crate::io::h5::{self, Table};
use crate::laws::{CohesionLaw, TangentialLaw};
use crate::particles::{Particles, V3};
use crate::protocol::checkpoint::{Progress, PROGRESS, REPORTS, TRIAXIAL_ROWS};
use crate::protocol::StageRecord;

/// Input keys that may differ between a checkpoint's input and the restarted one: they
/// change what is written and when, or how the ranks share the work, never a result.
pub const FREE_KEYS: [&str; 4] = ["title", "output", "checkpoint", "balance"];

/// A checkpoint read back.
#[derive(Debug, Clone)]
pub struct Restart {
    /// The file.
    pub path: PathBuf,
    /// Its state part (particles and contacts as in any state file; the root attributes).
    pub state: h5::State,
    /// Its `/checkpoint` tables by name (`checkpoint/md_particles`, ...).
    pub tables: BTreeMap<String, Table>,
    /// "md" or "cd".
    pub method: String,
}

/// The tables of a method's checkpoint.
fn table_names(method: &str) -> Vec<&'static str> {
    let mut v = match method {
        "md" => vec![
            crate::md::checkpoint::PARTICLES,
            crate::md::checkpoint::PAIRS,
            crate::md::checkpoint::WALL_CONTACTS,
            crate::md::checkpoint::SCALARS,
        ],
        _ => vec![
            crate::cd::checkpoint::PARTICLES,
            crate::cd::checkpoint::CONTACTS,
            crate::cd::checkpoint::SCALARS,
        ],
    };
    v.extend([PROGRESS, TRIAXIAL_ROWS, REPORTS]);
    v
}

impl Restart {
    /// Reads a checkpoint file (every table; serial). Errors name the file and what is wrong.
    pub fn read(path: &Path) -> Result<Self, String> {
        let state = h5::read_state(path).map_err(|e| e.to_string())?;
        let method = state.meta.method.clone();
        if method != "md" && method != "cd" {
            return Err(format!(
                "{}: method \"{method}\" in the file; a checkpoint is of an \"md\" or \"cd\" run",
                path.display()
            ));
        }
        let file = hdf5::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        if !file.link_exists("checkpoint") {
            return Err(format!(
                "{}: not a checkpoint: it has no /checkpoint group (a state file such as final.h5 or stage-<k>.h5 holds the particles, not the contact histories and the protocol's progress; start a new run from it with particles.file, or restart from checkpoint.h5)",
                path.display()
            ));
        }
        drop(file);
        let mut tables = BTreeMap::new();
        for name in table_names(&method) {
            let t = h5::read_table(path, name).map_err(|e| {
                format!("{e} (every {method} checkpoint has it: the file is damaged or foreign)")
            })?;
            tables.insert(name.to_string(), t);
        }
        Ok(Restart {
            path: path.to_path_buf(),
            state,
            tables,
            method,
        })
    }

    /// Table `name`.
    pub fn table(&self, name: &str) -> Result<&Table, String> {
        self.tables
            .get(name)
            .ok_or_else(|| format!("{}: /{name} is missing", self.path.display()))
    }

    /// A message naming the file, for errors found in its content.
    pub fn bad(&self, what: impl std::fmt::Display) -> String {
        format!("{}: {what}", self.path.display())
    }
}

/// The physics keys (dotted paths; stages as `stage[k]`) whose values differ between two
/// input texts; [`FREE_KEYS`] are left out.
pub fn physics_diff(old: &str, new: &str) -> Result<Vec<String>, String> {
    let parse = |t: &str, which: &str| -> Result<toml::Table, String> {
        t.parse::<toml::Table>()
            .map_err(|e| format!("the {which} input cannot be parsed: {e}"))
    };
    let (a, b) = (parse(old, "checkpoint's")?, parse(new, "new")?);
    let mut out = Vec::new();
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    for k in keys {
        if FREE_KEYS.contains(&k.as_str()) {
            continue;
        }
        diff_value(k, a.get(k), b.get(k), &mut out);
    }
    Ok(out)
}

fn diff_value(path: &str, a: Option<&toml::Value>, b: Option<&toml::Value>, out: &mut Vec<String>) {
    use toml::Value;
    match (a, b) {
        (Some(Value::Table(x)), Some(Value::Table(y))) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            for k in keys {
                diff_value(&format!("{path}.{k}"), x.get(k), y.get(k), out);
            }
        }
        (Some(Value::Array(x)), Some(Value::Array(y)))
            if x.iter().chain(y).all(|v| v.is_table()) =>
        {
            // arrays of tables ([[stage]]): element by element
            let name = if path == "stage" { "stage" } else { path };
            for k in 0..x.len().max(y.len()) {
                diff_value(&format!("{name}[{}]", k + 1), x.get(k), y.get(k), out);
            }
        }
        (Some(x), Some(y)) if same_value(x, y) => {}
        (None, None) => {}
        (x, y) => out.push(format!(
            "{path} ({} → {})",
            x.map_or("absent".into(), |v| v.to_string()),
            y.map_or("absent".into(), |v| v.to_string())
        )),
    }
}

/// Equal values; an integer equals the same float (`kn = 1000` and `kn = 1000.0`).
fn same_value(a: &toml::Value, b: &toml::Value) -> bool {
    use toml::Value;
    match (a, b) {
        (Value::Integer(i), Value::Float(f)) | (Value::Float(f), Value::Integer(i)) => {
            *i as f64 == *f
        }
        _ => a == b,
    }
}

/// What a checkpoint holds, for `granmpi check --restart`.
pub fn describe(r: &Restart, stage_names: &[String]) -> Vec<String> {
    let m = &r.state.meta;
    let mut lines = vec![
        format!("checkpoint       {}", r.path.display()),
        format!(
            "written by       granmpi {}, method {}, step {}, time {:.6e} s",
            m.version, r.method, m.step, m.time
        ),
        format!(
            "state            {} particles, {} contacts, solid fraction {:.5}, box {:?} .. {:?}",
            r.state.particles.id.len(),
            r.state.contacts.i.len(),
            m.solid_fraction,
            m.box_lo,
            m.box_hi
        ),
    ];
    if let Ok(p) = r.table(PROGRESS) {
        let stage = crate::io::h5::scalar(p, "stage", 1)
            .map(|s| s[0] as usize)
            .unwrap_or(usize::MAX);
        let start = crate::io::h5::scalar(p, "start", 2).ok();
        let name = |k: usize| {
            stage_names
                .get(k)
                .map_or("?".to_string(), |n| format!("\"{n}\""))
        };
        lines.push(match start {
            Some(s) if s[0] != 0 => format!(
                "progress         stage {} {} in progress since step {} ({} steps done)",
                stage + 1,
                name(stage),
                s[1],
                m.step.saturating_sub(s[1])
            ),
            _ if stage >= stage_names.len() => {
                format!("progress         every stage done ({} stages)", stage)
            }
            _ => format!(
                "progress         {} stage(s) done; stage {} {} starts next",
                stage,
                stage + 1,
                name(stage)
            ),
        });
    }
    let rows = |n: &str| r.tables.get(n).map_or(0, |t| t.rows);
    if r.method == "md" {
        lines.push(format!(
            "contact history  {} pairs (tangential springs{}), {} wall contacts",
            rows(crate::md::checkpoint::PAIRS),
            if m.wet.is_some() {
                ", liquid bridges"
            } else {
                ""
            },
            rows(crate::md::checkpoint::WALL_CONTACTS)
        ));
    } else {
        lines.push(format!(
            "warm start       {} contact impulses",
            rows(crate::cd::checkpoint::CONTACTS)
        ));
    }
    lines
}

/// Reads a checkpoint and checks it against the scene: the same physics (every key but
/// [`FREE_KEYS`]), a known method.
pub fn open(path: &Path, scene: &Scene) -> Result<Restart, String> {
    let r = Restart::read(path)?;
    let diff = physics_diff(&r.state.meta.input, &scene.text).map_err(|e| r.bad(e))?;
    if !diff.is_empty() {
        return Err(format!(
            "{}: the physics of this input differs from the checkpoint's {}: {}; a restart continues the same run, so only {} may differ (start a new run from a state file with particles.file instead)",
            scene.path.display(),
            path.display(),
            diff.join(", "),
            FREE_KEYS.join(", ")
        ));
    }
    Ok(r)
}

/// The particles of a checkpoint (sorted by id, every rank holds them all) and its box.
pub fn packing(r: &Restart, scene: &Scene) -> Result<(Particles, SimBox), String> {
    let mut p = match scene.method {
        Method::Md => {
            crate::md::checkpoint::read_particles(r.table(crate::md::checkpoint::PARTICLES)?)
                .map_err(|e| r.bad(e))?
                .0
        }
        Method::Cd => {
            // the CD system takes its particles from the table itself (per rank); this
            // copy serves the checks and the wall mass
            let t = r.table(crate::cd::checkpoint::PARTICLES)?;
            crate::io::h5::read_particle_table(t, false, |_| Ok(true)).map_err(|e| r.bad(e))?
        }
    };
    if p.is_empty() {
        return Err(r.bad("the checkpoint holds no particle"));
    }
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_unstable_by_key(|&i| p.id[i]);
    p.permute(&order);
    let m = &r.state.meta;
    let sbox = SimBox {
        lo: V3::from(m.box_lo),
        hi: V3::from(m.box_hi),
        periodic: m.periodic,
    };
    Ok((p, sbox))
}

/// What an MD system resumes from: its scalars table and the contact data.
pub type MdResume<T, C> = (Table, crate::md::checkpoint::Restore<T, C>);

/// The MD contact data and the protocol's progress of a checkpoint.
pub fn md_resume<T: TangentialLaw, C: CohesionLaw>(
    r: &Restart,
    scene: &Scene,
) -> Result<(MdResume<T, C>, Progress<()>), String> {
    use crate::md::checkpoint as mc;
    let (_, x_build) = mc::read_particles(r.table(mc::PARTICLES)?).map_err(|e| r.bad(e))?;
    let restore =
        mc::read_contacts::<T, C>(r.table(mc::PAIRS)?, r.table(mc::WALL_CONTACTS)?, x_build)
            .map_err(|e| r.bad(e))?;
    let progress = progress(r, scene, "md")?;
    Ok(((r.table(mc::SCALARS)?.clone(), restore), progress))
}

/// The protocol's progress of a checkpoint.
pub fn progress<R: StageRecord>(
    r: &Restart,
    scene: &Scene,
    kind: &str,
) -> Result<Progress<R>, String> {
    let names: Vec<String> = scene.stages.iter().map(|s| s.name.clone()).collect();
    Progress::from_tables(
        r.table(PROGRESS)?,
        r.table(TRIAXIAL_ROWS)?,
        r.table(REPORTS)?,
        &names,
        kind,
    )
    .map_err(|e| r.bad(e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diff_names_physics_keys_only() {
        let a = "version = 1\ntitle = \"a\"\n[material]\nkn = 1000\nmu = 0.4\n[output]\nlog_every = 10\n[[stage]]\nkind = \"run\"\nsteps = 5\n";
        let b = "version = 1\ntitle = \"b\"\n[material]\nkn = 1000.0\nmu = 0.5\n[output]\nlog_every = 20\n[checkpoint]\nevery_steps = 3\n[[stage]]\nkind = \"run\"\nsteps = 6\n[[stage]]\nkind = \"run\"\nsteps = 1\n";
        let d = physics_diff(a, b).unwrap();
        assert_eq!(d.len(), 3, "{d:?}");
        assert!(d[0].starts_with("material.mu (0.4 → 0.5)"), "{d:?}");
        assert!(d[1].starts_with("stage[1].steps"), "{d:?}");
        assert!(d[2].starts_with("stage[2] (absent"), "{d:?}");
        assert!(physics_diff(a, a).unwrap().is_empty());
    }
}
