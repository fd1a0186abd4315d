//! The assumption behind our rapier patch (vendor/rapier3d/PATCHED.md): a
//! multibody link's Jacobian is exactly zero outside its own and its
//! ancestors' generalized coordinates, and links come parent first. The
//! patched mass matrix skips those zero columns; if rapier ever filled them,
//! the skipped products would no longer be zero and this test fails.

use morphadapt::sim::generate;
use morphadapt::sim::physics::{PhysicsParams, RobotTemplate, Sim};
use rand::{Rng, SeedableRng};

#[test]
fn link_jacobians_touch_only_their_ancestors_coordinates() {
    let dir = std::env::temp_dir().join(format!("morphadapt-massmat-{}", std::process::id()));
    std::fs::remove_dir_all(&dir).ok();
    let robots = generate::random_robots(5, 11).unwrap();
    let files = generate::write_all(&robots, &dir).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let (mut links_checked, mut zeros_checked) = (0, 0);
    for f in &files {
        let t = RobotTemplate::load(f).unwrap();
        let mut sim = Sim::new(&t, PhysicsParams::default());
        for step in 0..40 {
            let torques: Vec<f32> = (0..t.actuators.len())
                .map(|_| rng.gen_range(-200.0..200.0))
                .collect();
            sim.step(&t, &torques);
            if step % 10 != 9 {
                continue;
            }
            for mb in sim.world.multibody_joints.multibodies() {
                let links: Vec<_> = mb.links().collect();
                // touched[i]: generalized coordinates of link i and its ancestors.
                let mut touched: Vec<Vec<usize>> = Vec::new();
                for (i, l) in links.iter().enumerate() {
                    assert_eq!(l.link_id(), i);
                    let mut own: Vec<usize> = match l.parent_id() {
                        Some(p) => {
                            assert!(p < i, "{}: link {i} after its parent {p}", f.display());
                            touched[p].clone()
                        }
                        None => Vec::new(),
                    };
                    own.extend(l.assembly_id()..l.assembly_id() + l.joint().ndofs());
                    touched.push(own);
                }
                for (i, cols) in touched.iter().enumerate() {
                    let j = mb.body_jacobian(i);
                    assert_eq!(j.ncols(), mb.ndofs());
                    for c in (0..mb.ndofs()).filter(|c| !cols.contains(c)) {
                        for r in 0..6 {
                            assert_eq!(
                                j[(r, c)],
                                0.0,
                                "{}: link {i}, coordinate {c} is not an ancestor's",
                                f.display()
                            );
                            zeros_checked += 1;
                        }
                    }
                    links_checked += 1;
                }
            }
        }
    }
    // Branching robots: most links have coordinates they must not touch.
    assert!(
        links_checked > 20 && zeros_checked > 100,
        "{links_checked} / {zeros_checked}"
    );
}
