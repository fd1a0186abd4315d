//! Padding invariance: what sits in padded limb slots (features, hfield is
//! per robot) changes neither mu on the real limbs' slots nor val.

mod model_common;
use model_common::{batch, tiny_cfg, upload, widen_decoders};
use morphadapt::device::Backend;
use morphadapt::model::{ActorCritic, Task};
use morphadapt::reference::CpuBackend;

#[test]
fn padded_limb_features_do_not_matter() {
    let b = CpuBackend::new();
    for task in [Task::Flat, Task::Variable] {
        let cfg = tiny_cfg(task);
        let mut m = ActorCritic::new(&b, cfg.clone(), 2).unwrap();
        widen_decoders(&b, &mut m, 5);
        let hb = batch(&cfg, 1);
        let mut hb2 = hb.clone();
        let (l, f) = (cfg.max_limbs, cfg.limb_obs);
        let mut changed = 0;
        for i in 0..hb.bsz {
            for j in 0..l {
                if hb.obs_mask[i * l + j] != 0.0 {
                    for v in &mut hb2.proprio[(i * l + j) * f..(i * l + j + 1) * f] {
                        *v = 100.0 - *v * 7.0;
                        changed += 1;
                    }
                }
            }
        }
        assert!(changed > 0);
        let (d1, d2) = (upload(&b, &cfg, &hb), upload(&b, &cfg, &hb2));
        let (mu1, v1) = m.act(&b, &d1.obs());
        let (mu2, v2) = m.act(&b, &d2.obs());
        let (mu1, mu2) = (b.download(&mu1), b.download(&mu2));
        let k = cfg.act_per_limb;
        for i in 0..hb.bsz {
            for j in 0..l {
                if hb.obs_mask[i * l + j] == 0.0 {
                    for a in 0..k {
                        let s = (i * l + j) * k + a;
                        assert_eq!(mu1[s], mu2[s], "{task:?} sample {i} limb {j}");
                    }
                }
            }
        }
        assert_eq!(b.download(&v1), b.download(&v2), "{task:?} val");
        // Real features do matter (the test can fail).
        let mut hb3 = hb.clone();
        hb3.proprio[0] += 1.0;
        let (mu3, _) = m.act(&b, &upload(&b, &cfg, &hb3).obs());
        assert_ne!(b.download(&mu3)[0], mu1[0]);
    }
}
