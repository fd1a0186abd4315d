//! Random UNIMAL robots from the DERL design space, and kinematic or dynamic
//! variants of a given robot, written in Metamorph's layout
//! (`DIR/xml/NAME.xml`, `DIR/metadata/NAME.json`).
//!
//! Design space (DERL `derl/config.py`, `derl/envs/morphology.py`): a sphere
//! torso of radius 0.1 with a free joint; capsule limbs of radius 0.05 and
//! length h ∈ {0.2, 0.3, 0.4} (the capsule's `fromto` spans r + h); a limb
//! grows from the torso centre or from the middle or end of a limb, pointing
//! at θ ∈ 45° steps around z and φ ∈ {90°, 135°, 180°} from +z (the lower
//! hemisphere); one or two hinges about the limb's geom-frame x and/or y axis;
//! ranges from DERL's `JOINT_ANGLE_LIST`; gears 150–300 in steps of 50;
//! densities 500–1000 in steps of 100 (one for the torso, one for all limbs);
//! bilateral symmetry about the xz plane; 2 to 10 limbs. Positions are
//! rounded to centimetres as DERL writes them. Robots whose capsules overlap
//! (other than a limb and its parent) are rejected, as DERL rejects new
//! contacts.
//!
//! The robot is held as a [`Design`] (the genome) and turned into MJCF by
//! [`Design::to_xml`]; variants rebuild the design of an existing file with
//! [`Design::from_morphology`] and resample some of its genes.

use super::mjcf;
use super::morphology::{norm3, rotate, sub3, z_to_vec_quat, Morphology};
use crate::util::atomic::write_atomic;
use anyhow::{anyhow, bail, Context, Result};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// DERL's `BODY.JOINT_ANGLE_LIST` (degrees).
pub const JOINT_RANGES: [[i32; 2]; 13] = [
    [-30, 0],
    [0, 30],
    [-30, 30],
    [-45, 45],
    [-45, 0],
    [0, 45],
    [-60, 0],
    [0, 60],
    [-60, 60],
    [-90, 0],
    [0, 90],
    [-60, 30],
    [-30, 60],
];
pub const GEARS: [f64; 4] = [150.0, 200.0, 250.0, 300.0];
pub const LIMB_LENGTHS: [f64; 3] = [0.2, 0.3, 0.4];
pub const DENSITIES: [f64; 6] = [500.0, 600.0, 700.0, 800.0, 900.0, 1000.0];
/// Dynamic variants draw joint damping and armature from these (the
/// `normal_joint` class has 1 and 1).
pub const DAMPINGS: [f64; 5] = [0.5, 0.75, 1.0, 1.5, 2.0];
pub const ARMATURES: [f64; 5] = [0.5, 0.75, 1.0, 1.5, 2.0];
pub const TORSO_RADIUS: f64 = 0.1;
pub const LIMB_RADIUS: f64 = 0.05;
pub const MIN_LIMBS: usize = 2;
pub const MAX_LIMBS: usize = 10;
/// DERL's `BODY.FLOOR_OFFSET`: gap between the lowest point and the floor.
pub const FLOOR_OFFSET: f64 = 0.2;
/// Least gap between capsules that are not parent and child.
const CLEARANCE: f64 = 0.005;
/// `normal_joint` class defaults, written out only when a joint differs.
const CLASS_DAMPING: f64 = 1.0;
const CLASS_STIFFNESS: f64 = 1.0;
const CLASS_ARMATURE: f64 = 1.0;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum VariantKind {
    /// Limb lengths, joint ranges, attachment angles.
    Kinematic,
    /// Densities, gears, joint damping and armature.
    Dynamic,
}

/// Where on its parent a limb is attached (DERL's growth sites).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Site {
    TorsoCentre,
    Mid,
    End,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
}

#[derive(Clone, Debug, PartialEq)]
pub struct JointGene {
    pub name: String,
    pub axis: Axis,
    pub range: [f64; 2],
    pub gear: f64,
    pub damping: f64,
    pub stiffness: f64,
    pub armature: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct LimbGene {
    pub name: String,
    /// Index of the parent limb in [`Design::limbs`]; `None`: the torso.
    pub parent: Option<usize>,
    pub site: Site,
    /// Direction in degrees: θ around +z from +x, φ down from +z.
    pub theta: f64,
    pub phi: f64,
    /// Limb length without the radius (the `fromto` spans radius + length).
    pub length: f64,
    pub radius: f64,
    pub density: f64,
    pub joints: Vec<JointGene>,
    /// Index of the mirror twin (reflection through the xz plane).
    pub mirror: Option<usize>,
    /// The limb's geometry exactly as a source file wrote it; `None` once a
    /// kinematic change (here or in an ancestor) means it is recomputed.
    pub fixed: Option<FixedGeometry>,
}

/// Body position, capsule end, joint anchors and axes as read from a file.
#[derive(Clone, Debug, PartialEq)]
pub struct FixedGeometry {
    pub pos: [f64; 3],
    pub to: [f64; 3],
    pub joint_pos: Vec<[f64; 3]>,
    pub joint_axis: Vec<[f64; 3]>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Design {
    pub torso_name: String,
    pub torso_radius: f64,
    pub torso_density: f64,
    /// Torso height as a source file wrote it; `None`: computed.
    pub torso_z: Option<f64>,
    /// Parents come before children.
    pub limbs: Vec<LimbGene>,
}

/// Metamorph's `metadata/NAME.json`.
#[derive(Serialize, Deserialize, Debug, PartialEq)]
pub struct Metadata {
    pub symmetric_limbs: Vec<[usize; 2]>,
    pub dof: usize,
    pub num_limbs: usize,
}

/// Rounds to centimetres as DERL's `sph2cart` does: `round(x, 2)` on a numpy
/// float, which scales by 100 and rounds half to even; never gives -0.
fn cm(x: f64) -> f64 {
    let r = (x * 100.0).round_ties_even() / 100.0;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

/// Unit direction of (θ, φ) in degrees.
fn direction(theta: f64, phi: f64) -> [f64; 3] {
    let (t, p) = (theta.to_radians(), phi.to_radians());
    [p.sin() * t.cos(), p.sin() * t.sin(), p.cos()]
}

/// `r` along (θ, φ), rounded to centimetres, multiplied in DERL's order
/// (`r * sin φ * cos θ`, ...) so that ties round the same way.
fn sph(r: f64, theta: f64, phi: f64) -> [f64; 3] {
    let (t, p) = (theta.to_radians(), phi.to_radians());
    [
        cm(r * p.sin() * t.cos()),
        cm(r * p.sin() * t.sin()),
        cm(r * p.cos()),
    ]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// Number formatting for the XML: the shortest text that reads back as the
/// same f64 (Python's repr, as DERL writes), never -0.
fn num(x: f64) -> String {
    let x = if x == 0.0 { 0.0 } else { x };
    format!("{x}")
}

fn nums(v: &[f64]) -> String {
    v.iter().map(|x| num(*x)).collect::<Vec<_>>().join(" ")
}

/// The geometry of one limb at rest, derived from the design.
#[derive(Clone, Debug)]
struct LimbFrame {
    /// Body origin relative to its parent body's origin.
    pos: [f64; 3],
    /// Capsule end in the body frame (the capsule starts at the origin).
    to: [f64; 3],
    /// Body origin relative to the torso centre.
    world: [f64; 3],
}

impl Design {
    fn parent_radius(&self, limb: &LimbGene) -> f64 {
        match limb.parent {
            None => self.torso_radius,
            Some(p) => self.limbs[p].radius,
        }
    }

    /// Body positions and capsule ends, DERL's way: a limb's origin is its
    /// parent's site plus the parent's radius along the limb's direction.
    fn frames(&self) -> Vec<LimbFrame> {
        let mut out: Vec<LimbFrame> = Vec::with_capacity(self.limbs.len());
        for limb in &self.limbs {
            let (pos, to) = match &limb.fixed {
                Some(f) => (f.pos, f.to),
                None => {
                    let site = match (limb.site, limb.parent) {
                        (Site::TorsoCentre, _) | (_, None) => [0.0; 3],
                        (s, Some(p)) => {
                            let pl = &self.limbs[p];
                            match (s, &pl.fixed) {
                                (Site::End, Some(f)) => f.to,
                                (Site::Mid, _) => {
                                    sph(pl.radius + pl.length / 2.0, pl.theta, pl.phi)
                                }
                                _ => sph(pl.radius + pl.length, pl.theta, pl.phi),
                            }
                        }
                    };
                    // Both terms are whole centimetres; keep the sum so.
                    let pos =
                        add(site, sph(self.parent_radius(limb), limb.theta, limb.phi)).map(cm);
                    (pos, sph(limb.radius + limb.length, limb.theta, limb.phi))
                }
            };
            let world = match limb.parent {
                None => pos,
                Some(p) => add(out[p].world, pos),
            };
            out.push(LimbFrame { pos, to, world });
        }
        out
    }

    /// Lowest point of the robot relative to the torso centre.
    fn lowest(&self, frames: &[LimbFrame]) -> f64 {
        let mut z = -self.torso_radius;
        for (l, f) in self.limbs.iter().zip(frames) {
            z = z
                .min(f.world[2] - l.radius)
                .min(f.world[2] + f.to[2] - l.radius);
        }
        z
    }

    /// Torso height: the lowest point `FLOOR_OFFSET` above the floor, rounded up to a cm.
    pub fn torso_height(&self) -> f64 {
        let frames = self.frames();
        ((FLOOR_OFFSET - self.lowest(&frames)) * 100.0 - 1e-9).ceil() / 100.0
    }

    /// Whether two capsules (or a capsule and the torso) overlap or touch
    /// (closer than `CLEARANCE`) where they should not: every pair except a
    /// limb and its parent. MuJoCo would report those as contacts at rest.
    pub fn self_intersects(&self) -> bool {
        !self.overlapping_pairs().is_empty()
    }

    /// The pairs behind [`Self::self_intersects`]: `(i, None)` is limb i
    /// against the torso, `(i, Some(j))` limb i against limb j < i.
    pub fn overlapping_pairs(&self) -> Vec<(usize, Option<usize>)> {
        let mut out = Vec::new();
        let frames = self.frames();
        let seg = |i: usize| {
            let f = &frames[i];
            (f.world, add(f.world, f.to), self.limbs[i].radius)
        };
        for i in 0..self.limbs.len() {
            let (a0, a1, ra) = seg(i);
            if self.limbs[i].parent.is_some()
                && segment_distance(a0, a1, [0.0; 3], [0.0; 3]) < ra + self.torso_radius + CLEARANCE
            {
                out.push((i, None));
            }
            for j in 0..i {
                if self.limbs[i].parent == Some(j) {
                    continue;
                }
                let (b0, b1, rb) = seg(j);
                if segment_distance(a0, a1, b0, b1) < ra + rb + CLEARANCE {
                    out.push((i, Some(j)));
                }
            }
        }
        out
    }

    /// A limb pointing back along or straight on from a parent's middle is
    /// not a new shape (DERL's `is_same_orient` rule, and folding back).
    fn degenerate_direction(&self, i: usize) -> bool {
        let l = &self.limbs[i];
        let Some(p) = l.parent else { return false };
        let pl = &self.limbs[p];
        let d = direction(l.theta, l.phi);
        let dp = direction(pl.theta, pl.phi);
        let dot = d[0] * dp[0] + d[1] * dp[1] + d[2] * dp[2];
        (l.site == Site::Mid && dot > 1.0 - 1e-9) || dot < -1.0 + 1e-9
    }

    pub fn dof(&self) -> usize {
        self.limbs.iter().map(|l| l.joints.len()).sum()
    }

    /// Mirror pairs as metadata lists them (limb name suffixes, lower first).
    pub fn symmetric_limbs(&self) -> Vec<[usize; 2]> {
        let mut out = Vec::new();
        for (i, l) in self.limbs.iter().enumerate() {
            if let Some(j) = l.mirror {
                if i < j {
                    let a = Morphology::limb_id(&l.name).unwrap_or(i);
                    let b = Morphology::limb_id(&self.limbs[j].name).unwrap_or(j);
                    out.push([a.min(b), a.max(b)]);
                }
            }
        }
        out.sort();
        out
    }

    pub fn metadata(&self) -> Metadata {
        Metadata {
            symmetric_limbs: self.symmetric_limbs(),
            dof: self.dof(),
            num_limbs: self.limbs.len(),
        }
    }

    /// The MJCF text, in the conventions of the UNIMAL files.
    pub fn to_xml(&self) -> String {
        let frames = self.frames();
        let mut s = String::new();
        s += "<?xml version='1.0' encoding='UTF-8'?>\n";
        s += "<!-- Universal Animal Template: unimal (generated by morphadapt) -->\n";
        s += "<mujoco model=\"unimal\">\n";
        s += "  <compiler angle=\"degree\"/>\n";
        s += "  <size njmax=\"2000\" nconmax=\"500\"/>\n";
        s += "  <option timestep=\".005\">\n    <flag filterparent=\"disable\"/>\n  </option>\n";
        s += DEFAULTS_XML;
        s += "  <worldbody>\n";
        s += "    <light diffuse=\"1 1 1\" directional=\"true\" exponent=\"1\" pos=\"0 0 1\" specular=\".1 .1 .1\"/>\n";
        let _ = writeln!(
            s,
            "    <body name=\"{}\" pos=\"0 0 {}\">",
            self.torso_name,
            num(self.torso_z.unwrap_or_else(|| self.torso_height()))
        );
        s += "      <joint name=\"root\" type=\"free\" class=\"free\"/>\n";
        let _ = writeln!(
            s,
            "      <geom name=\"{}\" type=\"sphere\" size=\"{}\" condim=\"3\" density=\"{}\"/>",
            self.torso_name,
            num(self.torso_radius),
            num(self.torso_density)
        );
        s += "      <camera name=\"side\" pos=\"0 -7 2\" xyaxes=\"1 0 0 0 1 2\" mode=\"trackcom\"/>\n";
        self.write_children(&mut s, None, &frames, 3);
        s += "    </body>\n  </worldbody>\n  <actuator>\n";
        for i in self.file_order() {
            for j in &self.limbs[i].joints {
                let _ = writeln!(
                    s,
                    "    <motor joint=\"{}\" gear=\"{}\" name=\"{}\"/>",
                    j.name,
                    num(j.gear),
                    j.name
                );
            }
        }
        s += "  </actuator>\n  <contact/>\n";
        s += "  <asset>\n    <material name=\"self\" rgba=\".7 .5 .3 1\"/>\n  </asset>\n";
        s += "</mujoco>\n";
        s
    }

    /// Limbs in the depth-first order the XML nests them.
    pub fn file_order(&self) -> Vec<usize> {
        fn visit(d: &Design, parent: Option<usize>, out: &mut Vec<usize>) {
            for (i, l) in d.limbs.iter().enumerate() {
                if l.parent == parent {
                    out.push(i);
                    visit(d, Some(i), out);
                }
            }
        }
        let mut out = Vec::new();
        visit(self, None, &mut out);
        out
    }

    fn write_children(
        &self,
        s: &mut String,
        parent: Option<usize>,
        frames: &[LimbFrame],
        depth: usize,
    ) {
        let pad = "  ".repeat(depth);
        for (i, l) in self.limbs.iter().enumerate() {
            if l.parent != parent {
                continue;
            }
            let f = &frames[i];
            let _ = writeln!(
                s,
                "{pad}<body name=\"{}\" pos=\"{}\">",
                l.name,
                nums(&f.pos)
            );
            // The hinge sits at the parent's surface, a radius behind the origin.
            let back = sph(l.radius, l.theta, l.phi);
            let (x_axis, y_axis) = geom_axes(f.to);
            for (k, j) in l.joints.iter().enumerate() {
                let (jpos, axis) = match &l.fixed {
                    Some(fx) => (fx.joint_pos[k], fx.joint_axis[k]),
                    None => (
                        [-back[0], -back[1], -back[2]].map(|x| if x == 0.0 { 0.0 } else { x }),
                        match j.axis {
                            Axis::X => x_axis,
                            Axis::Y => y_axis,
                        },
                    ),
                };
                let mut extra = String::new();
                if j.damping != CLASS_DAMPING {
                    let _ = write!(extra, " damping=\"{}\"", num(j.damping));
                }
                if j.stiffness != CLASS_STIFFNESS {
                    let _ = write!(extra, " stiffness=\"{}\"", num(j.stiffness));
                }
                if j.armature != CLASS_ARMATURE {
                    let _ = write!(extra, " armature=\"{}\"", num(j.armature));
                }
                let _ = writeln!(
                    s,
                    "{pad}  <joint name=\"{}\" type=\"hinge\" class=\"normal_joint\" range=\"{}\" pos=\"{}\" axis=\"{}\"{extra}/>",
                    j.name,
                    nums(&j.range),
                    nums(&jpos),
                    nums(&axis)
                );
            }
            let _ = writeln!(
                s,
                "{pad}  <geom name=\"{}\" type=\"capsule\" fromto=\"0 0 0 {}\" size=\"{}\" density=\"{}\"/>",
                l.name,
                nums(&f.to),
                num(l.radius),
                num(l.density)
            );
            self.write_children(s, Some(i), frames, depth + 1);
            let _ = writeln!(s, "{pad}</body>");
        }
    }
}

/// The capsule's geom-frame x and y axes in the body frame, rounded to 4
/// decimals as the UNIMAL files write joint axes.
fn geom_axes(to: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let q = z_to_vec_quat([-to[0], -to[1], -to[2]]);
    let r4 = |v: [f64; 3]| v.map(|x| (x * 1e4).round() / 1e4);
    (
        r4(rotate(q, [1.0, 0.0, 0.0])),
        r4(rotate(q, [0.0, 1.0, 0.0])),
    )
}

/// Shortest distance between segments p0–p1 and q0–q1 (Ericson, RTCD 5.1.9).
pub fn segment_distance(p0: [f64; 3], p1: [f64; 3], q0: [f64; 3], q1: [f64; 3]) -> f64 {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let d1 = sub3(p1, p0);
    let d2 = sub3(q1, q0);
    let r = sub3(p0, q0);
    let (a, e, f) = (dot(d1, d1), dot(d2, d2), dot(d2, r));
    let (s, t);
    if a <= 1e-12 && e <= 1e-12 {
        return norm3(r);
    }
    if a <= 1e-12 {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = dot(d1, r);
        if e <= 1e-12 {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = dot(d1, d2);
            let denom = a * e - b * b;
            let mut s0 = if denom > 1e-12 {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let mut t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t0 = 0.0;
                s0 = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t0 = 1.0;
                s0 = ((b - c) / a).clamp(0.0, 1.0);
            }
            s = s0;
            t = t0;
        }
    }
    let cp = [p0[0] + d1[0] * s, p0[1] + d1[1] * s, p0[2] + d1[2] * s];
    let cq = [q0[0] + d2[0] * t, q0[1] + d2[1] * t, q0[2] + d2[2] * t];
    norm3(sub3(cp, cq))
}

const DEFAULTS_XML: &str = r#"  <default>
    <motor ctrlrange="-1 1" ctrllimited="true"/>
    <default class="normal_joint">
      <joint type="hinge" damping="1" stiffness="1" armature="1" limited="true" range="-120 120" solimplimit="0 0.99 0.01"/>
    </default>
    <default class="walker_joint">
      <joint type="hinge" damping="0.2" stiffness="1" armature=".01" limited="true" range="-120 120" solimplimit="0 0.99 0.01"/>
    </default>
    <default class="stiff_joint">
      <joint type="hinge" damping="5" stiffness="10" armature=".01" limited="true" solimplimit="0 0.99 0.01"/>
    </default>
    <default class="free">
      <joint limited="false" damping="0" armature="0" stiffness="0"/>
    </default>
    <geom type="capsule" condim="3" friction="0.7 0.1 0.1" material="self"/>
  </default>
"#;

// ---------------------------------------------------------------- sampling

const THETAS: [f64; 8] = [0.0, 45.0, 90.0, 135.0, 180.0, -135.0, -90.0, -45.0];
const PHIS: [f64; 3] = [90.0, 135.0, 180.0];

/// θ of the mirror image through the xz plane.
fn mirror_theta(theta: f64) -> f64 {
    if theta == 0.0 || theta == 180.0 {
        theta
    } else {
        -theta
    }
}

/// Whether a direction lies in the symmetry plane (y = 0).
fn in_plane(theta: f64, phi: f64) -> bool {
    phi == 180.0 || theta == 0.0 || theta == 180.0
}

fn sample_joints(rng: &mut ChaCha8Rng, id: usize) -> Vec<JointGene> {
    let axes: &[Axis] = [&[Axis::X][..], &[Axis::Y][..], &[Axis::X, Axis::Y][..]]
        .choose(rng)
        .expect("non-empty");
    axes.iter()
        .map(|&axis| {
            let r = *JOINT_RANGES.choose(rng).expect("non-empty");
            JointGene {
                name: format!("limb{}/{id}", if axis == Axis::X { "x" } else { "y" }),
                axis,
                range: [r[0] as f64, r[1] as f64],
                gear: *GEARS.choose(rng).expect("non-empty"),
                damping: CLASS_DAMPING,
                stiffness: CLASS_STIFFNESS,
                armature: CLASS_ARMATURE,
            }
        })
        .collect()
}

/// Renames a twin's joints to its own limb id.
fn rename_joints(joints: &[JointGene], id: usize) -> Vec<JointGene> {
    joints
        .iter()
        .map(|j| JointGene {
            name: format!("limb{}/{id}", if j.axis == Axis::X { "x" } else { "y" }),
            ..j.clone()
        })
        .collect()
}

/// One random robot, grown limb by limb as DERL's `grow_limb` does.
pub fn random_design(rng: &mut ChaCha8Rng) -> Design {
    let target = rng.gen_range(MIN_LIMBS..=MAX_LIMBS);
    let limb_density = *DENSITIES.choose(rng).expect("non-empty");
    let mut d = Design {
        torso_name: "torso/0".into(),
        torso_radius: TORSO_RADIUS,
        torso_density: *DENSITIES.choose(rng).expect("non-empty"),
        torso_z: None,
        limbs: Vec::new(),
    };
    for _attempt in 0..500 {
        if d.limbs.len() >= target {
            break;
        }
        // Sites: the torso centre, and the middle and end of every limb.
        let mut sites = vec![(None, Site::TorsoCentre)];
        for i in 0..d.limbs.len() {
            sites.push((Some(i), Site::Mid));
            sites.push((Some(i), Site::End));
        }
        let (parent, site) = *sites.choose(rng).expect("non-empty");
        let twin_parent = parent.and_then(|p| d.limbs[p].mirror);
        let pair = twin_parent.is_some() || rng.gen_bool(0.5);
        let add = if pair { 2 } else { 1 };
        if d.limbs.len() + add > target {
            continue;
        }
        let theta = *THETAS.choose(rng).expect("non-empty");
        let phi = *PHIS.choose(rng).expect("non-empty");
        // A single limb must lie in the symmetry plane; a pair at one site
        // must leave it (else the twins coincide).
        if !pair && !in_plane(theta, phi) {
            continue;
        }
        if pair && twin_parent.is_none() && in_plane(theta, phi) {
            continue;
        }
        let length = *LIMB_LENGTHS.choose(rng).expect("non-empty");
        let id = d.limbs.len();
        let joints = sample_joints(rng, id);
        let mut trial = d.clone();
        trial.limbs.push(LimbGene {
            name: format!("limb/{id}"),
            parent,
            site,
            theta,
            phi,
            length,
            radius: LIMB_RADIUS,
            density: limb_density,
            joints: joints.clone(),
            mirror: None,
            fixed: None,
        });
        if pair {
            let twin_id = id + 1;
            trial.limbs[id].mirror = Some(twin_id);
            trial.limbs.push(LimbGene {
                name: format!("limb/{twin_id}"),
                parent: twin_parent.or(parent),
                theta: mirror_theta(theta),
                joints: rename_joints(&joints, twin_id),
                mirror: Some(id),
                ..trial.limbs[id].clone()
            });
        }
        let bad = (id..trial.limbs.len()).any(|i| trial.degenerate_direction(i));
        if bad || trial.self_intersects() {
            continue;
        }
        d = trial;
    }
    d
}

// ---------------------------------------------------------------- from a file

impl Design {
    /// Recovers the design of a UNIMAL robot (e.g. one of Metamorph's),
    /// with mirror pairs from `symmetric` (metadata limb ids) or, without
    /// it, found geometrically.
    pub fn from_morphology(m: &Morphology, symmetric: Option<&[[usize; 2]]>) -> Result<Design> {
        let torso = m.torso();
        let mut limbs: Vec<LimbGene> = Vec::new();
        for b in &m.bodies[1..] {
            let g = &b.geom;
            let [from, to] = g
                .fromto
                .ok_or_else(|| anyhow!("limb {}: capsule without fromto", b.name))?;
            if norm3(from) > 1e-9 {
                bail!(
                    "limb {}: capsule does not start at the body origin (not a UNIMAL limb)",
                    b.name
                );
            }
            let span = norm3(to);
            let d = [to[0] / span, to[1] / span, to[2] / span];
            let theta = snap_deg(d[1].atan2(d[0]).to_degrees());
            let phi = snap_deg(d[2].clamp(-1.0, 1.0).acos().to_degrees());
            let parent = b.parent.filter(|&p| p > 0).map(|p| p - 1);
            let p_r = match parent {
                None => torso.geom.radius,
                Some(p) => limbs[p].radius,
            };
            // Site = body origin minus the parent's radius along the limb.
            let site_pos = sub3(b.pos, sph(p_r, theta, phi));
            let site = match parent {
                None => {
                    if norm3(site_pos) > 0.015 {
                        bail!("limb {}: not attached at the torso centre", b.name);
                    }
                    Site::TorsoCentre
                }
                Some(p) => {
                    let pl = &limbs[p];
                    let mid = sph(pl.radius + pl.length / 2.0, pl.theta, pl.phi);
                    let end = sph(pl.radius + pl.length, pl.theta, pl.phi);
                    let (dm, de) = (norm3(sub3(site_pos, mid)), norm3(sub3(site_pos, end)));
                    if de <= dm && de < 0.015 {
                        Site::End
                    } else if dm < 0.015 {
                        Site::Mid
                    } else {
                        bail!(
                            "limb {}: attached neither at the middle nor at the end of {}",
                            b.name,
                            pl.name
                        );
                    }
                }
            };
            let (x_axis, y_axis) = geom_axes(to);
            let mut joints = Vec::new();
            for j in &b.joints {
                let near = |a: [f64; 3]| norm3(sub3(a, j.axis)) < 2e-3;
                let axis = if near(x_axis) {
                    Axis::X
                } else if near(y_axis) {
                    Axis::Y
                } else {
                    bail!(
                        "limb {}: joint {} axis {:?} is neither the limb's x nor y axis",
                        b.name,
                        j.name,
                        j.axis
                    );
                };
                joints.push(JointGene {
                    name: j.name.clone(),
                    axis,
                    range: j.range_deg,
                    gear: j.gear,
                    damping: j.damping,
                    stiffness: j.stiffness,
                    armature: j.armature,
                });
            }
            limbs.push(LimbGene {
                name: b.name.clone(),
                parent,
                site,
                theta,
                phi,
                length: span - g.radius,
                radius: g.radius,
                density: g.density,
                fixed: Some(FixedGeometry {
                    pos: b.pos,
                    to,
                    joint_pos: b.joints.iter().map(|j| j.pos).collect(),
                    joint_axis: b.joints.iter().map(|j| file_axis(j.axis)).collect(),
                }),
                joints,
                mirror: None,
            });
        }
        let mut design = Design {
            torso_name: torso.name.clone(),
            torso_radius: torso.geom.radius,
            torso_density: torso.geom.density,
            torso_z: (torso.pos[0] == 0.0 && torso.pos[1] == 0.0).then_some(torso.pos[2]),
            limbs,
        };
        match symmetric {
            Some(pairs) => {
                let ids: Vec<Option<usize>> = design
                    .limbs
                    .iter()
                    .map(|l| Morphology::limb_id(&l.name))
                    .collect();
                let index = |id: usize| {
                    ids.iter()
                        .position(|&l| l == Some(id))
                        .ok_or_else(|| anyhow!("metadata names limb {id}, the robot has none"))
                };
                for &[a, b] in pairs {
                    let (ia, ib) = (index(a)?, index(b)?);
                    design.limbs[ia].mirror = Some(ib);
                    design.limbs[ib].mirror = Some(ia);
                }
            }
            None => design.find_mirrors(),
        }
        Ok(design)
    }

    /// Pairs limbs whose parents are twins (or the same) and whose
    /// directions mirror through the xz plane.
    fn find_mirrors(&mut self) {
        let n = self.limbs.len();
        for i in 0..n {
            if self.limbs[i].mirror.is_some() {
                continue;
            }
            for j in (i + 1)..n {
                let (a, b) = (&self.limbs[i], &self.limbs[j]);
                if b.mirror.is_some() {
                    continue;
                }
                let parents_match = match (a.parent, b.parent) {
                    (None, None) => true,
                    (Some(pa), Some(pb)) => pa == pb || self.limbs[pa].mirror == Some(pb),
                    _ => false,
                };
                let mirrored = (a.theta + b.theta).rem_euclid(360.0).abs() < 1e-6
                    && (a.phi - b.phi).abs() < 1e-6
                    && !(parents_match && a.parent == b.parent && in_plane(a.theta, a.phi));
                if parents_match
                    && mirrored
                    && a.site == b.site
                    && (a.length - b.length).abs() < 1e-9
                    && a.joints.len() == b.joints.len()
                {
                    self.limbs[i].mirror = Some(j);
                    self.limbs[j].mirror = Some(i);
                    break;
                }
            }
        }
    }

    /// Limb groups that vary together: a twin pair or a single limb.
    fn groups(&self) -> Vec<Vec<usize>> {
        let mut out = Vec::new();
        for (i, l) in self.limbs.iter().enumerate() {
            match l.mirror {
                Some(j) if j < i => {}
                Some(j) => out.push(vec![i, j]),
                None => out.push(vec![i]),
            }
        }
        out
    }
}

/// The axis a file holds, as written (MuJoCo normalises; the UNIMAL files
/// write 4 decimals, e.g. 0.7071, which this restores).
fn file_axis(a: [f64; 3]) -> [f64; 3] {
    a.map(|x| (x * 1e4).round() / 1e4)
}

/// Directions read back from centimetre-rounded files land within a few
/// degrees of DERL's 45° grid.
fn snap_deg(a: f64) -> f64 {
    let g = (a / 45.0).round() * 45.0;
    let r = if (a - g).abs() < 3.0 { g } else { a };
    if r == -180.0 {
        180.0
    } else if r == 0.0 {
        0.0
    } else {
        r
    }
}

// ---------------------------------------------------------------- variants

/// A variant of `base` that keeps its limb tree (parents, sites, joint axes,
/// names) and changes its kinematics or its dynamics.
///
/// A kinematic variant may not make capsules overlap that did not overlap
/// in `base` (Metamorph's robots have a few touching pairs of their own).
pub fn variant(base: &Design, kind: VariantKind, rng: &mut ChaCha8Rng) -> Design {
    let allowed = base.overlapping_pairs();
    for _ in 0..100 {
        let mut d = base.clone();
        match kind {
            VariantKind::Kinematic => {
                vary_kinematics(&mut d, rng);
                let fits = d.overlapping_pairs().iter().all(|p| allowed.contains(p));
                if d != *base && fits {
                    return d;
                }
            }
            VariantKind::Dynamic => {
                vary_dynamics(&mut d, rng);
                if d != *base {
                    return d;
                }
            }
        }
    }
    // Lengths, angles and ranges that never fit: vary the ranges alone,
    // which cannot make capsules overlap.
    let mut d = base.clone();
    for g in d.groups() {
        let r = *JOINT_RANGES.choose(rng).expect("non-empty");
        for &i in &g {
            for j in &mut d.limbs[i].joints {
                j.range = [r[0] as f64, r[1] as f64];
            }
        }
    }
    d
}

impl Design {
    /// Forgets the file geometry of limb `i` and everything below it.
    fn unfix(&mut self, i: usize) {
        self.torso_z = None;
        self.limbs[i].fixed = None;
        for c in 0..self.limbs.len() {
            if self.limbs[c].parent == Some(i) {
                self.unfix(c);
            }
        }
    }
}

fn vary_kinematics(d: &mut Design, rng: &mut ChaCha8Rng) {
    for g in d.groups() {
        let lead = d.limbs[g[0]].clone();
        if rng.gen_bool(0.5) {
            let length = *LIMB_LENGTHS.choose(rng).expect("non-empty");
            for &i in &g {
                if d.limbs[i].length != length {
                    d.limbs[i].length = length;
                    d.unfix(i);
                }
            }
        }
        if rng.gen_bool(0.5) {
            let ranges: Vec<[f64; 2]> = lead
                .joints
                .iter()
                .map(|_| {
                    let r = *JOINT_RANGES.choose(rng).expect("non-empty");
                    [r[0] as f64, r[1] as f64]
                })
                .collect();
            for &i in &g {
                for (j, r) in d.limbs[i].joints.iter_mut().zip(&ranges) {
                    j.range = *r;
                }
            }
        }
        if rng.gen_bool(0.5) {
            let mut theta = *THETAS.choose(rng).expect("non-empty");
            let phi = *PHIS.choose(rng).expect("non-empty");
            let shared_site = g.len() == 2 && d.limbs[g[0]].parent == d.limbs[g[1]].parent;
            // Twins at one site keep their sides (a swap is the same robot).
            if shared_site && theta.to_radians().sin() * lead.theta.to_radians().sin() < 0.0 {
                theta = mirror_theta(theta);
            }
            let ok = if g.len() == 1 {
                in_plane(theta, phi)
            } else {
                !shared_site || !in_plane(theta, phi)
            };
            let before: Vec<(f64, f64)> = g
                .iter()
                .map(|&i| (d.limbs[i].theta, d.limbs[i].phi))
                .collect();
            if ok {
                d.limbs[g[0]].theta = theta;
                d.limbs[g[0]].phi = phi;
                if g.len() == 2 {
                    d.limbs[g[1]].theta = mirror_theta(theta);
                    d.limbs[g[1]].phi = phi;
                }
                if g.iter().any(|&i| d.degenerate_direction(i)) {
                    for (&i, &(t, p)) in g.iter().zip(&before) {
                        d.limbs[i].theta = t;
                        d.limbs[i].phi = p;
                    }
                } else {
                    for (&i, &(t, p)) in g.iter().zip(&before) {
                        if (t, p) != (d.limbs[i].theta, d.limbs[i].phi) {
                            d.unfix(i);
                        }
                    }
                }
            }
        }
    }
}

fn vary_dynamics(d: &mut Design, rng: &mut ChaCha8Rng) {
    d.torso_density = *DENSITIES.choose(rng).expect("non-empty");
    let limb_density = *DENSITIES.choose(rng).expect("non-empty");
    for l in &mut d.limbs {
        l.density = limb_density;
    }
    for g in d.groups() {
        let n = d.limbs[g[0]].joints.len();
        for k in 0..n {
            let gear = rng
                .gen_bool(0.5)
                .then(|| *GEARS.choose(rng).expect("non-empty"));
            let damping = rng
                .gen_bool(0.5)
                .then(|| *DAMPINGS.choose(rng).expect("non-empty"));
            let armature = rng
                .gen_bool(0.5)
                .then(|| *ARMATURES.choose(rng).expect("non-empty"));
            for &i in &g {
                let j = &mut d.limbs[i].joints[k];
                if let Some(v) = gear {
                    j.gear = v;
                }
                if let Some(v) = damping {
                    j.damping = v;
                }
                if let Some(v) = armature {
                    j.armature = v;
                }
            }
        }
    }
}

// ---------------------------------------------------------------- writing

/// One robot ready to write: file stem, XML text, metadata.
pub struct Generated {
    pub name: String,
    pub xml: String,
    pub metadata: Metadata,
}

/// The RNG for robot `index` of a run with `seed`: each robot has its own
/// stream, so robot i is the same whatever `count` is.
pub fn robot_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// Builds `count` random robots (in memory, each checked by the loader).
pub fn random_robots(count: usize, seed: u64) -> Result<Vec<Generated>> {
    (0..count).map(|i| random_robot(i, seed)).collect()
}

/// Robot `index` of `random_robots(count, seed)`, for any `count > index`.
pub fn random_robot(index: usize, seed: u64) -> Result<Generated> {
    let d = random_design(&mut robot_rng(seed, index));
    finish(format!("gen-s{seed}-{index:04}"), &d)
}

/// Builds `count` variants of the robot in `of`.
pub fn variant_robots(
    of: &Path,
    kind: VariantKind,
    count: usize,
    seed: u64,
) -> Result<Vec<Generated>> {
    let m = mjcf::load(of)?;
    let symmetric = read_metadata_beside(of)?;
    let base = Design::from_morphology(&m, symmetric.as_ref().map(|md| &md.symmetric_limbs[..]))
        .with_context(|| {
            format!(
                "robot file {}: cannot recover its UNIMAL design",
                of.display()
            )
        })?;
    let stem = of
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "robot".into());
    let tag = match kind {
        VariantKind::Kinematic => "kin",
        VariantKind::Dynamic => "dyn",
    };
    (0..count)
        .map(|i| {
            let d = variant(&base, kind, &mut robot_rng(seed, i));
            finish(format!("{stem}-{tag}-s{seed}-{i:04}"), &d)
        })
        .collect()
}

/// Metamorph's metadata for `DIR/xml/NAME.xml` lives at `DIR/metadata/NAME.json`.
pub fn read_metadata_beside(xml: &Path) -> Result<Option<Metadata>> {
    let (Some(dir), Some(stem)) = (xml.parent().and_then(Path::parent), xml.file_stem()) else {
        return Ok(None);
    };
    let path = dir.join("metadata").join(stem).with_extension("json");
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("metadata file {}: cannot read", path.display()))?;
    let md = serde_json::from_str(&text)
        .with_context(|| format!("metadata file {}: not Metamorph metadata", path.display()))?;
    Ok(Some(md))
}

fn finish(name: String, d: &Design) -> Result<Generated> {
    let xml = d.to_xml();
    let metadata = d.metadata();
    // Our own loader must read it back with the same counts.
    let m = mjcf::parse(&xml, &format!("{name}.xml (generated)"))?;
    if m.dof != metadata.dof || m.num_limbs != metadata.num_limbs {
        bail!("generated {name}: loader disagrees with the design");
    }
    Ok(Generated {
        name,
        xml,
        metadata,
    })
}

/// Writes robots into `out/xml` and `out/metadata` (atomically, file by file).
pub fn write_all(robots: &[Generated], out: &Path) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for r in robots {
        let xml = out.join("xml").join(format!("{}.xml", r.name));
        let meta = out.join("metadata").join(format!("{}.json", r.name));
        write_atomic(&xml, r.xml.as_bytes())?;
        let mut js = serde_json::to_string_pretty(&r.metadata)?;
        js.push('\n');
        write_atomic(&meta, js.as_bytes())?;
        written.push(xml);
    }
    Ok(written)
}

pub fn write_random(count: usize, seed: u64, out: &Path) -> Result<Vec<PathBuf>> {
    write_all(&random_robots(count, seed)?, out)
}

pub fn write_variants(
    of: &Path,
    kind: VariantKind,
    count: usize,
    seed: u64,
    out: &Path,
) -> Result<Vec<PathBuf>> {
    write_all(&variant_robots(of, kind, count, seed)?, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn centimetres_round_like_numpy() {
        // numpy: round(np.float64(0.175), 2) == 0.18, 0.125 -> 0.12, 0.045 -> 0.04.
        assert_eq!(cm(0.175), 0.18);
        assert_eq!(cm(0.125), 0.12);
        assert_eq!(cm(0.375), 0.38);
        assert_eq!(cm(-0.175), -0.18);
        assert_eq!(cm(0.045), 0.04);
        assert_eq!(cm(-0.001).to_bits(), 0.0f64.to_bits(), "no -0");
        // DERL's sph2cart(0.35, 45°, 135°).
        assert_eq!(sph(0.35, 45.0, 135.0), [0.18, 0.18, -0.25]);
    }

    #[test]
    fn numbers_are_written_exactly_and_without_minus_zero() {
        assert_eq!(num(-0.0), "0");
        assert_eq!(num(1.0), "1");
        assert_eq!(num(0.7071), "0.7071");
        assert_eq!(num(-0.18000000000000002), "-0.18000000000000002");
        assert_eq!(nums(&[0.0, -0.05, 0.45]), "0 -0.05 0.45");
    }

    #[test]
    fn segment_distances() {
        let o = [0.0; 3];
        // Parallel, 0.3 apart.
        let d = segment_distance(o, [1.0, 0.0, 0.0], [0.0, 0.3, 0.0], [1.0, 0.3, 0.0]);
        assert!((d - 0.3).abs() < 1e-12);
        // Crossing at right angles, 0.2 apart in z.
        let d = segment_distance(
            [-1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.2],
            [0.0, 1.0, 0.2],
        );
        assert!((d - 0.2).abs() < 1e-12);
        // End point to end point.
        let d = segment_distance(o, [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 1.0, 0.0]);
        assert!((d - 1.0).abs() < 1e-12);
        // A point (the torso centre) against a segment.
        let d = segment_distance([0.0, 0.5, 0.0], [1.0, 0.5, 0.0], o, o);
        assert!((d - 0.5).abs() < 1e-12);
    }

    #[test]
    fn mirror_twins_are_reflections() {
        let mut rng = robot_rng(1, 0);
        for _ in 0..20 {
            let d = random_design(&mut rng);
            let frames = d.frames();
            for (i, l) in d.limbs.iter().enumerate() {
                if let Some(j) = l.mirror {
                    let (a, b) = (frames[i].world, frames[j].world);
                    assert_eq!([a[0], -a[1], a[2]], b);
                    assert_eq!(frames[i].to.map(|x| x.abs()), frames[j].to.map(|x| x.abs()));
                }
            }
            assert!(!d.self_intersects());
        }
    }
}
