//! The Metamorph actor-critic: limb embedding, pre-LN encoder layers, decoders,
//! named parameters.
