//! The body velocities in the observation agree with the joint velocities
//! in it: for a limb on one hinge, ω_child − ω_parent = ω_hinge · axis (world
//! frame), at every step of a random-action rollout. (rapier's own rigid-body
//! velocities of multibody links lag the joint state by a solver substep
//! after a step; reading them failed this by up to several rad/s.)

use morphadapt::sim::layout::{ACT_SLOTS, LIMB_FEATS};
use morphadapt::sim::observation::{F_JOINT, F_VELR, F_XQUAT, J_AXIS, J_QVEL};
use morphadapt::sim::task::TaskKind;
use morphadapt::sim::vec_env::VecEnv;
use rand::{Rng, SeedableRng};

fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let (w, x, y, z) = (q[0], q[1], q[2], q[3]);
    let u = [x, y, z];
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [0, 1, 2].map(|i| v[i] + w * t[i] + ut[i])
}

#[test]
fn body_angular_velocities_match_hinge_velocities() {
    let d = std::env::temp_dir().join(format!("morphadapt-vel-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let files = morphadapt::sim::generate::write_random(3, 21, &d).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut checked = 0;
    for f in &files {
        let mut env = VecEnv::new(std::slice::from_ref(f), TaskKind::Flat, 1, 4).unwrap();
        let morph = env.robots()[0].morph.clone();
        for step in 0..60 {
            let act: Vec<f32> = (0..ACT_SLOTS).map(|_| rng.gen_range(-1.0..1.0)).collect();
            env.step(&act);
            let o = env.obs().obs.to_vec();
            let tok = |b: usize| &o[b * LIMB_FEATS..(b + 1) * LIMB_FEATS];
            for (b, body) in morph.bodies.iter().enumerate() {
                let (Some(p), [_]) = (body.parent, body.joints.as_slice()) else {
                    continue;
                };
                // the one hinge sits in slot 0 or 1: the slot with a non-zero axis
                let slot = (0..2)
                    .find(|s| {
                        let a = F_JOINT + s * 11 + J_AXIS;
                        tok(b)[a..a + 3].iter().any(|x| *x != 0.0)
                    })
                    .unwrap();
                let at = F_JOINT + slot * 11;
                let axis = [0, 1, 2].map(|k| tok(b)[at + J_AXIS + k]);
                let q = [0, 1, 2, 3].map(|k| tok(b)[F_XQUAT + k]);
                let world_axis = rotate(q, axis);
                let rate = tok(b)[at + J_QVEL];
                for k in 0..3 {
                    let rel = tok(b)[F_VELR + k] - tok(p)[F_VELR + k];
                    let want = rate * world_axis[k];
                    assert!(
                        (rel - want).abs() <= 1e-3 * (1.0 + want.abs()),
                        "{}: step {step}, body `{}`: ω_child − ω_parent [{k}] = {rel}, hinge says {want}",
                        f.display(),
                        body.name
                    );
                }
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "only {checked} single-hinge limbs checked");
    std::fs::remove_dir_all(&d).ok();
}
