//! This process's resident memory, from /proc/self/status (Linux).

use anyhow::{Context, Result};

/// Resident set sizes in KiB.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Resident {
    /// VmHWM: the peak since the process started.
    pub peak_kib: u64,
    /// VmRSS: now.
    pub now_kib: u64,
}

/// Reads VmHWM and VmRSS.
pub fn resident() -> Result<Resident> {
    let text = std::fs::read_to_string("/proc/self/status")
        .context("reading /proc/self/status (resident memory is read on Linux only)")?;
    let field = |key: &str| -> Result<u64> {
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .with_context(|| format!("/proc/self/status has no {key}"))?;
        let kib = line.trim().trim_end_matches("kB").trim();
        kib.parse()
            .with_context(|| format!("/proc/self/status: {key} {line:?}"))
    };
    Ok(Resident {
        peak_kib: field("VmHWM:")?,
        now_kib: field("VmRSS:")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_allocation_raises_the_peak() {
        let a = resident().unwrap();
        assert!(a.now_kib > 0 && a.peak_kib >= a.now_kib);
        // 64 MiB, touched so that it is resident
        let v = vec![1u8; 64 << 20];
        let b = resident().unwrap();
        assert!(v.iter().step_by(4096).all(|&x| x == 1));
        assert!(
            b.peak_kib >= a.peak_kib.max(a.now_kib + 60 * 1024),
            "{a:?} {b:?}"
        );
    }
}
