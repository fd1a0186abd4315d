//! `morphadapt demo` end to end, cut to one training iteration: generated
//! robots that pass the viability test, a run directory, and both
//! evaluations over them.

use morphadapt::demo::scratch::{demo, DemoOptions};
use morphadapt::device::DeviceArg;
use morphadapt::exp::quick::{viable, DEMO_ROBOT_SEED, MIN_LIMBS};
use morphadapt::sim::generate;

#[test]
fn viability_rejects_designs_that_fall() {
    // generated robot 0 of the demo's seed falls over at rest within 60 steps
    let d = std::env::temp_dir().join(format!("morphadapt-viable-test-{}", std::process::id()));
    let g = generate::random_robots(1, DEMO_ROBOT_SEED).unwrap();
    let f = generate::write_all(&g, &d).unwrap();
    assert!(!viable(&f[0]).unwrap());
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn demo_runs_end_to_end() {
    let d = std::env::temp_dir().join(format!("morphadapt-demo-test-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let r = demo(&DemoOptions {
        out: Some(d.clone()),
        device: DeviceArg::Cpu,
        iterations: Some(1),
        robots: None,
    })
    .unwrap();
    let robots: Vec<_> = std::fs::read_dir(d.join("robots/xml"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(robots.len(), 3);
    for f in &robots {
        // the kept designs pass the test again, and have enough limbs
        assert!(viable(f).unwrap(), "{}", f.display());
        let stem = f.file_stem().unwrap().to_str().unwrap();
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(d.join(format!("robots/metadata/{stem}.json"))).unwrap(),
        )
        .unwrap();
        assert!(meta["num_limbs"].as_u64().unwrap() as usize >= MIN_LIMBS);
    }
    for rep in [&r.untrained, &r.trained] {
        assert_eq!(rep.robots.len(), 3);
        assert!(rep
            .robots
            .iter()
            .all(|x| x.episodes == 4 && x.mean_return.is_finite()));
    }
    assert!(d.join("run/checkpoints/final.safetensors").exists());
    assert_eq!(
        morphadapt::exp::metrics::read_rows(&d.join("run/metrics.jsonl"))
            .unwrap()
            .len(),
        1
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn demo_takes_viable_robots_from_a_directory() {
    let d = std::env::temp_dir().join(format!("morphadapt-demo-dir-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    // three designs that fall (0, 1, 2) and the three viable ones the
    // generated demo keeps (0047, 0161, 0162), in one directory
    let pick: Vec<_> = [0, 1, 2, 47, 161, 162]
        .iter()
        .map(|&i| generate::random_robot(i, DEMO_ROBOT_SEED).unwrap())
        .collect();
    generate::write_all(&pick, &d.join("from")).unwrap();

    let err = morphadapt::exp::quick::viable_robots_from(4, &d.join("from"), &d.join("few"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("only 3 of its 6 robots"), "{err}");

    let r = demo(&DemoOptions {
        out: Some(d.join("out")),
        device: DeviceArg::Cpu,
        iterations: Some(1),
        robots: Some(d.join("from")),
    })
    .unwrap();
    let names: Vec<_> = r.trained.robots.iter().map(|x| x.robot.as_str()).collect();
    assert_eq!(names, ["gen-s7-0047", "gen-s7-0161", "gen-s7-0162"]);
    std::fs::remove_dir_all(&d).ok();
}
