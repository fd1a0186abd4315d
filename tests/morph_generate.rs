//! The generator: determinism, the design space, symmetry, the floor
//! clearance, and variants that keep the limb tree.

use morphadapt::sim::generate::{self, Design, VariantKind};
use morphadapt::sim::mjcf;
use morphadapt::sim::morphology::{GeomKind, Morphology};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
}

/// Every file under `dir`, relative path → bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    for sub in ["xml", "metadata"] {
        for e in std::fs::read_dir(dir.join(sub)).unwrap() {
            let p = e.unwrap().path();
            out.insert(
                format!("{sub}/{}", p.file_name().unwrap().to_string_lossy()),
                std::fs::read(&p).unwrap(),
            );
        }
    }
    out
}

fn generate(dir: &Path, seed: u64, count: usize) {
    let st = bin()
        .args([
            "morph",
            "generate",
            "--count",
            &count.to_string(),
            "--seed",
            &seed.to_string(),
            "--out",
        ])
        .arg(dir)
        .status()
        .unwrap();
    assert!(st.success());
}

#[test]
fn same_seed_same_bytes_other_seed_other_robots() {
    let (a, b, c) = (tmp("gen-a"), tmp("gen-b"), tmp("gen-c"));
    generate(&a, 11, 6);
    generate(&b, 11, 6);
    generate(&c, 12, 6);
    let (ta, tb, tc) = (tree(&a), tree(&b), tree(&c));
    assert_eq!(ta.len(), 12, "6 xml + 6 metadata");
    assert_eq!(ta, tb, "same seed must write identical bytes");
    let xml_a: Vec<&Vec<u8>> = ta
        .iter()
        .filter(|(k, _)| k.starts_with("xml/"))
        .map(|(_, v)| v)
        .collect();
    let xml_c: Vec<&Vec<u8>> = tc
        .iter()
        .filter(|(k, _)| k.starts_with("xml/"))
        .map(|(_, v)| v)
        .collect();
    assert!(
        xml_a.iter().zip(&xml_c).all(|(x, y)| x != y),
        "another seed, other robots"
    );
    // Robot i does not depend on how many are generated.
    let first = generate::random_robots(2, 11).unwrap();
    assert_eq!(
        first[1].xml.as_bytes(),
        ta["xml/gen-s11-0001.xml"].as_slice()
    );
    for d in [a, b, c] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// Checks one generated robot against the DERL design space.
fn check_design_space(m: &Morphology, md: &generate::Metadata) {
    assert_eq!(m.dof, md.dof);
    assert_eq!(m.num_limbs, md.num_limbs);
    assert!((2..=10).contains(&m.num_limbs), "{} limbs", m.num_limbs);
    assert!(m.bodies.len() <= 12);
    let torso = m.torso();
    assert_eq!(torso.geom.kind, GeomKind::Sphere);
    assert_eq!(torso.geom.radius, 0.1);
    for b in &m.bodies[1..] {
        assert_eq!(b.geom.kind, GeomKind::Capsule);
        assert_eq!(b.geom.radius, 0.05);
        assert!((500.0..=1000.0).contains(&b.geom.density));
        // fromto spans radius + length, length in {0.2, 0.3, 0.4} (cm-rounded).
        let span = 2.0 * b.geom.half_length;
        assert!(
            [0.25, 0.35, 0.45].iter().any(|s| (span - s).abs() < 0.012),
            "{}: span {span}",
            b.name
        );
        assert!((1..=2).contains(&b.joints.len()));
        for j in &b.joints {
            assert!(generate::JOINT_RANGES
                .iter()
                .any(|r| [r[0] as f64, r[1] as f64] == j.range_deg));
            assert!(generate::GEARS.contains(&j.gear));
            assert!(j.range_deg[0] >= -90.0 && j.range_deg[1] <= 90.0);
        }
    }
    // Lowest point of any geom at rest: FLOOR_OFFSET above the floor (z = 0).
    let mut lowest = torso.world_pos[2] - torso.geom.radius;
    for b in &m.bodies[1..] {
        let [from, to] = b.geom.fromto.unwrap();
        for p in [from, to] {
            lowest = lowest.min(b.world_pos[2] + p[2] - b.geom.radius);
        }
    }
    assert!(
        lowest >= generate::FLOOR_OFFSET - 1e-9,
        "{}: lowest {lowest}",
        m.file
    );
    assert!(
        lowest < generate::FLOOR_OFFSET + 0.011,
        "{}: lowest {lowest}",
        m.file
    );
}

/// Mirror pairs: same mass, same joints' ranges and gears, y-mirrored positions.
fn check_symmetry(m: &Morphology, pairs: &[[usize; 2]]) {
    let by_id = |id: usize| {
        m.bodies
            .iter()
            .find(|b| Morphology::limb_id(&b.name) == Some(id) && b.parent.is_some())
            .unwrap()
    };
    let mut paired = vec![false; m.bodies.len()];
    for &[a, b] in pairs {
        let (ba, bb) = (by_id(a), by_id(b));
        assert!((ba.mass - bb.mass).abs() < 1e-12);
        let (pa, pb) = (ba.world_pos, bb.world_pos);
        assert!(
            (pa[0] - pb[0]).abs() < 1e-12
                && (pa[1] + pb[1]).abs() < 1e-12
                && (pa[2] - pb[2]).abs() < 1e-12
        );
        assert_eq!(ba.joints.len(), bb.joints.len());
        for (ja, jb) in ba.joints.iter().zip(&bb.joints) {
            assert_eq!((ja.range_deg, ja.gear), (jb.range_deg, jb.gear));
        }
        for (i, body) in m.bodies.iter().enumerate() {
            if body.name == ba.name || body.name == bb.name {
                paired[i] = true;
            }
        }
    }
    // Unpaired limbs lie in the symmetry plane, so the centre of mass does too.
    for (i, b) in m.bodies.iter().enumerate().skip(1) {
        if !paired[i] {
            assert!(b.world_pos[1].abs() < 1e-12, "{} off the plane", b.name);
            let [_, to] = b.geom.fromto.unwrap();
            assert!(to[1].abs() < 1e-12, "{} points off the plane", b.name);
        }
    }
    let com_y: f64 = m
        .bodies
        .iter()
        .map(|b| b.mass * (b.world_pos[1] + b.ipos[1]))
        .sum::<f64>()
        / m.total_mass;
    assert!(com_y.abs() < 1e-9, "centre of mass y {com_y}");
}

#[test]
fn generated_robots_load_back_in_the_design_space() {
    let robots = generate::random_robots(40, 3).unwrap();
    let mut limb_counts = std::collections::BTreeSet::new();
    let mut with_pairs = 0;
    for r in &robots {
        let m = mjcf::parse(&r.xml, &r.name).unwrap();
        check_design_space(&m, &r.metadata);
        check_symmetry(&m, &r.metadata.symmetric_limbs);
        limb_counts.insert(m.num_limbs);
        with_pairs += usize::from(!r.metadata.symmetric_limbs.is_empty());
        // The design the file came from is recovered from the file alone.
        let d = Design::from_morphology(&m, None).unwrap();
        assert_eq!(
            d.symmetric_limbs(),
            r.metadata.symmetric_limbs,
            "{}",
            r.name
        );
    }
    assert!(limb_counts.len() >= 5, "limb counts drawn: {limb_counts:?}");
    assert!(
        with_pairs >= 20,
        "only {with_pairs} of 40 robots have mirror pairs"
    );
}

#[test]
fn cli_writes_metamorph_layout() {
    let dir = tmp("gen-layout");
    generate(&dir, 5, 3);
    for i in 0..3 {
        let xml = dir.join(format!("xml/gen-s5-{i:04}.xml"));
        let meta = dir.join(format!("metadata/gen-s5-{i:04}.json"));
        let m = mjcf::load(&xml).unwrap();
        let md: generate::Metadata =
            serde_json::from_str(&std::fs::read_to_string(meta).unwrap()).unwrap();
        check_design_space(&m, &md);
    }
    std::fs::remove_dir_all(dir).ok();
}

/// Tree identity: names, parents, joint names.
fn skeleton(m: &Morphology) -> Vec<(String, Option<usize>, Vec<String>)> {
    m.bodies
        .iter()
        .map(|b| {
            (
                b.name.clone(),
                b.parent,
                b.joints.iter().map(|j| j.name.clone()).collect(),
            )
        })
        .collect()
}

#[test]
fn variants_keep_the_tree_and_change_only_their_kind() {
    let base_robot = &generate::random_robots(8, 21).unwrap()[..];
    // A base with a few limbs, so kinematics has room to change.
    let base_robot = base_robot
        .iter()
        .max_by_key(|r| r.metadata.num_limbs)
        .unwrap();
    let dir = tmp("variants");
    let xml = dir.join("xml").join(format!("{}.xml", base_robot.name));
    generate::write_all(std::slice::from_ref(base_robot), &dir).unwrap();
    let base = mjcf::load(&xml).unwrap();

    let dyns = generate::variant_robots(&xml, VariantKind::Dynamic, 4, 1).unwrap();
    for v in &dyns {
        let m = mjcf::parse(&v.xml, &v.name).unwrap();
        assert_eq!(skeleton(&m), skeleton(&base));
        assert_eq!(v.metadata, base_robot.metadata);
        // Geometry identical to the byte.
        for (a, b) in m.bodies.iter().zip(&base.bodies) {
            assert_eq!(
                (a.world_pos, a.geom.fromto, a.geom.radius),
                (b.world_pos, b.geom.fromto, b.geom.radius)
            );
            for (ja, jb) in a.joints.iter().zip(&b.joints) {
                assert_eq!(
                    (ja.axis, ja.pos, ja.range_deg),
                    (jb.axis, jb.pos, jb.range_deg)
                );
            }
        }
        let changed = m.bodies.iter().zip(&base.bodies).any(|(a, b)| {
            a.geom.density != b.geom.density
                || a.joints.iter().zip(&b.joints).any(|(ja, jb)| {
                    (ja.gear, ja.damping, ja.armature) != (jb.gear, jb.damping, jb.armature)
                })
        });
        assert!(
            changed,
            "{}: a dynamic variant must change dynamics",
            v.name
        );
        check_symmetry(&m, &v.metadata.symmetric_limbs);
    }

    let kins = generate::variant_robots(&xml, VariantKind::Kinematic, 4, 1).unwrap();
    for v in &kins {
        let m = mjcf::parse(&v.xml, &v.name).unwrap();
        assert_eq!(skeleton(&m), skeleton(&base));
        for (a, b) in m.bodies.iter().zip(&base.bodies) {
            assert_eq!(a.geom.density, b.geom.density);
            for (ja, jb) in a.joints.iter().zip(&b.joints) {
                assert_eq!(
                    (ja.gear, ja.damping, ja.armature),
                    (jb.gear, jb.damping, jb.armature)
                );
            }
        }
        let changed = m.bodies.iter().zip(&base.bodies).any(|(a, b)| {
            a.geom.fromto != b.geom.fromto
                || a.joints
                    .iter()
                    .zip(&b.joints)
                    .any(|(ja, jb)| ja.range_deg != jb.range_deg)
        });
        assert!(
            changed,
            "{}: a kinematic variant must change kinematics",
            v.name
        );
        check_symmetry(&m, &v.metadata.symmetric_limbs);
        check_design_space(&m, &v.metadata);
    }
    // Deterministic too.
    let again = generate::variant_robots(&xml, VariantKind::Kinematic, 4, 1).unwrap();
    assert!(kins.iter().zip(&again).all(|(a, b)| a.xml == b.xml));
    let other = generate::variant_robots(&xml, VariantKind::Kinematic, 4, 2).unwrap();
    assert!(kins.iter().zip(&other).any(|(a, b)| a.xml != b.xml));
    std::fs::remove_dir_all(dir).ok();
}
