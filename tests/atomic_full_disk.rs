//! `write_atomic` on a full disk, for real: a 1 MiB tmpfs mounted by the
//! test (needs root and mount permission; skipped with a message otherwise).
//! The previous file must survive whole, no temporary file may be left, and
//! the error must say what filled.

use morphadapt::model::checkpoint::{Checkpoint, HostTensor};
use morphadapt::util::atomic::write_atomic;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

/// The two tests run one at a time. A `mount`/`umount` that one test spawns
/// holds a copy of every open descriptor of this process until it execs, so
/// the other test's just-removed temporary file could still hold its space
/// (seen once in 200 parallel runs on a loaded machine, never serialised).
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Unmounts (and removes the mount point) when dropped.
struct Tmpfs(PathBuf);

impl Drop for Tmpfs {
    fn drop(&mut self) {
        Command::new("umount").arg(&self.0).status().ok();
        std::fs::remove_dir(&self.0).ok();
    }
}

fn mount_tmpfs(name: &str, size: &str) -> Option<Tmpfs> {
    // SAFETY: geteuid has no preconditions
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: mounting a tmpfs needs root");
        return None;
    }
    let d = std::env::temp_dir().join(format!("morphadapt-full-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let out = Command::new("mount")
        .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
        .arg(&d)
        .output();
    match out {
        Ok(o) if o.status.success() => Some(Tmpfs(d)),
        Ok(o) => {
            eprintln!(
                "skipped: cannot mount a tmpfs: {}",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            std::fs::remove_dir(&d).ok();
            None
        }
        Err(e) => {
            eprintln!("skipped: cannot run mount: {e}");
            std::fs::remove_dir(&d).ok();
            None
        }
    }
}

fn leftovers(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp"))
        .collect()
}

#[test]
fn a_full_disk_keeps_the_previous_file_and_says_so() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = mount_tmpfs("keep", "1M") else {
        return;
    };
    let p = fs.0.join("state.bin");
    let old = vec![1u8; 600 << 10];
    write_atomic(&p, &old).unwrap();

    let e = format!("{:#}", write_atomic(&p, &vec![2u8; 700 << 10]).unwrap_err());
    assert!(
        e.contains(&format!("no space left on device writing {}", p.display())),
        "{e}"
    );
    assert!(e.contains("the previous file is kept"), "{e}");
    assert_eq!(
        std::fs::read(&p).unwrap(),
        old,
        "the previous file is whole"
    );
    assert!(leftovers(&fs.0).is_empty(), "{:?}", leftovers(&fs.0));

    // the space the failed write took is free again
    write_atomic(&p, &vec![3u8; 300 << 10]).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), vec![3u8; 300 << 10]);

    // a checkpoint that does not fit: the same, through Checkpoint::save
    let ck_path = fs.0.join("final.safetensors");
    let mut ck = Checkpoint::new();
    ck.insert_tensor("w", HostTensor::new(vec![64], vec![0.5; 64]));
    ck.save(&ck_path).unwrap();
    let mut big = Checkpoint::new();
    big.insert_tensor("w", HostTensor::new(vec![1 << 18], vec![0.5; 1 << 18]));
    let e = format!("{:#}", big.save(&ck_path).unwrap_err());
    assert!(e.contains("no space left on device writing"), "{e}");
    assert_eq!(Checkpoint::load(&ck_path).unwrap().tensors, ck.tensors);
    assert!(leftovers(&fs.0).is_empty());
}

#[test]
fn a_new_file_that_does_not_fit_leaves_nothing() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let Some(fs) = mount_tmpfs("new", "256k") else {
        return;
    };
    let p = fs.0.join("new.bin");
    let e = format!("{:#}", write_atomic(&p, &vec![7u8; 512 << 10]).unwrap_err());
    assert!(
        e.contains(&format!("no space left on device writing {}", p.display())),
        "{e}"
    );
    assert!(!e.contains("previous file"), "{e}");
    assert!(!p.exists());
    assert!(leftovers(&fs.0).is_empty());
}
