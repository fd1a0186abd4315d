//! Parameter-efficient finetuning (after huggingface/peft): a method is a
//! `MethodSpec` plus a small module that names what it trains or adds to
//! a named target of both nets (`mu_net`, `v_net`, each its own copy).
//!
//! - `spec`: methods and options (flags, sweep keys, peft.json);
//! - `apply`: freezing, and the dispatch to one file per method (`full`
//!   for e2e / scratch / zero-shot, `layers`, `embedding`, `decoder`,
//!   `lora`, `input_adapter`, `prefix`); the computation itself lives in
//!   `model` (`model::lora`, `model::prefix`, `model::input_adapter`);
//! - `adapter_file`: peft-layout adapter directories (`file_method`: the
//!   method a file describes, told without its `method` key); `load`: models with a
//!   method from run checkpoints or base + adapter; `merge`; `counts`.

pub mod adapter_file;
pub mod apply;
pub mod cli;
pub mod counts;
pub mod decoder;
pub mod embedding;
pub mod file_method;
pub mod full;
pub mod input_adapter;
pub mod layers;
pub mod load;
pub mod lora;
pub mod merge;
pub mod net;
pub mod prefix;
pub mod spec;

pub use apply::{apply, META_PEFT};
pub use counts::Counts;
pub use load::{load_model, load_with_adapter, model_from_checkpoint};
pub use spec::{Method, MethodOptions, MethodSpec};
