//! The `[physics]` section of a run config and its command-line form:
//! a profile (`default` | `fast` | `mujoco` | `mujoco-pyramidal`) plus
//! overrides of single factors. A run stores its physics with every factor
//! written out (`explicit`), so its config states the physics it ran even
//! if a profile changes later.

use anyhow::{bail, Context, Result};
use serde::{Deserialize, Serialize};

use super::physics_params::{
    Contacts, Coriolis, FrictionCombine, FrictionCone, JointLimits, PhysicsParams, Profile,
};

/// `[physics]`: every key but `profile` overrides one factor of it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsConfig {
    #[serde(default)]
    pub profile: Profile,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub substeps: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub solver_iterations: Option<usize>,
    /// "hard" | "speculative" | "soft" | "mujoco"
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joint_limits: Option<JointLimits>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit_frequency: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub limit_damping_ratio: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_frequency: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_damping_ratio: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prediction_distance: Option<f64>,
    /// "average" | "max"
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_combine: Option<FrictionCombine>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub self_contacts: Option<bool>,
    /// "implicit" | "explicit"
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coriolis: Option<Coriolis>,
    /// "spring" | "mujoco"
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contacts: Option<Contacts>,
    /// "elliptic" | "pyramidal"
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction_cone: Option<FrictionCone>,
}

/// Largest substep and solver-iteration counts a config may ask for.
pub const MAX_SUBSTEPS: usize = 64;

impl PhysicsConfig {
    pub fn of_profile(profile: Profile) -> Self {
        PhysicsConfig {
            profile,
            ..Default::default()
        }
    }

    /// The profile's settings with the overrides applied.
    pub fn params(&self) -> PhysicsParams {
        let mut p = self.profile.params();
        macro_rules! over {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { p.$f = v; } )* };
        }
        over!(
            substeps,
            solver_iterations,
            joint_limits,
            limit_frequency,
            limit_damping_ratio,
            contact_frequency,
            contact_damping_ratio,
            prediction_distance,
            friction_combine,
            self_contacts,
            coriolis,
            contacts,
            friction_cone
        );
        p
    }

    /// The same physics with every factor written out.
    pub fn explicit(&self) -> Self {
        let p = self.params();
        PhysicsConfig {
            profile: self.profile,
            substeps: Some(p.substeps),
            solver_iterations: Some(p.solver_iterations),
            joint_limits: Some(p.joint_limits),
            limit_frequency: Some(p.limit_frequency),
            limit_damping_ratio: Some(p.limit_damping_ratio),
            contact_frequency: Some(p.contact_frequency),
            contact_damping_ratio: Some(p.contact_damping_ratio),
            prediction_distance: Some(p.prediction_distance),
            friction_combine: Some(p.friction_combine),
            self_contacts: Some(p.self_contacts),
            coriolis: Some(p.coriolis),
            contacts: Some(p.contacts),
            friction_cone: Some(p.friction_cone),
        }
    }

    /// Range checks; errors name the key (`physics.KEY`).
    pub fn validate(&self) -> Result<()> {
        let p = self.params();
        for (key, v) in [
            ("substeps", p.substeps),
            ("solver_iterations", p.solver_iterations),
        ] {
            if !(1..=MAX_SUBSTEPS).contains(&v) {
                bail!("physics.{key} = {v}: must be 1 to {MAX_SUBSTEPS}");
            }
        }
        // (key, value, whether 0 is allowed)
        for (key, v, zero_ok) in [
            ("limit_frequency", p.limit_frequency, false),
            ("limit_damping_ratio", p.limit_damping_ratio, true),
            ("contact_frequency", p.contact_frequency, false),
            ("contact_damping_ratio", p.contact_damping_ratio, true),
            ("prediction_distance", p.prediction_distance, true),
        ] {
            let ok = v.is_finite() && if zero_ok { v >= 0.0 } else { v > 0.0 };
            if !ok {
                let want = if zero_ok { "≥ 0" } else { "> 0" };
                bail!("physics.{key} = {v}: must be finite and {want}");
            }
        }
        if p.prediction_distance > 1.0 {
            bail!(
                "physics.prediction_distance = {}: more than 1 m",
                p.prediction_distance
            );
        }
        Ok(())
    }

    /// This section with `KEY=VALUE` overrides (the section's own keys; a
    /// value that is not TOML is taken as a string, so `joint_limits=soft`
    /// works unquoted). `origin` names the source in errors.
    pub fn with_overrides(&self, sets: &[String], origin: &str) -> Result<Self> {
        let mut table = match toml::Value::try_from(self).expect("physics serialises") {
            toml::Value::Table(t) => t,
            _ => unreachable!("a struct serialises to a table"),
        };
        for s in sets {
            let (k, v) = s
                .split_once('=')
                .with_context(|| format!("{origin} {s:?}: want KEY=VALUE"))?;
            let (k, v) = (k.trim(), v.trim());
            let value = toml::from_str::<toml::Table>(&format!("v = {v}"))
                .ok()
                .and_then(|mut t| t.remove("v"))
                .unwrap_or_else(|| toml::Value::String(v.to_string()));
            table.insert(k.to_string(), value);
        }
        let c: PhysicsConfig = toml::Value::Table(table)
            .try_into()
            .map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        c.validate().with_context(|| origin.to_string())?;
        Ok(c)
    }

    /// The physics a stored config (a run's config.toml, a checkpoint's
    /// config metadata) ran with: its `[physics]`, or `fast` when it has
    /// none: configs written before the section existed all ran `fast`.
    pub fn of_stored(text: &str, origin: &str) -> Result<Self> {
        let v: toml::Table = toml::from_str(text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))?;
        let c = match v.get("physics") {
            Some(t) => {
                let mut c: PhysicsConfig = t
                    .clone()
                    .try_into()
                    .map_err(|e| anyhow::anyhow!("{origin}: [physics]: {e}"))?;
                // configs written before the key existed ran spring contacts
                c.contacts.get_or_insert(Contacts::Spring);
                // and rapier's circular friction bound
                c.friction_cone.get_or_insert(FrictionCone::Elliptic);
                c
            }
            None => PhysicsConfig::of_profile(Profile::Fast).explicit(),
        };
        c.validate().with_context(|| origin.to_string())?;
        Ok(c)
    }

    /// One line for messages: the profile and every factor.
    pub fn describe(&self) -> String {
        let p = self.params();
        format!(
            "profile {}, {} substeps × {} iterations, {:?} limits ({} Hz, ζ {}), contacts {} Hz ζ {}, \
             prediction {} m, {:?} friction, {:?} friction cone, self contacts {}, {:?} Coriolis, {:?} contact normals",
            self.profile.name(),
            p.substeps,
            p.solver_iterations,
            p.joint_limits,
            p.limit_frequency,
            p.limit_damping_ratio,
            p.contact_frequency,
            p.contact_damping_ratio,
            p.prediction_distance,
            p.friction_combine,
            p.friction_cone,
            p.self_contacts,
            p.coriolis,
            p.contacts
        )
    }
}

/// `--physics PROFILE` and `--physics-set KEY=VALUE`, for the commands
/// that step environments.
#[derive(clap::Args, Clone, Debug, Default)]
pub struct PhysicsArgs {
    /// Physics profile (replaces the physics the command would use: a
    /// checkpoint's own for eval, `default` elsewhere).
    #[arg(long = "physics", value_enum)]
    pub profile: Option<Profile>,
    /// Override one physics setting (a key of a config's [physics]
    /// section, e.g. substeps=2, joint_limits=soft); repeatable.
    #[arg(long = "physics-set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

impl PhysicsArgs {
    pub fn is_empty(&self) -> bool {
        self.profile.is_none() && self.set.is_empty()
    }

    /// `base` with these arguments applied.
    pub fn apply(&self, base: &PhysicsConfig) -> Result<PhysicsConfig> {
        let start = match self.profile {
            Some(p) => PhysicsConfig::of_profile(p),
            None => base.clone(),
        };
        start.with_overrides(&self.set, "--physics-set")
    }

    /// The `default` profile with these arguments applied.
    pub fn resolve(&self) -> Result<PhysicsParams> {
        Ok(self.apply(&PhysicsConfig::default())?.params())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_apply_on_the_profile() {
        let c = PhysicsConfig::of_profile(Profile::Fast)
            .with_overrides(
                &["substeps=3".into(), "joint_limits=soft".into()],
                "--physics-set",
            )
            .unwrap();
        let p = c.params();
        assert_eq!(p.substeps, 3);
        assert_eq!(p.joint_limits, JointLimits::Soft);
        assert_eq!(p.solver_iterations, PhysicsParams::fast().solver_iterations);
        // explicit() keeps the physics and writes every factor
        let e = c.explicit();
        assert_eq!(e.params(), p);
        assert!(e.contact_frequency.is_some() && e.self_contacts.is_some());
    }

    #[test]
    fn bad_overrides_name_the_key() {
        let base = PhysicsConfig::default();
        let e = format!(
            "{:#}",
            base.with_overrides(&["substeps=0".into()], "--physics-set")
                .unwrap_err()
        );
        assert!(
            e.contains("physics.substeps") && e.contains("--physics-set"),
            "{e}"
        );
        let e = format!(
            "{:#}",
            base.with_overrides(&["substepz=2".into()], "--physics-set")
                .unwrap_err()
        );
        assert!(e.contains("substepz") && e.contains("--physics-set"), "{e}");
        let e = format!(
            "{:#}",
            base.with_overrides(&["joint_limits=rubber".into()], "--physics-set")
                .unwrap_err()
        );
        assert!(e.contains("rubber"), "{e}");
        assert!(base.with_overrides(&["substeps".into()], "x").is_err());
        let e = format!(
            "{:#}",
            base.with_overrides(&["contact_frequency=-1".into()], "--physics-set")
                .unwrap_err()
        );
        assert!(e.contains("physics.contact_frequency"), "{e}");
    }

    #[test]
    fn a_stored_config_without_physics_ran_fast() {
        let c = PhysicsConfig::of_stored("seed = 1\n[env]\ntask = \"flat\"\n", "old.toml").unwrap();
        assert_eq!(c.params(), PhysicsParams::fast());
        // a stored section without `contacts` or `friction_cone` was written
        // before the key existed, by builds whose contacts were all springs
        // under the circle
        let c = PhysicsConfig::of_stored("[physics]\nprofile = \"default\"\n", "new.toml").unwrap();
        assert_eq!(
            c.params(),
            PhysicsParams {
                contacts: Contacts::Spring,
                friction_cone: FrictionCone::Elliptic,
                ..PhysicsParams::default()
            }
        );
        let e = PhysicsConfig::of_stored("[physics]\nsubsteps = 0\n", "bad.toml").unwrap_err();
        assert!(format!("{e:#}").contains("bad.toml"));
    }

    #[test]
    fn a_stored_config_without_the_contact_model_ran_spring_contacts() {
        // whatever the profile says today
        let c = PhysicsConfig::of_stored("[physics]\nprofile = \"mujoco\"\n", "old.toml").unwrap();
        assert_eq!(c.params().contacts, Contacts::Spring);
        let c = PhysicsConfig::of_stored(
            "[physics]\nprofile = \"fast\"\ncontacts = \"mujoco\"\n",
            "new.toml",
        )
        .unwrap();
        assert_eq!(c.params().contacts, Contacts::Mujoco);
        let c = PhysicsConfig::of_profile(Profile::Fast)
            .with_overrides(&["contacts=mujoco".into()], "--physics-set")
            .unwrap();
        assert_eq!(c.explicit().contacts, Some(Contacts::Mujoco));
        let e = PhysicsConfig::of_profile(Profile::Fast)
            .with_overrides(&["contacts=soft".into()], "--physics-set")
            .unwrap_err();
        assert!(format!("{e:#}").contains("contacts"), "{e:#}");
    }

    #[test]
    fn args_replace_or_amend_the_base() {
        let base = PhysicsConfig::of_profile(Profile::Fast)
            .with_overrides(&["substeps=2".into()], "x")
            .unwrap();
        let keep = PhysicsArgs {
            profile: None,
            set: vec!["solver_iterations=3".into()],
        };
        let p = keep.apply(&base).unwrap().params();
        assert_eq!((p.substeps, p.solver_iterations), (2, 3));
        let replace = PhysicsArgs {
            profile: Some(Profile::Fast),
            set: vec![],
        };
        assert_eq!(
            replace.apply(&base).unwrap().params(),
            PhysicsParams::fast()
        );
    }
}
