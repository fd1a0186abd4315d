//! How a run records its robots: `RUN/robots.json` and the metadata
//! `morphadapt.robots` of each of its checkpoints hold one entry per robot
//! file, `{"path": P, "sha256": H}`. P is relative to the run directory, so
//! that a run moved together with its robots, or a clone with `../shared`
//! beside it, finds them again; H is the file's sha256, so that a robot
//! file changed since is refused (naming the file, the record and both
//! hashes) instead of training or evaluating another robot under the old
//! name.
//!
//! Records written before (a list of absolute path strings) load as they
//! are. An entry without `sha256` (rewritten from such a record by
//! `scripts/relativize_paths.py` where the file was not at hand) is found
//! by its path and not checked.
//!
//! A checkpoint's run directory is the one above its `checkpoints/`, or,
//! for a checkpoint exported beside its run (a shipped base:
//! `DIR/base.safetensors` with `DIR/run/`), that `run/`.

use crate::peft::adapter_file::sha256_file;
use crate::util::atomic::write_atomic;
use crate::util::paths::{record_string, relative_to};
use anyhow::{bail, Context, Result};
use serde::Serialize;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// One robot of a record.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RobotEntry {
    /// Relative to the run directory, `/`-separated.
    pub path: String,
    /// Lowercase hex; none in an entry rewritten from an old record whose
    /// file was not at hand.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sha256: Option<String>,
}

/// An entry as stored: an old record's path (used as it is) or a new one.
#[derive(Clone, Debug, PartialEq)]
pub enum Stored {
    Plain(PathBuf),
    Relative(RobotEntry),
}

/// The record of `robots` (paths that open from here) for the run
/// directory `run`, which must exist.
pub fn entries(robots: &[PathBuf], run: &Path) -> Result<Vec<RobotEntry>> {
    robots
        .iter()
        .map(|r| {
            Ok(RobotEntry {
                path: record_string(&relative_to(r, run)?),
                sha256: Some(sha256_file(r)?),
            })
        })
        .collect()
}

/// The metadata value `morphadapt.robots` of `entries`.
pub fn metadata_value(entries: &[RobotEntry]) -> String {
    serde_json::to_string(entries).expect("robot entries serialise")
}

fn is_sha256(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// Reads a record (either form); `origin` names it in errors.
pub fn parse(text: &str, origin: &str) -> Result<Vec<Stored>> {
    let v: Value = serde_json::from_str(text)
        .with_context(|| format!("{origin}: not a list of robots (not JSON)"))?;
    let Value::Array(items) = v else {
        bail!("{origin}: not a list of robots");
    };
    let mut out = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let n = i + 1;
        out.push(match item {
            Value::String(s) => Stored::Plain(PathBuf::from(s)),
            Value::Object(m) => {
                if let Some(k) = m.keys().find(|k| *k != "path" && *k != "sha256") {
                    bail!("{origin}: robot {n}: unknown key `{k}` (an entry has `path` and `sha256`)");
                }
                let path = match m.get("path") {
                    Some(Value::String(p)) if !p.is_empty() => p.clone(),
                    _ => bail!("{origin}: robot {n}: `path` is missing or not a non-empty string"),
                };
                let sha256 = match m.get("sha256") {
                    None | Some(Value::Null) => None,
                    Some(Value::String(h)) if is_sha256(h) => Some(h.clone()),
                    Some(other) => bail!(
                        "{origin}: robot {n}: `sha256` = {other} is not a sha256 (64 lowercase hex digits)"
                    ),
                };
                Stored::Relative(RobotEntry { path, sha256 })
            }
            other => bail!(
                "{origin}: robot {n}: {other} is neither a path nor an object {{\"path\", \"sha256\"}}"
            ),
        });
    }
    Ok(out)
}

/// The robot files of a record: old entries as they are, new ones under
/// `run` (None: the record's run directory is unknown), each checked
/// against its sha256.
pub fn resolve(stored: &[Stored], run: Option<&Path>, origin: &str) -> Result<Vec<PathBuf>> {
    let mut out = Vec::with_capacity(stored.len());
    for (i, s) in stored.iter().enumerate() {
        let n = i + 1;
        let e = match s {
            Stored::Plain(p) => {
                out.push(p.clone());
                continue;
            }
            Stored::Relative(e) => e,
        };
        let Some(run) = run else {
            bail!(
                "{origin}: robot {n} ({}) is recorded relative to the run directory, and this \
                 checkpoint is neither in one (RUN/checkpoints/) nor beside one (run/): give --robots",
                e.path
            );
        };
        let file = run.join(&e.path);
        if !file.is_file() {
            bail!(
                "{origin}: robot {n}: {} does not exist (recorded as {}, relative to the run \
                 directory {}: move a run together with its robots)",
                file.display(),
                e.path,
                run.display()
            );
        }
        let file = std::fs::canonicalize(&file).unwrap_or(file);
        if let Some(want) = &e.sha256 {
            let now = sha256_file(&file)?;
            if &now != want {
                bail!(
                    "robot file {} changed since {origin} recorded it (robot {n}, {}): sha256 {want} \
                     then, {now} now; restore the file, or start a new run on the changed robot",
                    file.display(),
                    e.path
                );
            }
        }
        out.push(file);
    }
    Ok(out)
}

/// `RUN/robots.json` of `layout`'s run directory.
pub fn robots_json(run: &Path) -> PathBuf {
    run.join("robots.json")
}

/// The robots of the run in `run` (its `robots.json`), checked.
pub fn load_run_robots(run: &Path) -> Result<Vec<PathBuf>> {
    let path = robots_json(run);
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let origin = path.display().to_string();
    resolve(&parse(&text, &origin)?, Some(run), &origin)
}

/// Writes `RUN/robots.json`.
pub fn write_run_robots(run: &Path, entries: &[RobotEntry]) -> Result<()> {
    let text = serde_json::to_string_pretty(entries).expect("robot entries serialise");
    write_atomic(&robots_json(run), text.as_bytes())
}

/// The run directory of the checkpoint file `ck`: the directory above its
/// `checkpoints/`, else `run/` beside it (an exported base), else none.
pub fn checkpoint_run_dir(ck: &Path) -> Option<PathBuf> {
    let ck = std::fs::canonicalize(ck).ok()?;
    let dir = ck.parent()?;
    if dir.file_name().is_some_and(|n| n == "checkpoints") {
        return dir.parent().map(Path::to_path_buf);
    }
    let beside = dir.join("run");
    beside.is_dir().then_some(beside)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("morphadapt-rr-{name}-{}", std::process::id()));
        std::fs::remove_dir_all(&d).ok();
        std::fs::create_dir_all(d.join("robots")).unwrap();
        std::fs::create_dir_all(d.join("run")).unwrap();
        std::fs::write(d.join("robots/a.xml"), "<mujoco/>").unwrap();
        d
    }

    #[test]
    fn entries_are_relative_and_hashed_and_resolve_after_a_move() {
        let d = scratch("move");
        let robots = vec![d.join("robots/a.xml")];
        let e = entries(&robots, &d.join("run")).unwrap();
        assert_eq!(e[0].path, "../robots/a.xml");
        assert_eq!(e[0].sha256.as_deref().unwrap().len(), 64);
        write_run_robots(&d.join("run"), &e).unwrap();
        let moved = d.with_file_name(format!(
            "{}-moved",
            d.file_name().unwrap().to_string_lossy()
        ));
        std::fs::remove_dir_all(&moved).ok();
        std::fs::rename(&d, &moved).unwrap();
        let got = load_run_robots(&moved.join("run")).unwrap();
        assert_eq!(
            got,
            vec![moved.join("robots/a.xml").canonicalize().unwrap()]
        );
        std::fs::remove_dir_all(&moved).ok();
    }

    #[test]
    fn a_changed_robot_is_refused_naming_file_record_and_hashes() {
        let d = scratch("changed");
        let e = entries(&[d.join("robots/a.xml")], &d.join("run")).unwrap();
        write_run_robots(&d.join("run"), &e).unwrap();
        std::fs::write(d.join("robots/a.xml"), "<mujoco></mujoco>").unwrap();
        let now = sha256_file(&d.join("robots/a.xml")).unwrap();
        let err = format!("{:#}", load_run_robots(&d.join("run")).unwrap_err());
        let then = e[0].sha256.as_deref().unwrap();
        for want in ["a.xml", "robots.json", then, now.as_str()] {
            assert!(err.contains(want), "{want} missing from: {err}");
        }
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn old_records_load_as_they_are_and_bad_entries_are_named() {
        let s = parse(r#"["/abs/a.xml", {"path": "b.xml"}]"#, "R").unwrap();
        assert_eq!(s[0], Stored::Plain("/abs/a.xml".into()));
        let got = resolve(&s[..1], None, "R").unwrap();
        assert_eq!(got, vec![PathBuf::from("/abs/a.xml")]);
        let e = resolve(&s, None, "R").unwrap_err().to_string();
        assert!(e.contains("robot 2") && e.contains("--robots"), "{e}");
        for (text, want) in [
            (r#"{"a": 1}"#, "not a list"),
            (r#"[{"path": "a", "sha": "x"}]"#, "unknown key `sha`"),
            (r#"[{"path": "a", "sha256": "xyz"}]"#, "`sha256`"),
            (r#"[{"sha256": null}]"#, "`path`"),
            (r#"[3]"#, "robot 1"),
            ("[", "not JSON"),
        ] {
            let e = format!("{:#}", parse(text, "R").unwrap_err());
            assert!(e.contains(want) && e.starts_with("R: "), "{text}: {e}");
        }
    }

    #[test]
    fn a_checkpoint_finds_its_run_directory() {
        let d = scratch("ckdir");
        std::fs::create_dir_all(d.join("run/checkpoints")).unwrap();
        std::fs::write(d.join("run/checkpoints/final.safetensors"), "").unwrap();
        std::fs::write(d.join("base.safetensors"), "").unwrap();
        std::fs::write(d.join("robots/x.safetensors"), "").unwrap();
        let run = d.join("run").canonicalize().unwrap();
        assert_eq!(
            checkpoint_run_dir(&d.join("run/checkpoints/final.safetensors")),
            Some(run.clone())
        );
        assert_eq!(checkpoint_run_dir(&d.join("base.safetensors")), Some(run));
        assert_eq!(checkpoint_run_dir(&d.join("robots/x.safetensors")), None);
        std::fs::remove_dir_all(&d).ok();
    }
}
