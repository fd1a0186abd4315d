//! What MuJoCo's compiler refuses in the parts of a robot file that the
//! simulator does not use: numbers too large for their type (a double, or
//! a float for colours and rendering) and malformed integers in any
//! attribute, zero quaternions, sites, cameras, lights, builtin textures,
//! `<size>` and `<visual><map>`. None of these changes the
//! physics, but a file MuJoCo refuses is refused here as well. The rules
//! cover what UNIMAL files carry, measured on MuJoCo 4.0.1
//! (`scripts/mjcf_differential_mujoco.py`).

use super::morphology::{normvec, MJ_EPS};
use anyhow::{bail, Result};
use roxmltree::Node;

/// `<body name="limb/3"> (line 12)`: how errors point at an element
/// (here and in `mjcf`).
pub(super) fn here(node: Node) -> String {
    let pos = node.document().text_pos_at(node.range().start);
    match node.attribute("name") {
        Some(n) => format!(
            "<{} name=\"{n}\"> (line {})",
            node.tag_name().name(),
            pos.row
        ),
        None => format!("<{}> (line {})", node.tag_name().name(), pos.row),
    }
}

/// Attributes that hold names or keywords, never numbers.
const TEXT_ATTRS: &[&str] = &[
    "name",
    "class",
    "childclass",
    "model",
    "joint",
    "body",
    "body1",
    "body2",
    "site",
    "material",
    "texture",
    "mesh",
    "hfield",
    "file",
    "type",
    "builtin",
    "mark",
    "prefix",
    "target",
];

/// Attributes MuJoCo reads as one integer: anything else ("3.0", "1e3",
/// "nan") is its "bad format".
const INT_ATTRS: &[(&str, &[&str])] = &[
    (
        "geom",
        &["condim", "contype", "conaffinity", "group", "priority"],
    ),
    ("site", &["group"]),
    ("joint", &["group"]),
    ("motor", &["group"]),
    ("texture", &["width", "height"]),
    ("size", &["njmax", "nconmax"]),
    ("quality", &["shadowsize"]),
];

/// Attributes MuJoCo keeps in single precision (colours, materials, lights,
/// and everything under `<visual>`): a number beyond a float's range is its
/// "number is too large".
const FLOAT_ATTRS: &[(&str, &[&str])] = &[
    (
        "material",
        &[
            "emission",
            "specular",
            "shininess",
            "reflectance",
            "texrepeat",
        ],
    ),
    (
        "light",
        &[
            "ambient",
            "diffuse",
            "specular",
            "attenuation",
            "cutoff",
            "exponent",
        ],
    ),
];

fn is_float_attr(n: Node, attr: &str) -> bool {
    attr == "rgba"
        || FLOAT_ATTRS
            .iter()
            .any(|(t, attrs)| n.has_tag_name(*t) && attrs.contains(&attr))
        || n.ancestors().any(|a| a.has_tag_name("visual"))
}

fn is_int_attr(tag: &str, attr: &str) -> bool {
    INT_ATTRS
        .iter()
        .any(|(t, attrs)| *t == tag && attrs.contains(&attr))
}

/// A decimal number as MJCF writes one (`-1`, `.5`, `2e-3`); not `nan`,
/// `inf` or hex.
fn is_decimal(t: &str) -> bool {
    let t = t.strip_prefix(['+', '-']).unwrap_or(t);
    let (mantissa, exp) = match t.find(['e', 'E']) {
        Some(i) => (&t[..i], Some(&t[i + 1..])),
        None => (t, None),
    };
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|c| c.is_ascii_digit());
    let m_ok = match mantissa.split_once('.') {
        Some((a, b)) => {
            (digits(a) || a.is_empty()) && (digits(b) || b.is_empty()) && mantissa != "."
        }
        None => digits(mantissa),
    };
    let e_ok = exp.is_none_or(|e| digits(e.strip_prefix(['+', '-']).unwrap_or(e)));
    m_ok && e_ok
}

/// The one integer of an integer attribute, as MuJoCo reads it (a sign,
/// digits, surrounding blanks; within 32 bits).
pub fn int_attr(node: Node, attr: &str, v: &str) -> Result<i64> {
    let t = v.trim();
    let digits = t.strip_prefix(['+', '-']).unwrap_or(t);
    if digits.is_empty() || !digits.bytes().all(|c| c.is_ascii_digit()) {
        bail!("{}: attribute {attr}=\"{v}\" is not an integer", here(node));
    }
    match t.parse::<i32>() {
        Ok(i) => Ok(i.into()),
        Err(_) => bail!(
            "{}: attribute {attr}=\"{v}\" is too large for a 32-bit integer",
            here(node)
        ),
    }
}

/// Every element's attributes, and the elements of the file's rendering and
/// sizing parts (the loader reads neither).
pub fn check_document(root: Node) -> Result<()> {
    for n in root.descendants().filter(|n| n.is_element()) {
        let tag = n.tag_name().name();
        for a in n.attributes() {
            let (k, v) = (a.name(), a.value());
            if TEXT_ATTRS.contains(&k) {
                continue;
            }
            if is_int_attr(tag, k) {
                int_attr(n, k, v)?;
                continue;
            }
            let toks: Vec<&str> = v.split_whitespace().collect();
            if toks.is_empty() || !toks.iter().all(|t| is_decimal(t)) {
                continue;
            }
            let x: Vec<f64> = toks.iter().map(|t| t.parse().unwrap_or(f64::NAN)).collect();
            if x.iter().any(|x| x.is_infinite()) {
                bail!(
                    "{}: attribute {k}=\"{v}\" holds a number too large for a double",
                    here(n)
                );
            }
            if is_float_attr(n, k) && x.iter().any(|&x| (x as f32).is_infinite()) {
                bail!(
                    "{}: attribute {k}=\"{v}\" holds a number too large for a float \
                     (MuJoCo keeps {k} in single precision)",
                    here(n)
                );
            }
            if k == "quat" && x.iter().all(|&x| x == 0.0) {
                bail!("{}: attribute quat=\"{v}\" is zero", here(n));
            }
        }
        match tag {
            "texture" => texture(n)?,
            "light" => {
                if let Some(v) = n.attribute("dir") {
                    let mut d: Vec<f64> = v
                        .split_whitespace()
                        .map(|t| t.parse().unwrap_or(f64::NAN))
                        .collect();
                    if d.len() == 3 && normvec(&mut d) < MJ_EPS {
                        bail!("{}: light dir=\"{v}\" has no direction", here(n));
                    }
                }
            }
            "size" => {
                for k in ["njmax", "nconmax"] {
                    if let Some(v) = n.attribute(k) {
                        if int_attr(n, k, v)? < -1 {
                            bail!("{}: attribute {k}=\"{v}\" must be -1 or more", here(n));
                        }
                    }
                }
            }
            "map" if n.parent_element().is_some_and(|p| p.has_tag_name("visual")) => {
                if let Some(v) = n.attribute("znear") {
                    // A float: 1e-300 is 0 there.
                    let z: f64 = v.trim().parse().unwrap_or(f64::NAN);
                    if !(z as f32 > 0.0) {
                        bail!("{}: attribute znear=\"{v}\" must be positive", here(n));
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}

/// A builtin texture is drawn at its width (and, a 2d one, its height):
/// those must be positive. MuJoCo's default type is cube, whose faces are
/// width × width.
fn texture(n: Node) -> Result<()> {
    if n.attribute("builtin").is_none_or(|b| b == "none") {
        return Ok(());
    }
    let sides: &[&str] = match n.attribute("type") {
        Some("2d") => &["width", "height"],
        _ => &["width"],
    };
    for &k in sides {
        let w = match n.attribute(k) {
            Some(v) => int_attr(n, k, v)?,
            None => 0,
        };
        if w <= 0 {
            bail!(
                "{}: a builtin texture needs {k} > 0, it has {k}=\"{}\"",
                here(n),
                n.attribute(k).unwrap_or("")
            );
        }
    }
    Ok(())
}

/// A site's size (MuJoCo's default 0.005 each, then its class's, then its
/// own, each over the first numbers) must be positive where its type reads
/// it; a `fromto` gives the length, and its ends must be apart.
pub fn site(
    node: Node,
    kind: Option<&str>,
    class_size: Option<Vec<f64>>,
    own_size: Option<Vec<f64>>,
    fromto: Option<Vec<f64>>,
) -> Result<()> {
    let mut size = [0.005; 3];
    for s in [class_size, own_size].into_iter().flatten() {
        size[..s.len()].copy_from_slice(&s);
    }
    let read = match kind.unwrap_or("sphere") {
        "sphere" => 1,
        "capsule" | "cylinder" => 2,
        "box" | "ellipsoid" => 3,
        other => bail!(
            "{}: site type '{other}' is not a MuJoCo site type",
            here(node)
        ),
    };
    if let Some(ft) = fromto {
        let mut v = [ft[0] - ft[3], ft[1] - ft[4], ft[2] - ft[5]];
        if normvec(&mut v) / 2.0 < MJ_EPS {
            bail!("{}: site fromto has its two ends together", here(node));
        }
        // The length comes from fromto; only the radius is read.
        if !(size[0] > 0.0) {
            bail!("{}: site size {} must be positive", here(node), size[0]);
        }
        return Ok(());
    }
    if let Some(i) = (0..read).find(|&i| !(size[i] > 0.0)) {
        bail!(
            "{}: site size {i} ({}) must be positive for a {} site",
            here(node),
            size[i],
            kind.unwrap_or("sphere")
        );
    }
    Ok(())
}

/// A camera's `xyaxes` as MuJoCo resolves it: x made unit, y made
/// orthogonal to x and unit, z = x × y; each must not vanish.
pub fn camera_xyaxes(node: Node, xy: &[f64]) -> Result<()> {
    let mut x = [xy[0], xy[1], xy[2]];
    let mut y = [xy[3], xy[4], xy[5]];
    if normvec(&mut x) < MJ_EPS {
        bail!("{}: xyaxes: its x axis is too short", here(node));
    }
    let d = x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    for i in 0..3 {
        y[i] -= x[i] * d;
    }
    if normvec(&mut y) < MJ_EPS {
        bail!("{}: xyaxes: its y axis is too short or along x", here(node));
    }
    // An axis whose squared length overflowed is 0 here (normvec divided it
    // by an infinite length), so its cross product is 0.
    let mut z = [
        x[1] * y[2] - x[2] * y[1],
        x[2] * y[0] - x[0] * y[2],
        x[0] * y[1] - x[1] * y[0],
    ];
    if normvec(&mut z) < MJ_EPS {
        bail!("{}: xyaxes: x × y is too short", here(node));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn doc_err(xml: &str) -> Option<String> {
        let d = roxmltree::Document::parse(xml).unwrap();
        check_document(d.root_element())
            .err()
            .map(|e| format!("{e:#}"))
    }

    #[test]
    fn decimals() {
        for t in [
            "1", "-1", "+1", ".5", "5.", "1e3", "1E-3", "-0.0", "1.5e+300", "1e309",
        ] {
            assert!(is_decimal(t), "{t}");
        }
        for t in [
            "nan", "inf", "-inf", ".", "e3", "1e", "0x10", "1.2.3", "--1", "", "limb/0",
        ] {
            assert!(!is_decimal(t), "{t}");
        }
    }

    #[test]
    fn numbers_too_large_and_bad_integers_anywhere() {
        let cases = [
            (
                r#"<mujoco><light pos="0 0 1e309"/></mujoco>"#,
                "too large for a double",
            ),
            (
                r#"<mujoco><asset><material name="m" rgba="-1e309 1 1 1"/></asset></mujoco>"#,
                "rgba",
            ),
            (
                r#"<mujoco><size njmax="2000.0"/></mujoco>"#,
                "njmax=\"2000.0\" is not an integer",
            ),
            (
                r#"<mujoco><size nconmax="-2"/></mujoco>"#,
                "must be -1 or more",
            ),
            (
                r#"<mujoco><visual><quality shadowsize="nan"/></visual></mujoco>"#,
                "not an integer",
            ),
            (
                r#"<mujoco><default><geom condim="1e300"/></default></mujoco>"#,
                "condim",
            ),
            (
                r#"<mujoco><default><geom condim="2147483648"/></default></mujoco>"#,
                "32-bit",
            ),
            (
                r#"<mujoco><visual><map znear="0"/></visual></mujoco>"#,
                "znear=\"0\" must be positive",
            ),
            // znear is a float: 1e-300 is 0 there
            (
                r#"<mujoco><visual><map znear="1e-300"/></visual></mujoco>"#,
                "znear=\"1e-300\" must be positive",
            ),
            (
                r#"<mujoco><asset><texture name="t" builtin="flat" width="0" height="3"/></asset></mujoco>"#,
                "a builtin texture needs width > 0",
            ),
            (
                r#"<mujoco><asset><texture name="t" type="2d" builtin="flat" width="3"/></asset></mujoco>"#,
                "height > 0",
            ),
            (
                r#"<mujoco><asset><texture name="t" type="skybox" builtin="flat" height="3"/></asset></mujoco>"#,
                "width > 0",
            ),
            (
                r#"<mujoco><asset><material name="m" texrepeat="1 1e39"/></asset></mujoco>"#,
                "too large for a float",
            ),
            (
                r#"<mujoco><worldbody><geom rgba="1 -1e39 0 1"/></worldbody></mujoco>"#,
                "too large for a float",
            ),
            (
                r#"<mujoco><visual><headlight ambient=".4 4e38 .4"/></visual></mujoco>"#,
                "too large for a float",
            ),
            (
                r#"<mujoco><worldbody><light dir="0 0 0"/></worldbody></mujoco>"#,
                "has no direction",
            ),
            (
                r#"<mujoco><worldbody><site quat="0 0 0 0"/></worldbody></mujoco>"#,
                "quat=\"0 0 0 0\" is zero",
            ),
        ];
        for (xml, want) in cases {
            let e = doc_err(xml).unwrap_or_else(|| panic!("{xml}: accepted"));
            assert!(e.contains(want), "{xml}: {want:?} not in {e}");
            assert!(e.contains("(line 1)"), "{e}");
        }
        for xml in [
            r#"<mujoco><size njmax="-1" nconmax="+500"/><visual><quality shadowsize=" -3 "/><map znear=".01"/></visual></mujoco>"#,
            r#"<mujoco><asset><texture name="t" builtin="none" width="0"/><texture name="u" builtin="checker" width="1" height="1"/></asset></mujoco>"#,
            // a cube or skybox texture reads no height; a double takes 1e300
            r#"<mujoco><asset><texture name="s" type="skybox" builtin="flat" width="8" height="0"/></asset><worldbody><light pos="1e300 0 0" dir="0 0 -1"/></worldbody></mujoco>"#,
            r#"<mujoco><worldbody><body name="1e309" pos="1e300 nan 0"/></worldbody></mujoco>"#,
        ] {
            assert_eq!(doc_err(xml), None, "{xml}");
        }
    }

    fn site_err(
        kind: Option<&str>,
        class: Option<Vec<f64>>,
        own: Option<Vec<f64>>,
        ft: Option<Vec<f64>>,
    ) -> Option<String> {
        let d = roxmltree::Document::parse(r#"<site name="s"/>"#).unwrap();
        site(d.root_element(), kind, class, own, ft)
            .err()
            .map(|e| format!("{e:#}"))
    }

    #[test]
    fn site_sizes_by_type() {
        // a sphere reads one size, a capsule two, a box three
        assert_eq!(
            site_err(None, Some(vec![1e-6, 1e-6, 1e-6]), None, None),
            None
        );
        assert_eq!(site_err(None, None, Some(vec![1.0, 0.0, -1.0]), None), None);
        assert!(site_err(None, None, Some(vec![0.0]), None)
            .unwrap()
            .contains("site size 0 (0) must be positive"));
        assert!(
            site_err(Some("box"), None, Some(vec![0.05, -1.0, 1.0]), None)
                .unwrap()
                .contains("size 1 (-1)")
        );
        // the class's numbers, then the element's over the first
        assert_eq!(
            site_err(
                Some("box"),
                Some(vec![1.0, 1.0, 1.0]),
                Some(vec![0.5]),
                None
            ),
            None
        );
        assert!(site_err(
            Some("capsule"),
            Some(vec![1.0, -1.0]),
            Some(vec![0.5]),
            None
        )
        .unwrap()
        .contains("size 1"));
        // with fromto, only the radius; the ends must be apart
        let ft = Some(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.3]);
        assert_eq!(
            site_err(Some("capsule"), None, Some(vec![0.06, -1.0]), ft.clone()),
            None
        );
        assert!(site_err(Some("capsule"), None, Some(vec![-0.06]), ft)
            .unwrap()
            .contains("size -0.06"));
        let close = Some(vec![0.0, 0.0, 0.0, 0.0, 0.0, 1e-8]);
        assert!(site_err(Some("capsule"), None, None, close)
            .unwrap()
            .contains("two ends together"));
        assert!(site_err(Some("mesh"), None, None, None)
            .unwrap()
            .contains("site type 'mesh'"));
    }

    #[test]
    fn camera_axes_as_mujoco_resolves_them() {
        let d = roxmltree::Document::parse(r#"<camera name="c"/>"#).unwrap();
        let c = d.root_element();
        assert!(camera_xyaxes(c, &[1.0, 0.0, 0.0, 0.0, 1.0, 2.0]).is_ok());
        for (xy, want) in [
            ([0.0; 6], "x axis"),
            ([1.0, 0.0, 0.0, 2.0, 0.0, 0.0], "y axis"),
            ([1.0, 0.0, 0.0, 0.0, 1.0, -1e300], "x × y"),
            ([1e200, 0.0, 0.0, 0.0, 1e200, 0.0], "x × y"),
        ] {
            let e = format!("{:#}", camera_xyaxes(c, &xy).unwrap_err());
            assert!(
                e.contains(want) && e.contains("<camera name=\"c\">"),
                "{xy:?}: {e}"
            );
        }
    }
}
