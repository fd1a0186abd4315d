//! Checkpoints: safetensors files holding the model under Metamorph's
//! state_dict names, plus whatever else a run saves (normaliser state,
//! iteration, RNG state, config) as further tensors and string metadata.
//!
//! The model fills a `Checkpoint` (`ActorCritic::to_checkpoint`); the caller
//! may add its own entries with `insert_tensor` / `metadata` and then `save`
//! it atomically. Reading it back is `Checkpoint::load` then
//! `ActorCritic::from_checkpoint` (the model ignores entries that are not
//! under `mu_net.`, `v_net.` or `log_std`).
//!
//! Opaque byte strings (a run's saved environment state) are stored as 1-D
//! U8 tensors (`blobs`), so a checkpoint stays one file written atomically;
//! safetensors readers elsewhere (PyTorch's) see them as uint8 tensors.
//! Every other tensor is F32; files are checked before they are trusted
//! (`checkpoint_header`, and finite values in [`Checkpoint::from_bytes`]).

use super::checkpoint_header as header;
use anyhow::{bail, Context, Result};
use safetensors::tensor::{Dtype, TensorView};
use safetensors::SafeTensors;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// A dense f32 host tensor.
#[derive(Clone, Debug, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl HostTensor {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Self {
        assert_eq!(
            shape.iter().product::<usize>(),
            data.len(),
            "host tensor shape {shape:?} does not hold {} values",
            data.len()
        );
        HostTensor { shape, data }
    }
    pub fn scalar(v: f32) -> Self {
        HostTensor::new(vec![1], vec![v])
    }
}

/// Tensors (f32), byte strings (U8) and string metadata of one
/// safetensors file.
#[derive(Clone, Debug, Default)]
pub struct Checkpoint {
    pub tensors: BTreeMap<String, HostTensor>,
    /// 1-D U8 tensors, as raw bytes.
    pub blobs: BTreeMap<String, Vec<u8>>,
    pub metadata: BTreeMap<String, String>,
    /// Where it was read from (for error messages); None when built in memory.
    pub source: Option<PathBuf>,
}

impl Checkpoint {
    pub fn new() -> Self {
        Self::default()
    }

    /// The file name for error messages.
    pub fn origin(&self) -> String {
        match &self.source {
            Some(p) => p.display().to_string(),
            None => "<in-memory checkpoint>".into(),
        }
    }

    pub fn insert_tensor(&mut self, name: &str, t: HostTensor) {
        self.blobs.remove(name);
        self.tensors.insert(name.to_string(), t);
    }

    pub fn set_metadata(&mut self, key: &str, value: impl Into<String>) {
        self.metadata.insert(key.to_string(), value.into());
    }

    /// Stores `bytes` as the U8 tensor `name` (replacing a float tensor of
    /// that name, if any).
    pub fn insert_blob(&mut self, name: &str, bytes: Vec<u8>) {
        self.tensors.remove(name);
        self.blobs.insert(name.to_string(), bytes);
    }

    pub fn blob(&self, name: &str) -> Option<&[u8]> {
        self.blobs.get(name).map(|b| b.as_slice())
    }

    pub fn get(&self, name: &str) -> Option<&HostTensor> {
        self.tensors.get(name)
    }

    /// The tensor `name`, or an error naming the file and the key.
    pub fn require(&self, name: &str) -> Result<&HostTensor> {
        self.tensors
            .get(name)
            .with_context(|| format!("{}: missing tensor {name}", self.origin()))
    }

    /// The tensor `name` with exactly `shape`, or an error naming file and key.
    pub fn require_shape(&self, name: &str, shape: &[usize]) -> Result<&HostTensor> {
        let t = self.require(name)?;
        if t.shape != shape {
            bail!(
                "{}: tensor {name} has shape {:?}, expected {:?}",
                self.origin(),
                t.shape,
                shape
            );
        }
        Ok(t)
    }

    pub fn meta(&self, key: &str) -> Option<&str> {
        self.metadata.get(key).map(|s| s.as_str())
    }

    /// Reads a safetensors file: F32 tensors, and 1-D U8 tensors as blobs.
    /// Refused, with an error naming the file and the tensor: a header length
    /// that does not fit the file (checked before the rest is read), a header
    /// that is not a valid safetensors header, any other dtype, and any NaN or
    /// infinity (weights, Adam moments, normaliser statistics and inputs are
    /// all finite in a sound file).
    pub fn load(path: &Path) -> Result<Self> {
        use std::io::Read;
        let md = std::fs::metadata(path).with_context(|| format!("reading {}", path.display()))?;
        if !md.is_file() {
            bail!("{}: not a regular file", path.display());
        }
        let len = md.len();
        let mut f =
            std::fs::File::open(path).with_context(|| format!("reading {}", path.display()))?;
        // the header length first: a hostile one is refused before the rest is read
        let mut bytes = Vec::new();
        (&mut f)
            .take(8)
            .read_to_end(&mut bytes)
            .with_context(|| format!("reading {}", path.display()))?;
        header::header_len(&bytes, len).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        bytes.reserve_exact(len.saturating_sub(8) as usize);
        f.read_to_end(&mut bytes)
            .with_context(|| format!("reading {}", path.display()))?;
        Self::from_bytes(&bytes, Some(path.to_path_buf()))
    }

    /// [`Checkpoint::load`] from bytes in memory; `source` names them in errors.
    pub fn from_bytes(bytes: &[u8], source: Option<PathBuf>) -> Result<Self> {
        let origin = source
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<bytes>".into());
        let n = header::header_len(bytes, bytes.len() as u64)
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        header::check_header(&bytes[8..8 + n], bytes.len() - 8 - n)
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        let (_, meta) = SafeTensors::read_metadata(bytes)
            .map_err(|e| anyhow::anyhow!("{origin}: not a safetensors file: {e:?}"))?;
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| anyhow::anyhow!("{origin}: not a safetensors file: {e:?}"))?;
        let mut tensors = BTreeMap::new();
        let mut blobs = BTreeMap::new();
        let mut views = st.tensors();
        // sorted, so that the first bad tensor reported is the same every time
        views.sort_by(|a, b| a.0.cmp(&b.0));
        for (name, view) in views {
            match view.dtype() {
                Dtype::U8 => {
                    if view.shape().len() != 1 {
                        bail!(
                            "{origin}: tensor {name} is U8 with shape {:?} (byte strings are 1-D)",
                            view.shape()
                        );
                    }
                    blobs.insert(name, view.data().to_vec());
                }
                Dtype::F32 => {
                    let data: Vec<f32> = view
                        .data()
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                        .collect();
                    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                        bail!(
                            "{origin}: tensor {name} holds {} at index {i} of {} (values must be finite)",
                            data[i],
                            data.len()
                        );
                    }
                    tensors.insert(name, HostTensor::new(view.shape().to_vec(), data));
                }
                other => bail!(
                    "{origin}: tensor {name} has dtype {other:?}, expected F32 (or U8 for a byte string)"
                ),
            }
        }
        let metadata = meta
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default();
        Ok(Checkpoint {
            tensors,
            blobs,
            metadata,
            source,
        })
    }

    /// Serialises to safetensors bytes (all tensors f32, little-endian).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let raw: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(k, t)| {
                let mut b = Vec::with_capacity(t.data.len() * 4);
                for v in &t.data {
                    b.extend_from_slice(&v.to_le_bytes());
                }
                (k.clone(), b, t.shape.clone())
            })
            .collect();
        let mut views = Vec::with_capacity(raw.len() + self.blobs.len());
        for (k, b, s) in &raw {
            let v = TensorView::new(Dtype::F32, s.clone(), b)
                .map_err(|e| anyhow::anyhow!("tensor {k}: {e:?}"))?;
            views.push((k.clone(), v));
        }
        for (k, b) in &self.blobs {
            if self.tensors.contains_key(k) {
                bail!("checkpoint entry {k} is both a tensor and a byte string");
            }
            let v = TensorView::new(Dtype::U8, vec![b.len()], b)
                .map_err(|e| anyhow::anyhow!("byte string {k}: {e:?}"))?;
            views.push((k.clone(), v));
        }
        let meta: Option<HashMap<String, String>> = if self.metadata.is_empty() {
            None
        } else {
            Some(self.metadata.clone().into_iter().collect())
        };
        let bytes = safetensors::tensor::serialize(views, &meta)
            .map_err(|e| anyhow::anyhow!("serialising checkpoint: {e:?}"))?;
        Ok(sorted_header(bytes))
    }

    /// Writes atomically (temporary sibling, then rename).
    /// The first tensor (by name) holding a NaN or an infinity: its name,
    /// the index and the value. Loading refuses such a file, so a writer
    /// checks this first.
    pub fn first_non_finite(&self) -> Option<(&str, usize, f32)> {
        self.tensors.iter().find_map(|(name, t)| {
            t.data
                .iter()
                .position(|v| !v.is_finite())
                .map(|i| (name.as_str(), i, t.data[i]))
        })
    }

    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        crate::util::atomic::write_atomic(path, &bytes)
    }
}

/// The same file with its JSON header's keys in sorted order. The
/// `safetensors` crate writes `__metadata__` from a `HashMap`, whose order
/// changes from one process to the next, so two runs that agree bit for bit
/// would otherwise write different files. Reordering keeps the header's
/// length (the same compact JSON entries), so the tensor data and its
/// offsets stay where they are; serde_json's map is a BTreeMap (no
/// `preserve_order` feature).
fn sorted_header(mut bytes: Vec<u8>) -> Vec<u8> {
    let n = u64::from_le_bytes(bytes[..8].try_into().expect("8-byte length")) as usize;
    let header = &bytes[8..8 + n];
    let Ok(v) = serde_json::from_slice::<serde_json::Value>(header) else {
        return bytes;
    };
    let sorted = serde_json::to_vec(&v).expect("a parsed JSON value serialises");
    if sorted.len() > n {
        return bytes;
    }
    // safetensors pads the header with spaces to a multiple of 8
    bytes[8..8 + sorted.len()].copy_from_slice(&sorted);
    bytes[8 + sorted.len()..8 + n].fill(b' ');
    bytes
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_with_metadata() {
        let mut c = Checkpoint::new();
        c.insert_tensor(
            "a.b",
            HostTensor::new(vec![2, 3], vec![1., 2., 3., 4., 5., -6.5]),
        );
        c.insert_tensor("s", HostTensor::scalar(7.0));
        c.insert_blob("bytes", vec![0, 255, 7, 128, 3]);
        c.set_metadata("nhead", "2");
        let dir = std::env::temp_dir().join(format!("morphadapt-ckpt-{}", std::process::id()));
        let p = dir.join("c.safetensors");
        c.save(&p).unwrap();
        let r = Checkpoint::load(&p).unwrap();
        assert_eq!(r.tensors, c.tensors);
        assert_eq!(r.blob("bytes"), Some(&[0u8, 255, 7, 128, 3][..]));
        assert_eq!(r.meta("nhead"), Some("2"));
        let e = r.require_shape("a.b", &[3, 2]).unwrap_err().to_string();
        assert!(e.contains("c.safetensors") && e.contains("a.b"), "{e}");
        let e = r.require("nope").unwrap_err().to_string();
        assert!(e.contains("nope"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_same_checkpoint_is_the_same_bytes() {
        // HashMaps made in one process still differ in order from one
        // instance to the next (each gets its own random state), so many
        // keys make an unsorted header show up here
        let make = || {
            let mut c = Checkpoint::new();
            c.insert_tensor("w", HostTensor::new(vec![2], vec![1.5, -2.0]));
            c.insert_blob("env", vec![1, 2, 3]);
            for i in 0..40 {
                c.set_metadata(&format!("key{i}"), format!("value {i}"));
            }
            c.to_bytes().unwrap()
        };
        let a = make();
        for _ in 0..8 {
            assert_eq!(make(), a);
        }
        let r = Checkpoint::from_bytes(&a, None).unwrap();
        assert_eq!(r.meta("key17"), Some("value 17"));
        assert_eq!(r.tensors["w"].data, vec![1.5, -2.0]);
        assert_eq!(r.blob("env"), Some(&[1u8, 2, 3][..]));
    }

    #[test]
    fn garbage_is_an_error_naming_the_file() {
        let e = Checkpoint::from_bytes(b"garbage!", Some("x.safetensors".into()))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.safetensors"), "{e}");
    }
}
