//! The layers of the library point one way (docs/architecture.md): a module imports only
//! from the layers below its own, and only the communication layer, the HDF5 writer and the
//! application touch MPI. Read from the sources, so that an import uphill fails here.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The layers, bottom up: each module may import the modules of the layers below its own
/// (and its own submodules), never one of its layer or above.
const LAYERS: &[&[&str]] = &[
    &["exact", "exit"],
    &["particles"],
    &["domain", "system"],
    &["io", "laws", "neighbor", "walls"],
    &["geometry"],
    &["md", "cd"],
    &["config", "analysis"],
    &["protocol"],
    &["app"],
];

/// The files (outside `src/domain/mpi_comm.rs`, `src/io/h5/`, `src/app/` and `src/main.rs`)
/// may not name the `mpi` crate.
const MPI_ALLOWED: &[&str] = &[
    "src/domain/mpi_comm.rs",
    "src/io/h5/",
    "src/app/",
    "src/main.rs",
];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|l| l.contains(&module))
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The file's code without its unit tests (the `#[cfg(test)]` module at the end of a file)
/// and without comments.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = match text.find("#[cfg(test)]") {
        Some(k) => &text[..k],
        None => &text[..],
    };
    text.lines()
        .map(|l| l.split("//").next().unwrap_or(""))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The top-level modules a piece of code names as `crate::<module>`.
fn crate_imports(code: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(k) = rest.find("crate::") {
        rest = &rest[k + "crate::".len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        assert!(
            !name.is_empty(),
            "a grouped import `crate::{{...}}`: name each module (this test reads them one by one)"
        );
        out.push(name);
    }
    out
}

/// The top-level module of a source file (`src/md/kernel.rs` → `md`), None for the crate
/// root and the binary.
fn module_of(root: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(root.join("src")).unwrap();
    let first = rel
        .components()
        .next()?
        .as_os_str()
        .to_string_lossy()
        .to_string();
    let name = first.trim_end_matches(".rs").to_string();
    (name != "lib" && name != "main").then_some(name)
}

#[test]
fn every_module_imports_only_from_the_layers_below_its_own() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    files.sort();
    let mut uphill: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut seen = 0;
    for f in &files {
        let Some(module) = module_of(&root, f) else {
            continue;
        };
        let own = layer_of(&module)
            .unwrap_or_else(|| panic!("{}: module {module} is in no layer of LAYERS", f.display()));
        for dep in crate_imports(&code(f)) {
            seen += 1;
            if dep == module {
                continue;
            }
            let theirs = layer_of(&dep).unwrap_or_else(|| {
                panic!("{}: crate::{dep} is in no layer of LAYERS", f.display())
            });
            if theirs >= own {
                uphill
                    .entry(format!("{} ({module}, layer {own})", f.display()))
                    .or_default()
                    .push(format!("{dep} (layer {theirs})"));
            }
        }
    }
    assert!(
        seen > 100,
        "only {seen} imports found: the sources were not read"
    );
    assert!(
        uphill.is_empty(),
        "imports that do not point down the layers:\n{:#?}",
        uphill
    );
}

/// Whether code names the `mpi` crate (`mpi::...` not part of a longer name).
fn names_mpi(code: &str) -> bool {
    code.match_indices("mpi::").any(|(k, _)| {
        !code[..k]
            .chars()
            .next_back()
            .is_some_and(|c| c.is_ascii_alphanumeric() || c == '_')
    })
}

#[test]
fn only_the_communication_layer_the_hdf5_writer_and_the_application_touch_mpi() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    rust_files(&root.join("src"), &mut files);
    let mut named = 0;
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap().to_string_lossy().to_string();
        if names_mpi(&code(f)) {
            named += 1;
            assert!(
                MPI_ALLOWED.iter().any(|a| rel.starts_with(a)),
                "{rel} names the mpi crate; only {MPI_ALLOWED:?} may"
            );
        }
    }
    assert!(named >= 3, "the mpi crate was found in {named} files only");
}

#[test]
fn the_layer_table_knows_every_module_of_the_library() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let lib = std::fs::read_to_string(root.join("src/lib.rs")).unwrap();
    for l in lib.lines() {
        if let Some(m) = l.strip_prefix("pub mod ") {
            let m = m.trim_end_matches(';');
            assert!(
                layer_of(m).is_some(),
                "src/lib.rs has module {m}, LAYERS does not"
            );
        }
    }
}
