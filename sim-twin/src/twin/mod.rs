//! The digital twin of the bench: the study's hopper and fluted metering wheel, scaled so that a
//! 30 s prediction runs in minutes on the rig's 2-core computer, and the same case exported as a
//! LIGGGHTS deck for full scale on a cluster.
//!
//! A prediction ([`predict`]) loads the charge (1 kg by default) into the hopper on a lattice,
//! lets it settle with the wheel stopped, then starts the metering wheel at the run's speed and
//! the hopper's vibration (frequency, amplitude, principal direction) and reports the mass that
//! leaves the metering box in the duration (30 s), the discharge-rate curve, the retained mass,
//! the scaling used, the engine version, the wall time, the particle count and the steps
//! ([`Prediction`]). Geometry: [`geometry`] (its docs say which dimensions are the study's and
//! which are assumptions).
//!
//! # Scaling
//! One kilogram of the study's urea spheres (R = 0.8475 mm) is ~317 000 particles and a 30 s run
//! ~8 million steps at 20 % of the Rayleigh step: some 10¹² particle-steps, days on 2 cores. The
//! twin scales the model down in two documented ways ([`Scale`]; the values used are recorded in
//! every prediction's [`Scaling`]):
//!
//! - **Coarse graining by k** (default 3): particles k times larger, with the same density,
//!   Young's modulus, Poisson ratio, restitution, static friction and rolling friction; the
//!   charge keeps its mass, so N falls as k⁻³. This is the similarity scaling of Bierwisch,
//!   Kraft, Riedel & Moseler (2009, J. Mech. Phys. Solids 57, 10–31), also used by Radl,
//!   Radeke, Khinast & Sundaresan (2011, parcel-based DEM): under a given bulk stress σ the
//!   contact force grows as σ d² ∝ k², and a Hertz contact with unchanged E* carries it at
//!   the same overlap *relative* to the radius, so bulk stresses, packing and the dissipation
//!   per collision (set by e) are unchanged; friction and rolling-friction coefficients are
//!   ratios of forces and torques and stay as they are. Cohesion: the JKR surface energy is
//!   scaled by k. The pull-off force 1.5 πγR* then grows as k² (γ and R* both × k), as the
//!   contact forces do, so the bulk cohesive stress
//!   (pull-off force per d² of section) stays the same, and with it the critical arching span
//!   of the study's Equation (2), B_cr ∝ c/(ρb g); the granular Bond number (pull-off over
//!   weight) falls as 1/k. What coarse graining cannot keep: anything measured in particle
//!   diameters. The outlet is D/d = 29.5 diameters unscaled and 9.8 at k = 3 (Beverloo's
//!   (D − 1.5 d)^{5/2} falls by 25 %); the 12 mm flutes are 2.4 d deep at k = 3; wall layers are
//!   thicker. Cases whose outlet falls under 5 d ([`MIN_OUTLET_OVER_D`], where Beverloo's law
//!   breaks down) or whose flutes fall under 1.5 d are refused ([`TwinErrorKind::ScaleTooCoarse`]).
//!   The step (20 % of Rayleigh, ∝ R) grows as k, so the cost falls as k⁴.
//! - **Reduced shear modulus** (default: both moduli × 0.01, particle 2.8e5 Pa, PP wall 7e6 Pa,
//!   so every E* and G* ratio is kept): the step grows as the modulus' −1/2 power (×10). A
//!   softer contact is the usual DEM speed-up (Lommen, Schott & Lodewijks 2014, Particuology 12,
//!   107–112, study its effect on bulk behaviour); overlaps grow as the modulus' −2/3 power, to
//!   about 1.5 % of d at the bottom of the settled bed (0.07 % unscaled; coarse graining alone
//!   keeps the ratio), and contact durations as its −2/5 power (×6.3, to ~0.4 ms, 1/40 of the
//!   58.33 Hz period). Its effect on the metered rate is measured, not assumed (docs/dem.md,
//!   "Effect of the scaling on the discharge rate": about +20 % at /100 against the full
//!   modulus at k = 3 in the slice case; coarse graining alone, −29 % at k = 3; the rig's two
//!   together, −15 % against the unscaled model). Cohesion is where
//!   a soft model departs most: JKR's pull-off force does not depend on E, but its range and
//!   contact radius do.
//! - **Hopper slice** (optional, [`TwinGeometry::slice_width_m`]): a walled slab |y| ≤ W/2 of the
//!   whole geometry (wheel and box shortened to fit), for cases small enough to run unscaled;
//!   its effect on discharge is measured in docs/dem.md.
//!
//! The neighbour skin scales with k (0.4 mm × k). The time step stays the configured fraction
//! (0.2) of the scaled particle's Rayleigh step and must resolve the vibration (≥ 20 steps a
//! period, else [`TwinErrorKind::ExcitationOutOfRange`]).
//!
//! # Caching
//! [`TwinCase::cache_key`] is a stable key of every input that changes the result, with the
//! excitation rounded to [`FREQUENCY_STEP_HZ`], [`AMPLITUDE_STEP_MM`] and [`DIRECTION_STEP`] and
//! the metering speed to [`METERING_STEP_RPM`]; [`predict`] simulates exactly the rounded case.
//!
//! # Layout
//! - [`case`]: the case, its validation and errors, the scaling, the cache key;
//! - [`geometry`]: hopper, metering box and wheel as meshes, and the slice;
//! - [`run`]: the model on rigd's engine and [`predict`];
//! - [`jkr`]: the study's JKR sensitivity case;
//! - [`liggghts`]: the same case as a LIGGGHTS deck, its runner and its output reader;
//! - [`rom`]: the reduced-order model of the bench's discharge, fitted to predictions.

pub mod case;
pub mod geometry;
pub mod jkr;
pub mod liggghts;
pub mod rom;
pub mod run;

pub use case::{
    engine_version, CacheKey, Excitation, Scale, Scaling, TwinCase, TwinError, TwinErrorKind,
    AMPLITUDE_STEP_MM, DIRECTION_STEP, FREQUENCY_STEP_HZ, MAX_AMPLITUDE_MM, MAX_FREQUENCY_HZ,
    MAX_METERING_RPM, MAX_PEAK_ACCELERATION_G, METERING_STEP_RPM, MIN_FLUTE_DEPTH_OVER_D,
    MIN_OUTLET_OVER_D, TWIN_MODEL_VERSION,
};
pub use geometry::TwinGeometry;
pub use run::{
    predict, Engine, MassPoint, Model, Phase, Prediction, Progress, RatePoint, RunControl,
};
