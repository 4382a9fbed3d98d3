//! What several test modules share: the study's sphere (radius, density, mass) and a rayon pool
//! of a chosen size.

/// The study's urea sphere radius, m (diameter 1.695 mm).
pub const R: f64 = 0.8475e-3;

/// The study's urea particle density, kg/m³.
pub const UREA_DENSITY_KG_PER_M3: f64 = 1236.0;

/// Mass of a urea sphere of radius `r_m`, kg.
pub fn urea_mass_kg(r_m: f64) -> f64 {
    UREA_DENSITY_KG_PER_M3 * 4.0 / 3.0 * std::f64::consts::PI * r_m.powi(3)
}

/// Run `f` on a rayon pool of `threads` threads.
pub fn on_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}
