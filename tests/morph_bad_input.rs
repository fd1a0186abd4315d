//! Bad robot files: each gives an error naming the file and what is wrong,
//! a non-zero exit from the CLI, and nothing written.

use morphadapt::sim::mjcf;
use std::path::{Path, PathBuf};
use std::process::Command;

const GOOD: &str = r#"<mujoco model="unimal">
  <compiler angle="degree"/>
  <default>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120"/>
    </default>
    <default class="free">
      <joint limited="false" damping="0" armature="0" stiffness="0"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1"/>
  </default>
  <worldbody>
    <body name="torso/0" pos="0 0 0.5">
      <joint name="root" type="free" class="free"/>
      <geom name="torso/0" type="sphere" size="0.1" density="1000"/>
      <body name="limb/0" pos="0 0 -0.1">
        <joint name="limbx/0" type="hinge" class="normal_joint" range="-30 60" pos="0 0 0.05" axis="1 0 0"/>
        <geom name="limb/0" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="limbx/0" gear="150"/>
  </actuator>
</mujoco>
"#;

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("morphadapt-bad-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn write(name: &str, text: &str) -> PathBuf {
    let p = dir().join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// Loads `text` from a file called `name`; the error must name the file and say `what`.
fn refused(name: &str, text: &str, what: &str) {
    let p = write(name, text);
    let err = format!("{:#}", mjcf::load(&p).expect_err(name));
    assert!(
        err.contains(&p.display().to_string()),
        "{name}: no file name in: {err}"
    );
    assert!(err.contains(what), "{name}: expected '{what}' in: {err}");
}

fn edit(from: &str, to: &str) -> String {
    assert!(GOOD.contains(from), "test edit does not apply: {from}");
    GOOD.replace(from, to)
}

const LIMB_GEOM: &str =
    r#"<geom name="limb/0" fromto="0 0 0 0 0 -0.3" size="0.05" density="500"/>"#;

#[test]
fn the_good_file_loads() {
    let p = write("good.xml", GOOD);
    let m = mjcf::load(&p).unwrap();
    assert_eq!((m.num_limbs, m.dof), (1, 1));
}

#[test]
fn missing_and_malformed_files() {
    let missing = dir().join("no-such-robot.xml");
    let err = format!("{:#}", mjcf::load(&missing).unwrap_err());
    assert!(
        err.contains("no-such-robot.xml") && err.contains("cannot read"),
        "{err}"
    );
    refused("truncated.xml", &GOOD[..GOOD.len() / 2], "malformed XML");
    refused("empty.xml", "", "malformed XML");
    refused("not-mujoco.xml", "<robot/>", "expected <mujoco>");
    refused(
        "numbers.xml",
        &edit("pos=\"0 0 0.5\"", "pos=\"0 zero 0.5\""),
        "not a list of numbers",
    );
    refused(
        "short.xml",
        &edit("pos=\"0 0 0.5\"", "pos=\"0 0\""),
        "has 2 numbers, expected 3",
    );
}

#[test]
fn non_unimal_structures() {
    refused(
        "no-free.xml",
        &edit("<joint name=\"root\" type=\"free\" class=\"free\"/>", ""),
        "no free joint",
    );
    refused(
        "slide.xml",
        &edit(
            "name=\"limbx/0\" type=\"hinge\"",
            "name=\"limbx/0\" type=\"slide\"",
        ),
        "joint type 'slide'",
    );
    refused(
        "ball-torso.xml",
        &edit("name=\"root\" type=\"free\"", "name=\"root\" type=\"ball\""),
        "torso joint of type 'ball'",
    );
    let three = "<joint name=\"limbx/0\" type=\"hinge\" class=\"normal_joint\" range=\"-30 60\" pos=\"0 0 0.05\" axis=\"1 0 0\"/>";
    refused(
        "three-joints.xml",
        &edit(
            three,
            &format!(
                "{three}<joint name=\"a\" class=\"normal_joint\" axis=\"0 1 0\"/><joint name=\"b\" class=\"normal_joint\"/>"
            ),
        ),
        "3 joints on one limb, at most 2",
    );
    refused(
        "missing-joint.xml",
        &edit("<motor joint=\"limbx/0\"", "<motor joint=\"limbz/0\""),
        "motor names a missing joint 'limbz/0'",
    );
    refused(
        "sphere-limb.xml",
        &edit(
            "<geom name=\"limb/0\" fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\"",
            "<geom name=\"limb/0\" type=\"sphere\" size=\"0.05\"",
        ),
        "limb geom must be a capsule",
    );
    refused(
        "box-limb.xml",
        &edit(
            "<geom name=\"limb/0\" fromto",
            "<geom name=\"limb/0\" type=\"box\" fromto",
        ),
        "geom type 'box'",
    );
    refused(
        "no-fromto.xml",
        &edit(
            "fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\"",
            "size=\"0.05 0.1\"",
        ),
        "must be given by fromto",
    );
    refused(
        "two-torsos.xml",
        &edit(
            "  </worldbody>",
            "    <body name=\"other\"/>\n  </worldbody>",
        ),
        "2 top-level bodies",
    );
    refused(
        "unknown-class.xml",
        &edit(
            "class=\"normal_joint\" range=\"-30 60\"",
            "class=\"fancy_joint\" range=\"-30 60\"",
        ),
        "unknown default class 'fancy_joint'",
    );
    refused(
        "empty-range.xml",
        &edit("range=\"-30 60\"", "range=\"60 -30\""),
        "is empty",
    );
    refused(
        "two-motors.xml",
        &edit(
            "</actuator>",
            "<motor joint=\"limbx/0\" gear=\"100\"/></actuator>",
        ),
        "second motor",
    );
    refused(
        "position-actuator.xml",
        &edit(
            "<motor joint=\"limbx/0\" gear=\"150\"/>",
            "<position joint=\"limbx/0\"/>",
        ),
        "actuator type <position>",
    );
    // Thirteen bodies: the torso, limb/0 and a chain of eleven below it.
    let mut chain = String::new();
    for i in 1..=11 {
        chain += &format!(
            "<body name=\"limb/c{i}\" pos=\"0 0 -0.3\"><geom fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\"/>"
        );
    }
    chain += &"</body>".repeat(11);
    refused(
        "thirteen.xml",
        &edit(
            "<geom name=\"limb/0\" fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\" density=\"500\"/>",
            &format!("<geom name=\"limb/0\" fromto=\"0 0 0 0 0 -0.3\" size=\"0.05\" density=\"500\"/>{chain}"),
        ),
        "13 bodies, at most 12",
    );
}

/// Every limited range MuJoCo's compiler refuses (lower end not below the
/// upper one, while its flag is on), and the other values it refuses (each
/// checked against MuJoCo 4.0.1 but the two marked stricter).
#[test]
fn ranges_and_values_mujoco_refuses() {
    let motor = "<motor joint=\"limbx/0\" gear=\"150\"/>";
    let joint = "range=\"-30 60\" pos=\"0 0 0.05\"";
    let with_motor = |attrs: &str| {
        edit(
            motor,
            &format!("<motor joint=\"limbx/0\" gear=\"150\" {attrs}/>"),
        )
    };
    let with_joint = |attrs: &str| edit(joint, &format!("{joint} {attrs}"));
    let cases: Vec<(&str, String, &[&str])> = vec![
        (
            "ctrl-inverted.xml",
            with_motor("ctrlrange=\"1 -1\" ctrllimited=\"true\""),
            &["<motor> (line 23)", "motor ctrlrange [1, -1] is empty"],
        ),
        (
            "ctrl-empty.xml",
            with_motor("ctrlrange=\"0.5 0.5\" ctrllimited=\"true\""),
            &["motor ctrlrange [0.5, 0.5] is empty"],
        ),
        (
            "ctrl-no-range.xml",
            with_motor("ctrllimited=\"true\""),
            &["ctrllimited is true but no ctrlrange is given"],
        ),
        (
            // a written range switches an unwritten flag on (autolimits);
            // MuJoCo takes a backwards one as no limit, refused here
            "ctrl-auto.xml",
            with_motor("ctrlrange=\"1 -1\""),
            &["motor ctrlrange [1, -1] is empty"],
        ),
        (
            "ctrl-class.xml",
            edit(
                "<geom type=\"capsule\"",
                "<motor ctrlrange=\"1 -1\" ctrllimited=\"true\"/>\n    <geom type=\"capsule\"",
            ),
            &["<motor> (line 24)", "ctrlrange comes from its default class"],
        ),
        (
            "ctrl-flag.xml",
            with_motor("ctrlrange=\"-1 1\" ctrllimited=\"yes\""),
            &["ctrllimited=\"yes\" is not true, false or auto"],
        ),
        (
            "force-inverted.xml",
            with_motor("forcerange=\"100 -100\" forcelimited=\"true\""),
            &["<motor>", "motor forcerange [100, -100] is empty"],
        ),
        (
            "actfrc-inverted.xml",
            with_joint("actuatorfrcrange=\"5 -5\" actuatorfrclimited=\"true\""),
            &["<joint name=\"limbx/0\">", "joint actuatorfrcrange [5, -5] is empty"],
        ),
        (
            "range-no-limited.xml",
            edit("<compiler angle=\"degree\"/>", "<compiler angle=\"degree\" autolimits=\"false\"/>")
                .replace("limited=\"true\" range=\"-120 120\"", "range=\"-120 120\""),
            &["<joint name=\"limbx/0\">", "range is given without limited", "autolimits"],
        ),
        (
            "condim.xml",
            edit("condim=\"3\"", "condim=\"2\""),
            &["<geom name=\"torso/0\">", "condim 2 is not 1, 3, 4 or 6"],
        ),
        (
            "condim-float.xml",
            edit("condim=\"3\"", "condim=\"3.0\""),
            &["<geom> (line 10)", "condim=\"3.0\" is not an integer"],
        ),
        (
            "light-body.xml",
            edit("size=\"0.05\" density=\"500\"", "size=\"1e-5\" density=\"500\""),
            &["<body name=\"limb/0\">", "body inertia", "at least 1e-15"],
        ),
        (
            // MuJoCo loads this torso's infinite mass; refused here
            "overflowing-mass.xml",
            edit("size=\"0.1\" density=\"1000\"", "size=\"1e300\" density=\"1000\""),
            &["<body name=\"torso/0\">", "must be finite"],
        ),
        (
            "fromto-close.xml",
            edit("fromto=\"0 0 0 0 0 -0.3\"", "fromto=\"0 0 0 0 0 -1e-8\""),
            &["<geom name=\"limb/0\">", "fromto has its two ends together"],
        ),
        (
            "fromto-and-pos.xml",
            edit("fromto=\"0 0 0 0 0 -0.3\"", "fromto=\"0 0 0 0 0 -0.3\" pos=\"0 0 0.1\""),
            &["<geom name=\"limb/0\">", "both pos and fromto"],
        ),
        (
            "axis-short.xml",
            edit("axis=\"1 0 0\"", "axis=\"1e-8 0 0\""),
            &["<joint name=\"limbx/0\">", "joint axis [1e-8, 0.0, 0.0] cannot be normalised"],
        ),
        (
            "too-large.xml",
            edit("gear=\"150\"", "gear=\"1e309\""),
            &["<motor> (line 23)", "gear=\"1e309\" holds a number too large for a double"],
        ),
        (
            "site-size.xml",
            edit(LIMB_GEOM, &format!("{LIMB_GEOM}<site name=\"touch\" type=\"box\" size=\"0.05 -1 1\"/>")),
            &["<site name=\"touch\">", "site size 1 (-1) must be positive for a box site"],
        ),
        (
            "texture.xml",
            edit(
                "<worldbody>",
                "<asset><texture name=\"grid\" type=\"2d\" builtin=\"checker\" width=\"300\" height=\"0\"/></asset>\n  <worldbody>",
            ),
            &["<texture name=\"grid\">", "a builtin texture needs height > 0"],
        ),
        (
            "rgba.xml",
            edit("density=\"500\"", "density=\"500\" rgba=\"1 1 1e39 1\""),
            &["<geom name=\"limb/0\">", "too large for a float"],
        ),
    ];
    for (name, text, needles) in cases {
        for n in needles {
            refused(name, &text, n);
        }
    }
}

/// What MuJoCo loads, the loader loads: a range that is off, increasing
/// ranges with their flags written or not, the free joint's (MuJoCo never
/// limits it), and values only the renderer reads.
#[test]
fn ranges_mujoco_accepts_still_load() {
    let motor = "<motor joint=\"limbx/0\" gear=\"150\"/>";
    for (name, text) in [
        (
            "ctrl-off.xml",
            edit(motor, "<motor joint=\"limbx/0\" gear=\"150\" ctrlrange=\"1 -1\" ctrllimited=\"false\" forcerange=\"1 -1\"  forcelimited=\"false\"/>"),
        ),
        (
            "ctrl-on.xml",
            edit(motor, "<motor joint=\"limbx/0\" gear=\"150\" ctrlrange=\"-1 1\" forcerange=\"-100 100\" forcelimited=\"auto\"/>"),
        ),
        (
            "free.xml",
            edit("class=\"free\"/>", "class=\"free\" range=\"1 -1\" limited=\"true\" actuatorfrcrange=\"1 -1\" actuatorfrclimited=\"true\"/>"),
        ),
        (
            "joint-force.xml",
            edit("axis=\"1 0 0\"", "axis=\"1 0 0\" actuatorfrcrange=\"-5 5\""),
        ),
        (
            "autolimits.xml",
            edit("<compiler angle=\"degree\"/>", "<compiler angle=\"degree\" autolimits=\"false\"/>"),
        ),
        (
            "render.xml",
            edit(
                "<worldbody>",
                "<visual><map znear=\"0.01\"/><quality shadowsize=\"-1\"/></visual><asset><texture name=\"s\" type=\"skybox\" builtin=\"flat\" width=\"8\" height=\"0\"/></asset>\n  <worldbody><light pos=\"1e300 0 0\" diffuse=\"3e38 1 1\"/>",
            ),
        ),
        ("condims.xml", edit("condim=\"3\"", "condim=\" +6 \"")),
    ] {
        let p = write(name, &text);
        if let Err(e) = mjcf::load(&p) {
            panic!("{name}: {e:#}");
        }
    }
}

fn run(args: &[&str], extra: &[&Path]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_morphadapt"))
        .args(args)
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn cli_exits_non_zero_and_writes_nothing() {
    let bad = write("cli-slide.xml", &edit("type=\"hinge\"", "type=\"slide\""));
    let good = write("cli-good.xml", GOOD);

    // inspect: one bad file among good ones fails the whole command.
    let out = run(&["morph", "inspect", "--json"], &[&good, &bad]);
    assert!(!out.status.success());
    assert!(out.stdout.is_empty(), "nothing printed on failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("cli-slide.xml") && err.contains("joint type 'slide'"),
        "{err}"
    );

    // generate --variants of a bad or missing file: error, no output directory.
    let out_dir = dir().join("never-written");
    let o = out_dir.to_str().unwrap();
    for of in [bad.clone(), dir().join("absent.xml")] {
        let out = run(
            &[
                "morph",
                "generate",
                "--count",
                "2",
                "--seed",
                "1",
                "--out",
                o,
                "--variants",
                "dynamic",
                "--of",
            ],
            &[&of],
        );
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&of.file_name().unwrap().to_string_lossy().into_owned()),
            "{err}"
        );
        assert!(!out_dir.exists(), "nothing may be written");
    }
}
