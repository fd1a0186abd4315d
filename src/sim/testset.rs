//! The adaptation test set: six robots numbered 1–6 drawn from a pool of
//! held-out robots. Robots 1–4 are pool robots with four different limb
//! trees; robot 5 is a kinematic variant of one of them and robot 6 a
//! dynamic variant of another (the generator's variants, exactly what
//! `morph generate --variants KIND --of SOURCE --seed S --count 1` writes).
//!
//! Two pools ([`Pool`]): **far**, random UNIMAL designs (`--holdout DIR`);
//! **near**, mutants of the training robots (`--near DIR --train DIR`),
//! where robots 1–4 are mutants of four different training robots (a
//! mutant `P-mutate-K` names its parent `P`) and no limb tree among them
//! is a training robot's: the paper's kind of test robot, one mutation
//! away from the evolved population a base learns.
//!
//! Written in the generator's layout, `OUT/xml/N.xml` and
//! `OUT/metadata/N.json`, plus `OUT/testset.json` saying where each came
//! from (paths relative to OUT). The choice depends only on the seed and
//! the sorted file list. The whole directory is built beside OUT and
//! renamed into place, so OUT is either absent, or complete.

use super::generate::{self, Design, VariantKind};
use super::mjcf;
use super::morphology::Morphology;
use super::vec_env::list_robot_files;
use crate::util::atomic::write_atomic;
use crate::util::paths::{record_string, relative_to_new};
use anyhow::{bail, Context, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Held-out robots in a test set.
pub const HELD_OUT: usize = 4;

/// Where the four held-out robots are drawn from.
#[derive(Clone, Debug)]
pub enum Pool {
    /// Any robots (random designs: the far set).
    Far { holdout: PathBuf },
    /// Mutants `P-mutate-K` of the training robots `train/xml/P.xml`.
    Near { mutate: PathBuf, train: PathBuf },
}

impl Pool {
    /// `near` or `far`: the set's name wherever a figure comes from it.
    pub fn name(&self) -> &'static str {
        match self {
            Pool::Far { .. } => "far",
            Pool::Near { .. } => "near",
        }
    }
    fn dir(&self) -> &Path {
        match self {
            Pool::Far { holdout } => holdout,
            Pool::Near { mutate, .. } => mutate,
        }
    }
}

/// The training robot a mutant file `P-mutate-K.xml` was made from: `P`.
pub fn mutant_parent(file: &Path) -> Option<String> {
    let stem = file.file_stem()?.to_str()?;
    let (parent, k) = stem.rsplit_once("-mutate-")?;
    (!parent.is_empty() && !k.is_empty() && k.bytes().all(|b| b.is_ascii_digit()))
        .then(|| parent.to_string())
}

/// One robot of `testset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestRobot {
    /// 1–6.
    pub number: usize,
    /// Relative to OUT: `xml/N.xml`.
    pub file: String,
    /// Relative to OUT: `metadata/N.json`.
    pub metadata: String,
    /// The held-out file it is, or that it is a variant of (in
    /// `testset.json`: relative to OUT, as `holdout` and `train` are).
    pub source: PathBuf,
    /// `held_out`, `kinematic` or `dynamic`.
    pub kind: String,
    /// For a variant: the number of the held-out robot it varies.
    pub variant_of: Option<usize>,
    /// For the near set: the training robot (file stem) that `source`
    /// mutates, or that the robot `variant_of` mutates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parent: Option<String>,
    /// [`limb_tree`] of the robot (a variant shares its base's).
    pub limb_tree: String,
    pub num_limbs: usize,
    pub dof: usize,
}

/// `OUT/testset.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TestSet {
    pub seed: u64,
    /// `near` or `far` ([`Pool::name`]); sets written before the near set
    /// existed are far.
    #[serde(default = "far")]
    pub set: String,
    /// The pool the robots came from (the mutants for near).
    pub holdout: PathBuf,
    /// For near: the training robots whose limb trees were excluded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train: Option<PathBuf>,
    pub robots: Vec<TestRobot>,
}

/// The limb tree's shape, independent of body names, numbers and child
/// order: each body is `(` its children's codes, sorted, `)` (the AHU
/// encoding of the rooted tree at the torso). Two robots have the same limb
/// tree exactly when their codes are equal.
pub fn limb_tree(m: &Morphology) -> String {
    fn code(m: &Morphology, i: usize) -> String {
        let mut kids: Vec<String> = (0..m.bodies.len())
            .filter(|&c| m.bodies[c].parent == Some(i))
            .map(|c| code(m, c))
            .collect();
        kids.sort();
        format!("({})", kids.concat())
    }
    code(m, 0)
}

/// One robot to write: its text, its metadata text and its record.
struct Entry {
    xml: String,
    metadata: String,
    record: TestRobot,
}

fn far() -> String {
    "far".into()
}

/// A held-out robot: its file, parsed morphology and limb tree, and for
/// the near set the training robot it mutates.
struct Candidate {
    path: PathBuf,
    morph: Morphology,
    tree: String,
    parent: Option<String>,
}

/// The limb trees of the training robots, and their file stems.
fn training_trees(train: &Path) -> Result<(HashSet<String>, HashSet<String>)> {
    let mut trees = HashSet::new();
    let mut names = HashSet::new();
    for p in list_robot_files(train)? {
        trees.insert(limb_tree(&mjcf::load(&p)?));
        if let Some(n) = p.file_stem().and_then(|s| s.to_str()) {
            names.insert(n.to_string());
        }
    }
    Ok((trees, names))
}

/// The pool's robots that may be drawn: every one for far; for near the
/// mutants of a training robot whose limb tree no training robot has.
fn candidates(pool: &Pool) -> Result<Vec<Candidate>> {
    let files = list_robot_files(pool.dir())?;
    let train = match pool {
        Pool::Near { train, .. } => Some(training_trees(train)?),
        Pool::Far { .. } => None,
    };
    let mut out = Vec::new();
    for p in &files {
        let morph = mjcf::load(p)?;
        let tree = limb_tree(&morph);
        let parent = match &train {
            None => None,
            Some((trees, names)) => {
                let Some(parent) = mutant_parent(p) else {
                    bail!(
                        "robot file {}: a near pool holds mutants named PARENT-mutate-K.xml",
                        p.display()
                    );
                };
                if !names.contains(&parent) {
                    bail!(
                        "robot file {}: its parent {parent} is not among the training robots",
                        p.display()
                    );
                }
                if trees.contains(&tree) {
                    continue;
                }
                Some(parent)
            }
        };
        out.push(Candidate {
            path: p.clone(),
            morph,
            tree,
            parent,
        });
    }
    Ok(out)
}

/// Chooses and builds the test set in memory (nothing is written).
fn build(pool: &Pool, seed: u64) -> Result<(TestSet, Vec<Entry>)> {
    let holdout = pool.dir();
    let mut cands = candidates(pool)?;
    let eligible = cands.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    cands.shuffle(&mut rng);
    let mut chosen: Vec<Candidate> = Vec::new();
    for c in cands {
        let new_tree = chosen.iter().all(|h| h.tree != c.tree);
        let new_parent = c.parent.is_none() || chosen.iter().all(|h| h.parent != c.parent);
        if chosen.len() < HELD_OUT && new_tree && new_parent {
            chosen.push(c);
        }
    }
    if chosen.len() < HELD_OUT {
        let what = match pool {
            Pool::Far { .. } => "different limb trees",
            Pool::Near { .. } => {
                "different limb trees (none a training robot's) from different parents"
            }
        };
        bail!(
            "{} pool {}: its {eligible} eligible robots give {} {what}, a test set needs {HELD_OUT}",
            pool.name(),
            holdout.display(),
            chosen.len()
        );
    }

    let mut entries = Vec::new();
    for (k, c) in chosen.iter().enumerate() {
        let number = k + 1;
        let xml = std::fs::read_to_string(&c.path)
            .with_context(|| format!("robot file {}: cannot read", c.path.display()))?;
        entries.push(Entry {
            xml,
            metadata: held_out_metadata(&c.path, &c.morph)?,
            record: record(number, &c.path, "held_out", None, c),
        });
    }

    // The variants' bases: two different held-out robots, drawn by the
    // seed, among those whose UNIMAL design can be recovered.
    let mut order: Vec<usize> = (0..HELD_OUT).collect();
    order.shuffle(&mut rng);
    let mut used = None;
    for (number, kind) in [(5, VariantKind::Kinematic), (6, VariantKind::Dynamic)] {
        let mut made = None;
        let mut why = Vec::new();
        for &b in order.iter().filter(|&&b| Some(b) != used) {
            match generate::variant_robots(&chosen[b].path, kind, 1, seed) {
                Ok(mut v) => {
                    made = Some((b, v.remove(0)));
                    break;
                }
                Err(e) => why.push(format!("{e:#}")),
            }
        }
        let Some((b, g)) = made else {
            bail!(
                "{} pool {}: no held-out robot left to make a {kind:?} variant of: {}",
                pool.name(),
                holdout.display(),
                why.join("; ")
            );
        };
        used = Some(b);
        let base = &chosen[b];
        let kind_name = match kind {
            VariantKind::Kinematic => "kinematic",
            VariantKind::Dynamic => "dynamic",
        };
        let mut metadata = serde_json::to_string_pretty(&g.metadata)?;
        metadata.push('\n');
        let mut rec = record(number, &base.path, kind_name, Some(b + 1), base);
        let m = mjcf::parse(&g.xml, &format!("variant {number}"))?;
        rec.num_limbs = m.num_limbs;
        rec.dof = m.dof;
        entries.push(Entry {
            xml: g.xml,
            metadata,
            record: rec,
        });
    }
    let set = TestSet {
        seed,
        set: pool.name().into(),
        holdout: holdout.to_path_buf(),
        train: match pool {
            Pool::Near { train, .. } => Some(train.clone()),
            Pool::Far { .. } => None,
        },
        robots: entries.iter().map(|e| e.record.clone()).collect(),
    };
    Ok((set, entries))
}

fn record(
    number: usize,
    source: &Path,
    kind: &str,
    variant_of: Option<usize>,
    c: &Candidate,
) -> TestRobot {
    TestRobot {
        number,
        file: format!("xml/{number}.xml"),
        metadata: format!("metadata/{number}.json"),
        source: source.to_path_buf(),
        kind: kind.into(),
        variant_of,
        parent: c.parent.clone(),
        limb_tree: c.tree.clone(),
        num_limbs: c.morph.num_limbs,
        dof: c.morph.dof,
    }
}

/// The held-out file's own metadata (`DIR/metadata/NAME.json`) as it is,
/// else the metadata of its recovered design.
fn held_out_metadata(xml: &Path, m: &Morphology) -> Result<String> {
    if generate::read_metadata_beside(xml)?.is_some() {
        let p = xml
            .parent()
            .and_then(Path::parent)
            .expect("metadata was found beside it")
            .join("metadata")
            .join(xml.file_stem().expect("a file name"))
            .with_extension("json");
        return std::fs::read_to_string(&p)
            .with_context(|| format!("metadata file {}: cannot read", p.display()));
    }
    let d = Design::from_morphology(m, None).with_context(|| {
        format!(
            "robot file {}: no metadata beside it and its UNIMAL design cannot be recovered",
            xml.display()
        )
    })?;
    let mut s = serde_json::to_string_pretty(&d.metadata())?;
    s.push('\n');
    Ok(s)
}

impl TestSet {
    /// This set with its paths relative to the directory `dir` (which
    /// need not exist yet): what `testset.json` holds, so that the test set
    /// moved together with its pool still names it.
    fn relative_to(&self, dir: &Path) -> Result<TestSet> {
        let rel = |p: &Path| -> Result<PathBuf> {
            Ok(PathBuf::from(record_string(&relative_to_new(p, dir)?)))
        };
        let mut set = self.clone();
        set.holdout = rel(&self.holdout)?;
        set.train = self.train.as_deref().map(rel).transpose()?;
        for r in &mut set.robots {
            r.source = rel(&r.source)?;
        }
        Ok(set)
    }

    /// `DIR/testset.json`, its paths made usable from here (joined to DIR;
    /// a set written before they were relative holds them as given).
    pub fn load(dir: &Path) -> Result<TestSet> {
        let path = dir.join("testset.json");
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let mut set: TestSet = serde_json::from_str(&text)
            .with_context(|| format!("{}: not a test set", path.display()))?;
        set.holdout = dir.join(&set.holdout);
        set.train = set.train.map(|t| dir.join(t));
        for r in &mut set.robots {
            r.source = dir.join(&r.source);
        }
        Ok(set)
    }
}

/// Builds the test set from `holdout` and writes it to `out`, which must not
/// exist or be empty. Returns the set with its paths as given;
/// `testset.json` holds them relative to `out`.
pub fn write_testset(pool: &Pool, out: &Path, seed: u64) -> Result<TestSet> {
    if out.exists() {
        let empty = out.is_dir()
            && std::fs::read_dir(out)
                .with_context(|| format!("reading {}", out.display()))?
                .next()
                .is_none();
        if !empty {
            bail!(
                "{} exists and is not an empty directory; a test set is written only into a new or empty one",
                out.display()
            );
        }
    }
    let (set, entries) = build(pool, seed)?;
    let stored = set.relative_to(out)?;
    let tmp = crate::util::atomic::temp_beside(out)?;
    let staged = stage(&tmp, &stored, &entries);
    let moved = staged.and_then(|()| {
        std::fs::rename(&tmp, out)
            .with_context(|| format!("renaming {} to {}", tmp.display(), out.display()))
    });
    if moved.is_err() {
        std::fs::remove_dir_all(&tmp).ok();
    }
    moved?;
    Ok(set)
}

fn stage(tmp: &Path, set: &TestSet, entries: &[Entry]) -> Result<()> {
    for e in entries {
        write_atomic(&tmp.join(&e.record.file), e.xml.as_bytes())?;
        write_atomic(&tmp.join(&e.record.metadata), e.metadata.as_bytes())?;
    }
    let mut js = serde_json::to_string_pretty(set)?;
    js.push('\n');
    write_atomic(&tmp.join("testset.json"), js.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree(parents: &[Option<usize>]) -> String {
        let mut m = mjcf::parse(&generate::random_robot(0, 1).unwrap().xml, "t.xml").unwrap();
        let b0 = m.bodies[0].clone();
        m.bodies = parents
            .iter()
            .map(|&p| {
                let mut b = b0.clone();
                b.parent = p;
                b
            })
            .collect();
        limb_tree(&m)
    }

    #[test]
    fn limb_trees_ignore_child_order_and_see_shape() {
        // torso with a chain of two and a single limb, children in either order
        let a = tree(&[None, Some(0), Some(1), Some(0)]);
        let b = tree(&[None, Some(0), Some(0), Some(2)]);
        assert_eq!(a, b);
        assert_eq!(a, "((())())");
        // three limbs on the torso is another tree
        assert_ne!(a, tree(&[None, Some(0), Some(0), Some(0)]));
    }
}
