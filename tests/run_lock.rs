//! `RunLock` across processes: this test binary runs itself as the other
//! process (`lock_child` acts only when MORPHADAPT_LOCK_CHILD names a
//! directory), so each test sees a real second owner.

use morphadapt::util::run_lock::{RunLock, LOCK_FILE};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

const CHILD_DIR: &str = "MORPHADAPT_LOCK_CHILD";
const CHILD_HOLD_MS: &str = "MORPHADAPT_LOCK_HOLD_MS";

/// The other process: acquires, says so, holds for a while, releases.
#[test]
fn lock_child() {
    let Ok(dir) = std::env::var(CHILD_DIR) else {
        return;
    };
    let hold: u64 = std::env::var(CHILD_HOLD_MS).unwrap().parse().unwrap();
    match RunLock::acquire(Path::new(&dir)) {
        Ok(l) => {
            println!("acquired by {}", std::process::id());
            std::io::stdout().flush().unwrap();
            std::thread::sleep(Duration::from_millis(hold));
            drop(l);
        }
        Err(e) => println!("refused: {e:#}"),
    }
}

fn spawn_child(dir: &Path, hold_ms: u64) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "lock_child", "--nocapture", "--test-threads=1"])
        .env(CHILD_DIR, dir)
        .env(CHILD_HOLD_MS, hold_ms.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// Reads the child's stdout until its verdict line.
fn verdict(c: &mut Child) -> String {
    let out = c.stdout.as_mut().unwrap();
    for line in BufReader::new(out).lines() {
        // the test harness may print `test lock_child ... ` before it
        let line = line.unwrap();
        if let Some(i) = line.find("acquired by ").or_else(|| line.find("refused: ")) {
            return line[i..].to_string();
        }
    }
    panic!("the child said neither acquired nor refused");
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-runlock-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The PID of a process that has exited.
fn dead_pid() -> u32 {
    let mut c = Command::new("true").spawn().unwrap();
    let pid = c.id();
    c.wait().unwrap();
    pid
}

#[test]
fn a_live_owner_is_named_and_a_dead_one_is_taken_over() {
    let d = scratch("live");
    let mut owner = Command::new("sleep").arg("30").spawn().unwrap();
    std::fs::write(d.join(LOCK_FILE), format!("{}\n", owner.id())).unwrap();
    let e = format!("{:#}", RunLock::acquire(&d).unwrap_err());
    assert!(
        e.contains(&format!("held by PID {}", owner.id())) && e.contains(&d.display().to_string()),
        "{e}"
    );
    owner.kill().unwrap();
    owner.wait().unwrap();
    // the owner is gone: the child takes the lock over, with a warning
    let mut c = spawn_child(&d, 0);
    assert!(verdict(&mut c).starts_with("acquired"));
    let out = c.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "taking over the stale lock {}",
            d.join(LOCK_FILE).display()
        )) && err.contains(&format!("of PID {}", owner.id())),
        "{err}"
    );
    assert!(!d.join(LOCK_FILE).exists(), "released when dropped");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_held_lock_refuses_another_process_until_released() {
    let d = scratch("held");
    let l = RunLock::acquire(&d).unwrap();
    let mut c = spawn_child(&d, 0);
    let v = verdict(&mut c);
    assert!(
        v.contains(&format!("held by PID {}", std::process::id())),
        "{v}"
    );
    c.wait().unwrap();
    drop(l);
    let mut c = spawn_child(&d, 0);
    assert!(verdict(&mut c).starts_with("acquired"));
    c.wait().unwrap();
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn of_many_processes_racing_for_a_stale_lock_exactly_one_wins() {
    let d = scratch("race");
    std::fs::write(d.join(LOCK_FILE), format!("{}\n", dead_pid())).unwrap();
    let mut kids: Vec<Child> = (0..6).map(|_| spawn_child(&d, 5000)).collect();
    let verdicts: Vec<String> = kids.iter_mut().map(verdict).collect();
    let winners: Vec<&String> = verdicts
        .iter()
        .filter(|v| v.starts_with("acquired"))
        .collect();
    assert_eq!(winners.len(), 1, "{verdicts:#?}");
    let winner = winners[0].trim_start_matches("acquired by ").to_string();
    for v in verdicts.iter().filter(|v| v.starts_with("refused")) {
        assert!(v.contains(&format!("held by PID {winner}")), "{v}");
    }
    for mut k in kids {
        k.wait().unwrap();
    }
    assert!(!d.join(LOCK_FILE).exists());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_killed_owner_leaves_a_lock_the_next_run_takes() {
    let d = scratch("killed");
    let mut c = spawn_child(&d, 30_000);
    assert!(verdict(&mut c).starts_with("acquired"));
    c.kill().unwrap();
    c.wait().unwrap();
    assert!(d.join(LOCK_FILE).exists(), "SIGKILL leaves the lock");
    let l = RunLock::acquire(&d).unwrap();
    let held = std::fs::read_to_string(d.join(LOCK_FILE)).unwrap();
    assert_eq!(held.trim(), std::process::id().to_string());
    drop(l);
    std::fs::remove_dir_all(&d).ok();
}
