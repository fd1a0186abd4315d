//! Runs name their robots and base relative to the run directory, with
//! sha256s (`exp::robot_record`): a run moved together with its robots
//! resumes and evaluates, a robot changed since is refused naming the file,
//! the record and both hashes (exit 1 from the command line), records of
//! the old form (absolute paths) still resume and evaluate, the committed
//! bases find their robots in `../shared` from this checkout, and no
//! committed record holds an absolute path.

mod run_common;
use morphadapt::exp::eval::{eval, run_robots, EvalOptions};
use morphadapt::exp::metrics::read_rows;
use morphadapt::exp::pretrain::{pretrain, PretrainOptions, RunLayout};
use morphadapt::exp::robot_record::load_run_robots;
use morphadapt::model::checkpoint::Checkpoint;
use morphadapt::model::Task;
use morphadapt::peft::adapter_file::sha256_file;
use morphadapt::rl::toy_env::ToyFactory;
use morphadapt::util::run_lock::{process_alive, LOCK_FILE};
use run_common::{
    eval_opts, finetune_args, morphadapt, pretrain_opts, s, small_base, standing_robot, Tiny,
};
use std::path::{Path, PathBuf};
use std::process::Command;

const TOY: ToyFactory = ToyFactory { episode_steps: 10 };

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-rp-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(d.join("robots")).unwrap();
    for i in 0..3 {
        // the toy factory only counts robot files; their bytes differ
        std::fs::write(
            d.join("robots").join(format!("r{i}.xml")),
            format!("<mujoco model=\"r{i}\"/>"),
        )
        .unwrap();
    }
    let cfg = Tiny {
        seed: 5,
        num_robots: None,
        num_envs: 4,
        timesteps: 16,
        total_env_steps: 128,
        epochs: 1,
        minibatch: 32,
        checkpoint_every: Some(1),
    };
    std::fs::write(d.join("cfg.toml"), cfg.toml()).unwrap();
    d
}

fn new_run(d: &Path) -> PretrainOptions {
    pretrain_opts(d, &d.join("run"))
}

fn resume(d: &Path, iterations: usize) -> PretrainOptions {
    PretrainOptions {
        config: None,
        robots: None,
        iterations: Some(iterations),
        resume: true,
        ..new_run(d)
    }
}

fn eval_of(checkpoint: &Path) -> EvalOptions {
    eval_opts(checkpoint, 2, 0)
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// Moves directory `d` to a new name beside it and returns that.
fn moved(d: &Path) -> PathBuf {
    let to = d.with_file_name(format!(
        "{}-moved",
        d.file_name().unwrap().to_string_lossy()
    ));
    std::fs::remove_dir_all(&to).ok();
    std::fs::rename(d, &to).unwrap();
    to
}

#[test]
fn a_moved_run_finds_its_robots_and_a_changed_robot_is_refused() {
    let d = scratch("move");
    pretrain(&new_run(&d), &TOY).unwrap();
    let run = d.join("run");
    // robots.json: a path relative to the run directory and the sha256
    let rec = json(&run.join("robots.json"));
    let rec = rec.as_array().unwrap();
    assert_eq!(rec.len(), 3);
    for (i, e) in rec.iter().enumerate() {
        let robot = d.join(format!("robots/r{i}.xml"));
        assert_eq!(e["path"], format!("../robots/r{i}.xml"));
        assert_eq!(e["sha256"], sha256_file(&robot).unwrap().as_str());
    }
    // the checkpoints hold the same record
    let ck = Checkpoint::load(&RunLayout::new(&run).final_()).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(ck.meta("morphadapt.robots").unwrap()).unwrap();
    assert_eq!(meta.as_array().unwrap(), rec);

    // moved with its robots: resumes and evaluates from the new place
    let d = moved(&d);
    let run = d.join("run");
    pretrain(&resume(&d, 3), &TOY).unwrap();
    let rows = read_rows(&RunLayout::new(&run).metrics()).unwrap();
    assert_eq!(rows.last().unwrap().iteration, 3);
    let rep = eval(&eval_of(&run), &TOY).unwrap();
    let names: Vec<&str> = rep.robots.iter().map(|r| r.robot.as_str()).collect();
    assert_eq!(names, ["r0", "r1", "r2"]);
    // an exported base beside its run (DIR/base.safetensors, DIR/run/)
    std::fs::copy(RunLayout::new(&run).final_(), d.join("base.safetensors")).unwrap();
    assert_eq!(
        eval(&eval_of(&d.join("base.safetensors")), &TOY)
            .unwrap()
            .robots
            .len(),
        3
    );
    // a copy away from any run cannot place its robots: it says so
    std::fs::create_dir_all(d.join("elsewhere")).unwrap();
    std::fs::copy(
        d.join("base.safetensors"),
        d.join("elsewhere/b.safetensors"),
    )
    .unwrap();
    let e = format!(
        "{:#}",
        eval(&eval_of(&d.join("elsewhere/b.safetensors")), &TOY).unwrap_err()
    );
    assert!(e.contains("--robots") && e.contains("b.safetensors"), "{e}");

    // a robot changed since: refused naming the file, the record and both hashes
    let robot = d.join("robots/r1.xml");
    let then = sha256_file(&robot).unwrap();
    std::fs::write(&robot, "<mujoco model=\"another\"/>").unwrap();
    let now = sha256_file(&robot).unwrap();
    let metrics = std::fs::read(RunLayout::new(&run).metrics()).unwrap();
    let e = format!("{:#}", pretrain(&resume(&d, 4), &TOY).unwrap_err());
    for want in [
        s(&robot.canonicalize().unwrap()),
        "robots.json",
        &then,
        &now,
    ] {
        assert!(e.contains(want), "{want} missing from: {e}");
    }
    let e = format!("{:#}", eval(&eval_of(&run), &TOY).unwrap_err());
    for want in [
        "r1.xml",
        "final.safetensors",
        "morphadapt.robots",
        &then,
        &now,
    ] {
        assert!(e.contains(want), "{want} missing from: {e}");
    }
    // the command line: exit 1, one error line, nothing written
    for args in [
        vec!["pretrain", "--out", s(&run), "--resume", "--device", "cpu"],
        vec!["eval", "--checkpoint", s(&run), "--device", "cpu"],
    ] {
        let o = morphadapt(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.starts_with("error: ") && err.contains("r1.xml") && err.contains(&now),
            "{args:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert_eq!(
        std::fs::read(RunLayout::new(&run).metrics()).unwrap(),
        metrics
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_run_of_the_old_form_still_resumes_and_evaluates() {
    let d = scratch("old");
    let mut o = new_run(&d);
    o.iterations = Some(2);
    pretrain(&o, &TOY).unwrap();
    let run = d.join("run");
    let l = RunLayout::new(&run);
    // as a run written before: absolute paths, no hashes, in robots.json
    // and in every checkpoint
    let old: Vec<String> = (0..3)
        .map(|i| {
            let p = d.join(format!("robots/r{i}.xml")).canonicalize().unwrap();
            p.to_str().unwrap().to_string()
        })
        .collect();
    std::fs::write(l.robots(), serde_json::to_string_pretty(&old).unwrap()).unwrap();
    std::fs::remove_file(l.final_()).unwrap();
    for p in [l.init(), l.iter(1)] {
        let mut ck = Checkpoint::load(&p).unwrap();
        ck.set_metadata("morphadapt.robots", serde_json::to_string(&old).unwrap());
        ck.save(&p).unwrap();
    }
    let rep = eval(&eval_of(&l.iter(1)), &TOY).unwrap();
    assert_eq!(rep.robots.len(), 3);
    pretrain(&resume(&d, 3), &TOY).unwrap();
    assert_eq!(
        read_rows(&l.metrics()).unwrap().last().unwrap().iteration,
        3
    );
    // its robots.json stays as it was; the new checkpoints use the new form
    assert_eq!(json(&l.robots()), serde_json::json!(old));
    let ck = Checkpoint::load(&l.final_()).unwrap();
    let meta: serde_json::Value =
        serde_json::from_str(ck.meta("morphadapt.robots").unwrap()).unwrap();
    assert_eq!(meta[0]["path"], "../robots/r0.xml");
    assert_eq!(eval(&eval_of(&run), &TOY).unwrap().robots.len(), 3);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_moved_finetune_finds_its_base_and_robot() {
    let d = std::env::temp_dir().join(format!("morphadapt-rp-ft-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    let b = small_base(&d.join("base.safetensors"), Task::Flat, 1);
    let robot = standing_robot(&d);
    std::fs::write(
        d.join("ft.toml"),
        "seed = 4\n[env]\ntask = \"flat\"\n[ppo]\nnum_envs = 2\ntimesteps = 32\n\
         total_env_steps = 128\nepochs = 1\nminibatch = 32\nlr = 1e-3\n\
         update_obs_norm = false\n[run]\ncheckpoint_every = 1\n",
    )
    .unwrap();
    let run = d.join("runs/lora");
    let ft = d.join("ft.toml");
    let mut args = finetune_args(&b, &robot, &ft, "lora");
    args.extend(["--rank", "2", "--out", s(&run), "--device", "cpu"]);
    args.extend(["--eval-episodes", "1"]);
    let o = morphadapt(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let peft = json(&run.join("peft.json"));
    assert_eq!(peft["base"], "../../base.safetensors");
    let rec = json(&run.join("robots.json"));
    let named = rec[0]["path"].as_str().unwrap();
    assert!(named.starts_with("../../robot/"), "{named}");
    assert_eq!(
        run.join(named).canonicalize().unwrap(),
        robot.canonicalize().unwrap()
    );
    let cfg = json(&run.join("adapter/final/adapter_config.json"));
    assert_eq!(
        cfg["base_model_name_or_path"],
        "../../../../base.safetensors"
    );
    let ck = Checkpoint::load(&run.join("checkpoints/final.safetensors")).unwrap();
    assert_eq!(ck.meta("morphadapt.base"), Some("../../base.safetensors"));
    let eval_json = std::fs::read(run.join("eval.json")).unwrap();

    // as if stopped before its last checkpoint, then moved with its inputs
    std::fs::remove_file(run.join("eval.json")).unwrap();
    std::fs::remove_file(run.join("checkpoints/final.safetensors")).unwrap();
    std::fs::remove_dir_all(run.join("adapter/final")).unwrap();
    let d2 = moved(&d);
    let run2 = d2.join("runs/lora");
    let o = morphadapt(&["finetune", "--out", s(&run2), "--resume", "--device", "cpu"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(std::fs::read(run2.join("eval.json")).unwrap(), eval_json);

    // a changed base is refused naming it, peft.json and both hashes
    std::fs::remove_file(run2.join("eval.json")).unwrap();
    let then = sha256_file(&d2.join("base.safetensors")).unwrap();
    let mut bytes = std::fs::read(d2.join("base.safetensors")).unwrap();
    bytes.push(b' ');
    std::fs::write(d2.join("base.safetensors"), bytes).unwrap();
    let now = sha256_file(&d2.join("base.safetensors")).unwrap();
    let o = morphadapt(&["finetune", "--out", s(&run2), "--resume", "--device", "cpu"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    for want in ["base.safetensors", "peft.json", &then, &now] {
        assert!(err.contains(want), "{want} missing from: {err}");
    }
    std::fs::remove_dir_all(&d2).ok();
}

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The committed bases name their training robots in `../shared` by
/// relative paths and hashes: from this checkout, both their run's
/// robots.json and their checkpoint's metadata find every one, unchanged.
#[test]
fn committed_bases_find_their_robots_in_shared() {
    if !repo().join("../shared/unimal/train/xml").is_dir() {
        eprintln!("skipped: ../shared/unimal/train is not beside the checkout");
        return;
    }
    // the committed ones: a base being trained is not yet
    let Some(tracked) = git_files(&["assets/bases/*/base.safetensors"]) else {
        eprintln!("skipped: {} is not a git checkout", repo().display());
        return;
    };
    let mut n = 0;
    for f in tracked {
        let d = repo().join(f).parent().unwrap().to_path_buf();
        let ck = Checkpoint::load(&d.join("base.safetensors")).unwrap();
        let from_ck = run_robots(&ck).unwrap_or_else(|e| panic!("{}: {e:#}", d.display()));
        let from_run = load_run_robots(&d.join("run")).unwrap();
        assert_eq!(from_ck, from_run, "{}", d.display());
        assert!(from_ck.iter().all(|p| p.is_file()));
        n += 1;
    }
    assert!(n > 0, "no committed base under assets/bases");
}

/// `"/work/`, `"/root/`, `"/home/`, `"/tmp/` (and `'…` in TOML) in `text`.
fn absolute_path_in(text: &str, toml: bool) -> Option<String> {
    let quotes: &[char] = if toml { &['"', '\''] } else { &['"'] };
    for q in quotes {
        for top in ["work", "root", "home", "tmp"] {
            let pat = format!("{q}/{top}/");
            if let Some(i) = text.find(&pat) {
                let end = text[i + 1..]
                    .find(|c: char| c == *q || c == '\\')
                    .map_or(text.len(), |k| i + 1 + k);
                return Some(text[i + 1..end.min(i + 121)].to_string());
            }
        }
    }
    None
}

/// A safetensors file's header (its metadata: config, robots, base).
fn safetensors_header(p: &Path) -> Option<String> {
    let bytes = std::fs::read(p).ok()?;
    let n = u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?) as usize;
    let h = bytes.get(8..8usize.checked_add(n)?)?;
    Some(String::from_utf8_lossy(h).into_owned())
}

/// The run directory above `file` whose `.lock` names a live process.
fn live_run(file: &Path) -> Option<PathBuf> {
    file.ancestors().skip(1).find_map(|d| {
        let pid: u32 = std::fs::read_to_string(d.join(LOCK_FILE))
            .ok()?
            .split_whitespace()
            .next()?
            .parse()
            .ok()?;
        process_alive(pid).then(|| d.to_path_buf())
    })
}

/// The tracked files matching `patterns`, relative to the repository; None
/// outside a git checkout (or without git).
fn git_files(patterns: &[&str]) -> Option<Vec<String>> {
    let o = Command::new("git")
        .arg("-C")
        .arg(repo())
        .args(["ls-files", "-z", "--"])
        .args(patterns)
        .output()
        .ok()
        .filter(|o| o.status.success())?;
    Some(
        o.stdout
            .split(|&b| b == 0)
            .filter(|f| !f.is_empty())
            .map(|f| String::from_utf8_lossy(f).into_owned())
            .collect(),
    )
}

/// No committed JSON, JSONL or TOML file, nor checkpoint header, names an
/// absolute path of the machine it was made on (scripts/relativize_paths.py
/// rewrites old records).
#[test]
fn committed_records_hold_no_absolute_paths() {
    let Some(files) = git_files(&["*.json", "*.jsonl", "*.toml", "*.safetensors"]) else {
        eprintln!(
            "skipped: {} is not a git checkout (or git is missing)",
            repo().display()
        );
        return;
    };
    let mut bad = Vec::new();
    let mut live = std::collections::BTreeSet::new();
    for rel in files {
        let p = repo().join(&rel);
        // a run in training writes its records as it goes: they are
        // rewritten once it stops (scripts/relativize_paths.py skips it too)
        if let Some(run) = live_run(&p) {
            live.insert(run);
            continue;
        }
        let text = if rel.ends_with(".safetensors") {
            safetensors_header(&p)
        } else {
            std::fs::read_to_string(&p).ok()
        };
        let Some(text) = text else { continue };
        if let Some(hit) = absolute_path_in(&text, rel.ends_with(".toml")) {
            bad.push(format!("{rel}: {hit}"));
        }
    }
    for run in live {
        eprintln!(
            "skipped {}: a live process holds its .lock (a training)",
            run.display()
        );
    }
    assert!(
        bad.is_empty(),
        "{} committed files hold absolute paths (rewrite them with \
         scripts/relativize_paths.py), e.g.:\n{}",
        bad.len(),
        bad.iter().take(20).cloned().collect::<Vec<_>>().join("\n")
    );
}
