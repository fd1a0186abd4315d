//! The quick config (configs/quick/flat.toml, built in) and the generated
//! robots it trains on, those that pass a viability test: what
//! `morphadapt demo --from-scratch` (`demo::scratch`) and `bench memory`
//! run, and what the demo's transfer picks its robot from.

use anyhow::{Context, Result};
use std::path::PathBuf;

/// configs/quick/flat.toml, built into the binary.
pub const QUICK_FLAT: &str = include_str!("../../configs/quick/flat.toml");
/// Robots the demo generates (with this generator seed).
pub const DEMO_ROBOT_SEED: u64 = 7;

/// Random designs are not all viable: most fall over at rest, and most of
/// those that stand are toppled by a random policy within tens of steps
/// (tall designs then learn to lunge forward and fall, worth more under
/// γ 0.99 than a slow walk). The demo keeps designs that stand `STAND_STEPS`
/// steps with zero torques, survive a whole episode of uniformly random
/// actions for each of `RANDOM_SEEDS`, and have at least `MIN_LIMBS` limbs.
pub const STAND_STEPS: usize = 1000;
pub const RANDOM_SEEDS: [u64; 3] = [0, 1, 2];
pub const MIN_LIMBS: usize = 3;
/// How many generated designs the demo tries at most.
pub const MAX_CANDIDATES: usize = 400;

/// Whether the robot in `xml` passes the demo's viability test (above).
pub fn viable(xml: &std::path::Path) -> Result<bool> {
    use crate::sim::rollout::{rollout, ActionKind, RolloutSpec};
    // the full load (MuJoCo-style compile + rapier), as in training
    let t = crate::sim::vec_env::Robot::load(xml)?.template;
    let survives = |seed, actions| {
        let r = rollout(&t, &RolloutSpec::flat(STAND_STEPS, seed, actions));
        r.terminated_at.is_none() && r.steps == STAND_STEPS
    };
    Ok(t.body_names.len() - 1 >= MIN_LIMBS
        && survives(0, ActionKind::Zero)
        && RANDOM_SEEDS
            .iter()
            .all(|&s| survives(s, ActionKind::Random)))
}

/// The first `n` candidates whose file passes `viable` (fewer if the
/// candidates run out), and how many candidates were tried.
fn first_viable<T>(
    n: usize,
    candidates: impl Iterator<Item = Result<(PathBuf, T)>>,
) -> Result<(Vec<T>, usize)> {
    let mut keep = Vec::new();
    let mut tried = 0;
    for c in candidates {
        let (file, item) = c?;
        tried += 1;
        if viable(&file)? {
            keep.push(item);
            if keep.len() == n {
                break;
            }
        }
    }
    Ok((keep, tried))
}

/// Writes the first `n` viable generated robots to DIR/robots; returns
/// their files and how many designs were tried.
pub fn viable_robots(n: usize, dir: &std::path::Path) -> Result<(Vec<PathBuf>, usize)> {
    use crate::sim::generate;
    let cand_dir = dir.join("candidates");
    let candidates = (0..MAX_CANDIDATES).map(|i| {
        let g = generate::random_robot(i, DEMO_ROBOT_SEED)?;
        let f = generate::write_all(std::slice::from_ref(&g), &cand_dir)?.remove(0);
        Ok((f, g))
    });
    let (keep, tried) = first_viable(n, candidates)?;
    anyhow::ensure!(
        keep.len() == n,
        "only {} of {tried} generated robots pass the viability test; the demo needs {n}",
        keep.len()
    );
    std::fs::remove_dir_all(&cand_dir).ok();
    Ok((generate::write_all(&keep, &dir.join("robots"))?, tried))
}

/// Copies the first `n` viable robots of `from` (file-name order) to
/// DIR/robots/xml; returns the copies and how many files were tried.
pub fn viable_robots_from(
    n: usize,
    from: &std::path::Path,
    dir: &std::path::Path,
) -> Result<(Vec<PathBuf>, usize)> {
    let files = crate::sim::vec_env::list_robot_files(from)?;
    let (keep, tried) = first_viable(n, files.into_iter().map(|f| Ok((f.clone(), f))))?;
    anyhow::ensure!(
        keep.len() == n,
        "{}: only {} of its {tried} robots pass the viability test; the demo needs {n}",
        from.display(),
        keep.len()
    );
    let out = dir.join("robots").join("xml");
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    keep.iter()
        .map(|f| {
            let to = out.join(f.file_name().expect("listed files have names"));
            let text = std::fs::read(f).with_context(|| format!("reading {}", f.display()))?;
            crate::util::atomic::write_atomic(&to, &text)?;
            Ok(to)
        })
        .collect::<Result<Vec<_>>>()
        .map(|copies| (copies, tried))
}
