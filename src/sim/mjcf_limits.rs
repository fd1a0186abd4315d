//! MuJoCo's limited ranges: a range attribute that its flag switches on
//! (`limited`/`range` and `actuatorfrclimited`/`actuatorfrcrange` on a
//! hinge, `ctrllimited`/`ctrlrange` and `forcelimited`/`forcerange` on an
//! actuator). MuJoCo's compiler refuses a range that is on and whose lower
//! end is not below its upper one ("range[0] should be smaller than
//! range[1] in joint", "invalid control range for actuator", "invalid force
//! range for actuator", …); the loader reads every pair the same way.

use anyhow::{bail, Result};

/// A flag, the range it switches on, and how errors name the range.
#[derive(Clone, Copy, Debug)]
pub struct Pair {
    pub flag: &'static str,
    pub range: &'static str,
    pub what: &'static str,
}

pub const JOINT_RANGE: Pair = Pair {
    flag: "limited",
    range: "range",
    what: "joint range",
};
pub const JOINT_FORCE: Pair = Pair {
    flag: "actuatorfrclimited",
    range: "actuatorfrcrange",
    what: "joint actuatorfrcrange",
};
pub const CTRL: Pair = Pair {
    flag: "ctrllimited",
    range: "ctrlrange",
    what: "motor ctrlrange",
};
pub const FORCE: Pair = Pair {
    flag: "forcelimited",
    range: "forcerange",
    what: "motor forcerange",
};

/// What one element says of a pair, its class defaults resolved.
pub struct Given<'a> {
    /// How errors point at the element (`<motor name="m"> (line 9)`).
    pub at: &'a str,
    pub flag: Option<&'a str>,
    pub range: Option<[f64; 2]>,
    /// The range is its default class's, not written on the element.
    pub range_from_class: bool,
}

/// The range when it is on, `None` when off. `autolimits`: `<compiler
/// autolimits>` (MuJoCo's default true: an unwritten or `auto` flag is on
/// when a range is written).
pub fn limited(p: Pair, g: &Given, autolimits: bool) -> Result<Option<[f64; 2]>> {
    let on = match g.flag {
        Some("true") => true,
        Some("false") => false,
        None | Some("auto") => {
            if !autolimits && g.range.is_some_and(|r| r != [0.0, 0.0]) {
                bail!(
                    "{}: {} is given without {} under <compiler autolimits=\"false\"> \
                     (MuJoCo refuses it; write {}=\"true\" or \"false\")",
                    g.at,
                    p.range,
                    p.flag,
                    p.flag
                );
            }
            // MuJoCo takes an automatic range that is not increasing as no
            // limit at all; refused here as the mistake it most likely is.
            g.range.is_some()
        }
        Some(other) => bail!(
            "{}: {}=\"{other}\" is not true, false or auto",
            g.at,
            p.flag
        ),
    };
    if !on {
        return Ok(None);
    }
    let r = g.range.unwrap_or([0.0, 0.0]);
    // `!(a < b)`, not `a >= b`: the loader refuses NaN before, but an
    // unordered pair must never pass.
    if !(r[0] < r[1]) {
        let why = match (g.range.is_some(), g.range_from_class) {
            (false, _) => format!("; {} is true but no {} is given", p.flag, p.range),
            (true, true) => format!("; {} comes from its default class", p.range),
            (true, false) => String::new(),
        };
        bail!(
            "{}: {} [{}, {}] is empty (lower must be below upper{why})",
            g.at,
            p.what,
            r[0],
            r[1]
        );
    }
    Ok(Some(r))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn given(flag: Option<&'static str>, range: Option<[f64; 2]>) -> Given<'static> {
        Given {
            at: "<motor> (line 3)",
            flag,
            range,
            range_from_class: false,
        }
    }

    fn err(g: &Given, autolimits: bool) -> String {
        format!("{:#}", limited(CTRL, g, autolimits).unwrap_err())
    }

    #[test]
    fn on_off_and_auto() {
        let up = Some([-1.0, 1.0]);
        for flag in [Some("true"), Some("auto"), None] {
            assert_eq!(limited(CTRL, &given(flag, up), true).unwrap(), up);
        }
        assert_eq!(
            limited(CTRL, &given(Some("false"), up), true).unwrap(),
            None
        );
        // off: whatever the range, as MuJoCo
        let back = Some([1.0, -1.0]);
        assert_eq!(
            limited(CTRL, &given(Some("false"), back), true).unwrap(),
            None
        );
        // auto without a range: off
        assert_eq!(limited(CTRL, &given(None, None), true).unwrap(), None);
        assert_eq!(limited(CTRL, &given(None, None), false).unwrap(), None);
    }

    #[test]
    fn inverted_and_empty_ranges_that_are_on_are_refused() {
        for (flag, range, want) in [
            (
                Some("true"),
                Some([1.0, -1.0]),
                "motor ctrlrange [1, -1] is empty",
            ),
            (
                Some("true"),
                Some([0.5, 0.5]),
                "motor ctrlrange [0.5, 0.5] is empty",
            ),
            (
                Some("true"),
                None,
                "[0, 0] is empty (lower must be below upper; ctrllimited is true but no \
                 ctrlrange is given)",
            ),
            (None, Some([1.0, -1.0]), "motor ctrlrange [1, -1] is empty"),
            (Some("auto"), Some([0.0, 0.0]), "[0, 0] is empty"),
            (Some("true"), Some([f64::NAN, 1.0]), "[NaN, 1] is empty"),
        ] {
            let e = err(&given(flag, range), true);
            assert!(e.starts_with("<motor> (line 3): "), "{e}");
            assert!(e.contains(want), "{flag:?} {range:?}: {want:?} not in {e}");
        }
        let mut g = given(Some("true"), Some([2.0, 1.0]));
        g.range_from_class = true;
        assert!(err(&g, true).contains("ctrlrange comes from its default class"));
    }

    #[test]
    fn autolimits_false_wants_the_flag_written() {
        let e = err(&given(None, Some([-1.0, 1.0])), false);
        assert!(
            e.contains("ctrlrange is given without ctrllimited") && e.contains("autolimits"),
            "{e}"
        );
        assert!(err(&given(Some("auto"), Some([-1.0, 1.0])), false).contains("without"));
        // 0 0 is MuJoCo's "no range" and needs no flag there; written, it is
        // refused as empty here, as under autolimits
        assert!(err(&given(None, Some([0.0, 0.0])), false).contains("[0, 0] is empty"));
        let up = Some([-1.0, 1.0]);
        assert_eq!(limited(CTRL, &given(Some("true"), up), false).unwrap(), up);
    }

    #[test]
    fn a_flag_that_is_not_a_keyword_is_refused() {
        let e = err(&given(Some("yes"), Some([-1.0, 1.0])), true);
        assert!(
            e.contains("ctrllimited=\"yes\" is not true, false or auto"),
            "{e}"
        );
    }
}
