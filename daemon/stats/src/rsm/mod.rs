//! Response-surface methodology, as the study's calibration used it (Design-Expert 11): central
//! composite designs ([`design`]), the full quadratic model with its ANOVA and diagnostics
//! ([`fit`]), and desirability optimisation over the design region ([`optimize`]).
//!
//! Factors are coded: −1 and +1 at the ends of each factor's range, 0 at its centre, ±α on the
//! axes. The model and the optimiser work in coded units; [`design::FactorRange`] maps them to
//! actual values.

pub mod design;
pub mod fit;
pub mod optimize;

pub use design::{central_composite, Design, DesignRun, FactorRange};
pub use fit::{fit_quadratic, AnovaRow, LackOfFit, QuadraticFit, SumOfSquares, Term};
pub use optimize::{maximise_desirability, surface_range, Optimum, SurfaceRange, TargetGoal};

use crate::StatsError;

/// Why a design cannot be made or a model not fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum RsmError {
    /// The design's parameters are wrong.
    #[error("{0}")]
    BadDesign(String),
    /// The data are wrong (non-finite values, ragged rows, no spread).
    #[error("{0}")]
    BadData(String),
    /// Fewer runs than the model needs.
    #[error("{runs} runs are too few for the full quadratic model's {terms} terms: it needs at least {} (one residual degree of freedom)", terms + 1)]
    TooFewRuns {
        /// Runs given.
        runs: usize,
        /// Terms of the model.
        terms: usize,
    },
    /// A term cannot be estimated from the design.
    #[error("the design is singular: term {term} cannot be estimated (its column is a combination of earlier ones)")]
    Singular {
        /// The first term that cannot be estimated.
        term: String,
    },
    /// A distribution call failed.
    #[error("{0}")]
    Stats(#[from] StatsError),
}
