//! The output directory of a run and its log (the console and `log.txt`).

use std::io::Write;
use std::path::PathBuf;

use super::{agree, exit, Options};
use crate::config::Scene;
use crate::domain::Comm;

/// stdout plus a log file.
pub struct Tee {
    file: Option<std::fs::File>,
}

/// Creates the output directory (`--out`, or `results/<input stem>/`) and, on rank 0, its
/// log file: only once every check has passed. Collective.
pub fn open_output(
    scene: &Scene,
    opts: &Options,
    comm: &dyn Comm,
    particles: u64,
) -> Result<(PathBuf, Tee), (i32, Option<String>)> {
    let root = comm.rank() == 0;
    let out_dir = opts.out.clone().unwrap_or_else(|| {
        PathBuf::from("results").join(
            scene
                .path
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_else(|| "run".into()),
        )
    });
    let made = if root {
        std::fs::create_dir_all(&out_dir).map_err(|e| {
            (
                exit::IO,
                format!(
                    "{}: cannot create the output directory: {e}",
                    out_dir.display()
                ),
            )
        })
    } else {
        Ok(())
    };
    agree(comm, made)?;
    // the log (appended to when a run is resumed), and the room the files will need
    let file = if root {
        let log = out_dir.join("log.txt");
        let opened = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(opts.restart.is_some())
            .truncate(opts.restart.is_none())
            .open(&log)
            .map_err(|e| {
                (
                    exit::IO,
                    format!(
                        "{}: cannot write in the output directory: {e}",
                        log.display()
                    ),
                )
            })
            .and_then(|f| {
                crate::io::room::check_room(&out_dir, particles).map_err(|m| (exit::IO, m))?;
                Ok(f)
            });
        match opened {
            Ok(f) => Ok(Some(f)),
            Err(e) => Err(e),
        }
    } else {
        Ok(None)
    };
    let file = agree(comm, file)?;
    Ok((out_dir, Tee { file }))
}

impl Write for Tee {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        std::io::stdout().write_all(buf)?;
        if let Some(f) = self.file.as_mut() {
            f.write_all(buf)?;
        }
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        std::io::stdout().flush()?;
        if let Some(f) = self.file.as_mut() {
            f.flush()?;
        }
        Ok(())
    }
}
