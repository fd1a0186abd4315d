//! The shipped bases (`assets/bases/*/`, made by `scripts/train_base.sh`):
//! the demo's default base is among them; each loads, has at least 3 encoder
//! layers, its `base.json` names the config it was trained with (the same
//! config as in the checkpoint's own metadata) and its zero-shot figures,
//! and one forward gives finite actions and values of the right shape.

mod model_common;
use model_common::{batch, upload};
use morphadapt::demo::transfer::SHIPPED_BASE;
use morphadapt::device::Backend;
use morphadapt::exp::config::Config;
use morphadapt::model::ActorCritic;
use morphadapt::reference::CpuBackend;
use std::path::{Path, PathBuf};

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Every directory under assets/bases with a base.safetensors.
fn shipped() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join("assets/bases"))
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.join("base.safetensors").is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

#[test]
fn the_demo_base_ships() {
    assert!(
        root().join(SHIPPED_BASE).is_file(),
        "{SHIPPED_BASE} is missing: `scripts/train_base.sh 1` makes it"
    );
}

#[test]
fn each_shipped_base_loads_names_its_config_and_runs_a_forward() {
    let b = CpuBackend::new();
    let dirs = shipped();
    assert!(!dirs.is_empty(), "no base under assets/bases");
    for d in dirs {
        let name = d.display().to_string();
        let meta: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d.join("base.json")).unwrap())
                .unwrap_or_else(|e| panic!("{name}/base.json: {e}"));
        let cfg_file = d.join(meta["config"].as_str().expect("base.json: config"));
        let cfg = Config::load(&cfg_file).unwrap();
        assert!(
            root()
                .join(meta["config_source"].as_str().unwrap())
                .is_file(),
            "{name}: config_source {} is not in the repository",
            meta["config_source"]
        );
        assert!(meta["command"].as_str().unwrap().contains("pretrain"));
        let zs = &meta["zero_shot"];
        assert_eq!(zs["per_robot"].as_object().unwrap().len(), 6, "{name}");
        assert!(zs["mean_return"].as_f64().unwrap().is_finite());

        let (m, ck) = ActorCritic::<CpuBackend>::load(&b, &d.join("base.safetensors")).unwrap();
        let own = Config::parse(ck.meta("morphadapt.config").unwrap(), &name).unwrap();
        assert_eq!(
            own, cfg,
            "{name}: config.toml differs from the checkpoint's"
        );
        let mc = m.config().clone();
        assert!(mc.layers >= 3, "{name}: {} layers", mc.layers);
        assert_eq!(mc.d_model, cfg.model.d_model);
        assert_eq!(ck.meta("morphadapt.task"), Some("flat"));

        let hb = batch(&mc, 5);
        let dev = upload(&b, &mc, &hb);
        let (mu, v) = m.act(&b, &dev.obs());
        let (mu, v) = (b.download(&mu), b.download(&v));
        assert_eq!(mu.len(), hb.bsz * mc.num_actions(), "{name}");
        assert!(!v.is_empty());
        assert!(
            mu.iter().chain(&v).all(|x| x.is_finite()),
            "{name}: non-finite output"
        );
    }
}
