//! The Metamorph actor-critic: limb embedding, pre-LN encoder layers, decoders,
//! named parameters, and the safetensors checkpoint that holds them.

pub mod actor_critic;
pub mod checkpoint;
pub mod checkpoint_header;
pub mod config;
pub mod decoder;
pub mod embedding;
pub mod encoder_layer;
pub mod hfield_encoder;
pub mod init;
pub mod input_adapter;
pub mod lora;
pub mod params;
pub mod prefix;
pub mod transformer;

pub use actor_critic::{ActorCritic, Forward, ObsBatch, PpoGrads, PpoMinibatch, PpoScalars};
pub use config::{ModelConfig, Task};
pub use params::{Grads, Param, ParamId, ParamStore};
