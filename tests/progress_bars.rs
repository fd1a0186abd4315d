//! Progress bars on long commands: drawn on a terminal, absent from a pipe.
//! The terminal is a pseudo-terminal from util-linux's `script` (Debian's
//! essential bsdutils), which records what the command draws.

mod run_common;
use run_common::{s, Tiny};
use std::path::PathBuf;
use std::process::Command;

/// The tiny run this file's tests train.
fn tiny() -> String {
    Tiny::new(3).toml()
}

fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_morphadapt")
}

/// Two generated robots and a tiny pretrain run over them.
fn fixture() -> (PathBuf, PathBuf) {
    let d = std::env::temp_dir().join(format!("morphadapt-progress-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    morphadapt::sim::generate::write_random(2, 11, &d.join("robots")).unwrap();
    let cfg = d.join("cfg.toml");
    std::fs::write(&cfg, tiny()).unwrap();
    let run = d.join("run");
    let o = Command::new(bin())
        .args(["pretrain", "--config", s(&cfg), "--robots"])
        .arg(d.join("robots"))
        .args(["--out", s(&run), "--device", "cpu"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (d, run)
}

/// What `args` writes to a terminal (stdout and stderr together).
fn on_terminal(args: &[&str]) -> String {
    let cmd = std::iter::once(bin())
        .chain(args.iter().copied())
        .map(|a| format!("'{a}'"))
        .collect::<Vec<_>>()
        .join(" ");
    let o = Command::new("script")
        .args(["-qec", &cmd, "/dev/null"])
        .output()
        .expect("util-linux `script` runs");
    assert!(
        o.status.success(),
        "script -c {cmd}: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// stderr of `args` run with pipes.
fn piped_stderr(args: &[&str]) -> String {
    let o = Command::new(bin()).args(args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `args` draws `bar` (e.g. "/2 robots": position/length and what it
/// counts) on a terminal, and nothing of it into a pipe.
fn draws_on_terminal_only(args: &[&str], bar: &str) {
    let tty = on_terminal(args);
    assert!(tty.contains(bar), "{args:?} drew no `{bar}` bar: {tty:?}");
    let piped = piped_stderr(args);
    assert!(
        !piped.contains(bar),
        "a bar in {args:?}'s piped stderr: {piped:?}"
    );
}

#[test]
fn eval_and_benches_draw_a_bar_on_a_terminal_only() {
    let (d, run) = fixture();
    let robots = d.join("robots");
    let eval = [
        "eval",
        "--checkpoint",
        s(&run),
        "--episodes",
        "1",
        "--device",
        "cpu",
    ];
    draws_on_terminal_only(&eval, "/2 robots");
    let bench = ["bench", "env", "--robots", s(&robots), "--steps", "30"];
    draws_on_terminal_only(&bench, "/30 steps");
    // a tiny model's update and rollout forward: 2 + 3 bar steps
    let cfg = d.join("cfg.toml");
    let train = [
        "bench",
        "train",
        "--config",
        s(&cfg),
        "--device",
        "cpu",
        "--batch",
        "48",
        "--envs",
        "4",
        "--iters",
        "2",
        "--rollout-iters",
        "3",
    ];
    draws_on_terminal_only(&train, "/5 updates");
    std::fs::remove_dir_all(&d).ok();
}
