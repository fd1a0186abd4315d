//! Parses a UNIMAL MJCF file into a [`Morphology`], compiling it the way
//! MuJoCo's compiler does: class defaults resolved, `angle="degree"`
//! honoured, capsule frames from `fromto`, mass from density × volume,
//! inertial frame from the single geom, world poses at qpos0.
//!
//! roxmltree is used directly (not rapier3d-mjcf) so that every number is
//! the one MuJoCo computes and every refusal names the file, the element and
//! its line.

use super::layout::{JOINTS_PER_LIMB, MAX_LIMBS};
use super::mjcf_limits::{self as limits, Given, Pair};
use super::mjcf_unused::{self, here};
use super::morphology::{
    add3, normvec, quat_mul, rotate, sub3, z_to_vec_quat, Body, Geom, GeomKind, Joint, Morphology,
    MJ_EPS,
};
use anyhow::{anyhow, bail, Context, Result};
use roxmltree::Node;
use std::collections::HashMap;
use std::path::Path;

/// Loads and compiles one robot file; every error names the file.
pub fn load(path: &Path) -> Result<Morphology> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("robot file {}: cannot read", path.display()))?;
    parse(&text, &path.display().to_string())
}

/// Compiles MJCF text; `file` is used in the result and in every error.
pub fn parse(text: &str, file: &str) -> Result<Morphology> {
    compile(text, file).with_context(|| format!("robot file {file}"))
}

/// Attributes per element kind (`joint`, `geom`, `motor`) of one default class.
type ClassAttrs = HashMap<String, HashMap<String, String>>;

struct Defaults {
    classes: HashMap<String, ClassAttrs>,
}

impl Defaults {
    fn parse(root: Node) -> Result<Self> {
        let mut classes = HashMap::new();
        classes.insert("main".to_string(), ClassAttrs::new());
        for d in root.children().filter(|n| n.has_tag_name("default")) {
            Self::walk(d, &ClassAttrs::new(), true, &mut classes)?;
        }
        Ok(Self { classes })
    }

    fn walk(
        node: Node,
        inherited: &ClassAttrs,
        top: bool,
        out: &mut HashMap<String, ClassAttrs>,
    ) -> Result<()> {
        let name = match node.attribute("class") {
            Some(c) => c.to_string(),
            None if top => "main".to_string(),
            None => bail!("{}: nested <default> without a class", here(node)),
        };
        let mut attrs = inherited.clone();
        for el in node.children().filter(|n| n.is_element()) {
            if el.has_tag_name("default") {
                continue;
            }
            let kind = attrs.entry(el.tag_name().name().to_string()).or_default();
            for a in el.attributes() {
                kind.insert(a.name().to_string(), a.value().to_string());
            }
        }
        for child in node.children().filter(|n| n.has_tag_name("default")) {
            Self::walk(child, &attrs, false, out)?;
        }
        out.insert(name, attrs);
        Ok(())
    }
}

/// Attribute lookup for one element: its own value, else its class's default.
struct Resolved<'a, 'i> {
    node: Node<'a, 'i>,
    class: Option<String>,
    defaults: HashMap<String, String>,
}

impl<'a, 'i> Resolved<'a, 'i> {
    fn new(node: Node<'a, 'i>, childclass: Option<&str>, defs: &Defaults) -> Result<Self> {
        let explicit = node.attribute("class");
        let class_name = explicit.or(childclass).unwrap_or("main");
        let class = defs
            .classes
            .get(class_name)
            .ok_or_else(|| anyhow!("{}: unknown default class '{class_name}'", here(node)))?;
        let defaults = class
            .get(node.tag_name().name())
            .cloned()
            .unwrap_or_default();
        Ok(Self {
            node,
            class: explicit.or(childclass).map(str::to_string),
            defaults,
        })
    }

    fn get(&self, attr: &str) -> Option<&str> {
        self.node
            .attribute(attr)
            .or_else(|| self.defaults.get(attr).map(String::as_str))
    }

    fn numbers(&self, attr: &str, min: usize, max: usize) -> Result<Option<Vec<f64>>> {
        self.get(attr)
            .map(|s| numbers(self.node, attr, s, min, max))
            .transpose()
    }

    fn vec3(&self, attr: &str, default: [f64; 3]) -> Result<[f64; 3]> {
        Ok(self
            .numbers(attr, 3, 3)?
            .map(|v| [v[0], v[1], v[2]])
            .unwrap_or(default))
    }

    fn scalar(&self, attr: &str, default: f64) -> Result<f64> {
        Ok(self.numbers(attr, 1, 1)?.map(|v| v[0]).unwrap_or(default))
    }

    /// A limited range of this element (`None` when it is off); refuses an
    /// inverted or empty one that is on.
    fn limited(&self, p: Pair, autolimits: bool) -> Result<Option<[f64; 2]>> {
        let at = here(self.node);
        let g = Given {
            at: &at,
            flag: self.get(p.flag),
            range: self.numbers(p.range, 2, 2)?.map(|v| [v[0], v[1]]),
            range_from_class: self.node.attribute(p.range).is_none(),
        };
        limits::limited(p, &g, autolimits)
    }
}

/// MuJoCo's `mjMINVAL`: the least mass and principal inertia it compiles
/// for a moving body.
const MJ_MINVAL: f64 = 1e-15;

/// MuJoCo's default solref and solimp.
const DEFAULT_SOLREF: [f64; 2] = [0.02, 1.0];
const DEFAULT_SOLIMP: [f64; 5] = [0.9, 0.95, 0.001, 0.5, 2.0];

fn solreflimit(r: &Resolved) -> Result<[f64; 2]> {
    Ok(r.numbers("solreflimit", 2, 2)?
        .map(|v| [v[0], v[1]])
        .unwrap_or(DEFAULT_SOLREF))
}

/// MuJoCo fills a shorter solimp from its defaults.
fn solimplimit(r: &Resolved) -> Result<[f64; 5]> {
    let mut s = DEFAULT_SOLIMP;
    if let Some(v) = r.numbers("solimplimit", 1, 5)? {
        s[..v.len()].copy_from_slice(&v);
    }
    Ok(s)
}

/// A named joint's limit parameters (`jnt_solref`, `jnt_solimp`).
pub struct JointLimitParams {
    pub name: String,
    pub solreflimit: [f64; 2],
    pub solimplimit: [f64; 5],
}

/// Every named joint's solreflimit / solimplimit after class defaults, for
/// any MJCF file the physics loads (without the UNIMAL checks of `parse`).
pub fn joint_limit_params(text: &str, file: &str) -> Result<Vec<JointLimitParams>> {
    fn visit(
        node: Node,
        childclass: Option<&str>,
        defs: &Defaults,
        out: &mut Vec<JointLimitParams>,
    ) -> Result<()> {
        let childclass = node.attribute("childclass").or(childclass);
        for el in node.children().filter(|n| n.is_element()) {
            if el.has_tag_name("joint") {
                if let Some(name) = el.attribute("name") {
                    let r = Resolved::new(el, childclass, defs)?;
                    out.push(JointLimitParams {
                        name: name.to_string(),
                        solreflimit: solreflimit(&r)?,
                        solimplimit: solimplimit(&r)?,
                    });
                }
            } else if el.has_tag_name("body") {
                visit(el, childclass, defs, out)?;
            }
        }
        Ok(())
    }
    let go = || -> Result<Vec<JointLimitParams>> {
        let doc = roxmltree::Document::parse(text).map_err(|e| anyhow!("malformed XML: {e}"))?;
        let root = doc.root_element();
        let defs = Defaults::parse(root)?;
        let mut out = Vec::new();
        for wb in root.children().filter(|n| n.has_tag_name("worldbody")) {
            visit(wb, None, &defs, &mut out)?;
        }
        Ok(out)
    };
    go().with_context(|| format!("robot file {file}"))
}

pub(super) fn numbers(node: Node, attr: &str, s: &str, min: usize, max: usize) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split_whitespace()
        .map(|t| t.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| {
            anyhow!(
                "{}: attribute {attr}=\"{s}\" is not a list of numbers",
                here(node)
            )
        })?;
    if v.len() < min || v.len() > max {
        let want = if min == max {
            format!("{min}")
        } else {
            format!("{min} to {max}")
        };
        bail!(
            "{}: attribute {attr}=\"{s}\" has {} numbers, expected {want}",
            here(node),
            v.len()
        );
    }
    if let Some(bad) = v.iter().find(|x| !x.is_finite()) {
        bail!("{}: attribute {attr} holds {bad}", here(node));
    }
    Ok(v)
}

fn parse_bool(node: Node, attr: &str, s: &str) -> Result<bool> {
    match s {
        "true" => Ok(true),
        "false" => Ok(false),
        _ => bail!("{}: {attr}=\"{s}\" is not true/false", here(node)),
    }
}

fn compile(text: &str, file: &str) -> Result<Morphology> {
    let doc = roxmltree::Document::parse(text).map_err(|e| anyhow!("malformed XML: {e}"))?;
    let root = doc.root_element();
    if !root.has_tag_name("mujoco") {
        bail!(
            "root element is <{}>, expected <mujoco>",
            root.tag_name().name()
        );
    }
    check_file_references(root)?;
    mjcf_unused::check_document(root)?;
    let degree = match root
        .children()
        .find(|n| n.has_tag_name("compiler"))
        .and_then(|c| c.attribute("angle"))
    {
        None | Some("degree") => true,
        Some("radian") => false,
        Some(other) => bail!("<compiler angle=\"{other}\">: expected degree or radian"),
    };
    let mut autolimits = true;
    if let Some(c) = root.children().find(|n| n.has_tag_name("compiler")) {
        if c.attribute("coordinate") == Some("global") {
            bail!("<compiler coordinate=\"global\"> is not supported (UNIMAL files are local)");
        }
        if let Some(v) = c.attribute("autolimits") {
            autolimits = parse_bool(c, "autolimits", v)?;
        }
    }
    let timestep = match root.children().find(|n| n.has_tag_name("option")) {
        Some(o) => match o.attribute("timestep") {
            Some(s) => numbers(o, "timestep", s, 1, 1)?[0],
            None => 0.002,
        },
        None => 0.002,
    };
    let defaults = Defaults::parse(root)?;
    let world = root
        .children()
        .find(|n| n.has_tag_name("worldbody"))
        .ok_or_else(|| anyhow!("no <worldbody>"))?;
    let top: Vec<Node> = world
        .children()
        .filter(|n| n.has_tag_name("body"))
        .collect();
    let torso_node = match top.as_slice() {
        [t] => *t,
        [] => bail!("<worldbody> has no body: no torso"),
        many => bail!(
            "<worldbody> has {} top-level bodies, a UNIMAL robot has one torso",
            many.len()
        ),
    };

    let mut b = Builder {
        defaults: &defaults,
        degree,
        autolimits,
        bodies: Vec::new(),
        root_joint: None,
    };
    b.body(torso_node, None, None)?;
    let root_joint = b.root_joint.take().ok_or_else(|| {
        anyhow!(
            "{}: the torso has no free joint (not a UNIMAL robot)",
            here(torso_node)
        )
    })?;
    let mut bodies = b.bodies;
    if bodies.len() > MAX_LIMBS {
        bail!(
            "{} bodies, at most {MAX_LIMBS} are supported (torso included)",
            bodies.len()
        );
    }

    let dof = attach_motors(root, &defaults, autolimits, &mut bodies, &root_joint)?;
    let total_mass = bodies.iter().map(|b| b.mass).sum();
    let num_limbs = bodies.len() - 1;
    Ok(Morphology {
        file: file.to_string(),
        bodies,
        root_joint,
        dof,
        num_limbs,
        total_mass,
        timestep,
    })
}

/// Attributes that name other files or directories (MuJoCo's `<include>`,
/// assets and the compiler's asset directories).
const PATH_ATTRS: [&str; 4] = ["file", "meshdir", "texturedir", "assetdir"];

/// A UNIMAL robot is one self-contained file: no element may pull in another
/// file (`<include>` is refused), and no path may point outside the robot
/// file's directory. Nothing named here is ever opened; the check is on the
/// text of the path alone.
pub fn check_file_references(root: Node) -> Result<()> {
    for n in root.descendants().filter(|n| n.is_element()) {
        for attr in PATH_ATTRS {
            if let Some(v) = n.attribute(attr) {
                if leaves_directory(v) {
                    bail!(
                        "{}: {attr}=\"{v}\" points outside the robot file's directory; refused, not read",
                        here(n)
                    );
                }
            }
        }
        if n.has_tag_name("include") {
            bail!(
                "{}: <include> is not supported (a UNIMAL robot is one file); not read",
                here(n)
            );
        }
    }
    Ok(())
}

/// Whether a relative path climbs above its starting directory, or the
/// path is absolute (judged on the text alone, never on the file system).
fn leaves_directory(p: &str) -> bool {
    use std::path::Component;
    let mut depth: i64 = 0;
    for c in Path::new(p).components() {
        match c {
            Component::Prefix(_) | Component::RootDir => return true,
            Component::CurDir => {}
            Component::ParentDir => depth -= 1,
            Component::Normal(_) => depth += 1,
        }
        if depth < 0 {
            return true;
        }
    }
    false
}

struct Builder<'d> {
    defaults: &'d Defaults,
    degree: bool,
    /// `<compiler autolimits>`: an unwritten `limited` follows the range.
    autolimits: bool,
    bodies: Vec<Body>,
    root_joint: Option<String>,
}

impl<'d> Builder<'d> {
    fn body(&mut self, node: Node, parent: Option<usize>, childclass: Option<&str>) -> Result<()> {
        let name = node
            .attribute("name")
            .ok_or_else(|| anyhow!("{}: body without a name", here(node)))?
            .to_string();
        if let Some(dup) = self.bodies.iter().find(|b| b.name == name) {
            bail!("{}: body name '{}' used twice", here(node), dup.name);
        }
        for a in ["euler", "axisangle", "xyaxes", "zaxis"] {
            if node.attribute(a).is_some() {
                bail!(
                    "{}: orientation attribute '{a}' is not supported (use quat)",
                    here(node)
                );
            }
        }
        let pos = match node.attribute("pos") {
            Some(s) => to3(&numbers(node, "pos", s, 3, 3)?),
            None => [0.0; 3],
        };
        let quat = match node.attribute("quat") {
            Some(s) => normalize_quat(node, &numbers(node, "quat", s, 4, 4)?)?,
            None => [1.0, 0.0, 0.0, 0.0],
        };
        let childclass = node.attribute("childclass").or(childclass);
        let is_torso = parent.is_none();

        let mut joints = Vec::new();
        let mut geoms = Vec::new();
        let mut children = Vec::new();
        for el in node.children().filter(|n| n.is_element()) {
            match el.tag_name().name() {
                "joint" => {
                    let r = Resolved::new(el, childclass, self.defaults)?;
                    let kind = r.get("type").unwrap_or("hinge");
                    match (kind, is_torso) {
                        ("free", true) => self.free_joint(el, &joints)?,
                        ("hinge", false) => joints.push(self.hinge(&r)?),
                        ("free", false) => {
                            bail!(
                                "{}: a free joint on a limb (only the torso has one)",
                                here(el)
                            )
                        }
                        (other, true) => bail!(
                            "{}: torso joint of type '{other}', expected one free joint",
                            here(el)
                        ),
                        (other, false) => bail!(
                            "{}: joint type '{other}', UNIMAL limbs have hinge joints only",
                            here(el)
                        ),
                    }
                }
                "freejoint" if is_torso => self.free_joint(el, &joints)?,
                "freejoint" => {
                    bail!(
                        "{}: a free joint on a limb (only the torso has one)",
                        here(el)
                    )
                }
                "geom" => geoms.push(el),
                "body" => children.push(el),
                "inertial" => bail!(
                    "{}: explicit <inertial> is not supported (UNIMAL masses come from geoms)",
                    here(el)
                ),
                // Not simulated, but checked as MuJoCo checks them.
                "site" => {
                    let r = Resolved::new(el, childclass, self.defaults)?;
                    let class_size = match r.defaults.get("size") {
                        Some(s) => Some(numbers(el, "size", s, 1, 3)?),
                        None => None,
                    };
                    let own_size = match el.attribute("size") {
                        Some(s) => Some(numbers(el, "size", s, 1, 3)?),
                        None => None,
                    };
                    let fromto = r.numbers("fromto", 6, 6)?;
                    mjcf_unused::site(el, r.get("type"), class_size, own_size, fromto)?;
                }
                "camera" => {
                    let r = Resolved::new(el, childclass, self.defaults)?;
                    if let Some(xy) = r.numbers("xyaxes", 6, 6)? {
                        mjcf_unused::camera_xyaxes(el, &xy)?;
                    }
                }
                "light" => {}
                other => bail!("{}: unexpected element <{other}> in a body", here(el)),
            }
        }
        if joints.len() > JOINTS_PER_LIMB {
            bail!(
                "{}: {} joints on one limb, at most {JOINTS_PER_LIMB}",
                here(node),
                joints.len()
            );
        }
        let geom_node = match geoms.as_slice() {
            [g] => *g,
            [] => bail!("{}: body without a geom", here(node)),
            many => bail!(
                "{}: {} geoms in one body, a UNIMAL body has one",
                here(node),
                many.len()
            ),
        };
        let geom = self.geom(geom_node, childclass, is_torso)?;
        let mass = geom.density * geom.volume();
        let inertia = inertia(&geom, mass);
        // MuJoCo refuses a moving body lighter than mjMINVAL ("mass and
        // inertia of moving bodies must be larger than mjMINVAL"); a mass
        // that overflowed is refused too.
        for (what, v) in [
            ("mass", mass),
            ("inertia", inertia[0]),
            ("inertia", inertia[1]),
            ("inertia", inertia[2]),
        ] {
            if !(v.is_finite() && v >= MJ_MINVAL) {
                bail!(
                    "{}: body {what} {v:e} (from its geom's size and density or mass) \
                     must be finite and at least {MJ_MINVAL:e}",
                    here(node)
                );
            }
        }

        let (world_pos, world_quat) = match parent {
            None => (pos, quat),
            Some(p) => {
                let pb = &self.bodies[p];
                let wq = quat_mul(pb.world_quat, quat);
                let n = (wq.iter().map(|x| x * x).sum::<f64>()).sqrt();
                (
                    add3(rotate(pb.world_quat, pos), pb.world_pos),
                    [wq[0] / n, wq[1] / n, wq[2] / n, wq[3] / n],
                )
            }
        };
        if !world_pos.iter().chain(&world_quat).all(|x| x.is_finite()) {
            bail!(
                "{}: the body's world pose is not finite (a pos or quat too large)",
                here(node)
            );
        }
        let index = self.bodies.len();
        self.bodies.push(Body {
            name,
            parent,
            pos,
            quat,
            world_pos,
            world_quat,
            ipos: geom.pos,
            iquat: geom.quat,
            geom,
            mass,
            inertia,
            joints,
        });
        for child in children {
            self.body(child, Some(index), childclass)?;
        }
        Ok(())
    }

    fn free_joint(&mut self, el: Node, hinges: &[Joint]) -> Result<()> {
        if self.root_joint.is_some() || !hinges.is_empty() {
            bail!(
                "{}: the torso must have exactly one joint, a free one",
                here(el)
            );
        }
        self.root_joint = Some(el.attribute("name").unwrap_or("root").to_string());
        Ok(())
    }

    fn hinge(&self, r: &Resolved) -> Result<Joint> {
        let el = r.node;
        let name = el
            .attribute("name")
            .ok_or_else(|| anyhow!("{}: joint without a name", here(el)))?
            .to_string();
        let axis_raw = r.vec3("axis", [0.0, 0.0, 1.0])?;
        let n = normvec(&mut axis_raw.clone());
        // MuJoCo: "axis too small in joint"; an overflowing one is refused too.
        if n < MJ_EPS || !n.is_finite() {
            bail!(
                "{}: joint axis {axis_raw:?} cannot be normalised (its length must be at \
                 least 1e-7 and finite)",
                here(el)
            );
        }
        let axis = [axis_raw[0] / n, axis_raw[1] / n, axis_raw[2] / n];
        let pos = r.vec3("pos", [0.0; 3])?;
        let range = r
            .numbers("range", 2, 2)?
            .map(|v| [v[0], v[1]])
            .unwrap_or([0.0, 0.0]);
        let limited = r.limited(limits::JOINT_RANGE, self.autolimits)?.is_some();
        r.limited(limits::JOINT_FORCE, self.autolimits)?;
        let (range_deg, range_rad) = if self.degree {
            (range, [range[0].to_radians(), range[1].to_radians()])
        } else {
            ([range[0].to_degrees(), range[1].to_degrees()], range)
        };
        Ok(Joint {
            name,
            class: r.class.clone(),
            axis,
            pos,
            limited,
            range_deg,
            range_rad,
            gear: 0.0,
            actuator: None,
            damping: r.scalar("damping", 0.0)?,
            stiffness: r.scalar("stiffness", 0.0)?,
            armature: r.scalar("armature", 0.0)?,
        })
    }

    fn geom(&self, el: Node, childclass: Option<&str>, is_torso: bool) -> Result<Geom> {
        let r = Resolved::new(el, childclass, self.defaults)?;
        let name = el.attribute("name").unwrap_or("").to_string();
        let kind = match r.get("type").unwrap_or("sphere") {
            "sphere" => GeomKind::Sphere,
            "capsule" => GeomKind::Capsule,
            other => bail!(
                "{}: geom type '{other}', UNIMAL robots use a sphere torso and capsule limbs",
                here(el)
            ),
        };
        match (kind, is_torso) {
            (GeomKind::Sphere, true) | (GeomKind::Capsule, false) => {}
            (GeomKind::Capsule, true) => bail!("{}: the torso geom must be a sphere", here(el)),
            (GeomKind::Sphere, false) => {
                bail!(
                    "{}: a limb geom must be a capsule, found a sphere",
                    here(el)
                )
            }
        }
        for a in ["euler", "axisangle", "xyaxes", "zaxis"] {
            if el.attribute(a).is_some() {
                bail!("{}: orientation attribute '{a}' is not supported", here(el));
            }
        }
        let size = r
            .numbers("size", 1, 3)?
            .ok_or_else(|| anyhow!("{}: geom without a size", here(el)))?;
        let radius = size[0];
        if radius <= 0.0 {
            bail!("{}: geom radius {radius} must be positive", here(el));
        }
        let (half_length, fromto, pos, quat) = match kind {
            GeomKind::Sphere => {
                let pos = r.vec3("pos", [0.0; 3])?;
                let quat = match r.get("quat") {
                    Some(s) => normalize_quat(el, &numbers(el, "quat", s, 4, 4)?)?,
                    None => [1.0, 0.0, 0.0, 0.0],
                };
                (0.0, None, pos, quat)
            }
            GeomKind::Capsule => {
                let ft = r.numbers("fromto", 6, 6)?.ok_or_else(|| {
                    anyhow!(
                        "{}: a limb capsule must be given by fromto (as UNIMAL writes it)",
                        here(el)
                    )
                })?;
                let from = [ft[0], ft[1], ft[2]];
                let to = [ft[3], ft[4], ft[5]];
                let axis = sub3(from, to);
                let len = normvec(&mut axis.clone());
                // MuJoCo: "fromto points too close in geom".
                if len / 2.0 < MJ_EPS {
                    bail!(
                        "{}: capsule fromto has its two ends together (at least 1e-7 apart)",
                        here(el)
                    );
                }
                if r.vec3("pos", [0.0; 3])? != [0.0; 3] {
                    bail!(
                        "{}: both pos and fromto are given (MuJoCo refuses a geom with both)",
                        here(el)
                    );
                }
                let mid = [
                    (from[0] + to[0]) / 2.0,
                    (from[1] + to[1]) / 2.0,
                    (from[2] + to[2]) / 2.0,
                ];
                (len / 2.0, Some([from, to]), mid, z_to_vec_quat(axis))
            }
        };
        let friction_default = [1.0, 0.005, 0.0001];
        let mut friction = friction_default;
        if let Some(f) = r.numbers("friction", 1, 3)? {
            friction[..f.len()].copy_from_slice(&f);
        }
        let condim = match r.get("condim") {
            Some(s) => mjcf_unused::int_attr(el, "condim", s)? as i32,
            None => 3,
        };
        if ![1, 3, 4, 6].contains(&condim) {
            bail!("{}: condim {condim} is not 1, 3, 4 or 6", here(el));
        }
        let mut geom = Geom {
            name,
            kind,
            radius,
            half_length,
            fromto,
            pos,
            quat,
            density: 1000.0,
            friction,
            condim,
        };
        // An explicit mass overrides density (MuJoCo's rule).
        geom.density = match r.get("mass") {
            Some(_) => {
                let mass = r.scalar("mass", 0.0)?;
                if mass <= 0.0 {
                    bail!("{}: geom mass {mass} must be positive", here(el));
                }
                mass / geom.volume()
            }
            None => r.scalar("density", 1000.0)?,
        };
        if geom.density <= 0.0 {
            bail!(
                "{}: geom density {} must be positive",
                here(el),
                geom.density
            );
        }
        Ok(geom)
    }
}

/// Principal inertia of the geom about its centre, in the geom frame
/// (MuJoCo's `mjCGeom::SetInertia` formulas).
fn inertia(g: &Geom, mass: f64) -> [f64; 3] {
    let r = g.radius;
    match g.kind {
        GeomKind::Sphere => {
            let i = 2.0 * mass * r * r / 5.0;
            [i, i, i]
        }
        GeomKind::Capsule => {
            let h = 2.0 * g.half_length;
            let vol = g.volume();
            let sphere_mass = mass * (4.0 / 3.0 * std::f64::consts::PI * r * r * r) / vol;
            let cyl_mass = mass - sphere_mass;
            let sphere_i = 2.0 * sphere_mass * r * r / 5.0;
            let perp = cyl_mass * (3.0 * r * r + h * h) / 12.0
                + sphere_i
                + sphere_mass * h * (3.0 * r + 2.0 * h) / 8.0;
            let axial = cyl_mass * r * r / 2.0 + sphere_i;
            [perp, perp, axial]
        }
    }
}

/// Binds each `<motor>` to its hinge; returns the number of motors (dof).
fn attach_motors(
    root: Node,
    defaults: &Defaults,
    autolimits: bool,
    bodies: &mut [Body],
    root_joint: &str,
) -> Result<usize> {
    let mut count = 0;
    for act in root.children().filter(|n| n.has_tag_name("actuator")) {
        for m in act.children().filter(|n| n.is_element()) {
            if !m.has_tag_name("motor") {
                bail!(
                    "{}: actuator type <{}>, UNIMAL robots use <motor>",
                    here(m),
                    m.tag_name().name()
                );
            }
            let r = Resolved::new(m, None, defaults)?;
            let target = m
                .attribute("joint")
                .ok_or_else(|| anyhow!("{}: motor without a joint attribute", here(m)))?;
            if target == root_joint {
                bail!("{}: a motor on the torso's free joint", here(m));
            }
            let gear = r.numbers("gear", 1, 6)?.map(|g| g[0]).unwrap_or(1.0);
            // The simulator clips actions to [-1, 1] and reads neither range;
            // they are checked as MuJoCo checks them.
            r.limited(limits::CTRL, autolimits)?;
            r.limited(limits::FORCE, autolimits)?;
            let joint = bodies
                .iter_mut()
                .flat_map(|b| b.joints.iter_mut())
                .find(|j| j.name == target)
                .ok_or_else(|| anyhow!("{}: motor names a missing joint '{target}'", here(m)))?;
            if joint.actuator.is_some() {
                bail!("{}: joint '{target}' has a second motor", here(m));
            }
            joint.gear = gear;
            joint.actuator = Some(count);
            count += 1;
        }
    }
    Ok(count)
}

fn to3(v: &[f64]) -> [f64; 3] {
    [v[0], v[1], v[2]]
}

fn normalize_quat(node: Node, v: &[f64]) -> Result<[f64; 4]> {
    let n = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    if n < 1e-10 || !n.is_finite() {
        bail!(
            "{}: quat {v:?} cannot be normalised (its length must be at least 1e-10 and finite)",
            here(node)
        );
    }
    Ok([v[0] / n, v[1] / n, v[2] / n, v[3] / n])
}

#[cfg(test)]
mod tests {
    use super::leaves_directory;

    #[test]
    fn paths_that_leave_the_directory() {
        for p in [
            "/etc/passwd",
            "..",
            "../x.xml",
            "a/../../x",
            "./../x",
            "a/b/../../../c",
        ] {
            assert!(leaves_directory(p), "{p}");
        }
        for p in ["x.xml", "./a/b.stl", "a/../b", "a/b/../c", "", "..a/b"] {
            assert!(!leaves_directory(p), "{p}");
        }
    }
}
