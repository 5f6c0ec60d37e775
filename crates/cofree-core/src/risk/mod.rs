//! Risk estimation: a batch of candidate chunks for one state -> risk in [0, 1], predicted
//! minimum distance (mm) and time to contact (s) per candidate.
//!
//! [`GeometricRisk`] maps the geometric horizon check of each candidate to a risk with a
//! documented monotone function; a learned estimator (ONNX) implements the same trait.

#[cfg(feature = "onnx")]
mod onnx;
#[cfg(feature = "onnx")]
mod runtime;

#[cfg(feature = "onnx")]
pub use onnx::{
    ACTION_WIDTH, EstimatorMetadata, MetadataCalibration, MetadataDims, MetadataLabel,
    MetadataTensor, OnnxRisk, OnnxRiskOptions, SelfTest,
};
#[cfg(feature = "onnx")]
pub use runtime::{ORT_DYLIB_ENV, resolve_runtime, venv_runtime};

use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

use crate::error::Result;

/// What the geometry core found for one candidate (its IK'd horizon).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CandidateGeometry {
    /// Limit-feasible.
    pub feasible: bool,
    /// Contact on a waypoint (or on the swept motion, when that was checked).
    pub contact: bool,
    /// Minimum signed distance over the horizon (m).
    pub d_min: f64,
    /// Time to first contact (s); the horizon duration when there is none.
    pub ttc: f64,
}

/// The state and the candidates of one control cycle, as an estimator sees them.
#[derive(Clone, Copy, Debug)]
pub struct RiskBatch<'a> {
    /// Joint positions (rad / m), joint-vector order.
    pub q: &'a [f64],
    /// Tool-frame poses of both arms (world frame).
    pub ee: &'a [Isometry3<f64>; 2],
    /// Gripper joint positions, left then right (m).
    pub grippers: &'a [f64],
    /// The VLA's visual embedding (may be empty).
    pub z: &'a [f32],
    /// Steps per candidate.
    pub horizon: usize,
    /// Cartesian action stream per candidate: `N x horizon x 14` (per arm dx, dy, dz (m),
    /// rx, ry, rz (rad), gripper target).
    pub actions: &'a [f64],
    /// Geometric check per candidate.
    pub geometry: &'a [CandidateGeometry],
    /// Control period the actions are spaced by (s).
    pub dt: f64,
}

impl RiskBatch<'_> {
    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.geometry.len()
    }

    /// True when there is no candidate.
    pub fn is_empty(&self) -> bool {
        self.geometry.is_empty()
    }
}

/// One candidate's estimate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RiskEstimate {
    /// Calibrated collision risk in [0, 1].
    pub risk: f64,
    /// Predicted minimum distance over the horizon (mm, >= 0).
    pub d_min_mm: f64,
    /// Predicted time to contact (s, >= 0).
    pub ttc_s: f64,
}

/// Anything that scores a batch of candidates for one state.
pub trait RiskEstimator: Send {
    /// A short name for logs (`geometric`, `onnx:<file>`).
    fn name(&self) -> &str;
    /// Writes one estimate per candidate into `out` (`out.len() == batch.len()`).
    fn estimate(&mut self, batch: &RiskBatch<'_>, out: &mut [RiskEstimate]) -> Result<()>;
    /// True when the estimate uses every candidate's geometry (then it is computed for each
    /// candidate; otherwise only the chosen one is checked geometrically, by the floor).
    fn needs_geometry(&self) -> bool {
        true
    }
}

/// Risk from geometry alone:
///
/// `risk = 1` for an infeasible candidate or one in contact, else the logistic
/// `1 / (1 + exp((d_min - d_mid) / d_scale))`, strictly decreasing in the horizon's minimum
/// distance. With the defaults (`d_mid` 20 mm, `d_scale` 5 mm) the gate blocks
/// (risk > 0.85) below ~11 mm and resumes (risk <= 0.30) above ~24 mm. The predicted
/// distance and TTC are the geometric ones.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[serde(default, deny_unknown_fields)]
pub struct GeometricRisk {
    /// Distance (m) at which the risk is 0.5.
    pub d_mid: f64,
    /// Distance scale (m) of the logistic.
    pub d_scale: f64,
}

impl Default for GeometricRisk {
    fn default() -> Self {
        Self {
            d_mid: 0.020,
            d_scale: 0.005,
        }
    }
}

impl GeometricRisk {
    /// The risk of one candidate's geometry.
    pub fn risk_of(&self, g: &CandidateGeometry) -> f64 {
        if !g.feasible || g.contact {
            return 1.0;
        }
        let x = (g.d_min - self.d_mid) / self.d_scale.max(1e-9);
        1.0 / (1.0 + x.exp())
    }
}

impl RiskEstimator for GeometricRisk {
    fn name(&self) -> &str {
        "geometric"
    }

    fn estimate(&mut self, batch: &RiskBatch<'_>, out: &mut [RiskEstimate]) -> Result<()> {
        for (o, g) in out.iter_mut().zip(batch.geometry) {
            *o = RiskEstimate {
                risk: self.risk_of(g),
                d_min_mm: (g.d_min * 1000.0).max(0.0),
                ttc_s: g.ttc.max(0.0),
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geometric_risk_is_monotone_and_bounded() {
        let g = GeometricRisk::default();
        let mut last = 2.0;
        for mm in 0..200 {
            let r = g.risk_of(&CandidateGeometry {
                feasible: true,
                contact: false,
                d_min: mm as f64 / 1000.0,
                ttc: 0.5,
            });
            assert!((0.0..=1.0).contains(&r) && r < last);
            last = r;
        }
        let bad = CandidateGeometry {
            feasible: false,
            contact: false,
            d_min: 1.0,
            ttc: 0.5,
        };
        assert_eq!(g.risk_of(&bad), 1.0);
    }
}
