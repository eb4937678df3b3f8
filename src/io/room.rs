//! Room on the disk: what a run's files need, checked before it starts, and before each
//! write (a full disk is found now, not after hours).

use std::path::Path;

/// Bytes a run of `particles` particles may need at once in its output directory: a
/// checkpoint being written beside the previous one and a state file (about 1.5 kB per
/// particle each, contacts included), and a margin.
pub fn room_needed(particles: u64) -> u64 {
    3 * 1536 * particles + (16 << 20)
}

/// Refuses an output directory without room for the files of the run (checked before it
/// starts: a full disk is found now, not after hours).
pub fn check_room(dir: &Path, particles: u64) -> Result<(), String> {
    let Some(free) = free_bytes(dir) else {
        return Ok(());
    };
    let need = room_needed(particles);
    if free < need {
        return Err(format!(
            "{}: only {:.1} MB free on its file system; a run of {particles} particles needs about {:.1} MB there (a checkpoint written beside the previous one, and a state file); free some space or choose another --out",
            dir.display(),
            free as f64 / 1e6,
            need as f64 / 1e6
        ));
    }
    Ok(())
}

/// Free bytes for an unprivileged user on the file system of `dir` (None: unknown).
pub fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: a valid NUL-terminated path and a statvfs struct to fill.
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return None;
    }
    Some(st.f_bavail as u64 * st.f_frsize as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_output_without_room_is_refused_before_the_run() {
        let dir = tempfile::tempdir().unwrap();
        assert!(check_room(dir.path(), 1000).is_ok());
        let free = free_bytes(dir.path()).unwrap();
        let e = check_room(dir.path(), free / 1000).unwrap_err();
        assert!(
            e.contains("MB free") && e.contains(&*dir.path().to_string_lossy()),
            "{e}"
        );
    }
}
