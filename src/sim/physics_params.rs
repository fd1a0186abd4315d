//! The physics settings of a simulation: how a 0.02 s control step is
//! integrated and how contacts and joint limits behave. Named profiles
//! (`Profile`); a run's `[physics]` section (`physics_config`) picks one and
//! overrides single factors. How each factor was measured against MuJoCo:
//! docs/FIDELITY.md, "Physics settings".

use serde::{Deserialize, Serialize};

/// How a hinge's range is enforced.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointLimits {
    /// rapier's rigid multibody limit: it engages only once a joint is
    /// past its range, so a whole step's travel can overshoot.
    Hard,
    /// `Hard` plus a torque cut in the actuators (`Sim::limit_torque`): a
    /// torque that would carry the joint past a limit within this control
    /// step is cut to the one that lands it there.
    Speculative,
    /// A spring–damper past the range: rapier's limit constraint with
    /// `limit_frequency` / `limit_damping_ratio`.
    Soft,
    /// MuJoCo's soft limits as MuJoCo solves them: each hinge's
    /// solreflimit / solimplimit (the UNIMAL files: 0.02 / 1 and
    /// "0 0.99 0.01"), an impedance that rises from 0 at the boundary and
    /// cancels that share of the acceleration into the limit
    /// (`rapier3d::dynamics::MujocoImpedance`, vendor/rapier3d/PATCHED.md).
    Mujoco,
}

/// How the friction of two touching geoms combines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrictionCombine {
    /// rapier's default: the mean of the two.
    Average,
    /// MuJoCo's (geoms of equal priority): the larger of the two.
    Max,
}

/// The set a contact's friction force is bounded to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrictionCone {
    /// rapier's: the circle |f| ≤ μ f_n (MuJoCo's `cone="elliptic"`).
    Elliptic,
    /// MuJoCo's default: the diamond |f₁| + |f₂| ≤ μ f_n in the contact's
    /// two tangent directions (for a floor contact the world x and y
    /// axes, in both simulators), so a diagonal slide meets up to 1/√2 of
    /// the circle's friction (`rapier3d::dynamics::
    /// project_onto_friction_pyramid`, vendor/rapier3d/PATCHED.md).
    Pyramidal,
}

/// How a robot's Coriolis and gyroscopic forces enter a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coriolis {
    /// rapier's semi-implicit terms, in a mass matrix for free motion that
    /// differs from the one constraints are solved with: a large internal
    /// torque held by a constraint (a motor pressing a joint into its
    /// limit) leaves a spurious torque on the torso that grows with its
    /// angular velocity (tests/env_limit_mujoco.rs).
    Implicit,
    /// Explicit forces and one mass matrix for both, as MuJoCo's Euler
    /// integrator (`Multibody::set_explicit_coriolis`, vendor/rapier3d).
    Explicit,
}

/// How a contact's normal force is solved.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Contacts {
    /// rapier's soft contact: a spring–damper on the penetration
    /// (`contact_frequency`, `contact_damping_ratio`), rigid for points
    /// that are still apart (speculative contacts).
    Spring,
    /// MuJoCo's soft contact with its default solref 0.02 / 1 and solimp
    /// 0.9 / 0.95 / 0.001: an impedance that cancels that share of the
    /// acceleration into the ground (so a resting robot sinks a fraction of
    /// a millimetre, not the spring's millimetres), and no force at all
    /// before the bodies touch (`rapier3d::dynamics::MujocoImpedance`,
    /// vendor/rapier3d/PATCHED.md). Friction stays rapier's.
    Mujoco,
}

/// Solver settings per control step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhysicsParams {
    /// rapier steps per control step (collision detection runs once per step).
    pub substeps: usize,
    /// rapier's `num_solver_iterations` (its internal substeps) per step.
    pub solver_iterations: usize,
    pub joint_limits: JointLimits,
    // Real-valued settings are f64 so that a config states them as written
    // (0.005, not 0.004999999888); rapier takes them as f32.
    /// Soft limits only: natural frequency (Hz) and damping ratio of the
    /// limit spring. MuJoCo's solreflimit (timeconst 0.02 s, dampratio 1)
    /// with solimplimit's dmax 0.99 is a mass-normalised spring of
    /// ω = 1 / (dmax · timeconst · dampratio) = 50.5 rad/s (8.04 Hz), ζ = 1.
    pub limit_frequency: f64,
    pub limit_damping_ratio: f64,
    /// Robot–ground contacts' natural frequency (Hz; rapier's static contact
    /// softness); robot–robot contacts take half of it, as rapier's defaults
    /// (60 and 30 Hz) do. MuJoCo's default solref 0.02 / 1 with solimp's
    /// dmax 0.95 is 8.38 Hz, ζ = 1.
    pub contact_frequency: f64,
    pub contact_damping_ratio: f64,
    /// Distance (m) at which rapier creates speculative contacts.
    pub prediction_distance: f64,
    pub friction_combine: FrictionCombine,
    /// Collide robot bodies with each other (parent–child pairs never:
    /// Metamorph filters them). Off is a solver study only.
    pub self_contacts: bool,
    pub coriolis: Coriolis,
    /// The normal force of the robot's contacts (with the ground and
    /// between its own links); `contact_frequency` and
    /// `contact_damping_ratio` apply to `spring` only.
    pub contacts: Contacts,
    /// The friction bound of the robot's contacts.
    pub friction_cone: FrictionCone,
}

/// The named settings a `[physics]` section starts from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Profile {
    /// The setting that keeps the most of a trained policy's return in
    /// MuJoCo (docs/FIDELITY.md): today `mujoco-pyramidal`.
    #[default]
    Default,
    /// One rapier step per control step, one solver iteration, speculative
    /// limits, rapier's contact defaults: the physics of every run before
    /// the profiles existed, about as fast as MuJoCo.
    Fast,
    /// MuJoCo's step as far as rapier has it: 4 solver iterations (its
    /// 0.005 s), its soft joint limits, explicit Coriolis forces and its
    /// soft contact normals, with rapier's circular friction bound. The
    /// default before `mujoco-pyramidal`, at about 0.8× MuJoCo's speed.
    Mujoco,
    /// `mujoco` with MuJoCo's default friction bound, the pyramid, in
    /// MuJoCo's contact frame, and speculative contacts from 0.03 m: its
    /// walking bases keep the most return in MuJoCo (docs/FIDELITY.md).
    #[serde(rename = "mujoco-pyramidal")]
    #[value(name = "mujoco-pyramidal")]
    MujocoPyramidal,
}

impl Profile {
    pub const NAMES: [&'static str; 4] = ["default", "fast", "mujoco", "mujoco-pyramidal"];

    pub fn name(self) -> &'static str {
        match self {
            Profile::Default => "default",
            Profile::Fast => "fast",
            Profile::Mujoco => "mujoco",
            Profile::MujocoPyramidal => "mujoco-pyramidal",
        }
    }

    pub fn params(self) -> PhysicsParams {
        match self {
            Profile::Fast => PhysicsParams::fast(),
            Profile::Mujoco => PhysicsParams::mujoco(),
            Profile::MujocoPyramidal | Profile::Default => PhysicsParams::mujoco_pyramidal(),
        }
    }
}

impl PhysicsParams {
    /// The `fast` profile. Measured on the 100 training robots (zero-action
    /// drop after 200 control steps vs MuJoCo from the rest pose; full
    /// torque ±1 held for 50 steps, overshoot = how far a joint passes its
    /// range, as a fraction of it, `bench env --overshoot`), with
    /// parent–child contacts on in both simulators:
    ///
    /// | solver | drops ≤ 0.1 m (20 / 100) | overshoot median / max robot | speed vs MuJoCo (1 thread) |
    /// |---|---|---|---|
    /// | MuJoCo 0.005 × 4 (soft limits) | — | 12.7 % / 41 % | 1 |
    /// | 1 iteration, hard limits | 17 / 89 | 40 % / 70 % | ~1.5× |
    /// | 1 iteration, speculative limits (`fast`) | 17 / 89 | 8.8 % / 42 % | ~1.4× |
    /// | 2 iterations, hard limits | 20 / 96 | 15 % / 30 % | ~0.75× |
    /// | 4 iterations, hard limits | — | 6 % / 11 % | ~0.4× |
    ///
    /// With Metamorph's filterparent in both simulators, `fast`: drops 18/20
    /// and 95/100, overshoot 7.9 % / 25 % against MuJoCo's 16.2 % / 24 %.
    /// One rapier step of 0.02 s is stable (0 unstable episodes over the
    /// 100 robots × 1000 random steps). Each solver iteration rebuilds and
    /// factors every multibody's dense mass matrix (~60 % of a step), so
    /// iterations cost almost linearly; using 2 iterations only on steps
    /// that near a limit was no cheaper: under random actions nearly every
    /// step does.
    pub fn fast() -> Self {
        Self {
            substeps: 1,
            solver_iterations: 1,
            joint_limits: JointLimits::Speculative,
            limit_frequency: MUJOCO_LIMIT_HZ,
            limit_damping_ratio: 1.0,
            contact_frequency: 60.0,
            contact_damping_ratio: 10.0,
            prediction_distance: 0.02,
            friction_combine: FrictionCombine::Average,
            self_contacts: true,
            coriolis: Coriolis::Implicit,
            contacts: Contacts::Spring,
            friction_cone: FrictionCone::Elliptic,
        }
    }

    /// The `mujoco` profile: `fast` with MuJoCo's 0.005 s step (4 solver
    /// iterations), its limit model, explicit Coriolis forces and its soft
    /// contact normals. The spring contacts keep MuJoCo's softness as a
    /// spring (8.38 Hz, ζ 1), so `contacts = "spring"` on top of it is the
    /// profile as it was before the contact model (docs/FIDELITY.md).
    pub fn mujoco() -> Self {
        Self {
            solver_iterations: 4,
            joint_limits: JointLimits::Mujoco,
            coriolis: Coriolis::Explicit,
            contact_frequency: MUJOCO_CONTACT_HZ,
            contact_damping_ratio: 1.0,
            contacts: Contacts::Mujoco,
            ..Self::fast()
        }
    }

    /// The `mujoco-pyramidal` profile: `mujoco` with the pyramidal friction
    /// cone (in MuJoCo's contact frame, vendor/rapier3d/PATCHED.md) and
    /// speculative contacts from 0.03 m instead of 0.02 m, which hold 96 of
    /// the 100 training robots' drops where 0.02 m holds 93.
    pub fn mujoco_pyramidal() -> Self {
        Self {
            friction_cone: FrictionCone::Pyramidal,
            prediction_distance: 0.03,
            ..Self::mujoco()
        }
    }
}

/// MuJoCo's solreflimit 0.02 / 1 with solimplimit's dmax 0.99 as a
/// natural frequency: 1 / (2π · 0.99 · 0.02) Hz.
pub const MUJOCO_LIMIT_HZ: f64 = 8.038_5;
/// MuJoCo's default contact solref 0.02 / 1 with solimp's dmax 0.95:
/// 1 / (2π · 0.95 · 0.02) Hz.
pub const MUJOCO_CONTACT_HZ: f64 = 8.376_6;

impl Default for PhysicsParams {
    /// The `default` profile.
    fn default() -> Self {
        Profile::Default.params()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mujoco_profile_is_fast_with_mujocos_step_limits_coriolis_and_contacts() {
        let (m, f) = (Profile::Mujoco.params(), PhysicsParams::fast());
        assert_eq!(Profile::Mujoco.name(), "mujoco");
        assert_eq!(
            (
                m.substeps,
                m.solver_iterations,
                m.joint_limits,
                m.coriolis,
                m.contacts
            ),
            (
                1,
                4,
                JointLimits::Mujoco,
                Coriolis::Explicit,
                Contacts::Mujoco
            )
        );
        assert_eq!(
            (m.contact_frequency, m.contact_damping_ratio),
            (8.3766, 1.0)
        );
        // everything else as `fast`
        let back = PhysicsParams {
            solver_iterations: f.solver_iterations,
            joint_limits: f.joint_limits,
            coriolis: f.coriolis,
            contact_frequency: f.contact_frequency,
            contact_damping_ratio: f.contact_damping_ratio,
            contacts: f.contacts,
            ..m
        };
        assert_eq!(back, f);
    }

    #[test]
    fn the_default_is_mujoco_with_the_pyramid_and_contacts_from_3_cm() {
        let (d, m) = (PhysicsParams::default(), PhysicsParams::mujoco());
        assert_eq!(Profile::MujocoPyramidal.params(), d);
        assert_eq!(Profile::MujocoPyramidal.name(), "mujoco-pyramidal");
        assert_eq!(
            (d.friction_cone, d.prediction_distance),
            (FrictionCone::Pyramidal, 0.03)
        );
        let back = PhysicsParams {
            friction_cone: m.friction_cone,
            prediction_distance: m.prediction_distance,
            ..d
        };
        assert_eq!(back, m);
    }

    #[test]
    fn mujoco_frequencies_follow_from_solref_and_solimp() {
        let hz = |dmax: f64, tc: f64| 1.0 / (2.0 * std::f64::consts::PI * dmax * tc);
        assert!((hz(0.99, 0.02) - MUJOCO_LIMIT_HZ).abs() < 1e-3);
        assert!((hz(0.95, 0.02) - MUJOCO_CONTACT_HZ).abs() < 1e-3);
    }
}
