//! Random mutations of valid input files through their readers: a
//! checkpoint (safetensors, then the model loader), a TOML config and an MJCF
//! robot. Every case must end in Ok or Err, never a panic, and within 1 s.
//!
//! 10,000 cases per reader. The seed is fixed so CI runs the same cases;
//! `PROPTEST_RNG_SEED=N` explores others and `PROPTEST_CASES=N` changes the
//! count.

use morphadapt::exp::config::Config;
use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::model::{ActorCritic, ModelConfig};
use morphadapt::reference::CpuBackend;
use morphadapt::sim::generate::{self, Design};
use morphadapt::sim::mjcf;
use proptest::prelude::*;
use proptest::test_runner::{Config as PtConfig, RngSeed, TestRunner};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

const LIMIT: Duration = Duration::from_secs(1);

/// Cases running now (reader, start, input), watched by a thread that ends
/// the process, naming the input, if one runs 10 × LIMIT: a hang fails the
/// test instead of stalling it.
static RUNNING: Mutex<Vec<(&'static str, Instant, Vec<u8>)>> = Mutex::new(Vec::new());

fn watchdog() {
    static STARTED: OnceLock<()> = OnceLock::new();
    STARTED.get_or_init(|| {
        std::thread::spawn(|| loop {
            std::thread::sleep(Duration::from_millis(200));
            let running = RUNNING.lock().unwrap_or_else(|e| e.into_inner());
            for (what, t0, input) in running.iter() {
                if t0.elapsed() > 10 * LIMIT {
                    eprintln!(
                        "{what}: a case has run {:?}; its input: {:?}",
                        t0.elapsed(),
                        String::from_utf8_lossy(input)
                    );
                    std::process::abort();
                }
            }
        });
    });
}

/// Takes a case off the watch list when it ends (also by a panic, which
/// proptest catches and reports).
struct Watched(&'static str, Instant);

impl Drop for Watched {
    fn drop(&mut self) {
        let mut r = RUNNING.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = r.iter().position(|(w, t, _)| *w == self.0 && *t == self.1) {
            r.swap_remove(i);
        }
    }
}

/// Runs one case under the watchdog; its result, and how long it took.
fn timed<T>(what: &'static str, input: &[u8], f: impl FnOnce() -> T) -> (T, Duration) {
    watchdog();
    let t0 = Instant::now();
    RUNNING
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .push((what, t0, input.to_vec()));
    let _watched = Watched(what, t0);
    let r = f();
    (r, t0.elapsed())
}

/// Runs `case` on [`config`]'s many edit lists (a panic in it fails the
/// test, with the shrunk input); each case must take under [`LIMIT`].
/// Returns how many cases the reader accepted.
fn fuzz(what: &str, case: impl Fn(&[Edit]) -> (bool, Duration)) -> usize {
    let accepted = std::cell::Cell::new(0usize);
    let mut runner = TestRunner::new(config());
    let t0 = Instant::now();
    let result = runner.run(&edits(), |e| {
        let (ok, took) = case(&e);
        prop_assert!(took < LIMIT, "one case took {took:?}");
        accepted.set(accepted.get() + ok as usize);
        Ok(())
    });
    if let Err(e) = result {
        panic!("{what}: {e}");
    }
    eprintln!(
        "{what}: {} cases in {:.1} s, {} accepted by the reader",
        config().cases,
        t0.elapsed().as_secs_f64(),
        accepted.get()
    );
    accepted.get()
}

fn config() -> PtConfig {
    let env = PtConfig::default();
    PtConfig {
        cases: if std::env::var_os("PROPTEST_CASES").is_some() {
            env.cases
        } else {
            10_000
        },
        rng_seed: if std::env::var_os("PROPTEST_RNG_SEED").is_some() {
            env.rng_seed
        } else {
            RngSeed::Fixed(20_250_601)
        },
        // no regression files written into the source tree
        failure_persistence: None,
        max_shrink_iters: 2_000,
        ..env
    }
}

/// One edit of a file. Positions are taken modulo the length (or modulo the
/// header's length when `head` is set, to reach the structure more often).
#[derive(Clone, Debug)]
enum Edit {
    Set {
        at: usize,
        head: bool,
        byte: u8,
    },
    Insert {
        at: usize,
        head: bool,
        token: usize,
        byte: u8,
    },
    Delete {
        at: usize,
        head: bool,
        len: usize,
    },
    Truncate {
        at: usize,
    },
}

/// Mostly printable ASCII, so that text formats still parse often enough to
/// reach the checks behind the parser.
fn byte() -> impl Strategy<Value = u8> {
    prop_oneof![3 => 0x20u8..0x7f, 1 => any::<u8>()]
}

fn edits() -> impl Strategy<Value = Vec<Edit>> {
    let edit = prop_oneof![
        (any::<usize>(), any::<bool>(), byte()).prop_map(|(at, head, byte)| Edit::Set {
            at,
            head,
            byte
        }),
        (any::<usize>(), any::<bool>(), any::<usize>(), byte()).prop_map(
            |(at, head, token, byte)| Edit::Insert {
                at,
                head,
                token,
                byte
            }
        ),
        (any::<usize>(), any::<bool>(), 1usize..16).prop_map(|(at, head, len)| Edit::Delete {
            at,
            head,
            len
        }),
        any::<usize>().prop_map(|at| Edit::Truncate { at }),
    ];
    prop::collection::vec(edit, 1..4)
}

/// Applies `edits`; inserted text is a byte or one of `tokens` (odd token
/// indices pick the byte, so raw bytes stay common).
fn apply(base: &[u8], head_len: usize, edits: &[Edit], tokens: &[&str]) -> Vec<u8> {
    let mut b = base.to_vec();
    let pos = |b: &Vec<u8>, at: usize, head: bool| {
        let n = if head { head_len.min(b.len()) } else { b.len() };
        if n == 0 {
            0
        } else {
            at % n
        }
    };
    for e in edits {
        match *e {
            Edit::Set { at, head, byte } => {
                if !b.is_empty() {
                    let i = pos(&b, at, head);
                    b[i] = byte;
                }
            }
            Edit::Insert {
                at,
                head,
                token,
                byte,
            } => {
                let i = pos(&b, at, head);
                let ins: Vec<u8> = if token % 2 == 0 && !tokens.is_empty() {
                    tokens[(token / 2) % tokens.len()].as_bytes().to_vec()
                } else {
                    vec![byte]
                };
                b.splice(i..i, ins);
            }
            Edit::Delete { at, head, len } => {
                let i = pos(&b, at, head);
                let j = (i + len).min(b.len());
                b.drain(i..j);
            }
            Edit::Truncate { at } => {
                let i = at % (b.len() + 1);
                b.truncate(i);
            }
        }
    }
    b
}

// ------------------------------------------------------------ safetensors

/// A small model checkpoint with Adam-like moments, a byte string and
/// metadata, as bytes, and the length of its framing (8 + header).
fn checkpoint_bytes() -> &'static (Vec<u8>, usize) {
    static B: OnceLock<(Vec<u8>, usize)> = OnceLock::new();
    B.get_or_init(|| {
        let cfg = ModelConfig {
            d_model: 8,
            layers: 1,
            heads: 2,
            ff: 16,
            ..ModelConfig::default()
        };
        let b = CpuBackend::new();
        let m = ActorCritic::new(&b, cfg, 1).unwrap();
        let mut ck = m.to_checkpoint(&b);
        ck.insert_tensor(
            "adam.m.mu_net.limb_embed.bias",
            HostTensor::new(vec![8], vec![0.01; 8]),
        );
        ck.insert_blob("morphadapt.env_state", vec![1, 2, 3, 4, 5]);
        ck.set_metadata("morphadapt.iteration", "3");
        canonical_safetensors(&ck)
    })
}

/// `ck` as safetensors with its header in one fixed order (safetensors'
/// own writer orders the metadata by a HashMap, which differs run to run;
/// the mutations must apply to the same bytes every time). Returns the bytes
/// and the length of the framing (8 + header).
fn canonical_safetensors(ck: &Checkpoint) -> (Vec<u8>, usize) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    let mut put = |name: &str, dtype: &str, shape: Vec<usize>, bytes: Vec<u8>| {
        let span = [data.len(), data.len() + bytes.len()];
        header.insert(
            name.to_string(),
            serde_json::json!({"dtype": dtype, "shape": shape, "data_offsets": span}),
        );
        data.extend(bytes);
    };
    for (k, t) in &ck.tensors {
        let bytes = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
        put(k, "F32", t.shape.clone(), bytes);
    }
    for (k, b) in &ck.blobs {
        put(k, "U8", vec![b.len()], b.clone());
    }
    header.insert("__metadata__".into(), serde_json::json!(ck.metadata));
    let h = serde_json::to_vec(&header).unwrap();
    let mut out = (h.len() as u64).to_le_bytes().to_vec();
    out.extend(&h);
    out.extend(data);
    Checkpoint::from_bytes(&out, None).expect("the base checkpoint is valid");
    (out, 8 + h.len())
}

const JSON_TOKENS: &[&str] = &[
    "\"F16\"",
    "\"I64\"",
    "\"U8\"",
    "[]",
    "[0]",
    "[4294967296,4294967296]",
    "{}",
    "\"",
    ",",
    "99999999999999999999",
    "-1",
    "\"__metadata__\":{\"a\":1},",
    "null",
    "1e400",
];

#[test]
fn safetensors_mutations_never_panic() {
    let (base, head) = checkpoint_bytes();
    let read = fuzz("safetensors", |e| {
        let bytes = apply(base, *head, e, JSON_TOKENS);
        timed("safetensors", &bytes, || {
            match Checkpoint::from_bytes(&bytes, None) {
                // what survives the reader goes on to the model loader
                Ok(ck) => {
                    let _ = ActorCritic::from_checkpoint(&CpuBackend::new(), &ck);
                    true
                }
                Err(_) => false,
            }
        })
    });
    assert!(read >= 100, "only {read} mutated files passed the reader");
}

// ------------------------------------------------------------ TOML

const TOML: &str = r#"name = "fuzz"
seed = 3
[env]
task = "flat"
num_robots = 2
[model]
d_model = 16
layers = 1
heads = 2
ff = 32
decoder_dims = [8]
[ppo]
num_envs = 2
timesteps = 8
total_env_steps = 64
epochs = 2
minibatch = 8
lr = 1e-3
gamma = 0.99
gae_lambda = 0.95
clip_eps = 0.2
normalize_obs = true
[run]
checkpoint_every = 1
iterations = 2
"#;

const TOML_TOKENS: &[&str] = &[
    "0",
    "-1",
    "nan",
    "inf",
    "1e309",
    "18446744073709551616",
    "99999999999",
    "\"",
    "[",
    "]",
    "=",
    "\n",
    "[ppo]",
    "[[model]]",
    "true",
    "0x10",
    "{a=1}",
    "_",
];

#[test]
fn toml_mutations_never_panic() {
    Config::parse(TOML, "fuzz.toml").expect("the base config is valid");
    let read = fuzz("toml", |e| {
        let bytes = apply(TOML.as_bytes(), TOML.len(), e, TOML_TOKENS);
        let text = String::from_utf8_lossy(&bytes);
        timed("toml", &bytes, || match Config::parse(&text, "fuzz.toml") {
            Ok(c) => {
                let _ = c.iterations();
                let _ = c.to_toml();
                true
            }
            Err(_) => false,
        })
    });
    assert!(read >= 100, "only {read} mutated configs passed the parser");
}

// ------------------------------------------------------------ MJCF

fn robot_xml() -> &'static String {
    static X: OnceLock<String> = OnceLock::new();
    // a robot with several limbs and two-joint limbs (found by seed)
    X.get_or_init(|| {
        (0..50)
            .map(|i| generate::random_robot(i, 7).unwrap().xml)
            .max_by_key(|x| x.matches("<joint").count())
            .unwrap()
    })
}

const XML_TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-",
    "0",
    "1e309",
    "\"",
    "<",
    ">",
    "/>",
    "</body>",
    "<body name=\"x\">",
    "<joint name=\"j\"/>",
    "<include file=\"../x.xml\"/>",
    " file=\"/etc/passwd\"",
    "..",
    " class=\"nope\"",
    " mass=\"0\"",
    " range=\"5 -5\"",
    "&amp;",
    "<!--",
    "]]>",
];

#[test]
fn mjcf_mutations_never_panic() {
    let base = robot_xml();
    mjcf::parse(base, "fuzz.xml").expect("the base robot is valid");
    let read = fuzz("mjcf", |e| {
        let bytes = apply(base.as_bytes(), base.len(), e, XML_TOKENS);
        let text = String::from_utf8_lossy(&bytes);
        timed("mjcf", &bytes, || match mjcf::parse(&text, "fuzz.xml") {
            Ok(m) => {
                let _ = Design::from_morphology(&m, None);
                true
            }
            Err(_) => false,
        })
    });
    assert!(read >= 100, "only {read} mutated robots passed the parser");
}
