//! `morphadapt demo` end to end, cut to one training iteration: generated
//! robots that stand, a run directory, and both evaluations over them.

use morphadapt::device::DeviceArg;
use morphadapt::exp::demo::{demo, DemoOptions};

#[test]
fn demo_runs_end_to_end() {
    let d = std::env::temp_dir().join(format!("morphadapt-demo-test-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    let r = demo(&DemoOptions {
        out: Some(d.clone()),
        device: DeviceArg::Cpu,
        iterations: Some(1),
    })
    .unwrap();
    let robots = std::fs::read_dir(d.join("robots/xml")).unwrap().count();
    assert_eq!(robots, 3);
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
