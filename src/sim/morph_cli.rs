//! `morphadapt morph inspect|generate|testset`.
use super::generate::{self, VariantKind};
use super::mjcf;
use super::morphology::Morphology;
use anyhow::Result;
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Subcommand, Debug)]
pub enum MorphCmd {
    /// Print what a robot file compiles to.
    Inspect {
        files: Vec<PathBuf>,
        /// A JSON list, one object per file.
        #[arg(long)]
        json: bool,
        /// With --json: the whole compiled morphology (every field the
        /// simulator and the observation read) instead of the summary.
        #[arg(long)]
        full: bool,
    },
    /// Write UNIMAL robots (DIR/xml/*.xml and DIR/metadata/*.json).
    Generate {
        #[arg(long, default_value_t = 1)]
        count: usize,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        out: PathBuf,
        /// Variants of --of: same limb tree, other kinematics or dynamics.
        #[arg(long, value_enum, requires = "of")]
        variants: Option<VariantKind>,
        #[arg(long, requires = "variants")]
        of: Option<PathBuf>,
    },
    /// Write the six-robot adaptation test set: four held-out robots with
    /// different limb trees, a kinematic variant of one and a dynamic variant
    /// of another (OUT/xml/1..6.xml, OUT/metadata/, OUT/testset.json).
    /// `--near MUTANTS --train TRAIN` is the near set (mutants of four
    /// different training robots, no limb tree a training robot's);
    /// `--holdout DIR` the far set (any robots, e.g. random designs).
    #[command(group(clap::ArgGroup::new("pool").required(true).args(["holdout", "near"])))]
    Testset {
        /// Far set: held-out robots (DIR/xml/*.xml with DIR/metadata/, or DIR/*.xml).
        #[arg(long)]
        holdout: Option<PathBuf>,
        /// Near set: mutants PARENT-mutate-K.xml of the --train robots.
        #[arg(long, requires = "train")]
        near: Option<PathBuf>,
        /// With --near: the training robots (their names and limb trees).
        #[arg(long, requires = "near")]
        train: Option<PathBuf>,
        /// A new or empty directory.
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
}

/// The summary `inspect --json` prints for one file.
#[derive(Serialize)]
struct Summary<'a> {
    file: &'a str,
    num_limbs: usize,
    dof: usize,
    total_mass: f64,
    limbs: Vec<LimbSummary<'a>>,
}

#[derive(Serialize)]
struct LimbSummary<'a> {
    name: &'a str,
    parent: Option<usize>,
    mass: f64,
    pos: [f64; 3],
    joints: Vec<JointSummary<'a>>,
}

#[derive(Serialize)]
struct JointSummary<'a> {
    name: &'a str,
    axis: [f64; 3],
    range_deg: [f64; 2],
    gear: f64,
}

fn summary(m: &Morphology) -> Summary<'_> {
    Summary {
        file: &m.file,
        num_limbs: m.num_limbs,
        dof: m.dof,
        total_mass: m.total_mass,
        limbs: m
            .bodies
            .iter()
            .map(|b| LimbSummary {
                name: &b.name,
                parent: b.parent,
                mass: b.mass,
                pos: b.world_pos,
                joints: b
                    .joints
                    .iter()
                    .map(|j| JointSummary {
                        name: &j.name,
                        axis: j.axis,
                        range_deg: j.range_deg,
                        gear: j.gear,
                    })
                    .collect(),
            })
            .collect(),
    }
}

fn table(m: &Morphology) -> String {
    let mut s = format!(
        "{}: {} limbs, {} dof, total mass {:.4} kg, torso height {:.3} m\n",
        m.file,
        m.num_limbs,
        m.dof,
        m.total_mass,
        m.torso_height()
    );
    s += &format!(
        "  {:>2} {:<10} {:>6} {:>8} {:>24}  joints (axis, range deg, gear)\n",
        "#", "body", "parent", "mass", "world pos"
    );
    for (i, b) in m.bodies.iter().enumerate() {
        let parent = b.parent.map(|p| p.to_string()).unwrap_or("-".into());
        let joints: Vec<String> = b
            .joints
            .iter()
            .map(|j| {
                format!(
                    "{} [{:.3} {:.3} {:.3}] [{} {}] {}",
                    j.name, j.axis[0], j.axis[1], j.axis[2], j.range_deg[0], j.range_deg[1], j.gear
                )
            })
            .collect();
        s += &format!(
            "  {:>2} {:<10} {:>6} {:>8.4} {:>7.3} {:>7.3} {:>7.3}  {}\n",
            i,
            b.name,
            parent,
            b.mass,
            b.world_pos[0],
            b.world_pos[1],
            b.world_pos[2],
            joints.join("; ")
        );
    }
    s
}

pub fn run_morph(cmd: MorphCmd) -> Result<()> {
    match cmd {
        MorphCmd::Inspect { files, json, full } => {
            if files.is_empty() {
                anyhow::bail!("morph inspect: no files given");
            }
            // Load everything first: one bad file fails the command, nothing printed.
            let morphs = files
                .iter()
                .map(|f| mjcf::load(f))
                .collect::<Result<Vec<_>>>()?;
            if full {
                println!("{}", serde_json::to_string_pretty(&morphs)?);
            } else if json {
                let list: Vec<Summary> = morphs.iter().map(summary).collect();
                println!("{}", serde_json::to_string_pretty(&list)?);
            } else {
                for m in &morphs {
                    print!("{}", table(m));
                }
            }
            Ok(())
        }
        MorphCmd::Generate {
            count,
            seed,
            out,
            variants,
            of,
        } => {
            let written = match (variants, of) {
                (Some(kind), Some(of)) => generate::write_variants(&of, kind, count, seed, &out)?,
                _ => generate::write_random(count, seed, &out)?,
            };
            println!(
                "wrote {} robots to {} (xml/, metadata/)",
                written.len(),
                out.display()
            );
            Ok(())
        }
        MorphCmd::Testset {
            holdout,
            near,
            train,
            out,
            seed,
        } => {
            use super::testset::Pool;
            let pool = match (holdout, near, train) {
                (Some(holdout), _, _) => Pool::Far { holdout },
                (None, Some(mutate), Some(train)) => Pool::Near { mutate, train },
                _ => anyhow::bail!(
                    "morph testset: give --holdout DIR, or --near DIR with --train DIR"
                ),
            };
            let set = super::testset::write_testset(&pool, &out, seed)?;
            for r in &set.robots {
                let what = match r.variant_of {
                    Some(n) => format!("{} variant of {n}", r.kind),
                    None => "held out".into(),
                };
                println!(
                    "{}: {} ({what}; from {}, {} limbs, {} dof)",
                    r.number,
                    out.join(&r.file).display(),
                    r.source.display(),
                    r.num_limbs,
                    r.dof
                );
            }
            Ok(())
        }
    }
}
