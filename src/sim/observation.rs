//! Metamorph's limb-token observation (`agent.py: get_limb_obs`,
//! `get_joint_obs`, `combine_limb_joint_obs`; order from
//! `cfg.MODEL.PROPRIOCEPTIVE_OBS_TYPES`), padded to `MAX_LIMBS` tokens.
//!
//! One token per body, bodies in file order (torso first), 52 features:
//!
//! | index  | feature                                                   |
//! |--------|-----------------------------------------------------------|
//! | 0..3   | body_xpos: world position, x minus the torso's x (as Metamorph; y, z absolute) |
//! | 3..6   | body_xvelp: world linear velocity of the body's centre of mass |
//! | 6..9   | body_xvelr: world angular velocity                        |
//! | 9..13  | body_xquat: world orientation, w x y z                    |
//! | 13..16 | body_pos: body frame in the parent frame (torso: world)   |
//! | 16..19 | body_ipos: inertial frame position in the body frame      |
//! | 19..23 | body_iquat: inertial frame orientation in the body frame  |
//! | 23..27 | geom_quat: geom orientation in the body frame             |
//! | 27     | body_mass                                                 |
//! | 28..30 | body_shape: geom radius, capsule half-length (sphere 0)   |
//! | 30..41 | joint slot 0 (the limb's `limbx` hinge)                   |
//! | 41..52 | joint slot 1 (the limb's `limby` hinge)                   |
//!
//! Each joint slot (11): qpos rescaled to [0, 1] within its range,
//! qvel (rad/s), jnt_pos (3, body frame), jnt_range (2, rad), jnt_axis (3,
//! body frame), gear (1). An empty slot is zeros. Slots follow Metamorph's
//! `get_joint_mask_for_node_graph`: a joint named `limbx/…` takes slot 0,
//! `limby/…` slot 1; names without that letter fill the slots in file order.
//!
//! Masks (1.0 = padding): `obs_padding_mask[12]` marks tokens past the
//! robot's bodies; `act_padding_mask[24]` marks action slots without a joint
//! (the torso's two slots always). Action slot k drives token k / 2, joint
//! slot k % 2.
use anyhow::{bail, Result};

use super::layout::{
    ACT_SLOTS, BODY_FEATS, JOINTS_PER_LIMB, JOINT_FEATS, LIMB_FEATS, MAX_LIMBS, OBS_DIM,
};
use super::morphology::Morphology;

/// Offsets into a token.
pub const F_XPOS: usize = 0;
pub const F_VELP: usize = 3;
pub const F_VELR: usize = 6;
pub const F_XQUAT: usize = 9;
pub const F_BODY_POS: usize = 13;
pub const F_IPOS: usize = 16;
pub const F_IQUAT: usize = 19;
pub const F_GEOM_QUAT: usize = 23;
pub const F_MASS: usize = 27;
pub const F_SHAPE: usize = 28;
/// Joint slot j starts at `F_JOINT + j * JOINT_FEATS`; inside a slot:
pub const F_JOINT: usize = BODY_FEATS;
pub const J_QPOS: usize = 0;
pub const J_QVEL: usize = 1;
pub const J_POS: usize = 2;
pub const J_RANGE: usize = 5;
pub const J_AXIS: usize = 7;
pub const J_GEAR: usize = 10;

/// What the observation needs about one robot, fixed for its lifetime.
#[derive(Clone, Debug)]
pub struct ObsLayout {
    pub num_bodies: usize,
    /// Every token's static features (dynamic entries zero), [MAX_LIMBS × 52].
    pub statics: Vec<f32>,
    /// For each actuator (file `<actuator>` order): its action slot (token·2 + joint slot).
    pub actuator_slot: Vec<usize>,
    /// For each actuator: range low and 1/(high − low) for the qpos rescale.
    pub range_lo: Vec<f32>,
    pub range_inv: Vec<f32>,
    pub obs_padding_mask: [f32; MAX_LIMBS],
    pub act_padding_mask: [f32; ACT_SLOTS],
}

fn slot_letter(name: &str) -> Option<usize> {
    let kind = name.split('/').next()?;
    if kind.ends_with('x') {
        Some(0)
    } else if kind.ends_with('y') {
        Some(1)
    } else {
        None
    }
}

impl ObsLayout {
    pub fn new(m: &Morphology) -> Result<Self> {
        let n = m.bodies.len();
        if n > MAX_LIMBS {
            bail!(
                "robot file {}: {n} bodies, at most {MAX_LIMBS} (torso included)",
                m.file
            );
        }
        let mut statics = vec![0.0f32; OBS_DIM];
        let mut obs_padding_mask = [1.0f32; MAX_LIMBS];
        let mut act_padding_mask = [1.0f32; ACT_SLOTS];
        let mut actuator_slot = vec![usize::MAX; m.dof];
        let mut range_lo = vec![0.0f32; m.dof];
        let mut range_inv = vec![0.0f32; m.dof];
        for (b, body) in m.bodies.iter().enumerate() {
            obs_padding_mask[b] = 0.0;
            let tok = &mut statics[b * LIMB_FEATS..(b + 1) * LIMB_FEATS];
            let put = |tok: &mut [f32], at: usize, v: &[f64]| {
                for (k, x) in v.iter().enumerate() {
                    tok[at + k] = *x as f32;
                }
            };
            put(tok, F_BODY_POS, &body.pos);
            put(tok, F_IPOS, &body.ipos);
            put(tok, F_IQUAT, &body.iquat);
            put(tok, F_GEOM_QUAT, &body.geom.quat);
            put(tok, F_MASS, &[body.mass]);
            put(tok, F_SHAPE, &[body.geom.radius, body.geom.half_length]);
            if body.joints.len() > JOINTS_PER_LIMB {
                bail!(
                    "robot file {}: body `{}` has {} joints, at most {JOINTS_PER_LIMB}",
                    m.file,
                    body.name,
                    body.joints.len()
                );
            }
            if b == 0 && !body.joints.is_empty() {
                bail!("robot file {}: the torso has hinge joints", m.file);
            }
            // Slots by the x/y letter, else in order.
            let mut slots = [false; JOINTS_PER_LIMB];
            let mut chosen = Vec::new();
            for j in &body.joints {
                let s = match slot_letter(&j.name) {
                    Some(s) if !slots[s] => s,
                    _ => (0..JOINTS_PER_LIMB)
                        .find(|&s| !slots[s])
                        .expect("≤ 2 joints"),
                };
                slots[s] = true;
                chosen.push(s);
            }
            for (j, &s) in body.joints.iter().zip(&chosen) {
                let at = F_JOINT + s * JOINT_FEATS;
                put(tok, at + J_POS, &j.pos);
                put(tok, at + J_RANGE, &j.range_rad);
                put(tok, at + J_AXIS, &j.axis);
                put(tok, at + J_GEAR, &[j.gear]);
                let Some(ai) = j.actuator else {
                    bail!("robot file {}: joint `{}` has no motor", m.file, j.name);
                };
                if ai >= m.dof {
                    bail!(
                        "robot file {}: joint `{}`: motor index {ai} out of range",
                        m.file,
                        j.name
                    );
                }
                let slot = b * JOINTS_PER_LIMB + s;
                actuator_slot[ai] = slot;
                act_padding_mask[slot] = 0.0;
                let (lo, hi) = (j.range_rad[0] as f32, j.range_rad[1] as f32);
                range_lo[ai] = lo;
                range_inv[ai] = if hi > lo { 1.0 / (hi - lo) } else { 0.0 };
            }
        }
        if let Some(ai) = actuator_slot.iter().position(|&s| s == usize::MAX) {
            bail!("robot file {}: motor {ai} drives no limb hinge", m.file);
        }
        Ok(Self {
            num_bodies: n,
            statics,
            actuator_slot,
            range_lo,
            range_inv,
            obs_padding_mask,
            act_padding_mask,
        })
    }
}

/// The per-step state of one body, world frame.
#[derive(Clone, Copy, Debug, Default)]
pub struct BodyState {
    pub pos: [f32; 3],
    pub linvel: [f32; 3],
    pub angvel: [f32; 3],
    /// w x y z
    pub quat: [f32; 4],
}

/// Write one robot's observation row (`OBS_DIM` floats): the statics, then
/// the dynamic body features and joint angles / velocities (actuator order).
pub fn write_obs(
    layout: &ObsLayout,
    bodies: &[BodyState],
    qpos: &[f32],
    qvel: &[f32],
    out: &mut [f32],
) {
    debug_assert_eq!(out.len(), OBS_DIM);
    out.copy_from_slice(&layout.statics);
    let torso_x = bodies[0].pos[0];
    for (b, s) in bodies.iter().enumerate().take(layout.num_bodies) {
        let tok = &mut out[b * LIMB_FEATS..(b + 1) * LIMB_FEATS];
        tok[F_XPOS] = s.pos[0] - torso_x;
        tok[F_XPOS + 1] = s.pos[1];
        tok[F_XPOS + 2] = s.pos[2];
        tok[F_VELP..F_VELP + 3].copy_from_slice(&s.linvel);
        tok[F_VELR..F_VELR + 3].copy_from_slice(&s.angvel);
        tok[F_XQUAT..F_XQUAT + 4].copy_from_slice(&s.quat);
    }
    for (ai, &slot) in layout.actuator_slot.iter().enumerate() {
        let (b, s) = (slot / JOINTS_PER_LIMB, slot % JOINTS_PER_LIMB);
        let at = b * LIMB_FEATS + F_JOINT + s * JOINT_FEATS;
        out[at + J_QPOS] = (qpos[ai] - layout.range_lo[ai]) * layout.range_inv[ai];
        out[at + J_QVEL] = qvel[ai];
    }
}
