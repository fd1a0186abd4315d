//! A UNIMAL robot as MuJoCo compiles it: the data every simulator backend and
//! Metamorph's limb-token observation read. Built by [`crate::sim::mjcf`].
//!
//! Conventions (all MuJoCo's): quaternions are `[w, x, y, z]`; positions in
//! metres; every `pos`/`quat` is in the frame named in its comment; angles
//! are radians unless the field name ends in `_deg`.

use serde::{Deserialize, Serialize};

/// Geometric primitive of a body's single geom.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GeomKind {
    Sphere,
    Capsule,
}

/// The one collision/mass geom of a body.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Geom {
    pub name: String,
    pub kind: GeomKind,
    /// Sphere or capsule radius (MuJoCo `geom_size[0]`).
    pub radius: f64,
    /// Capsule half-length of the cylindrical part (`geom_size[1]`); 0 for a sphere.
    pub half_length: f64,
    /// Capsule end points `[from, to]` in the body frame, as written in `fromto`.
    pub fromto: Option<[[f64; 3]; 2]>,
    /// Geom centre in the body frame (`geom_pos`; the capsule's midpoint).
    pub pos: [f64; 3],
    /// Geom orientation in the body frame (`geom_quat`). For a capsule MuJoCo
    /// puts the local z axis along `from - to`.
    pub quat: [f64; 4],
    pub density: f64,
    /// Sliding, torsional, rolling friction (`geom_friction`).
    pub friction: [f64; 3],
    pub condim: i32,
}

impl Geom {
    /// Volume of the primitive (capsule: cylinder plus two hemispheres).
    pub fn volume(&self) -> f64 {
        let r = self.radius;
        let sphere = 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        match self.kind {
            GeomKind::Sphere => sphere,
            GeomKind::Capsule => std::f64::consts::PI * r * r * 2.0 * self.half_length + sphere,
        }
    }
}

/// One hinge joint of a limb (the torso's free joint is not listed here).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Joint {
    pub name: String,
    /// Default class the joint used (`normal_joint`, ...), if any.
    pub class: Option<String>,
    /// Unit rotation axis in the body frame (`jnt_axis`: the file's axis, normalised).
    pub axis: [f64; 3],
    /// Anchor in the body frame (`jnt_pos`).
    pub pos: [f64; 3],
    /// Whether the range is enforced (`jnt_limited`).
    pub limited: bool,
    /// Range in degrees, as the file states it after class defaults.
    pub range_deg: [f64; 2],
    /// Range in radians (`jnt_range`).
    pub range_rad: [f64; 2],
    /// Motor gear (`actuator_gear[0]`); 0 when no motor drives the joint.
    pub gear: f64,
    /// Index of the driving `<motor>` in the file's `<actuator>` list.
    pub actuator: Option<usize>,
    pub damping: f64,
    pub stiffness: f64,
    pub armature: f64,
}

/// One rigid body: the torso (index 0) or a limb.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub name: String,
    /// Index of the parent body in [`Morphology::bodies`]; `None` for the torso.
    pub parent: Option<usize>,
    /// Body frame in the parent frame (`body_pos`, `body_quat`); world frame for the torso.
    pub pos: [f64; 3],
    pub quat: [f64; 4],
    /// Body frame in the world at qpos0 (`xpos`, `xquat` after `mj_forward`).
    pub world_pos: [f64; 3],
    pub world_quat: [f64; 4],
    pub geom: Geom,
    /// Inertial frame in the body frame (`body_ipos`, `body_iquat`).
    pub ipos: [f64; 3],
    pub iquat: [f64; 4],
    /// `body_mass` (density × volume).
    pub mass: f64,
    /// Principal moments of inertia in the inertial frame (`body_inertia`).
    pub inertia: [f64; 3],
    /// The body's hinge joints in file order (at most two).
    pub joints: Vec<Joint>,
}

/// A whole robot. `bodies[0]` is the torso; bodies are in file order
/// (depth-first), so every parent index is smaller than its child's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Morphology {
    /// The file it was loaded from.
    pub file: String,
    pub bodies: Vec<Body>,
    /// Name of the torso's free joint.
    pub root_joint: String,
    /// Actuated hinges (number of `<motor>` elements).
    pub dof: usize,
    /// Bodies other than the torso.
    pub num_limbs: usize,
    pub total_mass: f64,
    /// `<option timestep>` of the file (MuJoCo's default 0.002 when absent).
    pub timestep: f64,
}

impl Morphology {
    pub fn torso(&self) -> &Body {
        &self.bodies[0]
    }

    /// Torso height at qpos0 (the reference for the fall termination).
    pub fn torso_height(&self) -> f64 {
        self.bodies[0].world_pos[2]
    }

    /// All hinge joints with their body index, bodies in file order.
    pub fn joints(&self) -> impl Iterator<Item = (usize, &Joint)> {
        self.bodies
            .iter()
            .enumerate()
            .flat_map(|(b, body)| body.joints.iter().map(move |j| (b, j)))
    }

    /// The numeric suffix of a limb name (`limb/7` → 7), as Metamorph's
    /// metadata indexes limbs.
    pub fn limb_id(name: &str) -> Option<usize> {
        name.rsplit('/').next()?.parse().ok()
    }
}

// --- small rigid-body helpers (MuJoCo's formulas, wxyz quaternions) ---

/// Rotation matrix (row-major) of a unit quaternion, as `mju_quat2Mat`.
pub fn quat_to_mat(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    if w == 1.0 && x == 0.0 && y == 0.0 && z == 0.0 {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let (q00, q01, q02, q03) = (w * w, w * x, w * y, w * z);
    let (q11, q12, q13) = (x * x, x * y, x * z);
    let (q22, q23, q33) = (y * y, y * z, z * z);
    [
        [q00 + q11 - q22 - q33, 2.0 * (q12 - q03), 2.0 * (q13 + q02)],
        [2.0 * (q12 + q03), q00 - q11 + q22 - q33, 2.0 * (q23 - q01)],
        [2.0 * (q13 - q02), 2.0 * (q23 + q01), q00 - q11 - q22 + q33],
    ]
}

pub fn mat_vec(m: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    ]
}

/// Rotates `v` by the unit quaternion `q`.
pub fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    mat_vec(&quat_to_mat(q), v)
}

/// Hamilton product `a ⊗ b` (as `mju_mulQuat`).
pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// MuJoCo's `mjEPS`: what its compiler takes as too small a squared length.
pub const MJ_EPS: f64 = 1e-14;

/// MuJoCo's `mjuu_normvec`: makes `v` unit and returns its length; returns 0
/// and leaves `v` as it is when the squared length is below `MJ_EPS` (so the
/// compiler's "too small" cuts at a length of 1e-7). A squared length that
/// overflows gives an infinite length and a zero vector, as there.
pub fn normvec(v: &mut [f64]) -> f64 {
    let mut n = 0.0;
    for x in v.iter() {
        n += x * x;
    }
    if n < MJ_EPS {
        return 0.0;
    }
    let n = n.sqrt();
    if (n - 1.0).abs() > MJ_EPS {
        for x in v.iter_mut() {
            *x /= n;
        }
    }
    n
}

pub fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// The rotation taking +z onto `vec`, as MuJoCo's compiler does it for
/// `fromto` geoms (`mjuu_z2quat`): a 180° turn about x when `vec` is along -z.
pub fn z_to_vec_quat(vec: [f64; 3]) -> [f64; 4] {
    // cross((0,0,1), vec)
    let mut axis = [-vec[1], vec[0], 0.0];
    let s = norm3(axis);
    if s < 1e-10 {
        axis = [1.0, 0.0, 0.0];
    } else {
        axis = [axis[0] / s, axis[1] / s, axis[2] / s];
    }
    let ang = s.atan2(vec[2]);
    let (sh, ch) = ((ang / 2.0).sin(), (ang / 2.0).cos());
    [ch, axis[0] * sh, axis[1] * sh, axis[2] * sh]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12)
    }

    /// MuJoCo's cut: a squared length below 1e-14 (a length of 1e-7) is 0.
    #[test]
    fn normvec_cuts_where_mujoco_does() {
        let mut v = [3.0, 0.0, 4.0];
        assert_eq!(normvec(&mut v), 5.0);
        assert!(close(&v, &[0.6, 0.0, 0.8]));
        let mut short = [9e-8, 0.0, 0.0];
        assert_eq!(normvec(&mut short), 0.0);
        assert_eq!(short, [9e-8, 0.0, 0.0], "left as it was");
        assert!(normvec(&mut [1.1e-7, 0.0, 0.0]) > 0.0);
        let mut huge = [1e300, 1.0, 0.0];
        assert_eq!(normvec(&mut huge), f64::INFINITY);
        assert_eq!(huge, [0.0; 3]);
    }

    #[test]
    fn z_to_vec_maps_z_onto_the_direction() {
        for v in [
            [1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [-1.0, 0.0, -1.0],
            [0.3, 0.4, 0.5],
            [0.0, 0.0, -2.0],
        ] {
            let q = z_to_vec_quat(v);
            let n = norm3(v);
            let z = rotate(q, [0.0, 0.0, 1.0]);
            assert!(close(&z, &[v[0] / n, v[1] / n, v[2] / n]), "{v:?} -> {z:?}");
        }
        // MuJoCo's value for a capsule whose from-to runs along -x (z axis +x).
        let q = z_to_vec_quat([0.45, 0.0, 0.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(&q, &[h, 0.0, h, 0.0]));
    }

    #[test]
    fn quat_mul_composes_rotations() {
        let a = z_to_vec_quat([1.0, 0.0, 0.0]);
        let b = z_to_vec_quat([0.0, 1.0, 0.0]);
        let v = [0.1, -0.2, 0.3];
        let lhs = rotate(quat_mul(a, b), v);
        let rhs = rotate(a, rotate(b, v));
        assert!(close(&lhs, &rhs));
    }
}
