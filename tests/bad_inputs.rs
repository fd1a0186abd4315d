//! A corpus of bad inputs through the command line: for every case the
//! process exits with status 1 (not 101, not a signal), prints one `error:`
//! message that names the file and, where there is one, the key or tensor,
//! and says what is wrong; and nothing is written (the case's directory and
//! the shared fixtures are byte for byte and mtime for mtime as before).
//!
//! Fixtures (built once): two generated robots, a tiny `policy init`
//! checkpoint with an observation file, and a two-iteration pretrain run.

mod run_common;
use morphadapt::model::actor_critic::infer_config;
use morphadapt::model::checkpoint::Checkpoint;
use run_common::{save_obs, Tiny};
use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant, SystemTime};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
}

fn root() -> PathBuf {
    std::env::temp_dir().join(format!("morphadapt-bad-inputs-{}", std::process::id()))
}

/// What the cases read: robots, a policy checkpoint, observations, a run.
struct Fixtures {
    dir: PathBuf,
    robots: PathBuf,
    policy: PathBuf,
    obs: PathBuf,
    run: PathBuf,
}

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny {
        seed: 3,
        num_robots: None,
        num_envs: 2,
        timesteps: 8,
        total_env_steps: 32,
        epochs: 1,
        minibatch: 8,
        checkpoint_every: Some(1),
    }
    .toml()
}

fn run_ok(c: &mut Command) {
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "{:?}: {}",
        c,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn fixtures() -> &'static Fixtures {
    static F: OnceLock<Fixtures> = OnceLock::new();
    F.get_or_init(|| {
        let dir = root().join("fixtures");
        std::fs::remove_dir_all(&dir).ok();
        std::fs::create_dir_all(&dir).unwrap();
        let robots = dir.join("robots");
        run_ok(
            bin()
                .args(["morph", "generate", "--count", "2", "--seed", "1", "--out"])
                .arg(&robots),
        );
        let policy = dir.join("policy.safetensors");
        run_ok(
            bin()
                .args(["policy", "init", "--d-model", "16", "--layers", "1"])
                .args(["--heads", "2", "--ff", "32", "--seed", "1", "--out"])
                .arg(&policy),
        );
        let cfg = infer_config(&Checkpoint::load(&policy).unwrap()).unwrap();
        let bsz = 2;
        let mut om = vec![0.0; bsz * cfg.max_limbs];
        om[3..cfg.max_limbs].iter_mut().for_each(|v| *v = 1.0);
        let proprio = (0..bsz * cfg.proprio_dim())
            .map(|i| (i % 5) as f32 * 0.1)
            .collect();
        let obs_path = dir.join("obs.safetensors");
        save_obs(&obs_path, &cfg, bsz, proprio, om);
        std::fs::write(dir.join("tiny.toml"), tiny()).unwrap();
        let run = dir.join("run");
        run_ok(
            bin()
                .args(["pretrain", "--device", "cpu", "--config"])
                .arg(dir.join("tiny.toml"))
                .arg("--robots")
                .arg(&robots)
                .arg("--out")
                .arg(&run),
        );
        // the good inputs pass, so each refusal below is the edit's doing
        let y = root().join("control-forward.safetensors");
        run_ok(
            bin()
                .args(["policy", "forward", "--device", "cpu", "--checkpoint"])
                .arg(&policy)
                .arg("--obs")
                .arg(&obs_path)
                .arg("--out")
                .arg(&y),
        );
        std::fs::remove_file(&y).unwrap();
        Fixtures {
            dir,
            robots,
            policy,
            obs: obs_path,
            run,
        }
    })
}

/// Every file under `dir`: relative path → (bytes, mtime).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, (Vec<u8>, SystemTime)> {
    fn walk(d: &Path, out: &mut BTreeMap<PathBuf, (Vec<u8>, SystemTime)>) {
        let Ok(rd) = std::fs::read_dir(d) else {
            return;
        };
        for e in rd.flatten() {
            let p = e.path();
            let md = std::fs::symlink_metadata(&p).unwrap();
            if md.is_dir() {
                out.insert(p.clone(), (Vec::new(), md.modified().unwrap()));
                walk(&p, out);
            } else if md.is_file() {
                let bytes = std::fs::read(&p).unwrap();
                out.insert(p, (bytes, md.modified().unwrap()));
            } else {
                // a FIFO: never opened
                out.insert(p, (b"<special>".to_vec(), md.modified().unwrap()));
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, &mut out);
    out
}

/// One bad input: the command line, and what its message must contain.
struct Case {
    name: &'static str,
    args: Vec<OsString>,
    /// Text that must appear: the file, the key or tensor, what is wrong.
    expect: Vec<String>,
}

/// A new directory for one case.
fn case_dir(name: &str) -> PathBuf {
    let d = root().join("cases").join(name);
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Runs every case; returns the failures (all of them, not the first).
fn check(dirs: &[&Path], cases: Vec<Case>) {
    let fx = fixtures();
    let mut failures = Vec::new();
    let n = cases.len();
    for c in cases {
        let mut watched: Vec<&Path> = dirs.to_vec();
        watched.push(&fx.dir);
        let before: Vec<_> = watched.iter().map(|d| snapshot(d)).collect();
        let mut child = bin()
            .args(&c.args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let t0 = Instant::now();
        let status = loop {
            if let Some(s) = child.try_wait().unwrap() {
                break Some(s);
            }
            if t0.elapsed() > Duration::from_secs(60) {
                child.kill().ok();
                child.wait().ok();
                break None;
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        let mut why = Vec::new();
        match status {
            None => why.push("hung (killed after 60 s)".to_string()),
            Some(s) if s.code() != Some(1) => {
                use std::os::unix::process::ExitStatusExt;
                why.push(format!("exit {:?}, signal {:?}", s.code(), s.signal()))
            }
            _ => {}
        }
        let errors = err.lines().filter(|l| l.starts_with("error:")).count();
        if errors != 1 {
            why.push(format!("{errors} `error:` lines"));
        }
        if err.contains("panicked") {
            why.push("a panic".into());
        }
        if !out.stdout.is_empty() {
            why.push(format!(
                "printed to stdout: {}",
                String::from_utf8_lossy(&out.stdout)
            ));
        }
        for e in &c.expect {
            if !err.contains(e.as_str()) {
                why.push(format!("no {e:?} in the message"));
            }
        }
        for (d, b) in watched.iter().zip(&before) {
            if snapshot(d) != *b {
                why.push(format!("{} changed", d.display()));
            }
        }
        if !why.is_empty() {
            failures.push(format!(
                "{}: {}\n    stderr: {}",
                c.name,
                why.join("; "),
                err.trim()
            ));
        }
    }
    eprintln!("{n} bad inputs refused");
    assert!(
        failures.is_empty(),
        "{} of {n} cases failed:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

// ------------------------------------------------------------ safetensors

/// A safetensors file entry by entry: (name, dtype, shape, bytes).
struct Raw {
    entries: Vec<(String, String, Vec<usize>, Vec<u8>)>,
    meta: BTreeMap<String, String>,
}

impl Raw {
    fn of(ck: &Checkpoint) -> Raw {
        let mut entries = Vec::new();
        for (k, t) in &ck.tensors {
            let b = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
            entries.push((k.clone(), "F32".into(), t.shape.clone(), b));
        }
        for (k, b) in &ck.blobs {
            entries.push((k.clone(), "U8".into(), vec![b.len()], b.clone()));
        }
        Raw {
            entries,
            meta: ck.metadata.clone(),
        }
    }

    fn load(p: &Path) -> Raw {
        Raw::of(&Checkpoint::load(p).unwrap())
    }

    fn entry(&mut self, name: &str) -> &mut (String, String, Vec<usize>, Vec<u8>) {
        self.entries
            .iter_mut()
            .find(|e| e.0 == name)
            .unwrap_or_else(|| panic!("fixture has no tensor {name}"))
    }

    /// Sets f32 element `i` of tensor `name`.
    fn poke(mut self, name: &str, i: usize, v: f32) -> Raw {
        let e = self.entry(name);
        e.3[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
        self
    }

    fn bytes(&self) -> Vec<u8> {
        let mut header = serde_json::Map::new();
        let mut at = 0usize;
        for (k, dt, shape, b) in &self.entries {
            header.insert(
                k.clone(),
                serde_json::json!({"dtype": dt, "shape": shape, "data_offsets": [at, at + b.len()]}),
            );
            at += b.len();
        }
        if !self.meta.is_empty() {
            header.insert("__metadata__".into(), serde_json::json!(self.meta));
        }
        let h = serde_json::to_vec(&header).unwrap();
        let mut out = (h.len() as u64).to_le_bytes().to_vec();
        out.extend(h);
        for e in &self.entries {
            out.extend(&e.3);
        }
        out
    }

    fn write(&self, p: &Path) -> PathBuf {
        std::fs::write(p, self.bytes()).unwrap();
        p.to_path_buf()
    }
}

/// The header length field followed by `body`.
fn framed(len: u64, body: &[u8]) -> Vec<u8> {
    let mut v = len.to_le_bytes().to_vec();
    v.extend(body);
    v
}

/// `policy forward` on checkpoint `ck` (into the case directory).
fn forward(name: &'static str, d: &Path, ck: &Path, expect: &[&str]) -> Case {
    let fx = fixtures();
    let mut e = vec![s(ck)];
    e.extend(expect.iter().map(|x| x.to_string()));
    Case {
        name,
        args: [
            "policy",
            "forward",
            "--device",
            "cpu",
            "--checkpoint",
            &s(ck),
            "--obs",
            &s(&fx.obs),
            "--out",
            &s(&d.join("y.safetensors")),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: e,
    }
}

fn eval(name: &'static str, ck: &Path, expect: &[&str]) -> Case {
    let mut e = vec![s(ck)];
    e.extend(expect.iter().map(|x| x.to_string()));
    Case {
        name,
        args: [
            "eval",
            "--device",
            "cpu",
            "--episodes",
            "1",
            "--checkpoint",
            &s(ck),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: e,
    }
}

/// A copy of the fixture run (to resume) in `d/run`.
fn copy_run(d: &Path) -> PathBuf {
    fn copy(from: &Path, to: &Path) {
        std::fs::create_dir_all(to).unwrap();
        for e in std::fs::read_dir(from).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                copy(&p, &to.join(e.file_name()));
            } else {
                std::fs::copy(&p, to.join(e.file_name())).unwrap();
            }
        }
    }
    let run = d.join("run");
    copy(&fixtures().run, &run);
    run
}

fn resume(name: &'static str, run: &Path, expect: &[&str]) -> Case {
    Case {
        name,
        args: ["pretrain", "--resume", "--device", "cpu", "--out", &s(run)]
            .iter()
            .map(OsString::from)
            .collect(),
        expect: expect.iter().map(|x| x.to_string()).collect(),
    }
}

#[test]
fn bad_checkpoints() {
    let fx = fixtures();
    let d = case_dir("checkpoints");
    let good = std::fs::read(&fx.policy).unwrap();
    let at = |n: &str| d.join(n);
    let mut cases = Vec::new();

    let p = at("truncated.safetensors");
    std::fs::write(&p, &good[..good.len() / 2]).unwrap();
    cases.push(forward("truncated", &d, &p, &["truncated file"]));

    let p = at("truncated-header.safetensors");
    std::fs::write(&p, &good[..20]).unwrap();
    cases.push(forward(
        "truncated inside the header",
        &d,
        &p,
        &["header length", "more than the 12 bytes"],
    ));

    let p = at("header-2-60.safetensors");
    std::fs::write(&p, framed(1 << 60, b"{}")).unwrap();
    cases.push(forward(
        "header length 2^60",
        &d,
        &p,
        &["header length 1152921504606846976 bytes"],
    ));

    let p = at("not-json.safetensors");
    std::fs::write(&p, framed(11, b"hello world")).unwrap();
    cases.push(forward("header not JSON", &d, &p, &["header is not JSON"]));

    let p = at("empty.safetensors");
    std::fs::write(&p, b"").unwrap();
    cases.push(forward("empty file", &d, &p, &["0 bytes", "too short"]));

    let mut raw = Raw::load(&fx.policy);
    let e = raw.entry("mu_net.limb_embed.weight");
    e.1 = "F16".into();
    e.3.truncate(e.3.len() / 2);
    let p = raw.write(&at("f16.safetensors"));
    cases.push(forward(
        "F16 where F32 is expected",
        &d,
        &p,
        &["tensor mu_net.limb_embed.weight", "dtype F16, expected F32"],
    ));

    let mut raw = Raw::load(&fx.policy);
    raw.entries
        .push(("step".into(), "I64".into(), vec![1], vec![0; 8]));
    let p = raw.write(&at("i64.safetensors"));
    cases.push(forward(
        "an I64 tensor",
        &d,
        &p,
        &["tensor step", "dtype I64"],
    ));

    let w2 = "mu_net.transformer_encoder.layers.0.linear2.weight";
    let mut raw = Raw::load(&fx.policy);
    raw.entry(w2).2.reverse();
    let p = raw.write(&at("shape.safetensors"));
    cases.push(forward(
        "wrong shape",
        &d,
        &p,
        &[&format!(
            "tensor {w2} has shape [32, 16], expected [16, 32]"
        )],
    ));

    let n1 = "mu_net.transformer_encoder.layers.0.norm1.weight";
    let mut raw = Raw::load(&fx.policy);
    raw.entries.retain(|e| e.0 != n1);
    let p = raw.write(&at("missing.safetensors"));
    cases.push(forward(
        "missing tensor",
        &d,
        &p,
        &[&format!("missing tensor {n1}")],
    ));

    let mut raw = Raw::load(&fx.policy);
    raw.entries.push((
        "mu_net.extra.weight".into(),
        "F32".into(),
        vec![1],
        vec![0; 4],
    ));
    let p = raw.write(&at("unexpected.safetensors"));
    cases.push(forward(
        "unexpected model tensor",
        &d,
        &p,
        &["unexpected tensor mu_net.extra.weight"],
    ));

    let p = Raw::load(&fx.policy)
        .poke("mu_net.limb_embed.weight", 3, f32::NAN)
        .write(&at("nan.safetensors"));
    cases.push(forward(
        "NaN weight",
        &d,
        &p,
        &["tensor mu_net.limb_embed.weight holds NaN at index 3"],
    ));

    let p = Raw::load(&fx.policy)
        .poke("v_net.decoder.0.bias", 0, f32::INFINITY)
        .write(&at("inf.safetensors"));
    cases.push(forward(
        "infinite weight",
        &d,
        &p,
        &["tensor v_net.decoder.0.bias holds inf at index 0"],
    ));

    let p = Raw::load(&fx.policy)
        .poke("log_std", 0, f32::NEG_INFINITY)
        .write(&at("log-std.safetensors"));
    cases.push(forward(
        "-inf log_std",
        &d,
        &p,
        &["tensor log_std holds -inf"],
    ));

    let mut raw = Raw::load(&fx.policy);
    raw.meta.insert("nhead".into(), "two".into());
    let p = raw.write(&at("nhead.safetensors"));
    cases.push(forward(
        "head count not a number",
        &d,
        &p,
        &["metadata nhead", "\"two\" is not a count"],
    ));

    let p = at("overlap.safetensors");
    let h = br#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},"b":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}}"#;
    let mut b = framed(h.len() as u64, h);
    b.extend([0u8; 12]);
    std::fs::write(&p, b).unwrap();
    cases.push(forward(
        "overlapping data",
        &d,
        &p,
        &["tensor b", "overlap"],
    ));

    let p = at("overflow.safetensors");
    let h = br#"{"a":{"dtype":"F32","shape":[4294967296,4294967296],"data_offsets":[0,0]}}"#;
    std::fs::write(&p, framed(h.len() as u64, h)).unwrap();
    cases.push(forward(
        "shape overflow",
        &d,
        &p,
        &["tensor a", "overflows"],
    ));

    let p = at("size.safetensors");
    let h = br#"{"a":{"dtype":"F32","shape":[3],"data_offsets":[0,8]}}"#;
    let mut b = framed(h.len() as u64, h);
    b.extend([0u8; 8]);
    std::fs::write(&p, b).unwrap();
    cases.push(forward(
        "shape and byte size disagree",
        &d,
        &p,
        &["tensor a", "12 bytes but its data_offsets span 8"],
    ));

    let mut raw = Raw::load(&fx.policy);
    raw.entries
        .push(("blob".into(), "U8".into(), vec![2, 2], vec![0; 4]));
    let p = raw.write(&at("u8-2d.safetensors"));
    cases.push(forward(
        "2-D byte string",
        &d,
        &p,
        &["tensor blob", "byte strings are 1-D"],
    ));

    let p = at("absent.safetensors");
    cases.push(eval("missing checkpoint", &p, &["does not exist"]));

    let p = at("no-checkpoints");
    std::fs::create_dir_all(&p).unwrap();
    cases.push(eval(
        "a directory with no checkpoint",
        &p,
        &["holds no checkpoint"],
    ));

    // the observations given to `policy forward`
    let obs = Raw::load(&fx.obs)
        .poke("proprioceptive", 7, f32::NAN)
        .write(&at("obs-nan.safetensors"));
    cases.push(Case {
        name: "NaN observation",
        args: [
            "policy",
            "forward",
            "--device",
            "cpu",
            "--checkpoint",
            &s(&fx.policy),
            "--obs",
            &s(&obs),
            "--out",
            &s(&d.join("y.safetensors")),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec![s(&obs), "tensor proprioceptive holds NaN at index 7".into()],
    });

    // eval --trace of a bad checkpoint: no trace file
    let p = Raw::load(&fx.policy)
        .poke("mu_net.limb_embed.weight", 0, f32::NAN)
        .write(&at("trace-nan.safetensors"));
    cases.push(Case {
        name: "eval --trace of a NaN checkpoint",
        args: [
            "eval",
            "--device",
            "cpu",
            "--task",
            "flat",
            "--checkpoint",
            &s(&p),
            "--robots",
            &s(&fx.robots),
            "--trace",
            &s(&d.join("trace.json")),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec![
            s(&p),
            "tensor mu_net.limb_embed.weight holds NaN at index 0".into(),
        ],
    });

    // a pretrain checkpoint: Adam's moments and the normaliser state
    let final_ = fx.run.join("checkpoints/final.safetensors");
    let ck = Checkpoint::load(&final_).unwrap();
    let moment = ck
        .tensors
        .keys()
        .find(|k| k.starts_with("adam.m."))
        .expect("final checkpoint has Adam moments")
        .clone();
    let p = Raw::load(&final_)
        .poke(&moment, 0, f32::NAN)
        .write(&at("adam-nan.safetensors"));
    let msg = format!("tensor {moment} holds NaN at index 0");
    cases.push(eval("NaN Adam moment", &p, &[&msg]));
    let vmoment = moment.replacen("adam.m.", "adam.v.", 1);
    let p = Raw::load(&final_)
        .poke(&vmoment, 0, f32::INFINITY)
        .write(&at("adam-v-inf.safetensors"));
    let msg = format!("tensor {vmoment} holds inf at index 0");
    cases.push(eval("infinite Adam second moment", &p, &[&msg]));

    let mut raw = Raw::load(&final_);
    let key = "morphadapt.ppo_state";
    let mut state: serde_json::Value = serde_json::from_str(&raw.meta[key]).unwrap();
    state["obs_rms"][1] = serde_json::json!(f64::NAN.to_bits());
    raw.meta.insert(key.into(), state.to_string());
    let p = raw.write(&at("norm-nan.safetensors"));
    cases.push(eval(
        "NaN in the normaliser state",
        &p,
        &["metadata morphadapt.ppo_state: obs_rms", "holds NaN"],
    ));

    let mut raw = Raw::load(&final_);
    raw.meta.insert(key.into(), "{\"iteration\": 1}".into());
    let p = raw.write(&at("state-malformed.safetensors"));
    cases.push(eval(
        "malformed PPO state",
        &p,
        &["metadata morphadapt.ppo_state is malformed"],
    ));

    // A `policy init` checkpoint (no observation statistics) is a valid
    // base: eval and finetune run it with identity statistics.

    // --resume from a run whose latest checkpoint is bad: nothing written
    let r1 = copy_run(&d.join("resume-inf"));
    let f1 = r1.join("checkpoints/final.safetensors");
    Raw::load(&f1)
        .poke("obs_rms.var", 2, f32::INFINITY)
        .write(&f1);
    let f1s = s(&f1);
    cases.push(resume(
        "resume: infinite normaliser variance",
        &r1,
        &[&f1s, "tensor obs_rms.var holds inf at index 2"],
    ));
    let r2 = copy_run(&d.join("resume-truncated"));
    let f2 = r2.join("checkpoints/final.safetensors");
    let b = std::fs::read(&f2).unwrap();
    std::fs::write(&f2, &b[..b.len() - 100]).unwrap();
    let f2s = s(&f2);
    cases.push(resume(
        "resume: truncated checkpoint",
        &r2,
        &[&f2s, "truncated file"],
    ));
    check(&[&d], cases);
}

// ------------------------------------------------------------ robot files

/// A minimal UNIMAL robot (torso and one limb) that loads and steps.
const GOOD: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <default>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120"/>
    </default>
    <default class="free">
      <joint limited="false" damping="0" armature="0" stiffness="0"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <body name="torso/0" pos="0 0 0.5">
      <joint name="root" type="free" class="free"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/0" pos="0 0 -0.1">
        <joint name="limbx/0" type="hinge" class="normal_joint" range="-30 60" pos="0 0 0.05" axis="1 0 0"/>
        <geom name="limb/0" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limbx/0" gear="150"/>
  </actuator>
</mujoco>
"#;

const LIMB_GEOM: &str =
    r#"<geom name="limb/0" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>"#;
const LIMB_JOINT: &str = r#"<joint name="limbx/0" type="hinge" class="normal_joint" range="-30 60" pos="0 0 0.05" axis="1 0 0"/>"#;
const MOTOR: &str = r#"<motor joint="limbx/0" gear="150"/>"#;

fn edit(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "test edit does not apply: {from}");
    GOOD.replacen(from, to, 1)
}

fn inspect(name: &'static str, f: &Path, expect: &[&str]) -> Case {
    let mut e = vec![s(f)];
    e.extend(expect.iter().map(|x| x.to_string()));
    Case {
        name,
        args: vec!["morph".into(), "inspect".into(), f.into()],
        expect: e,
    }
}

fn rollout(name: &'static str, f: &Path, expect: &[&str]) -> Case {
    let mut e = vec![s(f)];
    e.extend(expect.iter().map(|x| x.to_string()));
    Case {
        name,
        args: ["env", "rollout", "--steps", "5", "--robot", &s(f)]
            .iter()
            .map(OsString::from)
            .collect(),
        expect: e,
    }
}

#[test]
fn bad_robot_files() {
    let d = case_dir("robots");
    let robot_dir = d.join("robot");
    std::fs::create_dir_all(&robot_dir).unwrap();
    let w = |n: &str, text: &str| {
        let p = robot_dir.join(n);
        std::fs::write(&p, text).unwrap();
        p
    };
    // the good file passes both commands
    let good = w("good.xml", GOOD);
    run_ok(bin().args(["morph", "inspect"]).arg(&good));
    run_ok(
        bin()
            .args(["env", "rollout", "--steps", "5", "--robot"])
            .arg(&good),
    );

    // files outside the robot's directory; a FIFO hangs whoever opens it
    let outside = d.join("outside");
    std::fs::create_dir_all(&outside).unwrap();
    let fifo = outside.join("secret.fifo");
    let c = std::ffi::CString::new(s(&fifo)).unwrap();
    // SAFETY: a valid NUL-terminated path
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    std::fs::write(robot_dir.join("part.xml"), "<mujoco/>").unwrap();

    let mut chain = String::new();
    for i in 1..=11 {
        chain += &format!(
            "<body name=\"limb/c{i}\" pos=\"0 0 -0.3\"><joint name=\"j{i}\" axis=\"1 0 0\" range=\"-30 30\"/><geom fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\"/>"
        );
    }
    chain += &"</body>".repeat(11);
    let three = format!(
        "{LIMB_JOINT}<joint name=\"limby/0\" class=\"normal_joint\" axis=\"0 1 0\"/><joint name=\"limbz/0\" class=\"normal_joint\" axis=\"0 0 1\"/>"
    );
    let cases = vec![
        inspect(
            "truncated XML",
            &w("truncated.xml", &GOOD[..GOOD.len() / 2]),
            &["malformed XML"],
        ),
        inspect("empty file", &w("empty.xml", ""), &["malformed XML"]),
        rollout(
            "not MJCF (URDF)",
            &w(
                "urdf.xml",
                "<robot name=\"r\"><link name=\"base\"/></robot>",
            ),
            &["root element is <robot>, expected <mujoco>"],
        ),
        inspect(
            "not UTF-8",
            &{
                let p = robot_dir.join("binary.xml");
                std::fs::write(&p, [0xff, 0xfe, 0x00, 0x3c, 0x80]).unwrap();
                p
            },
            &["cannot read"],
        ),
        rollout(
            "missing robot file",
            &robot_dir.join("absent.xml"),
            &["cannot read"],
        ),
        inspect(
            "13 bodies",
            &w(
                "thirteen.xml",
                &edit(LIMB_GEOM, &format!("{LIMB_GEOM}{chain}")),
            ),
            &["13 bodies, at most 12"],
        ),
        rollout(
            "a limb with three joints",
            &w("three-joints.xml", &edit(LIMB_JOINT, &three)),
            &["<body name=\"limb/0\">", "3 joints on one limb, at most 2"],
        ),
        inspect(
            "joint range lo > hi",
            &w(
                "range.xml",
                &edit("range=\"-30 60\"", "range=\"60 -30\""),
            ),
            &["<joint name=\"limbx/0\">", "joint range [60, -30] is empty"],
        ),
        inspect(
            "zero mass",
            &w(
                "mass-zero.xml",
                &edit("size=\"0.05\" density=\"500\"", "size=\"0.05\" mass=\"0\""),
            ),
            &["<geom name=\"limb/0\">", "geom mass 0 must be positive"],
        ),
        rollout(
            "negative mass",
            &w(
                "mass-neg.xml",
                &edit("size=\"0.05\" density=\"500\"", "size=\"0.05\" mass=\"-2\""),
            ),
            &["<geom name=\"limb/0\">", "geom mass -2 must be positive"],
        ),
        inspect(
            "negative density",
            &w(
                "density.xml",
                &edit("density=\"500\"", "density=\"-500\""),
            ),
            &["<geom name=\"limb/0\">", "geom density -500 must be positive"],
        ),
        inspect(
            "zero size",
            &w(
                "size-zero.xml",
                &edit("size=\"0.05\" density", "size=\"0\" density"),
            ),
            &["<geom name=\"limb/0\">", "geom radius 0 must be positive"],
        ),
        rollout(
            "negative size",
            &w(
                "size-neg.xml",
                &edit("size=\"0.1\"", "size=\"-0.1\""),
            ),
            &["<geom name=\"torso/0\">", "geom radius -0.1 must be positive"],
        ),
        inspect(
            "include outside the directory",
            &w(
                "include-out.xml",
                &edit(
                    "<compiler angle=\"degree\"/>",
                    "<compiler angle=\"degree\"/>\n  <include file=\"../outside/secret.fifo\"/>",
                ),
            ),
            &[
                "<include> (line 3)",
                "file=\"../outside/secret.fifo\" points outside the robot file's directory",
            ],
        ),
        rollout(
            "include inside the directory",
            &w(
                "include-in.xml",
                &edit(
                    "<compiler angle=\"degree\"/>",
                    "<compiler angle=\"degree\"/>\n  <include file=\"part.xml\"/>",
                ),
            ),
            &["<include> is not supported"],
        ),
        rollout(
            "mesh with an absolute path",
            &w(
                "mesh-abs.xml",
                &edit(
                    "<worldbody>",
                    &format!(
                        "<asset><mesh name=\"m\" file=\"{}\"/></asset>\n  <worldbody>",
                        s(&fifo)
                    ),
                ),
            ),
            &["<mesh name=\"m\">", "points outside the robot file's directory"],
        ),
        inspect(
            "meshdir above the directory",
            &w(
                "meshdir.xml",
                &edit(
                    "<compiler angle=\"degree\"/>",
                    "<compiler angle=\"degree\" meshdir=\"../outside\"/>",
                ),
            ),
            &["meshdir=\"../outside\" points outside"],
        ),
        inspect(
            "texture file climbing out",
            &w(
                "texture.xml",
                &edit(
                    "<worldbody>",
                    "<asset><texture name=\"t\" type=\"2d\" file=\"a/../../outside/secret.fifo\"/></asset>\n  <worldbody>",
                ),
            ),
            &["<texture name=\"t\">", "points outside"],
        ),
        inspect(
            "number that is not a number",
            &w(
                "number.xml",
                &edit("gear=\"150\"", "gear=\"lots\""),
            ),
            &["<motor>", "gear=\"lots\" is not a list of numbers"],
        ),
        inspect(
            "NaN position",
            &w("nan.xml", &edit("pos=\"0 0 0.5\"", "pos=\"0 nan 0.5\"")),
            &["<body name=\"torso/0\">", "attribute pos holds NaN"],
        ),
        inspect(
            "motor ctrlrange lo > hi",
            &w(
                "ctrlrange.xml",
                &edit(MOTOR, &MOTOR.replace("/>", " ctrlrange=\"1 -1\" ctrllimited=\"true\"/>")),
            ),
            &["<motor> (line 23)", "motor ctrlrange [1, -1] is empty"],
        ),
        rollout(
            "motor ctrlrange lo > hi from its default class",
            &w(
                "ctrlrange-class.xml",
                &edit(
                    "<geom type=\"capsule\"",
                    "<motor ctrlrange=\"1 -1\" ctrllimited=\"true\"/><geom type=\"capsule\"",
                ),
            ),
            &["<motor> (line 23)", "ctrlrange comes from its default class"],
        ),
        rollout(
            "motor forcerange empty",
            &w(
                "forcerange.xml",
                &edit(MOTOR, &MOTOR.replace("/>", " forcerange=\"1 1\" forcelimited=\"true\"/>")),
            ),
            &["<motor> (line 23)", "motor forcerange [1, 1] is empty"],
        ),
        inspect(
            "joint actuatorfrcrange lo > hi",
            &w(
                "actuatorfrcrange.xml",
                &edit(
                    LIMB_JOINT,
                    &LIMB_JOINT.replace("/>", " actuatorfrcrange=\"5 -5\" actuatorfrclimited=\"true\"/>"),
                ),
            ),
            &["<joint name=\"limbx/0\">", "joint actuatorfrcrange [5, -5] is empty"],
        ),
        inspect(
            "condim MuJoCo has not",
            &w("condim.xml", &edit("condim=\"3\"", "condim=\"2\"")),
            &["<geom name=\"torso/0\">", "condim 2 is not 1, 3, 4 or 6"],
        ),
        rollout(
            "a body below MuJoCo's least inertia",
            &w("tiny.xml", &edit(LIMB_GEOM, &LIMB_GEOM.replace("size=\"0.05\"", "size=\"1e-5\""))),
            &["<body name=\"limb/0\">", "body inertia", "at least 1e-15"],
        ),
        inspect(
            "site size negative",
            &w(
                "site.xml",
                &edit(LIMB_GEOM, &format!("{LIMB_GEOM}<site name=\"touch\" size=\"-0.06\"/>")),
            ),
            &["<site name=\"touch\">", "site size 0 (-0.06) must be positive"],
        ),
        inspect(
            "number too large for a double",
            &w(
                "overflow.xml",
                &edit("<worldbody>", "<worldbody>\n    <light pos=\"0 0 1e309\"/>"),
            ),
            &["<light> (line 13)", "pos=\"0 0 1e309\" holds a number too large for a double"],
        ),
        inspect(
            "builtin texture of width 0",
            &w(
                "texture-width.xml",
                &edit(
                    "<worldbody>",
                    "<asset><texture name=\"grid\" builtin=\"checker\" width=\"0\" height=\"300\"/></asset>\n  <worldbody>",
                ),
            ),
            &["<texture name=\"grid\">", "a builtin texture needs width > 0"],
        ),
    ];
    // a bad robot among the training robots: the run is never created
    let robots = d.join("train");
    std::fs::create_dir_all(&robots).unwrap();
    std::fs::copy(&good, robots.join("a.xml")).unwrap();
    std::fs::copy(robot_dir.join("range.xml"), robots.join("b.xml")).unwrap();
    let cfg = d.join("tiny.toml");
    std::fs::write(&cfg, tiny()).unwrap();
    let mut cases = cases;
    let bad = s(&std::fs::canonicalize(robots.join("b.xml")).unwrap());
    cases.push(Case {
        name: "pretrain on a bad robot",
        args: pretrain_args(&cfg, &robots, &d.join("run")),
        expect: vec![bad, "is empty".into()],
    });
    // a robot MuJoCo refuses for its ctrlrange alone: the run is never created
    let robots2 = d.join("train-ctrl");
    std::fs::create_dir_all(&robots2).unwrap();
    std::fs::copy(&good, robots2.join("a.xml")).unwrap();
    std::fs::copy(robot_dir.join("ctrlrange.xml"), robots2.join("b.xml")).unwrap();
    let bad2 = s(&std::fs::canonicalize(robots2.join("b.xml")).unwrap());
    cases.push(Case {
        name: "pretrain on a robot with ctrlrange lo > hi",
        args: pretrain_args(&cfg, &robots2, &d.join("run-ctrl")),
        expect: vec![bad2, "motor ctrlrange [1, -1] is empty".into()],
    });
    let fx = fixtures();
    let range = std::fs::canonicalize(robot_dir.join("range.xml")).unwrap();
    cases.push(Case {
        name: "eval on a bad robot",
        args: [
            "eval",
            "--device",
            "cpu",
            "--episodes",
            "1",
            "--checkpoint",
            &s(&fx.run),
            "--robots",
            &s(&range),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec![s(&range), "joint range [60, -30] is empty".into()],
    });
    check(&[&d], cases);
    assert!(!d.join("run").exists());
    assert!(!d.join("run-ctrl").exists());
}

// ------------------------------------------------------------ configs

/// `pretrain --device cpu --config CFG --robots ROBOTS --out OUT`.
fn pretrain_args(cfg: &Path, robots: &Path, out: &Path) -> Vec<OsString> {
    [
        "pretrain",
        "--device",
        "cpu",
        "--config",
        &s(cfg),
        "--robots",
        &s(robots),
        "--out",
        &s(out),
    ]
    .iter()
    .map(OsString::from)
    .collect()
}

fn pretrain_cfg(name: &'static str, d: &Path, toml: &str, expect: &[&str]) -> Case {
    let fx = fixtures();
    let cfg = d.join(format!("{}.toml", name.replace([' ', '/', '>', '×'], "_")));
    std::fs::write(&cfg, toml).unwrap();
    let mut e = vec![s(&cfg)];
    e.extend(expect.iter().map(|x| x.to_string()));
    Case {
        name,
        args: pretrain_args(&cfg, &fx.robots, &d.join("run")),
        expect: e,
    }
}

fn tiny_with(from: &str, to: &str) -> String {
    assert!(tiny().contains(from), "test edit does not apply: {from}");
    tiny().replacen(from, to, 1)
}

#[test]
fn bad_configs() {
    let d = case_dir("configs");
    let cases = vec![
        pretrain_cfg(
            "unknown key",
            &d,
            &tiny_with("epochs = 1", "epochs = 1\nepohcs = 3"),
            &["unknown field `epohcs`"],
        ),
        pretrain_cfg(
            "unknown section",
            &d,
            &(tiny() + "[optimiser]\nlr = 1\n"),
            &["unknown field `optimiser`"],
        ),
        pretrain_cfg(
            "wrong type",
            &d,
            &tiny_with("num_envs = 2", "num_envs = \"two\""),
            &["num_envs", "invalid type: string \"two\""],
        ),
        pretrain_cfg(
            "negative steps",
            &d,
            &tiny_with("total_env_steps = 32", "total_env_steps = -32"),
            &["total_env_steps", "invalid value: integer `-32`"],
        ),
        pretrain_cfg(
            "zero steps",
            &d,
            &tiny_with("total_env_steps = 32", "total_env_steps = 0"),
            &["ppo.total_env_steps = 0: must be > 0"],
        ),
        pretrain_cfg(
            "zero envs",
            &d,
            &tiny_with("num_envs = 2", "num_envs = 0"),
            &["ppo.num_envs = 0: must be > 0"],
        ),
        pretrain_cfg(
            "negative envs",
            &d,
            &tiny_with("num_envs = 2", "num_envs = -2"),
            &["num_envs", "invalid value: integer `-2`"],
        ),
        pretrain_cfg(
            "zero timesteps",
            &d,
            &tiny_with("timesteps = 8", "timesteps = 0"),
            &["ppo.timesteps = 0: must be > 0"],
        ),
        pretrain_cfg(
            "zero minibatch",
            &d,
            &tiny_with("minibatch = 8", "minibatch = 0"),
            &["ppo.minibatch = 0: must be > 0"],
        ),
        pretrain_cfg(
            "minibatch larger than the batch",
            &d,
            &tiny_with("minibatch = 8", "minibatch = 17"),
            &["ppo.minibatch = 17 is larger than a rollout (num_envs·timesteps = 16)"],
        ),
        pretrain_cfg(
            "negative learning rate",
            &d,
            &tiny_with("lr = 1e-3", "lr = -1e-3"),
            &["ppo.lr = -0.001: must be finite, > 0"],
        ),
        pretrain_cfg(
            "NaN gamma",
            &d,
            &tiny_with("lr = 1e-3", "lr = 1e-3\ngamma = nan"),
            &["ppo.gamma = NaN"],
        ),
        pretrain_cfg(
            "huge model",
            &d,
            &tiny_with("d_model = 8", "d_model = 1_000_000_000"),
            &["model.d_model = 1000000000: more than 65536"],
        ),
        pretrain_cfg("not TOML", &d, "this is [not toml", &["TOML parse error"]),
        pretrain_cfg(
            "missing section",
            &d,
            &tiny().replace("[ppo]", "[ppo_]"),
            &["unknown field `ppo_`"],
        ),
        pretrain_cfg(
            "unknown task",
            &d,
            &tiny_with("task = \"flat\"", "task = \"moon\""),
            &["env.task = \"moon\""],
        ),
    ];
    check(&[&d], cases);
    assert!(!d.join("run").exists());
}

// ------------------------------------------------------------ command line

#[test]
fn bad_command_lines() {
    let fx = fixtures();
    let d = case_dir("cli");
    let mut cases = Vec::new();

    // --device gpu without a hardware GPU: the error lists what was found
    let info = bin().args(["info", "--json"]).output().unwrap();
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    let adapters = info["adapters"].as_array().unwrap();
    if adapters.iter().any(|a| a["type"] != "software") {
        eprintln!("skipped --device gpu: this machine has a hardware GPU");
    } else {
        let mut expect =
            vec!["--device gpu: no hardware GPU adapter found; adapters found: ".to_string()];
        if adapters.is_empty() {
            expect.push("adapters found: none".into());
        }
        for a in adapters {
            expect.push(a["name"].as_str().unwrap().to_string());
        }
        for (name, args) in [
            (
                "eval --device gpu",
                vec!["eval", "--device", "gpu", "--checkpoint", &s(&fx.run)],
            ),
            (
                "policy forward --device gpu",
                vec![
                    "policy",
                    "forward",
                    "--device",
                    "gpu",
                    "--checkpoint",
                    &s(&fx.policy),
                    "--obs",
                    &s(&fx.obs),
                    "--out",
                    &s(&d.join("y.safetensors")),
                ],
            ),
        ] {
            cases.push(Case {
                name,
                args: args.iter().map(OsString::from).collect(),
                expect: expect.clone(),
            });
        }
    }

    let empty = d.join("empty-dir");
    std::fs::create_dir_all(&empty).unwrap();
    cases.push(resume(
        "resume an empty directory",
        &empty,
        &[&s(&empty), "is not a run directory"],
    ));
    let other = d.join("other-dir");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "not a run").unwrap();
    cases.push(resume(
        "resume a directory of other files",
        &other,
        &[&s(&other), "is not a run directory"],
    ));
    let absent = d.join("absent-dir");
    cases.push(resume(
        "resume a directory that does not exist",
        &absent,
        &[&s(&absent), "is not a run directory"],
    ));
    let no_ck = copy_run(&d.join("no-checkpoints"));
    std::fs::remove_dir_all(no_ck.join("checkpoints")).unwrap();
    cases.push(resume(
        "resume a run without checkpoints",
        &no_ck,
        &["has no checkpoint"],
    ));
    let existing = copy_run(&d.join("existing"));
    cases.push(Case {
        name: "a new run into an existing run",
        args: [
            "pretrain",
            "--device",
            "cpu",
            "--config",
            &s(&fx.dir.join("tiny.toml")),
            "--robots",
            &s(&fx.robots),
            "--out",
            &s(&existing),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec![s(&existing), "already holds a run".into()],
    });
    cases.push(Case {
        name: "--iterations 0",
        args: [
            "pretrain",
            "--device",
            "cpu",
            "--config",
            &s(&fx.dir.join("tiny.toml")),
            "--robots",
            &s(&fx.robots),
            "--iterations",
            "0",
            "--out",
            &s(&d.join("run")),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec![
            s(&fx.dir.join("tiny.toml")),
            "run.iterations must be > 0".into(),
        ],
    });
    cases.push(Case {
        name: "eval --episodes 0",
        args: [
            "eval",
            "--device",
            "cpu",
            "--episodes",
            "0",
            "--checkpoint",
            &s(&fx.run),
        ]
        .iter()
        .map(OsString::from)
        .collect(),
        expect: vec!["--episodes must be > 0".into()],
    });
    check(&[&d], cases);
    assert!(!d.join("run").exists() && !absent.exists());
}
