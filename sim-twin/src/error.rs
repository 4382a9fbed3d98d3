//! The error type of the DEM engine: every refusal names what is wrong and what to change.

use thiserror::Error;

/// Everything the engine can refuse or stop on.
#[derive(Debug, Error)]
pub enum SimError {
    /// A parameter is NaN, infinite, negative or out of its range.
    #[error("invalid parameter {what} = {value}: {hint}")]
    InvalidParameter {
        /// Which parameter (with its owner, e.g. `material 0 (urea) shear_modulus_pa`).
        what: String,
        /// The value given.
        value: f64,
        /// What is allowed.
        hint: &'static str,
    },
    /// The time step is above the Rayleigh limit.
    #[error("time step {dt_s:e} s is above the Rayleigh limit {rayleigh_s:e} s (smallest particle {radius_m:e} m); use at most {rayleigh_s:e} s, typically 20 % of it")]
    StepTooLarge {
        /// The requested step.
        dt_s: f64,
        /// The Rayleigh step of the stiffest/smallest particle.
        rayleigh_s: f64,
        /// Radius of that particle.
        radius_m: f64,
    },
    /// Two initial particles overlap by more than the allowed fraction.
    #[error("initial particles {i} and {j} overlap by {overlap_m:e} m ({percent:.1} % of the smaller radius, limit {limit_percent:.1} %); move them apart or use a looser packing")]
    InitialOverlap {
        /// First particle index.
        i: usize,
        /// Second particle index.
        j: usize,
        /// Overlap depth.
        overlap_m: f64,
        /// Overlap as percent of the smaller radius.
        percent: f64,
        /// Allowed percent.
        limit_percent: f64,
    },
    /// A particle is outside the simulation domain.
    #[error("particle {particle} left the domain at step {step} (position [{:.4e}, {:.4e}, {:.4e}] m, domain [{:.4e}, {:.4e}, {:.4e}]..[{:.4e}, {:.4e}, {:.4e}] m); enlarge the domain, close the geometry, or remove particles below an outlet", position[0], position[1], position[2], lo[0], lo[1], lo[2], hi[0], hi[1], hi[2])]
    LeftDomain {
        /// Step number.
        step: u64,
        /// Particle index.
        particle: usize,
        /// Its position.
        position: [f64; 3],
        /// Domain lower corner.
        lo: [f64; 3],
        /// Domain upper corner.
        hi: [f64; 3],
    },
    /// A NaN or infinity appeared in the state.
    #[error("non-finite {quantity} of particle {particle} at step {step}; reduce the time step or check the parameters")]
    NonFinite {
        /// Step number at which it appeared.
        step: u64,
        /// Particle index.
        particle: usize,
        /// Which quantity (position, velocity, angular velocity).
        quantity: &'static str,
    },
    /// A triangle mesh is unusable.
    #[error("mesh {source_name}: {message}")]
    Mesh {
        /// File or mesh name.
        source_name: String,
        /// What is wrong (with the triangle index where it applies).
        message: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A file has the wrong content.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line (0 where not applicable).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// Anything else the configuration gets wrong (an unknown material index, …).
    #[error("{0}")]
    Config(String),
}

/// Check a parameter is finite and ≥ 0 (or > 0 with `strict`).
pub(crate) fn check_nonneg(
    what: impl Into<String>,
    value: f64,
    strict: bool,
) -> Result<(), SimError> {
    if !value.is_finite() || value < 0.0 || (strict && value == 0.0) {
        return Err(SimError::InvalidParameter {
            what: what.into(),
            value,
            hint: if strict {
                "must be finite and > 0"
            } else {
                "must be finite and >= 0"
            },
        });
    }
    Ok(())
}
