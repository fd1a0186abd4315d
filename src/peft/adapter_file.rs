//! Adapter directories in peft's layout: `DIR/adapter_config.json` and
//! `DIR/adapter_model.safetensors`, tensors under
//! `base_model.model.<state_dict name>`, in PyTorch's layouts (`lora_A
//! [r, in]`, `lora_B [out, r]`). Small, self-describing, and loadable onto
//! the base they name by sha256; a mismatch of base, shapes or tensor set
//! is refused with an error that names both files and the tensor.

use super::apply::{self, in_module};
use super::file_method;
pub use super::file_method::PeftType;
use super::lora::group_targets;
use super::net::Net;
use super::spec::{AdapterKind, Critic, EmbedPart, LoraGroup, Method, MethodSpec, PrefixInit};
use crate::device::Backend;
use crate::model::actor_critic::is_peft_tensor;
use crate::model::checkpoint::{Checkpoint, HostTensor};
use crate::model::lora::LoraTarget;
use crate::model::ActorCritic;
use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const CONFIG_FILE: &str = "adapter_config.json";
pub const MODEL_FILE: &str = "adapter_model.safetensors";
/// The tensor-name prefix peft gives a wrapped model.
pub const TENSOR_PREFIX: &str = "base_model.model.";

/// `adapter_config.json`. Keys of other peft types are absent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AdapterConfig {
    pub peft_type: PeftType,
    pub base_model_name_or_path: String,
    pub base_model_sha256: String,
    pub task_type: String,
    pub target_networks: Vec<String>,
    /// The finetune method that wrote it (`layers`, `lora`, …); peft's own
    /// files lack it, and then `peft_type` and `modules_to_save` tell it
    /// (`file_method`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub method: Option<String>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub modules_to_save: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lora_alpha: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub use_rslora: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub target_modules: Option<Vec<String>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layers_to_transform: Option<Vec<usize>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub num_virtual_tokens: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub injection_layer: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub per_layer: Option<bool>,
    /// Prefix only: zero-init gains on the prefix's attention.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gated: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adapter_kind: Option<AdapterKind>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hidden: Option<usize>,
}

const KNOWN_KEYS: &[&str] = &[
    "peft_type",
    "base_model_name_or_path",
    "base_model_sha256",
    "task_type",
    "target_networks",
    "method",
    "modules_to_save",
    "r",
    "lora_alpha",
    "use_rslora",
    "target_modules",
    "layers_to_transform",
    "num_virtual_tokens",
    "injection_layer",
    "per_layer",
    "gated",
    "adapter_kind",
    "hidden",
];

/// The sha256 of a file's bytes, as lowercase hex.
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("{:x}", sha2::Sha256::digest(&bytes)))
}

impl AdapterConfig {
    /// The config of `spec` applied to the base at `base` (sha `base_sha`).
    pub fn new(spec: &MethodSpec, base: &Path, base_sha: &str, has_hfield: bool) -> Self {
        let peft_type = match spec.method {
            Method::Lora => PeftType::Lora,
            Method::Prefix => PeftType::PrefixTuning,
            Method::Adapter => PeftType::InputAdapter,
            _ => PeftType::Direct,
        };
        let mut c = AdapterConfig {
            peft_type,
            base_model_name_or_path: base.display().to_string(),
            base_model_sha256: base_sha.to_string(),
            task_type: "METAMORPH".into(),
            target_networks: apply::target_nets(spec)
                .iter()
                .map(|n| n.name().to_string())
                .collect(),
            method: Some(spec.method.name().to_string()),
            modules_to_save: apply::modules_to_save(spec, has_hfield),
            r: None,
            lora_alpha: None,
            use_rslora: None,
            target_modules: None,
            layers_to_transform: None,
            num_virtual_tokens: None,
            injection_layer: None,
            per_layer: None,
            gated: None,
            adapter_kind: None,
            hidden: None,
        };
        match spec.method {
            Method::Lora => {
                c.r = Some(spec.rank);
                c.lora_alpha = Some(spec.alpha);
                c.use_rslora = Some(spec.rslora);
                c.target_modules = Some(
                    super::lora::targets(spec)
                        .iter()
                        .map(|t| t.module().to_string())
                        .collect(),
                );
                c.layers_to_transform = Some(spec.layers.clone());
            }
            Method::Prefix => {
                c.num_virtual_tokens = Some(spec.prefix_tokens);
                c.injection_layer = Some(spec.prefix_layer);
                c.per_layer = Some(spec.prefix_per_layer);
                c.gated = Some(spec.prefix_gate);
            }
            Method::Adapter => {
                c.adapter_kind = Some(spec.adapter_kind);
                c.hidden = Some(spec.adapter_hidden);
            }
            _ => {}
        }
        c
    }

    /// Reads and checks `DIR/adapter_config.json`; unknown keys are a
    /// warning, as in peft.
    pub fn load(dir: &Path) -> Result<Self> {
        let path = dir.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!(
                "reading {} (an adapter directory holds {CONFIG_FILE} and {MODEL_FILE})",
                path.display()
            )
        })?;
        let v: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        let obj = v
            .as_object()
            .with_context(|| format!("{}: not a JSON object", path.display()))?;
        if let Some(t) = obj.get("peft_type").and_then(|t| t.as_str()) {
            if !["LORA", "PREFIX_TUNING", "INPUT_ADAPTER", "DIRECT"].contains(&t) {
                bail!(
                    "{}: peft_type {t:?} is not supported (LORA, PREFIX_TUNING, INPUT_ADAPTER, \
                     DIRECT)",
                    path.display()
                );
            }
        }
        for k in obj.keys() {
            if !KNOWN_KEYS.contains(&k.as_str()) {
                eprintln!("warning: {}: unknown key {k:?} ignored", path.display());
            }
        }
        let c: AdapterConfig =
            serde_json::from_value(v).with_context(|| format!("{}", path.display()))?;
        if c.task_type != "METAMORPH" {
            bail!(
                "{}: task_type {:?} (this reads METAMORPH adapters)",
                path.display(),
                c.task_type
            );
        }
        Ok(c)
    }

    /// The finetune method: the `method` key, which must fit `peft_type`
    /// and, for DIRECT, `modules_to_save`; without the key (peft's files),
    /// what those two tell. `path`: this config, for the errors.
    pub fn method(&self, path: &Path) -> Result<Method> {
        let Some(name) = &self.method else {
            return file_method::derive(self.peft_type, &self.modules_to_save, path);
        };
        let method = match name.as_str() {
            "layers" => Method::Layers,
            "embedding" => Method::Embedding,
            "decoder" => Method::Decoder,
            "lora" => Method::Lora,
            "adapter" => Method::Adapter,
            "prefix" => Method::Prefix,
            m => bail!("{}: method {m:?} is not an adapter method", path.display()),
        };
        let expected = match method {
            Method::Lora => PeftType::Lora,
            Method::Prefix => PeftType::PrefixTuning,
            Method::Adapter => PeftType::InputAdapter,
            _ => PeftType::Direct,
        };
        if self.peft_type != expected {
            bail!(
                "{}: peft_type {:?} does not fit method {name}",
                path.display(),
                self.peft_type,
            );
        }
        if expected == PeftType::Direct {
            let told = file_method::direct(&self.modules_to_save, path)?;
            if told != method {
                bail!(
                    "{}: method {name} does not fit modules_to_save {:?} (a {} adapter's modules)",
                    path.display(),
                    self.modules_to_save,
                    told.name()
                );
            }
        }
        Ok(method)
    }

    /// The method this config describes (init options are irrelevant: the
    /// tensors come from the file).
    pub fn spec(&self, dir: &Path, n_layers: usize) -> Result<MethodSpec> {
        let path = dir.join(CONFIG_FILE);
        let method = self.method(&path)?;
        let mut nets: Vec<Net> = Vec::new();
        for n in &self.target_networks {
            nets.push(Net::from_name(n).with_context(|| {
                format!("{}: target_networks: unknown net {n:?}", path.display())
            })?);
        }
        let critic = match (
            nets.as_slice(),
            self.modules_to_save.iter().any(|m| m == "v_net"),
        ) {
            ([Net::Mu, Net::V], false) => Critic::Same,
            ([Net::Mu], true) => Critic::Full,
            _ => bail!(
                "{}: target_networks {:?} with modules_to_save {:?}: expected [\"mu_net\", \
                 \"v_net\"], or [\"mu_net\"] with \"v_net\" saved whole",
                path.display(),
                self.target_networks,
                self.modules_to_save
            ),
        };
        let need = |v: Option<usize>, k: &str| {
            v.with_context(|| format!("{}: missing key {k}", path.display()))
        };
        let mut spec = super::spec::MethodOptions::default().resolve(Method::E2e, n_layers)?;
        spec.method = method;
        spec.critic = critic;
        spec.prefix_init = PrefixInit::Zero;
        match method {
            Method::Lora => {
                spec.rank = need(self.r, "r")?;
                spec.alpha = self
                    .lora_alpha
                    .with_context(|| format!("{}: missing key lora_alpha", path.display()))?;
                spec.rslora = self.use_rslora.unwrap_or(false);
                let mods = self.target_modules.clone().unwrap_or_default();
                let mut groups = Vec::new();
                for g in [LoraGroup::Attn, LoraGroup::Mlp] {
                    let [a, b] = group_targets(g).map(|t| mods.iter().any(|m| m == t.module()));
                    match (a, b) {
                        (true, true) => groups.push(g),
                        (false, false) => {}
                        _ => bail!(
                            "{}: target_modules {mods:?}: LoRA here wraps attention (in_proj and \
                             out_proj) or MLP (linear1 and linear2) as pairs",
                            path.display()
                        ),
                    }
                }
                if let Some(bad) = mods.iter().find(|m| LoraTarget::from_module(m).is_none()) {
                    bail!("{}: target_modules: unknown module {bad:?}", path.display());
                }
                if groups.is_empty() {
                    bail!("{}: target_modules is empty", path.display());
                }
                spec.lora_targets = groups;
                spec.layers = self.layers_to_transform.clone().with_context(|| {
                    format!("{}: missing key layers_to_transform", path.display())
                })?;
            }
            Method::Prefix => {
                spec.prefix_tokens = need(self.num_virtual_tokens, "num_virtual_tokens")?;
                spec.prefix_layer = need(self.injection_layer, "injection_layer")?;
                spec.prefix_per_layer = self.per_layer.unwrap_or(false);
                spec.prefix_gate = self.gated.unwrap_or(false);
            }
            Method::Adapter => {
                spec.adapter_kind = self
                    .adapter_kind
                    .with_context(|| format!("{}: missing key adapter_kind", path.display()))?;
                spec.adapter_hidden = need(self.hidden, "hidden")?;
            }
            _ => {
                // Direct: the modules are the file's; the method's options
                // only name them.
                spec.embedding = EmbedPart::Both;
                if method == Method::Layers {
                    let mut layers: Vec<usize> = self
                        .modules_to_save
                        .iter()
                        .filter_map(|m| file_method::layer_of(m))
                        .collect();
                    layers.sort_unstable();
                    layers.dedup();
                    spec.layers = layers;
                }
            }
        }
        if spec.layers.iter().any(|&l| l >= n_layers) || spec.prefix_layer >= n_layers {
            bail!(
                "{}: names a layer the base does not have (it has {n_layers})",
                path.display()
            );
        }
        Ok(spec)
    }
}

/// The tensors an adapter file holds: every tensor the method added, and
/// every tensor of `modules_to_save`.
fn adapter_param_names<B: Backend>(model: &ActorCritic<B>, modules: &[String]) -> Vec<String> {
    model
        .params()
        .iter()
        .filter(|p| is_peft_tensor(&p.name) || modules.iter().any(|m| in_module(&p.name, m)))
        .map(|p| p.name.clone())
        .collect()
}

/// Writes `DIR` (atomically: a sibling temporary directory renamed over it).
pub fn save<B: Backend>(
    b: &B,
    model: &ActorCritic<B>,
    config: &AdapterConfig,
    dir: &Path,
) -> Result<()> {
    let mut ck = Checkpoint::new();
    for name in adapter_param_names(model, &config.modules_to_save) {
        let p = model
            .params()
            .by_name(&name)
            .expect("listed from the store");
        let data = p.to_file(b.download(&p.value));
        ck.insert_tensor(
            &format!("{TENSOR_PREFIX}{name}"),
            HostTensor::new(p.file_shape(), data),
        );
    }
    ck.set_metadata("format", "pt");
    let tmp = crate::util::atomic::temp_beside(dir)?;
    std::fs::create_dir_all(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    let json = serde_json::to_string_pretty(config)?;
    crate::util::atomic::write_atomic(&tmp.join(CONFIG_FILE), json.as_bytes())?;
    ck.save(&tmp.join(MODEL_FILE))?;
    if dir.exists() {
        // A rewrite after a resume: the old copy goes first.
        let old = crate::util::atomic::temp_beside(dir)?;
        std::fs::rename(dir, &old).with_context(|| format!("replacing {}", dir.display()))?;
        std::fs::rename(&tmp, dir).with_context(|| format!("writing {}", dir.display()))?;
        std::fs::remove_dir_all(&old).ok();
    } else {
        std::fs::rename(&tmp, dir).with_context(|| format!("writing {}", dir.display()))?;
    }
    Ok(())
}

/// An adapter directory read from disk.
pub struct AdapterDir {
    pub dir: PathBuf,
    pub config: AdapterConfig,
    /// Tensors under their model names (the `base_model.model.` prefix
    /// taken off), in file layouts.
    pub tensors: Checkpoint,
}

impl AdapterDir {
    pub fn load(dir: &Path) -> Result<Self> {
        let config = AdapterConfig::load(dir)?;
        let file = dir.join(MODEL_FILE);
        let raw = Checkpoint::load(&file)?;
        let mut tensors = Checkpoint::new();
        tensors.source = Some(file.clone());
        for (k, t) in raw.tensors {
            let Some(name) = k.strip_prefix(TENSOR_PREFIX) else {
                bail!(
                    "{}: tensor {k} is not under {TENSOR_PREFIX:?}",
                    file.display()
                );
            };
            if !t.data.iter().all(|v| v.is_finite()) {
                bail!("{}: tensor {k} holds NaN or Inf", file.display());
            }
            tensors.insert_tensor(name, t);
        }
        if !raw.blobs.is_empty() {
            bail!("{}: unexpected byte tensors in an adapter", file.display());
        }
        Ok(AdapterDir {
            dir: dir.to_path_buf(),
            config,
            tensors,
        })
    }

    /// Checks that this adapter was made for the base file `base`.
    pub fn check_base(&self, base: &Path) -> Result<()> {
        let sha = sha256_file(base)?;
        if sha != self.config.base_model_sha256 {
            bail!(
                "{} was made for a base with sha256 {} ({}), but {} has sha256 {sha}",
                self.dir.join(CONFIG_FILE).display(),
                self.config.base_model_sha256,
                self.config.base_model_name_or_path,
                base.display()
            );
        }
        Ok(())
    }

    /// Applies the adapter onto `model` (the base read from `base`): the
    /// method's tensors attached and loaded, `modules_to_save` replaced.
    /// Returns the method. Nothing trains afterwards unless the caller says so.
    pub fn apply_to<B: Backend>(
        &self,
        b: &B,
        model: &mut ActorCritic<B>,
        base: &Path,
    ) -> Result<MethodSpec> {
        self.check_base(base)?;
        let spec = self.config.spec(&self.dir, model.config().layers)?;
        let file = self.dir.join(MODEL_FILE);
        self.check_lora_ranks(&file)?;
        apply::apply(b, model, &spec, 0, None)?;
        let names = adapter_param_names(model, &self.config.modules_to_save);
        for n in &names {
            let p = model.params().by_name(n).expect("listed from the store");
            let want = p.file_shape();
            match self.tensors.get(n) {
                None => bail!(
                    "{}: missing tensor {TENSOR_PREFIX}{n} (the config in {} needs it)",
                    file.display(),
                    self.dir.join(CONFIG_FILE).display()
                ),
                Some(t) if t.shape != want => bail!(
                    "{}: tensor {TENSOR_PREFIX}{n} has shape {:?}, but the base {} needs {want:?}",
                    file.display(),
                    t.shape,
                    base.display()
                ),
                Some(_) => {}
            }
        }
        for k in self.tensors.tensors.keys() {
            if !names.contains(k) {
                bail!(
                    "{}: unexpected tensor {TENSOR_PREFIX}{k} (not part of a {} adapter on {})",
                    file.display(),
                    spec.method.name(),
                    base.display()
                );
            }
        }
        let ids: Vec<_> = names
            .iter()
            .map(|n| model.params().id(n).unwrap())
            .collect();
        model.load_params(b, &self.tensors, &ids)?;
        model.params_mut().set_trainable_where(|_| true, false);
        Ok(spec)
    }

    /// lora_A `[r, in]` and lora_B `[out, r]` must agree with each other and
    /// with the config's `r`.
    fn check_lora_ranks(&self, file: &Path) -> Result<()> {
        for (k, a) in &self.tensors.tensors {
            let Some(stem) = k.strip_suffix(".lora_A.weight") else {
                continue;
            };
            let kb = format!("{stem}.lora_B.weight");
            let Some(bt) = self.tensors.get(&kb) else {
                bail!(
                    "{}: {TENSOR_PREFIX}{k} has no {TENSOR_PREFIX}{kb}",
                    file.display()
                );
            };
            let (ra, rb) = (a.shape.first().copied(), bt.shape.get(1).copied());
            if a.shape.len() != 2 || bt.shape.len() != 2 || ra != rb {
                bail!(
                    "{}: LoRA ranks disagree: {TENSOR_PREFIX}{k} has shape {:?} and \
                     {TENSOR_PREFIX}{kb} {:?} (lora_A is [r, in], lora_B [out, r])",
                    file.display(),
                    a.shape,
                    bt.shape
                );
            }
            if let (Some(r), Some(ra)) = (self.config.r, ra) {
                if r != ra {
                    bail!(
                        "{}: {TENSOR_PREFIX}{k} has rank {ra}, but {} says r = {r}",
                        file.display(),
                        self.dir.join(CONFIG_FILE).display()
                    );
                }
            }
        }
        Ok(())
    }
}
