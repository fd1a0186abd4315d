//! The sweep spec (TOML): which finetune runs a study is made of. Paths are
//! relative to the spec file; every table denies unknown keys, and each
//! error names the spec file and the key.

use anyhow::{bail, Context, Result};
use serde::Deserialize;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use crate::sim::task::TaskKind;
use crate::sim::vec_env::list_robot_files;

/// The methods `finetune --method` takes.
pub const METHODS: [&str; 9] = [
    "e2e",
    "scratch",
    "zero-shot",
    "layers",
    "embedding",
    "decoder",
    "lora",
    "adapter",
    "prefix",
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    name: String,
    task: Option<String>,
    tasks: Option<Vec<String>>,
    config: Option<PathBuf>,
    bases: Vec<PathBuf>,
    robots: Vec<PathBuf>,
    seeds: usize,
    /// The first run seed: seed i (of `seeds`) runs with first_seed + i.
    #[serde(default)]
    first_seed: u64,
    steps: u64,
    #[serde(default = "default_eval_episodes")]
    eval_episodes: usize,
    #[serde(default)]
    deterministic: bool,
    checkpoint_every: Option<usize>,
    #[serde(default, rename = "method")]
    methods: Vec<toml::Table>,
}

fn default_eval_episodes() -> usize {
    32
}

/// The finetune options a `[[method]]` table may carry besides `name`,
/// `group` and `method`: finetune's flag names in snake_case. Only read to
/// check names and types; the plan keeps the table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(dead_code)]
struct MethodOptions {
    layers: Option<Vec<usize>>,
    embedding: Option<String>,
    lora_targets: Option<Vec<String>>,
    rank: Option<usize>,
    alpha: Option<f64>,
    rslora: Option<bool>,
    lora_init_std: Option<f64>,
    adapter_kind: Option<String>,
    adapter_hidden: Option<usize>,
    prefix_tokens: Option<usize>,
    prefix_layer: Option<usize>,
    prefix_per_layer: Option<bool>,
    prefix_gate: Option<bool>,
    prefix_init: Option<String>,
    prefix_inits: Option<Vec<String>>,
    critic: Option<String>,
}

/// One `[[method]]` table, checked.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodSpec {
    /// Row label in reports; unique within the spec.
    pub name: String,
    /// Default: `name`.
    pub group: String,
    /// finetune's `--method`.
    pub method: String,
    /// The other keys as written (finetune options in snake_case). A
    /// `prefix_init` directory is resolved to an absolute path.
    pub options: serde_json::Map<String, serde_json::Value>,
    /// For `prefix_init = "pretrained"`: the prefix adapter directory of
    /// each base (`pretrain --base --method prefix`), seed i using the
    /// i-th; absolute. Kept out of `options`, so that the report sees one
    /// configuration across seeds.
    pub prefix_inits: Vec<PathBuf>,
}

/// A checked spec with absolute paths.
#[derive(Clone, Debug, PartialEq)]
pub struct Spec {
    /// The spec file itself.
    pub path: PathBuf,
    pub name: String,
    /// Canonical names: "flat", "variable", "obstacle".
    pub tasks: Vec<String>,
    pub config: Option<PathBuf>,
    pub bases: Vec<PathBuf>,
    /// Every robot file, in spec order (a directory's files sorted by name).
    pub robots: Vec<PathBuf>,
    pub seeds: usize,
    /// Run seeds are first_seed, first_seed + 1, …; bases[i] still goes to
    /// the i-th.
    pub first_seed: u64,
    pub steps: u64,
    pub eval_episodes: usize,
    pub deterministic: bool,
    pub checkpoint_every: Option<usize>,
    pub methods: Vec<MethodSpec>,
}

fn canonical_task(s: &str) -> Result<&'static str> {
    Ok(match TaskKind::parse(s)? {
        TaskKind::Flat => "flat",
        TaskKind::Variable => "variable",
        TaskKind::Obstacle => "obstacle",
    })
}

fn one_of(key: &str, v: &str, allowed: &[&str]) -> Result<()> {
    if !allowed.contains(&v) {
        bail!("`{key}` = {v:?}: want one of {allowed:?}");
    }
    Ok(())
}

impl Spec {
    pub fn load(path: &Path) -> Result<Spec> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading sweep spec {}", path.display()))?;
        Spec::parse(&text, path)
    }

    /// `path` is the spec file: errors name it and relative paths start
    /// from its directory.
    pub fn parse(text: &str, path: &Path) -> Result<Spec> {
        let file = path.display();
        let raw: RawSpec =
            toml::from_str(text).map_err(|e| anyhow::anyhow!("sweep spec {file}: {e}"))?;
        let base_dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        let base_dir = std::path::absolute(base_dir)
            .with_context(|| format!("sweep spec {file}: resolving its directory"))?;
        Spec::check(raw, path, &base_dir).with_context(|| format!("sweep spec {file}"))
    }

    fn check(raw: RawSpec, path: &Path, dir: &Path) -> Result<Spec> {
        let resolve = |p: &Path| dir.join(p);
        if raw.name.trim().is_empty() {
            bail!("`name` is empty");
        }
        let tasks: Vec<String> = match (&raw.task, &raw.tasks) {
            (Some(_), Some(_)) => bail!("give `task` or `tasks`, not both"),
            (None, None) => bail!("missing `task` (or `tasks`)"),
            (Some(t), None) => vec![canonical_task(t).context("`task`")?.to_string()],
            (None, Some(ts)) => {
                if ts.is_empty() {
                    bail!("`tasks` is empty");
                }
                let mut out = Vec::new();
                for t in ts {
                    let c = canonical_task(t).context("`tasks`")?.to_string();
                    if out.contains(&c) {
                        bail!("`tasks` lists {c:?} twice");
                    }
                    out.push(c);
                }
                out
            }
        };
        if raw.seeds == 0 {
            bail!("`seeds` must be > 0");
        }
        if raw.steps == 0 {
            bail!("`steps` must be > 0");
        }
        if raw.eval_episodes == 0 {
            bail!("`eval_episodes` must be > 0");
        }
        if raw.checkpoint_every == Some(0) {
            bail!("`checkpoint_every` must be > 0");
        }
        let config = match &raw.config {
            Some(c) => {
                let p = resolve(c);
                if !p.is_file() {
                    bail!("`config`: {} does not exist", p.display());
                }
                Some(p)
            }
            None => None,
        };
        if raw.bases.len() < raw.seeds {
            bail!(
                "`bases` has {} checkpoints for {} seeds: seed i uses bases[i], so give at least as many bases as seeds",
                raw.bases.len(),
                raw.seeds
            );
        }
        let mut bases = Vec::new();
        for b in &raw.bases {
            let p = resolve(b);
            if !p.is_file() {
                bail!("`bases`: base checkpoint {} does not exist", p.display());
            }
            bases.push(p);
        }
        if raw.robots.is_empty() {
            bail!("`robots` is empty: list robot files or directories");
        }
        let mut robots = Vec::new();
        for r in &raw.robots {
            let p = resolve(r);
            if p.is_dir() {
                robots.extend(list_robot_files(&p).context("`robots`")?);
            } else if p.is_file() {
                robots.push(p);
            } else {
                bail!("`robots`: {} does not exist", p.display());
            }
        }
        let mut seen = BTreeSet::new();
        for r in &robots {
            if !seen.insert(r.clone()) {
                bail!("`robots`: {} is listed twice", r.display());
            }
        }
        if raw.methods.is_empty() {
            bail!("no `[[method]]` tables");
        }
        let mut methods: Vec<MethodSpec> = Vec::new();
        for (i, t) in raw.methods.into_iter().enumerate() {
            let m = check_method(t, dir).with_context(|| format!("[[method]] #{}", i + 1))?;
            if methods.iter().any(|o| o.name == m.name) {
                bail!(
                    "[[method]] #{}: name {:?} is used twice (names label report rows and must be unique)",
                    i + 1,
                    m.name
                );
            }
            if !m.prefix_inits.is_empty() && m.prefix_inits.len() < raw.seeds {
                bail!(
                    "[[method]] #{} ({:?}): `prefix_inits` has {} directories for {} seeds: give one per base",
                    i + 1,
                    m.name,
                    m.prefix_inits.len(),
                    raw.seeds
                );
            }
            methods.push(m);
        }
        Ok(Spec {
            path: path.to_path_buf(),
            name: raw.name,
            tasks,
            config,
            bases,
            robots,
            seeds: raw.seeds,
            first_seed: raw.first_seed,
            steps: raw.steps,
            eval_episodes: raw.eval_episodes,
            deterministic: raw.deterministic,
            checkpoint_every: raw.checkpoint_every,
            methods,
        })
    }
}

fn take_string(t: &mut toml::Table, key: &str) -> Result<Option<String>> {
    match t.remove(key) {
        None => Ok(None),
        Some(toml::Value::String(s)) => Ok(Some(s)),
        Some(v) => bail!("`{key}` must be a string, got {}", v.type_str()),
    }
}

fn check_method(mut t: toml::Table, dir: &Path) -> Result<MethodSpec> {
    let name = take_string(&mut t, "name")?.context("missing `name`")?;
    if name.trim().is_empty() {
        bail!("`name` is empty");
    }
    let group = take_string(&mut t, "group")?.unwrap_or_else(|| name.clone());
    let method = take_string(&mut t, "method")?.context("missing `method`")?;
    one_of("method", &method, &METHODS)?;
    // Names and types through serde (its error names an unknown key and
    // lists the known ones), values by hand.
    let opts: MethodOptions = toml::Value::Table(t.clone())
        .try_into()
        .map_err(|e: toml::de::Error| anyhow::anyhow!("{}", e.message()))?;
    if let Some(e) = &opts.embedding {
        one_of("embedding", e, &["embed", "pos", "both"])?;
    }
    if let Some(ts) = &opts.lora_targets {
        if ts.is_empty() {
            bail!("`lora_targets` is empty");
        }
        for x in ts {
            one_of("lora_targets", x, &["attn", "mlp"])?;
        }
    }
    if let Some(ls) = &opts.layers {
        if ls.is_empty() {
            bail!("`layers` is empty");
        }
    }
    if let Some(k) = &opts.adapter_kind {
        one_of("adapter_kind", k, &["direct", "residual"])?;
    }
    if let Some(c) = &opts.critic {
        one_of("critic", c, &["same", "full"])?;
    }
    let mut prefix_inits = Vec::new();
    if let Some(toml::Value::Array(ds)) = t.remove("prefix_inits") {
        for d in ds {
            let p = dir.join(d.as_str().unwrap_or_default());
            if !p.is_dir() {
                bail!(
                    "`prefix_inits`: prefix adapter directory {} does not exist",
                    p.display()
                );
            }
            prefix_inits.push(p);
        }
    }
    let pretrained = opts.prefix_init.as_deref() == Some("pretrained");
    if pretrained && prefix_inits.is_empty() {
        bail!("prefix_init = \"pretrained\" needs `prefix_inits`: one prefix adapter directory per base");
    }
    if !pretrained && !prefix_inits.is_empty() {
        bail!("`prefix_inits` is only read with prefix_init = \"pretrained\"");
    }
    let mut options = serde_json::Map::new();
    for (k, v) in t {
        let mut v = serde_json::to_value(&v).with_context(|| format!("`{k}`"))?;
        if k == "prefix_init" {
            // zero | normal | pretrained (`prefix_inits`, one per base) | a
            // directory (relative to the spec file)
            let s = v.as_str().unwrap_or_default();
            if s != "zero" && s != "normal" && s != "pretrained" {
                let p = dir.join(s);
                if !p.exists() {
                    bail!(
                        "`prefix_init`: {} does not exist (want zero, normal, pretrained or a directory)",
                        p.display()
                    );
                }
                v = serde_json::Value::String(p.to_string_lossy().into_owned());
            }
        }
        options.insert(k, v);
    }
    Ok(MethodSpec {
        name,
        group,
        method,
        options,
        prefix_inits,
    })
}
