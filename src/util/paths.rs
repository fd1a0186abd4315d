//! Paths between files, for the records a run writes: each names the files
//! it depends on relative to its own directory, so that a clone elsewhere,
//! or a directory moved together with its inputs, finds them again.

use anyhow::{Context, Result};
use std::path::{Component, Path, PathBuf};

/// `target` relative to the directory `base` (both made absolute and
/// canonical first, so `..` and symlinks are resolved).
pub fn relative_to(target: &Path, base: &Path) -> Result<PathBuf> {
    let t = target
        .canonicalize()
        .with_context(|| format!("resolving {}", target.display()))?;
    let b = base
        .canonicalize()
        .with_context(|| format!("resolving {}", base.display()))?;
    Ok(between(&t, &b))
}

/// [`relative_to`] for a directory `base` that may not exist yet (a
/// directory about to be renamed into place): from its nearest existing
/// ancestor, one `..` more per missing component. An absolute `target`
/// that is gone (a base removed while its finetune runs) is taken as it is,
/// so that a record naming it can still be written.
pub fn relative_to_new(target: &Path, base: &Path) -> Result<PathBuf> {
    let base =
        std::path::absolute(base).with_context(|| format!("resolving {}", base.display()))?;
    let mut missing = Vec::new();
    let mut at = base.as_path();
    while !at.exists() {
        let (Some(parent), Some(name)) = (at.parent(), at.file_name()) else {
            break;
        };
        missing.push(name.to_os_string());
        at = parent;
    }
    let t = match target.canonicalize() {
        Ok(t) => t,
        Err(_) if target.is_absolute() => target.to_path_buf(),
        Err(e) => {
            return Err(e).with_context(|| format!("resolving {}", target.display()));
        }
    };
    let mut b = at
        .canonicalize()
        .with_context(|| format!("resolving {}", at.display()))?;
    for name in missing.into_iter().rev() {
        b.push(name);
    }
    Ok(between(&t, &b))
}

/// The path from the absolute, normalised directory `b` to `t`.
fn between(t: &Path, b: &Path) -> PathBuf {
    let tc: Vec<Component> = t.components().collect();
    let bc: Vec<Component> = b.components().collect();
    let common = tc.iter().zip(&bc).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..bc.len() {
        out.push("..");
    }
    for c in &tc[common..] {
        out.push(c.as_os_str());
    }
    if out.as_os_str().is_empty() {
        out.push(".");
    }
    out
}

/// A path as a record stores it: `/`-separated text.
pub fn record_string(p: &Path) -> String {
    p.components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect::<Vec<_>>()
        .join("/")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_directory_not_made_yet_counts_from_its_existing_ancestor() {
        let d = std::env::temp_dir().join(format!("morphadapt-paths-{}", std::process::id()));
        std::fs::create_dir_all(d.join("in")).unwrap();
        std::fs::write(d.join("in/f.xml"), "").unwrap();
        let rel = relative_to_new(&d.join("in/f.xml"), &d.join("new/deeper")).unwrap();
        assert_eq!(rel, PathBuf::from("../../in/f.xml"));
        assert_eq!(
            relative_to(&d.join("in/f.xml"), &d).unwrap(),
            PathBuf::from("in/f.xml")
        );
        assert_eq!(record_string(Path::new("../a/b.xml")), "../a/b.xml");
        std::fs::remove_dir_all(&d).ok();
    }
}
