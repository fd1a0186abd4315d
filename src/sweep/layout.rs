//! Where a sweep directory keeps its files. Everything a run writes lives
//! under `runs/<id>/` (finetune's run directory, then `result.json` or
//! `error.txt`); the rest is the plan and the runners' bookkeeping.

use std::path::{Path, PathBuf};

#[derive(Clone, Debug)]
pub struct SweepDir {
    pub root: PathBuf,
}

impl SweepDir {
    pub fn new(root: &Path) -> Self {
        SweepDir {
            root: root.to_path_buf(),
        }
    }
    /// One run per line; its presence means the directory holds a plan.
    pub fn plan(&self) -> PathBuf {
        self.root.join("plan.jsonl")
    }
    /// The spec as given to `sweep plan`, byte for byte.
    pub fn spec_copy(&self) -> PathBuf {
        self.root.join("spec.toml")
    }
    pub fn runs(&self) -> PathBuf {
        self.root.join("runs")
    }
    /// finetune's `--out`.
    pub fn run(&self, id: &str) -> PathBuf {
        self.runs().join(id)
    }
    /// Held (flock) by the `sweep task` running this run; beside the run
    /// directory so that finetune finds its `--out` empty on a first start.
    pub fn lock(&self, id: &str) -> PathBuf {
        self.runs().join(format!("{id}.lock"))
    }
    /// Written last, when the run is complete.
    pub fn result(&self, id: &str) -> PathBuf {
        self.run(id).join("result.json")
    }
    /// The last stderr line of a failed attempt.
    pub fn error(&self, id: &str) -> PathBuf {
        self.run(id).join("error.txt")
    }
    /// stdout and stderr of `sweep task` under the local pool, appended to.
    pub fn log(&self, id: &str) -> PathBuf {
        self.root.join("logs").join(format!("{id}.log"))
    }
    pub fn slurm(&self) -> PathBuf {
        self.root.join("slurm")
    }
    pub fn sbatch(&self) -> PathBuf {
        self.slurm().join("sweep.sbatch")
    }
    pub fn slurm_logs(&self) -> PathBuf {
        self.slurm().join("logs")
    }
    /// The id `sbatch --parsable` printed for the last `sweep slurm --submit`.
    pub fn job_id(&self) -> PathBuf {
        self.slurm().join("job_id")
    }
}
