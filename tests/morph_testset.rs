//! `morph testset`: six robots, four held-out ones with different limb trees
//! and two variants made exactly as `morph generate --variants` makes them;
//! deterministic; refuses a non-empty OUT and a holdout without four limb
//! trees, writing nothing.

use morphadapt::sim::mjcf;
use morphadapt::sim::testset::{limb_tree, TestSet};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-ts-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    d
}

fn bin(args: &[&str], paths: &[(&str, &Path)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_morphadapt"));
    c.args(args);
    for (flag, p) in paths {
        c.arg(flag).arg(p);
    }
    c.output().unwrap()
}

/// Generated robots standing in for a held-out directory.
fn holdout(name: &str, count: usize, seed: u64) -> PathBuf {
    let d = tmp(name);
    let o = bin(
        &[
            "morph",
            "generate",
            "--count",
            &count.to_string(),
            "--seed",
            &seed.to_string(),
        ],
        &[("--out", &d)],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    d
}

fn testset(h: &Path, out: &Path, seed: u64) -> Output {
    bin(
        &["morph", "testset", "--seed", &seed.to_string()],
        &[("--holdout", h), ("--out", out)],
    )
}

/// Every file under `dir` (relative path → bytes).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// `out`'s test set, its paths resolved (they are stored relative to `out`).
fn read_set(out: &Path) -> TestSet {
    let raw: TestSet =
        serde_json::from_slice(&std::fs::read(out.join("testset.json")).unwrap()).unwrap();
    assert!(raw.holdout.is_relative(), "{}", raw.holdout.display());
    assert!(raw.robots.iter().all(|r| r.source.is_relative()));
    let mut set = TestSet::load(out).unwrap();
    set.holdout = set.holdout.canonicalize().unwrap();
    set.train = set.train.map(|t| t.canonicalize().unwrap());
    for r in &mut set.robots {
        r.source = r.source.canonicalize().unwrap();
    }
    set
}

/// Checks the six robots of a test set written to `out` from `h`.
fn check_set(h: &Path, out: &Path, seed: u64) -> TestSet {
    let set = read_set(out);
    let h = &h.canonicalize().unwrap();
    assert_eq!(&set.holdout, h);
    assert_eq!(set.seed, seed);
    let f = files(out);
    let mut want: Vec<String> = (1..=6)
        .flat_map(|n| [format!("xml/{n}.xml"), format!("metadata/{n}.json")])
        .collect();
    want.push("testset.json".into());
    want.sort();
    assert_eq!(f.keys().cloned().collect::<Vec<_>>(), want);
    assert_eq!(
        set.robots.iter().map(|r| r.number).collect::<Vec<_>>(),
        vec![1, 2, 3, 4, 5, 6]
    );
    let morphs: Vec<_> = (1..=6)
        .map(|n| mjcf::load(&out.join(format!("xml/{n}.xml"))).unwrap())
        .collect();
    // 1-4: held-out robots, byte for byte, with four different limb trees
    let mut trees = Vec::new();
    for r in &set.robots[..4] {
        assert_eq!(r.kind, "held_out");
        assert_eq!(r.variant_of, None);
        assert_eq!(f[&r.file], std::fs::read(&r.source).unwrap());
        assert!(r.source.starts_with(h), "{}", r.source.display());
        let tree = limb_tree(&morphs[r.number - 1]);
        assert_eq!(tree, r.limb_tree);
        assert!(!trees.contains(&tree), "limb tree {tree} twice");
        trees.push(tree);
    }
    // 5 kinematic, 6 dynamic: of two different held-out robots, keeping their
    // limb trees, and exactly the generator's variant
    let (k, d) = (&set.robots[4], &set.robots[5]);
    assert_eq!((k.kind.as_str(), d.kind.as_str()), ("kinematic", "dynamic"));
    let (kb, db) = (k.variant_of.unwrap(), d.variant_of.unwrap());
    assert_ne!(kb, db);
    for (r, base, kind) in [(k, kb, "kinematic"), (d, db, "dynamic")] {
        assert!((1..=4).contains(&base));
        assert_eq!(r.source, set.robots[base - 1].source);
        assert_eq!(limb_tree(&morphs[r.number - 1]), trees[base - 1]);
        assert_ne!(
            f[&r.file],
            f[&set.robots[base - 1].file],
            "a variant differs"
        );
        let g = tmp(&format!("gen-{kind}-{seed}"));
        let o = bin(
            &[
                "morph",
                "generate",
                "--count",
                "1",
                "--seed",
                &seed.to_string(),
                "--variants",
                kind,
            ],
            &[("--of", &r.source), ("--out", &g)],
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let gen = files(&g);
        let xml = gen.iter().find(|(k, _)| k.starts_with("xml/")).unwrap().1;
        assert_eq!(
            &f[&r.file], xml,
            "robot {} is `morph generate --variants {kind}`",
            r.number
        );
        std::fs::remove_dir_all(&g).ok();
    }
    // kinematic: other lengths/angles/ranges, same dynamics; dynamic: the reverse
    let kbm = &morphs[kb - 1];
    let km = &morphs[4];
    assert_eq!(km.num_limbs, kbm.num_limbs);
    let dbm = &morphs[db - 1];
    let dm = &morphs[5];
    let geo = |m: &morphadapt::sim::morphology::Morphology| {
        m.bodies.iter().map(|b| b.geom.fromto).collect::<Vec<_>>()
    };
    assert_eq!(geo(dm), geo(dbm), "a dynamic variant keeps the geometry");
    set
}

#[test]
fn six_robots_deterministic_and_seeded() {
    let h = holdout("hold", 16, 21);
    let (a, b) = (tmp("a"), tmp("b"));
    let o = testset(&h, &a, 5);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sa = check_set(&h, &a, 5);
    let o = testset(&h, &b, 5);
    assert!(o.status.success());
    assert_eq!(files(&a), files(&b), "same seed, same bytes");
    // other seeds choose other robots (at least one of these does)
    let mut differs = false;
    for seed in [6, 7, 8] {
        let c = tmp(&format!("c{seed}"));
        assert!(testset(&h, &c, seed).status.success());
        let sc = check_set(&h, &c, seed);
        differs |= sc
            .robots
            .iter()
            .map(|r| &r.source)
            .ne(sa.robots.iter().map(|r| &r.source));
        std::fs::remove_dir_all(&c).ok();
    }
    assert!(differs);
    // an existing empty OUT is fine
    let e = tmp("empty");
    std::fs::create_dir_all(&e).unwrap();
    assert!(testset(&h, &e, 5).status.success());
    assert_eq!(files(&e), files(&a));
    for d in [&h, &a, &b, &e] {
        std::fs::remove_dir_all(d).ok();
    }
}

#[test]
fn refusals_write_nothing() {
    let h = holdout("hold-r", 8, 3);
    // a non-empty OUT is refused and left as it was
    let out = tmp("full");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("keep.txt"), "mine").unwrap();
    let o = testset(&h, &out, 1);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&out.display().to_string()) && err.contains("not an empty directory"),
        "{err}"
    );
    assert_eq!(files(&out).len(), 1);

    // four copies of one robot have one limb tree
    let same = tmp("same");
    std::fs::create_dir_all(same.join("xml")).unwrap();
    let one = std::fs::read_dir(h.join("xml"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    for i in 0..5 {
        std::fs::copy(&one, same.join(format!("xml/{i}.xml"))).unwrap();
    }
    let out2 = tmp("never");
    let o = testset(&same, &out2, 1);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("1 different limb trees") && err.contains(&same.display().to_string()),
        "{err}"
    );
    assert!(!out2.exists());

    // a bad robot in the holdout: its name in the error, nothing written
    std::fs::write(same.join("xml/9.xml"), "<robot/>").unwrap();
    let o = testset(&same, &out2, 1);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("9.xml") && err.contains("expected <mujoco>"),
        "{err}"
    );
    assert!(!out2.exists());
    let parent = out2.parent().unwrap();
    let stray = std::fs::read_dir(parent)
        .unwrap()
        .flatten()
        .any(|e| e.file_name().to_string_lossy().contains("ts-never") && e.path() != out2);
    assert!(!stray, "no staging directory left behind");
    for d in [&h, &out, &same] {
        std::fs::remove_dir_all(d).ok();
    }
}

/// Metamorph's held-out robots, when ../shared is beside the checkout.
#[test]
fn from_the_shared_holdout_when_present() {
    let h = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/unimal/holdout");
    if !h.join("xml").is_dir() {
        eprintln!("skipped: {} is absent", h.display());
        return;
    }
    let out = tmp("shared");
    let o = testset(&h, &out, 0);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let set = check_set(&h, &out, 0);
    // held-out metadata is copied as it is
    for r in &set.robots[..4] {
        let stem = r.source.file_stem().unwrap();
        let md = h.join("metadata").join(stem).with_extension("json");
        assert_eq!(
            std::fs::read(out.join(&r.metadata)).unwrap(),
            std::fs::read(md).unwrap()
        );
    }
    std::fs::remove_dir_all(&out).ok();
}

fn near_testset(mutants: &Path, train: &Path, out: &Path, seed: u64) -> Output {
    bin(
        &["morph", "testset", "--seed", &seed.to_string()],
        &[("--near", mutants), ("--train", train), ("--out", out)],
    )
}

/// Copies robot `src` (xml and metadata) of `from` into `to` as `name`.
fn copy_robot(from: &Path, src: &str, to: &Path, name: &str) {
    for (sub, ext) in [("xml", "xml"), ("metadata", "json")] {
        std::fs::create_dir_all(to.join(sub)).unwrap();
        std::fs::copy(
            from.join(sub).join(format!("{src}.{ext}")),
            to.join(sub).join(format!("{name}.{ext}")),
        )
        .unwrap();
    }
}

fn stems(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir.join("xml"))
        .unwrap()
        .map(|e| {
            e.unwrap()
                .path()
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect();
    v.sort();
    v
}

/// The near set: mutants of four different training robots, none with a
/// training robot's limb tree; deterministic; the same checks as far.
#[test]
fn near_set_from_mutants_of_different_parents() {
    let train = holdout("near-train", 6, 40);
    let other = holdout("near-other", 12, 41);
    let parents = stems(&train);
    // two "mutants" per parent: other designs named PARENT-mutate-K, and
    // for the first parent a copy of a training robot, whose tree is a
    // training robot's and must never be drawn
    let pool = tmp("near-pool");
    for (i, o) in stems(&other).iter().enumerate() {
        copy_robot(
            &other,
            o,
            &pool,
            &format!("{}-mutate-{}", parents[i % 6], i / 6 + 1),
        );
    }
    copy_robot(
        &train,
        &parents[1],
        &pool,
        &format!("{}-mutate-0", parents[0]),
    );
    let (a, b) = (tmp("near-a"), tmp("near-b"));
    let o = near_testset(&pool, &train, &a, 3);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let set = check_set(&pool, &a, 3);
    assert_eq!(set.set, "near");
    assert_eq!(set.train, Some(train.canonicalize().unwrap()));
    let train_trees: Vec<String> = parents
        .iter()
        .map(|p| limb_tree(&mjcf::load(&train.join(format!("xml/{p}.xml"))).unwrap()))
        .collect();
    let mut seen = Vec::new();
    for r in &set.robots[..4] {
        let parent = r.parent.clone().unwrap();
        let stem = r.source.file_stem().unwrap().to_string_lossy().into_owned();
        assert!(stem.starts_with(&format!("{parent}-mutate-")), "{stem}");
        assert!(!seen.contains(&parent), "parent {parent} twice");
        assert!(
            !train_trees.contains(&r.limb_tree),
            "{stem} has a training tree"
        );
        seen.push(parent);
    }
    for r in &set.robots[4..] {
        assert_eq!(r.parent, set.robots[r.variant_of.unwrap() - 1].parent);
    }
    assert!(near_testset(&pool, &train, &b, 3).status.success());
    assert_eq!(files(&a), files(&b), "same seed, same bytes");

    // a pool file that is not PARENT-mutate-K, or whose parent is not a
    // training robot, is refused naming it, and nothing is written
    let c = tmp("near-c");
    copy_robot(&other, &stems(&other)[0], &pool, "stray");
    let o = near_testset(&pool, &train, &c, 3);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("stray.xml") && err.contains("PARENT-mutate-K"),
        "{err}"
    );
    std::fs::rename(
        pool.join("xml/stray.xml"),
        pool.join("xml/nobody-mutate-0.xml"),
    )
    .unwrap();
    let o = near_testset(&pool, &train, &c, 3);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("nobody-mutate-0.xml") && err.contains("not among the training robots"),
        "{err}"
    );
    assert!(!c.exists());
    for d in [&train, &other, &pool, &a, &b] {
        std::fs::remove_dir_all(d).ok();
    }
}
