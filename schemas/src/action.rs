//! The action `(s, d, g)` of the paper, its bounds and the two search spaces.

use serde::{Deserialize, Serialize};

/// Number of servos on the hand (two per finger, fingers m1, m2, m3).
pub const SERVO_COUNT: usize = 6;

/// Finger of each servo id 0..5.
pub const SERVO_FINGERS: [&str; SERVO_COUNT] = ["m1", "m1", "m2", "m2", "m3", "m3"];

/// One trial's action: servo deltas `s` (degrees), catch delay `d` (seconds) and grasp offset
/// `g` (millimetres, positive towards the object's green marker).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Action {
    /// Spin: servo angle changes relative to the pre-spin angles, servo ids 0..5, degrees.
    pub servo_deltas_deg: [f64; SERVO_COUNT],
    /// Delay between the end of the spin and the start of m1's catch, seconds.
    pub catch_delay_secs: f64,
    /// Horizontal grasp offset from the object's geometric centre, millimetres.
    pub grasp_offset_mm: f64,
}

/// Inclusive bounds of every action parameter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionBounds {
    /// Servo deltas, degrees (the hand's servos are limited to about +-20 degrees).
    pub servo_delta_deg: (f64, f64),
    /// Catch delay, seconds.
    pub catch_delay_secs: (f64, f64),
    /// Grasp offset, millimetres (keeps the fingers on the object).
    pub grasp_offset_mm: (f64, f64),
}

/// The bounds the optimiser and the recorder enforce.
pub const BOUNDS: ActionBounds = ActionBounds {
    servo_delta_deg: (-20.0, 20.0),
    catch_delay_secs: (0.0, 0.5),
    grasp_offset_mm: (-40.0, 40.0),
};

/// Which parameters the optimiser searches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SearchSpace {
    /// `(s, d, g)`: all eight parameters.
    Full,
    /// `(s, d)`: seven parameters, grasp at the centre (`g = 0`).
    Sd,
}

impl SearchSpace {
    /// Number of searched parameters.
    pub fn dimension(self) -> usize {
        match self {
            SearchSpace::Full => 8,
            SearchSpace::Sd => 7,
        }
    }

    /// Lower and upper bounds of the searched parameters, in vector order.
    pub fn bounds(self) -> (Vec<f64>, Vec<f64>) {
        let mut lo = vec![BOUNDS.servo_delta_deg.0; SERVO_COUNT];
        let mut hi = vec![BOUNDS.servo_delta_deg.1; SERVO_COUNT];
        lo.push(BOUNDS.catch_delay_secs.0);
        hi.push(BOUNDS.catch_delay_secs.1);
        if self == SearchSpace::Full {
            lo.push(BOUNDS.grasp_offset_mm.0);
            hi.push(BOUNDS.grasp_offset_mm.1);
        }
        (lo, hi)
    }
}

/// An action parameter outside its bounds, or not a finite number.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{parameter} = {value} is outside its bounds [{min}, {max}]")]
pub struct OutOfBounds {
    /// Parameter name, e.g. `servo_deltas_deg[2]`.
    pub parameter: String,
    /// The offending value.
    pub value: f64,
    /// Lower bound.
    pub min: f64,
    /// Upper bound.
    pub max: f64,
}

/// A search vector that is not an action.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VectorError {
    /// The vector's length does not match the search space.
    #[error("a {space:?} action vector has {expected} values, got {found}")]
    Length {
        /// The search space.
        space: SearchSpace,
        /// Its dimension.
        expected: usize,
        /// The vector's length.
        found: usize,
    },
    /// A value is outside its bounds.
    #[error(transparent)]
    OutOfBounds(#[from] OutOfBounds),
}

impl Action {
    /// The hand-crafted initial action: m2 pushes, m1 pulls back out of the way, m3 holds still,
    /// a quarter-second catch delay and a centre grasp. It is the CMA-ES starting mean, and (as
    /// in the paper) it does not spin any of the pens: m1 and m2 do not get far enough out of
    /// the object's way.
    pub const INITIAL: Action = Action {
        servo_deltas_deg: [-12.0, 0.0, 12.0, 0.0, 0.0, 0.0],
        catch_delay_secs: 0.25,
        grasp_offset_mm: 0.0,
    };

    /// Checks every parameter against [`BOUNDS`].
    pub fn validate(&self) -> Result<(), OutOfBounds> {
        let check = |parameter: String, value: f64, (min, max): (f64, f64)| {
            if value.is_finite() && value >= min && value <= max {
                Ok(())
            } else {
                Err(OutOfBounds {
                    parameter,
                    value,
                    min,
                    max,
                })
            }
        };
        for (i, &v) in self.servo_deltas_deg.iter().enumerate() {
            check(format!("servo_deltas_deg[{i}]"), v, BOUNDS.servo_delta_deg)?;
        }
        check(
            "catch_delay_secs".into(),
            self.catch_delay_secs,
            BOUNDS.catch_delay_secs,
        )?;
        check(
            "grasp_offset_mm".into(),
            self.grasp_offset_mm,
            BOUNDS.grasp_offset_mm,
        )
    }

    /// The searched parameters as a vector (`s`, `d`, and `g` in the full space).
    pub fn to_vector(&self, space: SearchSpace) -> Vec<f64> {
        let mut v = self.servo_deltas_deg.to_vec();
        v.push(self.catch_delay_secs);
        if space == SearchSpace::Full {
            v.push(self.grasp_offset_mm);
        }
        v
    }

    /// Builds an action from a search vector, checked against [`BOUNDS`]: a vector of the
    /// wrong length or outside the bounds is an error, never silently replaced.
    pub fn from_vector(v: &[f64], space: SearchSpace) -> Result<Action, VectorError> {
        if v.len() != space.dimension() {
            return Err(VectorError::Length {
                space,
                expected: space.dimension(),
                found: v.len(),
            });
        }
        let mut servo_deltas_deg = [0.0; SERVO_COUNT];
        servo_deltas_deg.copy_from_slice(&v[..SERVO_COUNT]);
        let action = Action {
            servo_deltas_deg,
            catch_delay_secs: v[SERVO_COUNT],
            grasp_offset_mm: if space == SearchSpace::Full {
                v[SERVO_COUNT + 1]
            } else {
                0.0
            },
        };
        action.validate()?;
        Ok(action)
    }

    /// The schema message for this action.
    pub fn to_proto(&self) -> crate::softspin::Action {
        crate::softspin::Action {
            servo_deltas_deg: self.servo_deltas_deg.to_vec(),
            catch_delay_secs: self.catch_delay_secs,
            grasp_offset_mm: self.grasp_offset_mm,
        }
    }
}
