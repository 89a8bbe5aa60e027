//! The three runtime risk cues of RAIL, each a pure function of sensor quantities into a
//! risk in `[0, 1]` plus a fault flag.
//!
//! Fault rule shared by every cue: an input that is non-finite or outside its physical
//! range yields [`CueReading::FAULT`], i.e. maximal risk (`1.0`) with the fault flag set.
//! A broken sensor must raise risk, never hide it.

pub mod curvature;
pub mod ood;
pub mod ttc;

pub use curvature::CurvatureCue;
pub use ood::{OodModel, OodParams};
pub use ttc::TtcCue;

/// Index of a cue in the cue vector `c_t = [r_curv, r_ttc, r_ood]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[repr(u8)]
pub enum Cue {
    /// Curvature mismatch between plan and execution (control integrity).
    Curvature = 0,
    /// Time-to-collision (physical proximity).
    Ttc = 1,
    /// LiDAR observation shift (sensor integrity).
    Ood = 2,
}

impl Cue {
    /// All cues in cue-vector order.
    pub const ALL: [Cue; 3] = [Cue::Curvature, Cue::Ttc, Cue::Ood];

    /// Position of this cue in the cue vector.
    #[inline]
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Short lowercase name, as used in logs and config files.
    pub const fn name(self) -> &'static str {
        match self {
            Cue::Curvature => "curvature",
            Cue::Ttc => "ttc",
            Cue::Ood => "ood",
        }
    }

    /// The cue with index `i` (`0..3`), if any.
    pub const fn from_index(i: usize) -> Option<Cue> {
        match i {
            0 => Some(Cue::Curvature),
            1 => Some(Cue::Ttc),
            2 => Some(Cue::Ood),
            _ => None,
        }
    }
}

/// The output of one cue: its risk and whether its inputs were faulty.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CueReading {
    /// Risk in `[0, 1]`.
    pub risk: f32,
    /// The inputs were non-finite or out of range; `risk` is then `1.0`.
    pub fault: bool,
}

impl CueReading {
    /// Maximal risk because the inputs could not be trusted.
    pub const FAULT: CueReading = CueReading { risk: 1.0, fault: true };

    /// A healthy reading; the risk is clamped to `[0, 1]` and a NaN becomes a fault.
    #[inline]
    pub fn ok(risk: f32) -> Self {
        if risk.is_nan() {
            Self::FAULT
        } else {
            Self { risk: crate::math::unit(risk, 1.0), fault: false }
        }
    }
}
