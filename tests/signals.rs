//! Stop signals: recorded by the handler and seen by `pending()`, in this
//! process and in a child (this test binary run again: `signal_child` acts
//! only when MORPHADAPT_SIGNAL_CHILD is set); a second signal of the same
//! kind ends the process.

use morphadapt::util::signals;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::ExitStatusExt;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const CHILD: &str = "MORPHADAPT_SIGNAL_CHILD";

/// The child: installs the handlers, says "ready", then waits for a stop
/// signal. `stop`: exits as a run would (128 + n); `linger`: reports it and
/// keeps going (a checkpoint still being written).
#[test]
fn signal_child() {
    let Ok(mode) = std::env::var(CHILD) else {
        return;
    };
    signals::install().unwrap();
    println!("ready");
    std::io::stdout().flush().unwrap();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(30) {
        if let Some(s) = signals::pending() {
            println!("stopping on {}", signals::name(s));
            std::io::stdout().flush().unwrap();
            if mode == "stop" {
                std::process::exit(signals::exit_code(s));
            }
            std::thread::sleep(Duration::from_secs(30));
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    std::process::exit(3);
}

fn spawn(mode: &str) -> Child {
    Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "signal_child", "--nocapture", "--test-threads=1"])
        .env(CHILD, mode)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn wait_for(lines: &mut impl Iterator<Item = std::io::Result<String>>, what: &str) {
    for l in lines {
        if l.unwrap().contains(what) {
            return;
        }
    }
    panic!("the child never said {what:?}");
}

fn send(c: &Child, sig: i32) {
    // SAFETY: kill with a live child's PID
    assert_eq!(unsafe { libc::kill(c.id() as libc::pid_t, sig) }, 0);
}

#[test]
fn in_this_process_the_first_signal_is_the_one_pending() {
    signals::install().unwrap();
    assert_eq!(signals::pending(), None);
    // SAFETY: raise on this process, whose handler is installed
    unsafe { libc::raise(libc::SIGTERM) };
    assert_eq!(signals::pending(), Some(libc::SIGTERM));
    unsafe { libc::raise(libc::SIGINT) };
    assert_eq!(
        signals::pending(),
        Some(libc::SIGTERM),
        "the first one wins"
    );
    signals::install().unwrap();
    assert_eq!(signals::pending(), None, "install forgets the last one");
    unsafe { libc::raise(libc::SIGINT) };
    assert_eq!(signals::pending(), Some(libc::SIGINT));
    // leave the handlers installed: a default SIGTERM would end the tests
    signals::install().unwrap();
}

#[test]
fn a_child_stops_with_143_on_sigterm_and_130_on_sigint() {
    for (sig, code, name) in [
        (libc::SIGTERM, 143, "SIGTERM"),
        (libc::SIGINT, 130, "SIGINT"),
    ] {
        let mut c = spawn("stop");
        let mut lines = BufReader::new(c.stdout.take().unwrap()).lines();
        wait_for(&mut lines, "ready");
        send(&c, sig);
        wait_for(&mut lines, &format!("stopping on {name}"));
        let st = c.wait().unwrap();
        assert_eq!(st.code(), Some(code), "{name}: {st:?}");
    }
}

#[test]
fn a_second_signal_of_the_same_kind_ends_the_child() {
    let mut c = spawn("linger");
    let mut lines = BufReader::new(c.stdout.take().unwrap()).lines();
    wait_for(&mut lines, "ready");
    send(&c, libc::SIGTERM);
    wait_for(&mut lines, "stopping on SIGTERM");
    send(&c, libc::SIGTERM);
    let st = c.wait().unwrap();
    assert_eq!(st.signal(), Some(libc::SIGTERM), "{st:?}");
}
