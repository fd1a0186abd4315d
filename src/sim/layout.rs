//! The fixed sizes of Metamorph's observation and action layout, shared by the
//! environment (which writes them) and the model (which reads them).

/// Robots are padded to this many limb tokens (torso included).
pub const MAX_LIMBS: usize = 12;
/// Features per limb token: 30 body features + 2 joint slots × 11.
pub const LIMB_FEATS: usize = 52;
pub const BODY_FEATS: usize = 30;
pub const JOINT_FEATS: usize = 11;
pub const JOINTS_PER_LIMB: usize = 2;
/// Action slots: 2 per limb token (the torso's slots are always padding).
pub const ACT_SLOTS: usize = MAX_LIMBS * JOINTS_PER_LIMB;
/// Flattened proprioceptive observation per environment.
pub const OBS_DIM: usize = MAX_LIMBS * LIMB_FEATS;
