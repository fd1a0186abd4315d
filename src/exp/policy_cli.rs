//! `morphadapt policy init|forward|grad`: make a fresh checkpoint, run the
//! network on given inputs, and take the PPO loss gradient: the interop
//! checks against Metamorph's PyTorch model (scripts/torch_metamorph.py).

use crate::device::backend::PpoLossConfig;
use crate::device::select::{resolve, DeviceArg, Resolved};
use crate::device::{Backend, TensorLike};
use crate::model::checkpoint::{Checkpoint, HostTensor};
use crate::model::{ActorCritic, ModelConfig, ObsBatch, PpoMinibatch, Task};
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};

#[derive(clap::Subcommand, Debug)]
pub enum PolicyCmd {
    /// Write a freshly initialised model (Metamorph's init) as a checkpoint.
    Init(InitArgs),
    /// Forward pass on given observations: mu, val (and logp when `act` is given).
    Forward {
        #[arg(long)]
        checkpoint: PathBuf,
        /// safetensors with proprioceptive [B, 624], obs_padding_mask [B, 12],
        /// act_padding_mask [B, 24], optional hfield [B, H] and act [B, 24].
        #[arg(long)]
        obs: PathBuf,
        /// An adapter directory applied onto --checkpoint.
        #[arg(long)]
        adapter: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
        device: DeviceArg,
    },
    /// Gradient of Metamorph's PPO loss under each trainable parameter's name
    /// (every parameter of a base; the adapter's tensors with --adapter).
    Grad {
        #[arg(long)]
        checkpoint: PathBuf,
        /// The forward's inputs plus act [B, 24], logp_old, val, ret, adv [B, 1].
        #[arg(long)]
        batch: PathBuf,
        /// An adapter directory applied onto --checkpoint: gradients for its
        /// tensors only, under its names (the base is frozen).
        #[arg(long)]
        adapter: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = DeviceArg::Auto)]
        device: DeviceArg,
    },
}

#[derive(clap::Args, Debug)]
pub struct InitArgs {
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Task::Flat)]
    pub task: Task,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Heightfield observation length (needed by the terrain tasks).
    #[arg(long)]
    pub hfield_dim: Option<usize>,
    #[arg(long)]
    pub d_model: Option<usize>,
    #[arg(long)]
    pub layers: Option<usize>,
    #[arg(long)]
    pub heads: Option<usize>,
    #[arg(long)]
    pub ff: Option<usize>,
    /// Decoder hidden widths, comma separated (overrides the task's).
    #[arg(long, value_delimiter = ',')]
    pub decoder_dims: Option<Vec<usize>>,
    /// Heightfield encoder widths, comma separated (overrides the task's).
    #[arg(long, value_delimiter = ',')]
    pub hfield_dims: Option<Vec<usize>>,
}

/// Work that runs on whichever backend `--device` picks.
pub trait BackendJob {
    type Out;
    fn run<B: Backend>(self, b: &B) -> Result<Self::Out>;
}

/// Resolves `--device` and runs `job` on its backend.
pub fn on_device<J: BackendJob>(device: DeviceArg, job: J) -> Result<J::Out> {
    match resolve(device)? {
        Resolved::Cpu => job.run(&crate::reference::CpuBackend::new()),
        Resolved::Wgpu(adapter) => job.run(&crate::kernels::GpuBackend::new(adapter)?),
    }
}

pub fn run_policy(c: PolicyCmd) -> Result<()> {
    match c {
        PolicyCmd::Init(a) => run_init(&a),
        PolicyCmd::Forward {
            checkpoint,
            obs,
            adapter,
            out,
            device,
        } => on_device(
            device,
            ForwardJob {
                checkpoint,
                obs,
                adapter,
                out,
            },
        ),
        PolicyCmd::Grad {
            checkpoint,
            batch,
            adapter,
            out,
            device,
        } => on_device(
            device,
            GradJob {
                checkpoint,
                batch,
                adapter,
                out,
            },
        ),
    }
}

fn run_init(a: &InitArgs) -> Result<()> {
    let mut cfg = ModelConfig::default();
    if let Some(v) = a.d_model {
        cfg.d_model = v;
    }
    if let Some(v) = a.layers {
        cfg.layers = v;
    }
    if let Some(v) = a.heads {
        cfg.heads = v;
    }
    if let Some(v) = a.ff {
        cfg.ff = v;
    }
    cfg.set_task(a.task, a.hfield_dim.unwrap_or(0))
        .map_err(|e| anyhow::anyhow!("{e}; pass --hfield-dim H for --task {:?}", a.task))?;
    if let Some(v) = &a.decoder_dims {
        cfg.decoder_dims = v.clone();
    }
    if let Some(v) = &a.hfield_dims {
        cfg.hfield_dims = v.clone();
    }
    let b = crate::reference::CpuBackend::new();
    let m = ActorCritic::new(&b, cfg, a.seed)?;
    m.save(&b, &a.out)?;
    eprintln!(
        "wrote {} ({} parameters, {} trainable)",
        a.out.display(),
        m.params().numel(),
        m.params().trainable_numel()
    );
    Ok(())
}

/// The observation tensors of an input file, checked against the model.
struct ObsHost<'a> {
    proprio: &'a HostTensor,
    obs_mask: &'a HostTensor,
    act_mask: &'a HostTensor,
    hfield: Option<&'a HostTensor>,
    bsz: usize,
}

fn read_obs<'a>(f: &'a Checkpoint, cfg: &ModelConfig) -> Result<ObsHost<'a>> {
    let p = f.require("proprioceptive")?;
    let bsz = match p.shape[..] {
        [b, _] => b,
        _ => bail!(
            "{}: tensor proprioceptive has shape {:?}, expected [B, {}]",
            f.origin(),
            p.shape,
            cfg.proprio_dim()
        ),
    };
    let proprio = f.require_shape("proprioceptive", &[bsz, cfg.proprio_dim()])?;
    let obs_mask = f.require_shape("obs_padding_mask", &[bsz, cfg.max_limbs])?;
    let act_mask = f.require_shape("act_padding_mask", &[bsz, cfg.num_actions()])?;
    for (i, row) in obs_mask.data.chunks(cfg.max_limbs).enumerate() {
        if row.iter().all(|&m| m != 0.0) {
            bail!(
                "{}: obs_padding_mask row {i} marks every limb as padding",
                f.origin()
            );
        }
    }
    let hfield = if cfg.has_hfield() {
        Some(f.require_shape("hfield", &[bsz, cfg.hfield_dim])?)
    } else {
        None
    };
    Ok(ObsHost {
        proprio,
        obs_mask,
        act_mask,
        hfield,
        bsz,
    })
}

fn up<B: Backend>(b: &B, t: &HostTensor) -> B::Tensor {
    b.upload(&t.data, &t.shape)
}

fn down<B: Backend>(b: &B, t: &B::Tensor) -> HostTensor {
    HostTensor::new(t.shape().to_vec(), b.download(t))
}

struct ForwardJob {
    checkpoint: PathBuf,
    obs: PathBuf,
    adapter: Option<PathBuf>,
    out: PathBuf,
}

impl BackendJob for ForwardJob {
    type Out = ();
    fn run<B: Backend>(self, b: &B) -> Result<()> {
        let (m, _) = crate::peft::load_with_adapter(b, &self.checkpoint, self.adapter.as_deref())?;
        let f = Checkpoint::load(&self.obs)?;
        let o = read_obs(&f, m.config())?;
        let act = match f.get("act") {
            Some(_) => Some(f.require_shape("act", &[o.bsz, m.config().num_actions()])?),
            None => None,
        };
        let (p, om, am) = (up(b, o.proprio), up(b, o.obs_mask), up(b, o.act_mask));
        let h = o.hfield.map(|t| up(b, t));
        let obs = ObsBatch {
            proprio: &p,
            obs_mask: &om,
            act_mask: &am,
            hfield: h.as_ref(),
        };
        let (mu, val) = m.act(b, &obs);
        let mut y = Checkpoint::new();
        if let Some(a) = act {
            let logp = m.logp(b, &mu, &up(b, a), &am);
            y.insert_tensor("logp", down(b, &logp));
        }
        y.insert_tensor("mu", down(b, &mu));
        y.insert_tensor("val", down(b, &val));
        y.set_metadata("device", b.name());
        y.save(&self.out)?;
        Ok(())
    }
}

struct GradJob {
    checkpoint: PathBuf,
    batch: PathBuf,
    adapter: Option<PathBuf>,
    out: PathBuf,
}

impl BackendJob for GradJob {
    type Out = ();
    fn run<B: Backend>(self, b: &B) -> Result<()> {
        let (mut m, _) =
            crate::peft::load_with_adapter(b, &self.checkpoint, self.adapter.as_deref())?;
        let names = match &self.adapter {
            Some(dir) => {
                // The adapter's tensors train, under the adapter's names.
                let a = crate::peft::adapter_file::AdapterDir::load(dir)?;
                let keys: Vec<String> = a.tensors.tensors.keys().cloned().collect();
                m.params_mut()
                    .set_trainable_where(|n| keys.iter().any(|k| k == n), true);
                GradNames::Adapter
            }
            // A base trains whole; a finetune checkpoint, as its method says.
            None => GradNames::Model,
        };
        write_grads(b, &m, &self.batch, &self.out, names)
    }
}

/// How `policy grad` names its gradients.
#[derive(Clone, Copy, PartialEq, Eq)]
enum GradNames {
    /// The model's state_dict names.
    Model,
    /// The adapter file's (`base_model.model.` + state_dict name).
    Adapter,
}

fn write_grads<B: Backend>(
    b: &B,
    m: &ActorCritic<B>,
    batch: &Path,
    out: &Path,
    names: GradNames,
) -> Result<()> {
    let f = Checkpoint::load(batch)?;
    let o = read_obs(&f, m.config())?;
    let a = m.config().num_actions();
    let act = f.require_shape("act", &[o.bsz, a])?;
    let col = |k: &str| f.require_shape(k, &[o.bsz, 1]);
    let (lo, vo, ret, adv) = (col("logp_old")?, col("val")?, col("ret")?, col("adv")?);
    let (p, om, am) = (up(b, o.proprio), up(b, o.obs_mask), up(b, o.act_mask));
    let h = o.hfield.map(|t| up(b, t));
    let (act, lo, vo, ret, adv) = (up(b, act), up(b, lo), up(b, vo), up(b, ret), up(b, adv));
    let mb = PpoMinibatch {
        obs: ObsBatch {
            proprio: &p,
            obs_mask: &om,
            act_mask: &am,
            hfield: h.as_ref(),
        },
        act: &act,
        logp_old: &lo,
        val_old: &vo,
        ret: &ret,
        adv: &adv,
    };
    let g = m.ppo_grads(b, &mb, &PpoLossConfig::default());
    let s = m.read_scalars(b, &g);
    let mut y = Checkpoint::new();
    for (id, t) in g.grads.iter() {
        let p = m.params().param(id);
        let name = match names {
            GradNames::Model => p.name.clone(),
            GradNames::Adapter => {
                format!("{}{}", crate::peft::adapter_file::TENSOR_PREFIX, p.name)
            }
        };
        y.insert_tensor(
            &name,
            HostTensor::new(p.file_shape(), p.to_file(b.download(t))),
        );
    }
    y.insert_tensor("loss", HostTensor::scalar(s.loss));
    y.insert_tensor("pi_loss", HostTensor::scalar(s.pi_loss));
    y.insert_tensor("val_loss", HostTensor::scalar(s.val_loss));
    y.insert_tensor("approx_kl", HostTensor::scalar(s.approx_kl));
    y.insert_tensor("logp", down(b, &g.logp));
    y.set_metadata("device", b.name());
    y.save(out)
}
