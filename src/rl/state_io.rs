//! PPO's carried state in a checkpoint: the observation statistics as f32
//! tensors `obs_rms.mean|var` (what another tool reads, as Metamorph's
//! ob_rms), and the whole state exactly (f64 bit patterns) in the metadata
//! key `morphadapt.ppo_state`, so a resumed run continues bit for bit.
//!
//! Beside it, what the environments carry (`save_env_state`): the bytes of
//! `VecEnvApi::save_state` (episodes in progress, RNG streams, physics
//! worlds, terrain), raw DEFLATE-compressed (level 1: the terrain grids make
//! it 8 MB per env on variable terrain, ~0.1 MB compressed; the codec is
//! named in the metadata key `morphadapt.env_state_codec`), in the U8
//! tensor `morphadapt.env_state`, and the
//! normalised observation PPO acts on next (bincode) in
//! `morphadapt.pending_obs`. The action-noise and minibatch streams need no
//! saving: each is derived from (seed, iteration). Checkpoints written
//! before this have neither; `load_env_state` then returns None.

use super::env_api::ObsBatch;
use super::normalizer::{ObsNormalizer, RewardNormalizer, RunningMeanStd};
use super::ppo::PpoState;
use super::robot_sampler::RobotSampler;
use crate::model::checkpoint::{Checkpoint, HostTensor};
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

pub const META_PPO_STATE: &str = "morphadapt.ppo_state";
pub const BLOB_ENV_STATE: &str = "morphadapt.env_state";
pub const BLOB_PENDING_OBS: &str = "morphadapt.pending_obs";
pub const META_ENV_CODEC: &str = "morphadapt.env_state_codec";
const CODEC_DEFLATE: &str = "deflate";
/// A saved env state larger than this is refused as corrupt.
const MAX_ENV_STATE: usize = 16 << 30;

/// The environments' side of a checkpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct EnvResume {
    /// `VecEnvApi::save_state`'s bytes.
    pub env: Vec<u8>,
    /// `Ppo::pending_obs` when the checkpoint was written.
    pub pending_obs: Option<ObsBatch>,
}

pub fn save_env_state(ck: &mut Checkpoint, env: Vec<u8>, pending_obs: Option<&ObsBatch>) {
    ck.insert_blob(
        BLOB_ENV_STATE,
        miniz_oxide::deflate::compress_to_vec(&env, 1),
    );
    ck.set_metadata(META_ENV_CODEC, CODEC_DEFLATE);
    ck.insert_blob(
        BLOB_PENDING_OBS,
        bincode::serialize(&pending_obs).expect("an observation batch serialises"),
    );
}

/// None when the checkpoint holds no environment state (an older format,
/// or an env that cannot save its state).
pub fn load_env_state(ck: &Checkpoint) -> Result<Option<EnvResume>> {
    let Some(stored) = ck.blob(BLOB_ENV_STATE) else {
        return Ok(None);
    };
    let env = match ck.meta(META_ENV_CODEC) {
        None => stored.to_vec(),
        Some(CODEC_DEFLATE) => {
            miniz_oxide::inflate::decompress_to_vec_with_limit(stored, MAX_ENV_STATE).map_err(
                |e| anyhow::anyhow!("{}: {BLOB_ENV_STATE} does not inflate: {e:?}", ck.origin()),
            )?
        }
        Some(c) => anyhow::bail!(
            "{}: metadata {META_ENV_CODEC} = {c:?} (this build reads {CODEC_DEFLATE:?})",
            ck.origin()
        ),
    };
    let pending = ck.blob(BLOB_PENDING_OBS).with_context(|| {
        format!(
            "{}: has {BLOB_ENV_STATE} but no {BLOB_PENDING_OBS}",
            ck.origin()
        )
    })?;
    let pending_obs: Option<ObsBatch> = bincode::deserialize(pending)
        .with_context(|| format!("{}: {BLOB_PENDING_OBS} is malformed", ck.origin()))?;
    Ok(Some(EnvResume { env, pending_obs }))
}

#[derive(Serialize, Deserialize)]
struct Saved {
    iteration: usize,
    obs_rms: Vec<u64>,
    obs_clip: u64,
    rew_rms: Vec<u64>,
    rew_ret: Vec<u64>,
    rew_gamma: u64,
    rew_clip: u64,
    sampler: RobotSampler,
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}
fn unbits(v: &[u64]) -> Vec<f64> {
    v.iter().map(|&x| f64::from_bits(x)).collect()
}

pub fn save_state(s: &PpoState, ck: &mut Checkpoint) {
    let rms = &s.obs_norm.rms;
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
    ck.insert_tensor(
        "obs_rms.mean",
        HostTensor::new(vec![rms.dim()], f32s(&rms.mean)),
    );
    ck.insert_tensor(
        "obs_rms.var",
        HostTensor::new(vec![rms.dim()], f32s(&rms.var)),
    );
    let saved = Saved {
        iteration: s.iteration,
        obs_rms: bits(&rms.to_state()),
        obs_clip: s.obs_norm.clip.to_bits(),
        rew_rms: bits(&s.rew_norm.rms.to_state()),
        rew_ret: bits(&s.rew_norm.ret),
        rew_gamma: s.rew_norm.gamma.to_bits(),
        rew_clip: s.rew_norm.clip.to_bits(),
        sampler: s.sampler.clone(),
    };
    ck.set_metadata(
        META_PPO_STATE,
        serde_json::to_string(&saved).expect("state serialises"),
    );
}

/// The observation statistics a checkpoint holds, or fresh ones of `dim`
/// features clipped at `clip` (identity until updated) for one without PPO
/// state (`policy init`).
pub fn obs_norm_or_fresh(ck: &Checkpoint, dim: usize, clip: f64) -> Result<ObsNormalizer> {
    if ck.meta(META_PPO_STATE).is_some() {
        Ok(load_state(ck)?.obs_norm)
    } else {
        Ok(ObsNormalizer::new(dim, clip))
    }
}

pub fn load_state(ck: &Checkpoint) -> Result<PpoState> {
    let text = ck.meta(META_PPO_STATE).with_context(|| {
        format!(
            "{}: no metadata {META_PPO_STATE} (not a pretrain checkpoint)",
            ck.origin()
        )
    })?;
    let s: Saved = serde_json::from_str(text)
        .with_context(|| format!("{}: metadata {META_PPO_STATE} is malformed", ck.origin()))?;
    let bad = |what: &str| format!("{}: metadata {META_PPO_STATE}: {what}", ck.origin());
    let obs_rms =
        RunningMeanStd::from_state(&unbits(&s.obs_rms)).with_context(|| bad("obs_rms"))?;
    let rew_rms =
        RunningMeanStd::from_state(&unbits(&s.rew_rms)).with_context(|| bad("rew_rms"))?;
    let rew_ret = unbits(&s.rew_ret);
    if rew_ret.iter().any(|v| !v.is_finite()) {
        bail!("{}", bad("rew_ret holds a NaN or infinity"));
    }
    let (obs_clip, rew_clip) = (f64::from_bits(s.obs_clip), f64::from_bits(s.rew_clip));
    let gamma = f64::from_bits(s.rew_gamma);
    if !(obs_clip > 0.0 && rew_clip > 0.0 && (0.0..=1.0).contains(&gamma)) {
        bail!(
            "{}",
            bad(&format!(
                "obs_clip {obs_clip}, rew_clip {rew_clip}, gamma {gamma}: clips must be > 0, gamma in [0, 1]"
            ))
        );
    }
    Ok(PpoState {
        obs_norm: ObsNormalizer {
            rms: obs_rms,
            clip: obs_clip,
        },
        rew_norm: RewardNormalizer {
            rms: rew_rms,
            ret: rew_ret,
            gamma,
            clip: rew_clip,
        },
        sampler: s.sampler,
        iteration: s.iteration,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::ppo_config::tests_support::tiny;

    #[test]
    fn state_round_trips_exactly_through_a_file() {
        let ppo = tiny();
        let mut s = PpoState::new(&ppo, 4, 3);
        let mut b = vec![0.1f32, 0.2, 0.3, 0.4, 1.7, -2.2, 0.9, 3.1];
        s.obs_norm.update_and_normalize(&mut b);
        s.rew_norm
            .step(&mut vec![0.3; ppo.num_envs], &vec![false; ppo.num_envs]);
        s.sampler.record_episode(2, 17);
        s.iteration = 5;
        let mut ck = Checkpoint::new();
        save_state(&s, &mut ck);
        let dir = std::env::temp_dir().join(format!("morphadapt-state-{}", std::process::id()));
        let p = dir.join("s.safetensors");
        ck.save(&p).unwrap();
        let back = load_state(&Checkpoint::load(&p).unwrap()).unwrap();
        assert_eq!(back.obs_norm, s.obs_norm);
        assert_eq!(back.rew_norm, s.rew_norm);
        assert_eq!(back.sampler.mean_len(2), 17.0);
        assert_eq!(back.iteration, 5);
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn env_state_round_trips_and_is_absent_from_old_checkpoints() {
        let mut ck = Checkpoint::new();
        assert_eq!(load_env_state(&ck).unwrap(), None);
        let obs = ObsBatch {
            n: 1,
            obs: vec![f32::from_bits(0x7fc0_0001), -0.0, 1e-42],
            obs_mask: vec![0.0, 1.0],
            act_mask: vec![1.0],
            hfield: vec![],
        };
        let env: Vec<u8> = (0..5000u32).map(|i| (i % 7) as u8).collect();
        save_env_state(&mut ck, env.clone(), Some(&obs));
        assert!(
            ck.blob(BLOB_ENV_STATE).unwrap().len() < env.len() / 10,
            "compressed"
        );
        let back = Checkpoint::from_bytes(&ck.to_bytes().unwrap(), None).unwrap();
        let r = load_env_state(&back).unwrap().unwrap();
        assert_eq!(r.env, env);
        let p = r.pending_obs.unwrap();
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&p.obs),
            bits(&obs.obs),
            "bit for bit, NaN payload included"
        );
        assert_eq!(
            (p.n, &p.obs_mask, &p.act_mask),
            (1, &obs.obs_mask, &obs.act_mask)
        );
        save_env_state(&mut ck, vec![9], None);
        assert_eq!(load_env_state(&ck).unwrap().unwrap().pending_obs, None);
        ck.insert_blob(BLOB_ENV_STATE, vec![0xff; 8]);
        let e = load_env_state(&ck).unwrap_err().to_string();
        assert!(e.contains(BLOB_ENV_STATE), "{e}");
        ck.set_metadata(META_ENV_CODEC, "zstd");
        let e = load_env_state(&ck).unwrap_err().to_string();
        assert!(e.contains("zstd") && e.contains(META_ENV_CODEC), "{e}");
    }
}
