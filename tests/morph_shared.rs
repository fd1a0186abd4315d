//! Metamorph's 200 UNIMAL robots (../shared/unimal, beside the checkout; CI
//! has it): every one loads with the metadata's dof and num_limbs, its design
//! is recovered (mirror pairs found geometrically equal the metadata's), and
//! writing the recovered design back gives the same compiled robot. The
//! values themselves are checked against MuJoCo by
//! scripts/check_inspect_mujoco.py.

use morphadapt::sim::generate::{self, Design, VariantKind};
use morphadapt::sim::mjcf;
use std::path::PathBuf;

fn shared_dir() -> Option<PathBuf> {
    let here = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [
        here.join("../shared/unimal"),
        PathBuf::from("/work/shared/unimal"),
    ]
    .into_iter()
    .find(|p| p.join("train/xml").is_dir())
}

fn robot_files(root: &std::path::Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for split in ["train", "holdout"] {
        let dir = root.join(split).join("xml");
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for e in entries {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "xml") {
                files.push(p);
            }
        }
    }
    files.sort();
    files
}

#[test]
fn all_shared_robots_load_and_round_trip() {
    let Some(root) = shared_dir() else {
        eprintln!("no ../shared/unimal beside the checkout: nothing to check here");
        return;
    };
    let files = robot_files(&root);
    assert_eq!(files.len(), 200, "train + holdout in {}", root.display());
    let mut geometric_mirrors_agree = 0;
    for f in &files {
        let m = mjcf::load(f).unwrap();
        let md = generate::read_metadata_beside(f)
            .unwrap()
            .unwrap_or_else(|| panic!("no metadata for {}", f.display()));
        assert_eq!(m.dof, md.dof, "{}", f.display());
        assert_eq!(m.num_limbs, md.num_limbs, "{}", f.display());
        assert!(m.bodies.len() <= 12);

        let design = Design::from_morphology(&m, Some(&md.symmetric_limbs)).unwrap();
        assert_eq!(design.symmetric_limbs(), {
            let mut s: Vec<[usize; 2]> = md
                .symmetric_limbs
                .iter()
                .map(|[a, b]| [*a.min(b), *a.max(b)])
                .collect();
            s.sort();
            s
        });
        if Design::from_morphology(&m, None).unwrap().symmetric_limbs() == design.symmetric_limbs()
        {
            geometric_mirrors_agree += 1;
        }
        // Round trip: the rewritten file compiles to the same robot.
        let back = mjcf::parse(&design.to_xml(), "round-trip").unwrap();
        for (x, y) in back.bodies.iter().zip(&m.bodies) {
            assert_eq!(x, y, "{}: body {}", f.display(), y.name);
        }
        assert_eq!(back.bodies.len(), m.bodies.len());
        assert_eq!((back.dof, back.total_mass), (m.dof, m.total_mass));
    }
    assert_eq!(
        geometric_mirrors_agree,
        files.len(),
        "mirror pairs found from geometry alone"
    );
}

#[test]
fn variants_of_a_shared_robot() {
    let Some(root) = shared_dir() else {
        eprintln!("no ../shared/unimal beside the checkout: nothing to check here");
        return;
    };
    let f = robot_files(&root)
        .into_iter()
        .max_by_key(|f| mjcf::load(f).unwrap().num_limbs)
        .unwrap();
    let base = mjcf::load(&f).unwrap();
    for kind in [VariantKind::Kinematic, VariantKind::Dynamic] {
        let vs = generate::variant_robots(&f, kind, 3, 9).unwrap();
        for v in vs {
            let m = mjcf::parse(&v.xml, &v.name).unwrap();
            assert_eq!(m.num_limbs, base.num_limbs);
            assert_eq!(m.dof, base.dof);
            let names = |m: &morphadapt::sim::morphology::Morphology| {
                m.bodies
                    .iter()
                    .map(|b| (b.name.clone(), b.parent))
                    .collect::<Vec<_>>()
            };
            assert_eq!(names(&m), names(&base));
            assert_ne!(m.bodies, base.bodies, "{kind:?} variant must differ");
        }
    }
}
