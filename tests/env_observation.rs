//! Limb-token observation: layout, masks, action-slot mapping and the
//! features of a known robot at rest.
mod env_common;
use env_common::*;

use morphadapt::sim::layout::{ACT_SLOTS, LIMB_FEATS, MAX_LIMBS, OBS_DIM};
use morphadapt::sim::observation::*;
use morphadapt::sim::task::{TaskKind, RESET_NOISE};
use morphadapt::sim::vec_env::VecEnv;

fn tok(obs: &[f32], b: usize) -> &[f32] {
    &obs[b * LIMB_FEATS..(b + 1) * LIMB_FEATS]
}

#[test]
fn known_robot_at_rest() {
    let dir = scratch("obs-known");
    let f = write_three_body(&dir);
    let v = VecEnv::new(&[f], TaskKind::Flat, 1, 7).unwrap();
    let o = v.obs();
    assert_eq!(o.obs.len(), OBS_DIM);
    assert_eq!(o.hfield.len(), 0);
    // Masks: 3 bodies; slots: torso (0,1) padding, limb/0 both, limb/1 only y.
    let mut pad = [1.0f32; MAX_LIMBS];
    pad[..3].fill(0.0);
    assert_eq!(o.obs_padding_mask, &pad[..]);
    let mut act = [1.0f32; ACT_SLOTS];
    act[2] = 0.0;
    act[3] = 0.0;
    act[5] = 0.0;
    assert_eq!(o.act_padding_mask, &act[..]);
    // Padding tokens are all zero.
    assert!(o.obs[3 * LIMB_FEATS..].iter().all(|&x| x == 0.0));

    let torso = tok(o.obs, 0);
    assert_eq!(torso[F_XPOS], 0.0, "x is relative to the torso's");
    assert!(
        (torso[F_XPOS + 2] - 0.3).abs() < 0.02,
        "torso z {}",
        torso[F_XPOS + 2]
    );
    assert!((torso[F_XQUAT] - 1.0).abs() < 1e-3);
    assert!(
        (torso[F_BODY_POS + 2] - 0.3).abs() < 1e-6,
        "torso body_pos is its world pos"
    );
    let sphere_mass = 1000.0 * 4.0 / 3.0 * std::f32::consts::PI * 0.001;
    assert!((torso[F_MASS] - sphere_mass).abs() < 1e-3);
    assert_eq!(&torso[F_SHAPE..F_SHAPE + 2], &[0.1, 0.0]);
    assert!(
        torso[F_JOINT..].iter().all(|&x| x == 0.0),
        "the torso has no joints"
    );

    let l0 = tok(o.obs, 1);
    assert!((l0[F_XPOS] - 0.1).abs() < 0.01);
    assert_eq!(&l0[F_BODY_POS..F_BODY_POS + 3], &[0.1, 0.0, 0.0]);
    // Capsule from (0,0,0) to (0.2,0,-0.2): half-length √0.08/2, centre at the midpoint.
    let half = (0.08f32).sqrt() / 2.0;
    assert!((l0[F_SHAPE] - 0.05).abs() < 1e-6 && (l0[F_SHAPE + 1] - half).abs() < 1e-5);
    assert!((l0[F_IPOS] - 0.1).abs() < 1e-5 && (l0[F_IPOS + 2] + 0.1).abs() < 1e-5);
    let r = 0.05f32;
    let cap_mass = 500.0 * std::f32::consts::PI * r * r * (2.0 * half + 4.0 / 3.0 * r);
    assert!(
        (l0[F_MASS] - cap_mass).abs() < 1e-3,
        "{} vs {cap_mass}",
        l0[F_MASS]
    );
    // Joint slot 0 = limbx/0, slot 1 = limby/0.
    let j0 = &l0[F_JOINT..F_JOINT + 11];
    let j1 = &l0[F_JOINT + 11..F_JOINT + 22];
    let d = std::f32::consts::PI / 180.0;
    assert_eq!(&j0[J_AXIS..J_AXIS + 3], &[1.0, 0.0, 0.0]);
    assert_eq!(&j1[J_AXIS..J_AXIS + 3], &[0.0, 1.0, 0.0]);
    assert!((j0[J_RANGE] + 30.0 * d).abs() < 1e-6 && (j0[J_RANGE + 1] - 30.0 * d).abs() < 1e-6);
    assert!((j1[J_RANGE] + 60.0 * d).abs() < 1e-6 && j1[J_RANGE + 1] == 0.0);
    assert_eq!(j0[J_GEAR], 150.0);
    assert_eq!(j1[J_GEAR], 250.0);
    assert_eq!(&j0[J_POS..J_POS + 3], &[-0.05, 0.0, 0.0]);
    // At rest the angle is 0 (± reset noise): (0 − lo) / (hi − lo).
    let tol = RESET_NOISE / (60.0 * d) + 1e-3;
    assert!(
        (j0[J_QPOS] - 0.5).abs() < tol,
        "limbx/0 qpos {}",
        j0[J_QPOS]
    );
    assert!(
        (j1[J_QPOS] - 1.0).abs() < tol,
        "limby/0 qpos {}",
        j1[J_QPOS]
    );
    assert!(j0[J_QVEL].abs() <= RESET_NOISE + 1e-6);

    let l1 = tok(o.obs, 2);
    assert!(
        l1[F_JOINT..F_JOINT + 11].iter().all(|&x| x == 0.0),
        "limb/1 slot 0 empty"
    );
    let j = &l1[F_JOINT + 11..F_JOINT + 22];
    assert_eq!(j[J_GEAR], 200.0);
    assert!((j[J_QPOS] - 0.0).abs() < RESET_NOISE / (45.0 * d) + 1e-3);
}

#[test]
fn action_slot_drives_its_joint() {
    let dir = scratch("obs-slot");
    let f = write_three_body(&dir);
    // Slot 5 = token 2 (limb/1), joint slot 1 (limby/1): only that joint moves hard.
    // (Signs push away from the joint limits the rest pose sits on.)
    for (slot, sign, moved) in [
        (5usize, 1.0f32, (2usize, 1usize)),
        (2, 1.0, (1, 0)),
        (3, -1.0, (1, 1)),
    ] {
        let mut v = VecEnv::new(&[f.clone()], TaskKind::Flat, 1, 3).unwrap();
        let mut a = vec![0.0f32; ACT_SLOTS];
        a[slot] = sign;
        // Padding slots are ignored even when set.
        a[0] = 1.0;
        a[7] = -1.0;
        v.step(&a);
        let o = v.obs().obs.to_vec();
        let qvel = |b: usize, s: usize| o[b * LIMB_FEATS + F_JOINT + s * 11 + J_QVEL].abs();
        let driven = qvel(moved.0, moved.1);
        for (b, s) in [(1, 0), (1, 1), (2, 1)] {
            if (b, s) != moved {
                assert!(
                    driven > 3.0 * qvel(b, s),
                    "slot {slot}: {driven} vs ({b},{s}) {}",
                    qvel(b, s)
                );
            }
        }
    }
}

#[test]
fn too_many_joints_on_a_limb_is_an_error_naming_the_file() {
    let dir = scratch("obs-3joints");
    let xml = THREE_BODY.replace(
        r#"<joint name="limby/0""#,
        r#"<joint name="limbz/0" type="hinge" class="normal_joint" range="-10 10" pos="-0.05 0 0" axis="0 0 1"/>
        <joint name="limby/0""#,
    );
    let p = dir.join("three_joints.xml");
    std::fs::write(&p, xml).unwrap();
    let e = VecEnv::new(&[p.clone()], TaskKind::Flat, 1, 0)
        .err()
        .expect("must fail");
    let msg = format!("{e:#}");
    assert!(msg.contains("three_joints.xml"), "{msg}");
}

#[test]
fn joint_limits_hold_under_full_torque() {
    // MJCF ranges are in degrees (compiler angle="degree"); the multibody
    // limits must be the same angles: the rescaled qpos stays in [0, 1] up
    // to the overshoot of a limit hit under full gear (MuJoCo's soft limits
    // on this robot reach −0.062 … 1.066; ours, 2 solver iterations, up to
    // 0.17 on one joint). A degree/radian mix-up would be off by 57×.
    let dir = scratch("obs-limits");
    let f = write_quad(&dir);
    for sign in [1.0f32, -1.0] {
        let mut v = VecEnv::new(&[f.clone()], TaskKind::Flat, 1, 3).unwrap();
        let a = vec![sign; ACT_SLOTS];
        let mut extreme = 0.5f32;
        for _ in 0..50 {
            v.step(&a);
            let o = v.obs();
            for b in 1..5 {
                for s in 0..2 {
                    let at = b * LIMB_FEATS + F_JOINT + s * 11;
                    if o.obs[at + J_GEAR] > 0.0 {
                        let q = o.obs[at + J_QPOS];
                        assert!(
                            (-0.2..=1.2).contains(&q),
                            "body {b} slot {s}: rescaled qpos {q}"
                        );
                        extreme = if sign > 0.0 {
                            extreme.max(q)
                        } else {
                            extreme.min(q)
                        };
                    }
                }
            }
        }
        // Full torque drives the joints to their limits.
        let reached = if sign > 0.0 {
            extreme >= 0.95
        } else {
            extreme <= 0.05
        };
        assert!(reached, "sign {sign}: extreme {extreme}");
    }
}
