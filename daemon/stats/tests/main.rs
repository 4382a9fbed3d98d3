//! rig-stats' integration tests, one binary: the statistics against independent references
//! (the study's printed figures, scipy/statsmodels fixtures) and properties that hold for any data.
//! Each module opens with what it proves.

mod properties;
mod reference;
mod studentized_range;
