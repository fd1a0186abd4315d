//! Reading a sweep directory: every `runs/*/result.json`, and `plan.jsonl`
//! when present, for the method options and for counting the planned runs
//! that have no result yet.

use anyhow::{bail, Context, Result};
use serde_json::{Map, Value};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One finished run, as its `result.json` states it.
#[derive(Clone, Debug)]
pub struct RunResult {
    pub index: usize,
    pub id: String,
    /// Row label, e.g. "Lora".
    pub method: String,
    /// The report keeps each group's best configuration.
    pub group: String,
    /// 1-based index in the sweep spec's robot list.
    pub robot: usize,
    pub robot_file: String,
    pub task: String,
    pub seed: u64,
    pub base: String,
    pub trainable_params: u64,
    pub trainable_ratio: f64,
    pub final_return_mean: f64,
    pub final_return_std: f64,
    pub episodes: u64,
    /// `(env_steps, mean training-episode return)`; points whose return is
    /// null (no episode finished yet) are dropped.
    pub curve: Vec<(f64, f64)>,
    /// The finetune method and its options (`{"method": "lora", "rank": 8}`),
    /// from result.json or else the plan.
    pub options: Option<Map<String, Value>>,
    pub path: PathBuf,
}

/// The finished runs of a sweep, in plan order, and what the plan says of
/// the others.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub runs: Vec<RunResult>,
    /// Number of runs in plan.jsonl; `None` without a plan.
    pub planned: Option<usize>,
    /// Ids of planned runs without a result.json.
    pub missing: Vec<String>,
}

/// Reads `dir`; a malformed file is an error naming it (and the line and
/// field).
pub fn load(dir: &Path) -> Result<Sweep> {
    if !dir.is_dir() {
        bail!("{}: not a sweep directory", dir.display());
    }
    let plan = read_plan(&dir.join("plan.jsonl"))?;
    let mut runs = Vec::new();
    for path in result_files(dir)? {
        runs.push(read_result(&path)?);
    }
    let mut ids = BTreeMap::new();
    for r in &runs {
        if let Some(other) = ids.insert(r.id.clone(), r.path.clone()) {
            bail!(
                "{} and {}: both hold run id \"{}\"",
                other.display(),
                r.path.display(),
                r.id
            );
        }
    }
    if let Some(plan) = &plan {
        for r in runs.iter_mut().filter(|r| r.options.is_none()) {
            r.options = plan.iter().find(|p| p.0 == r.id).and_then(|p| p.1.clone());
        }
    }
    runs.sort_by(|a, b| (a.index, &a.id).cmp(&(b.index, &b.id)));
    let missing = plan
        .iter()
        .flatten()
        .filter(|p| !ids.contains_key(&p.0))
        .map(|p| p.0.clone())
        .collect();
    Ok(Sweep {
        runs,
        planned: plan.map(|p| p.len()),
        missing,
    })
}

/// `dir/runs/*/result.json`, sorted.
fn result_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let runs = dir.join("runs");
    if !runs.is_dir() {
        bail!("{}: no runs directory", runs.display());
    }
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&runs).with_context(|| format!("reading {}", runs.display()))? {
        let path = entry?.path().join("result.json");
        if path.is_file() {
            files.push(path);
        }
    }
    files.sort();
    Ok(files)
}

/// `(id, options)` per line of plan.jsonl; `None` when there is no plan.
type Plan = Vec<(String, Option<Map<String, Value>>)>;

fn read_plan(path: &Path) -> Result<Option<Plan>> {
    if !path.exists() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut plan = Vec::new();
    let mut seen = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let at = format!("{} line {}", path.display(), i + 1);
        let value: Value = serde_json::from_str(line).with_context(|| format!("{at}: not JSON"))?;
        let Some(obj) = value.as_object() else {
            bail!("{at}: expected a JSON object");
        };
        let f = Fields { at: &at, obj };
        let id = f.string("id")?;
        if !seen.insert(id.clone()) {
            bail!("{at}: field \"id\": run \"{id}\" is planned twice");
        }
        plan.push((id, f.options()?));
    }
    Ok(Some(plan))
}

fn read_result(path: &Path) -> Result<RunResult> {
    let at = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {at}"))?;
    let value: Value = serde_json::from_str(&text).with_context(|| format!("{at}: not JSON"))?;
    let Some(obj) = value.as_object() else {
        bail!("{at}: expected a JSON object");
    };
    let f = Fields { at: &at, obj };
    let robot = f.uint("robot")? as usize;
    if robot == 0 {
        bail!("{at}: field \"robot\": robots are numbered from 1");
    }
    Ok(RunResult {
        index: f.uint("index")? as usize,
        id: f.string("id")?,
        method: f.string("method")?,
        group: f.string("group")?,
        robot,
        robot_file: f.string("robot_file")?,
        task: f.string("task")?,
        seed: f.uint("seed")?,
        base: f.string("base")?,
        trainable_params: f.uint("trainable_params")?,
        trainable_ratio: f.number("trainable_ratio")?,
        final_return_mean: f.number("final_return_mean")?,
        final_return_std: f.number("final_return_std")?,
        episodes: f.uint("episodes")?,
        curve: f.curve("curve")?,
        options: f.options()?,
        path: path.to_path_buf(),
    })
}

/// Field access whose errors name the file (and line) and the field.
struct Fields<'a> {
    at: &'a str,
    obj: &'a Map<String, Value>,
}

impl Fields<'_> {
    fn get(&self, key: &str) -> Result<&Value> {
        self.obj
            .get(key)
            .with_context(|| format!("{}: missing field \"{key}\"", self.at))
    }

    fn fail<T>(&self, key: &str, expected: &str, v: &Value) -> Result<T> {
        bail!(
            "{}: field \"{key}\": expected {expected}, found {v}",
            self.at
        )
    }

    fn string(&self, key: &str) -> Result<String> {
        match self.get(key)? {
            Value::String(s) => Ok(s.clone()),
            v => self.fail(key, "a string", v),
        }
    }

    fn uint(&self, key: &str) -> Result<u64> {
        let v = self.get(key)?;
        v.as_u64()
            .map_or_else(|| self.fail(key, "a non-negative integer", v), Ok)
    }

    fn number(&self, key: &str) -> Result<f64> {
        let v = self.get(key)?;
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => self.fail(key, "a finite number", v),
        }
    }

    fn curve(&self, key: &str) -> Result<Vec<(f64, f64)>> {
        let v = self.get(key)?;
        let Some(points) = v.as_array() else {
            return self.fail(key, "a list of [env_steps, return]", v);
        };
        let mut curve = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            match p.as_array().map(|a| a.as_slice()) {
                Some([s, Value::Null]) if s.is_number() => {}
                Some([s, r]) if s.is_number() && r.as_f64().is_some_and(f64::is_finite) => curve
                    .push((
                        s.as_f64().unwrap_or_default(),
                        r.as_f64().unwrap_or_default(),
                    )),
                _ => return self.fail(&format!("{key}[{i}]"), "[env_steps, return]", p),
            }
        }
        curve.sort_by(|a, b| a.0.total_cmp(&b.0));
        Ok(curve)
    }

    /// `options` when present: an object naming its `method`.
    fn options(&self) -> Result<Option<Map<String, Value>>> {
        match self.obj.get("options") {
            None | Some(Value::Null) => Ok(None),
            Some(Value::Object(o)) if o.get("method").is_some_and(Value::is_string) => {
                Ok(Some(o.clone()))
            }
            Some(v) => self.fail("options", "an object with a \"method\" string", v),
        }
    }
}
