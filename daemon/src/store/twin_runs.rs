//! The digital twin's predictions (`twin_runs`, `twin_rate_curve`): stored by `rigd campaign
//! --twin` beside the campaign's runs and by `rigd twin run --db` on their own, found again by
//! their cache key.

use super::{software_version, unknown_word, FromRow, Store, StoreError};
use rusqlite::params;
use serde::Serialize;
use sim_twin::twin::{Engine, Prediction};

use super::runs::StoredRatePoint;

/// A prediction to store: the twin's result and where its excitation came from.
#[derive(Debug, Clone)]
pub struct NewTwinRun<'a> {
    /// The campaign it was made for (None: by hand).
    pub campaign_id: Option<i64>,
    /// The result (its excitation is the simulated one, rounded to the cache key's tolerances).
    pub prediction: &'a Prediction,
    /// The case's parameters (materials, rolling model, geometry, charge, phases, seed), as JSON.
    pub parameters: serde_json::Value,
    /// Where the excitation came from, in words (`measured in runs 3, 5`, `nominal`, `given`).
    pub excitation_source: String,
    /// The measured excitation it was rounded from, with the runs it was measured in (None:
    /// not measured).
    pub measured: Option<serde_json::Value>,
    /// The stored prediction whose result this one reuses (same cache key), if any.
    pub cached_from: Option<i64>,
    /// When, Unix s.
    pub created_unix_s: f64,
}

/// One stored prediction.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinRunRow {
    /// Its id.
    pub id: i64,
    /// The campaign it was made for (None: by hand).
    pub campaign_id: Option<i64>,
    /// Treatment.
    pub treatment: String,
    /// The engine.
    pub engine: Engine,
    /// Its name and version.
    pub engine_version: String,
    /// The case's cache key (`tw1-…`).
    pub cache_key: String,
    /// The prediction whose result this row reuses.
    pub cached_from: Option<i64>,
    /// The case's parameters, JSON text.
    pub parameters_json: String,
    /// Simulated vibration frequency, Hz.
    pub frequency_hz: f64,
    /// Simulated peak amplitude, mm.
    pub amplitude_mm: f64,
    /// Simulated direction (unit vector; x along the hopper's length, y along the wheel's
    /// axis, z up).
    pub direction: [f64; 3],
    /// Metering-wheel speed simulated, r/min.
    pub metering_rpm: f64,
    /// Where the excitation came from, in words.
    pub excitation_source: String,
    /// The measured excitation, JSON text (None: not measured).
    pub measured_json: Option<String>,
    /// Coarse-graining factor k.
    pub coarse_graining: f64,
    /// Shear-modulus factor.
    pub shear_modulus_factor: f64,
    /// The full scaling, JSON text.
    pub scaling_json: String,
    /// Simulated discharge time, s.
    pub duration_s: f64,
    /// Mass discharged in `duration_s`, g.
    pub predicted_mass_g: f64,
    /// Charge loaded, g.
    pub inserted_mass_g: f64,
    /// Left in the hopper at the end, g.
    pub retained_mass_g: f64,
    /// Particles.
    pub particles: i64,
    /// Steps.
    pub steps: i64,
    /// Threads or MPI ranks.
    pub threads: i64,
    /// Wall-clock time of the run, s (of the reused run for a cached row).
    pub wall_s: f64,
    /// When it was stored, Unix s.
    pub created_unix_s: f64,
    /// rigd's version that stored it.
    pub software_version: String,
}

fn engine_word(e: Engine) -> &'static str {
    match e {
        Engine::Rigd => "rigd",
        Engine::Liggghts => "liggghts",
    }
}

impl FromRow for TwinRunRow {
    const FROM: &'static str = "twin_runs t";
    const COLUMNS: &'static str = "t.id, t.campaign_id, t.treatment, t.engine, t.engine_version,
        t.cache_key, t.cached_from, t.parameters_json, t.frequency_hz, t.amplitude_mm,
        t.direction_x, t.direction_y, t.direction_z, t.metering_rpm, t.excitation_source,
        t.measured_json, t.coarse_graining, t.shear_modulus_factor, t.scaling_json, t.duration_s,
        t.predicted_mass_g, t.inserted_mass_g, t.retained_mass_g, t.particles, t.steps,
        t.threads, t.wall_s, t.created_unix_s, t.software_version";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        let engine: String = r.get(3)?;
        let engine = match engine.as_str() {
            "rigd" => Engine::Rigd,
            "liggghts" => Engine::Liggghts,
            other => return Err(unknown_word(3, "engine", other)),
        };
        Ok(Self {
            id: r.get(0)?,
            campaign_id: r.get(1)?,
            treatment: r.get(2)?,
            engine,
            engine_version: r.get(4)?,
            cache_key: r.get(5)?,
            cached_from: r.get(6)?,
            parameters_json: r.get(7)?,
            frequency_hz: r.get(8)?,
            amplitude_mm: r.get(9)?,
            direction: [r.get(10)?, r.get(11)?, r.get(12)?],
            metering_rpm: r.get(13)?,
            excitation_source: r.get(14)?,
            measured_json: r.get(15)?,
            coarse_graining: r.get(16)?,
            shear_modulus_factor: r.get(17)?,
            scaling_json: r.get(18)?,
            duration_s: r.get(19)?,
            predicted_mass_g: r.get(20)?,
            inserted_mass_g: r.get(21)?,
            retained_mass_g: r.get(22)?,
            particles: r.get(23)?,
            steps: r.get(24)?,
            threads: r.get(25)?,
            wall_s: r.get(26)?,
            created_unix_s: r.get(27)?,
            software_version: r.get(28)?,
        })
    }
}

/// The first figure of `p` that is not finite, by name (a prediction with one is refused).
fn non_finite(p: &Prediction) -> Option<&'static str> {
    let e = &p.excitation;
    let scalars = [
        ("frequency_hz", e.frequency_hz),
        ("amplitude_mm", e.amplitude_mm),
        (
            "direction",
            e.direction[0] + e.direction[1] + e.direction[2],
        ),
        ("metering_rpm", p.metering_rpm),
        ("duration_s", p.duration_s),
        ("predicted_mass_g", p.predicted_mass_g),
        ("inserted_mass_g", p.inserted_mass_g),
        ("retained_mass_g", p.retained_mass_g),
        ("wall_s", p.wall_s),
        ("coarse_graining", p.scaling.coarse_graining),
        ("shear_modulus_factor", p.scaling.shear_modulus_factor),
    ];
    if let Some((name, _)) = scalars.iter().find(|(_, v)| !v.is_finite()) {
        return Some(name);
    }
    p.rate_curve
        .iter()
        .any(|r| !(r.t_s.is_finite() && r.rate_g_per_s.is_finite()))
        .then_some("rate_curve")
}

impl Store {
    /// Store a prediction and its rate curve in one transaction; its id. A prediction with a
    /// figure that is not finite, or for a campaign the database lacks, is refused and nothing
    /// is written.
    pub fn insert_twin_run(&mut self, new: &NewTwinRun<'_>) -> Result<i64, StoreError> {
        let p = new.prediction;
        if let Some(what) = non_finite(p) {
            return Err(StoreError::Sqlite {
                path: self.path.display().to_string(),
                message: format!(
                    "twin prediction of {} has a {what} that is not a number; nothing was stored",
                    p.treatment
                ),
            });
        }
        if let Some(id) = new.campaign_id {
            self.campaign(id)?;
        }
        let json = |v: &serde_json::Value| v.to_string();
        let scaling = serde_json::to_string(&p.scaling).map_err(|e| StoreError::Sqlite {
            path: self.path.display().to_string(),
            message: format!("twin scaling: {e}"),
        })?;
        let d = p.excitation.direction;
        self.write(|tx| {
            tx.execute(
                "INSERT INTO twin_runs (campaign_id, treatment, engine, engine_version, cache_key,
                    cached_from, parameters_json, frequency_hz, amplitude_mm, direction_x,
                    direction_y, direction_z, metering_rpm, excitation_source, measured_json,
                    coarse_graining, shear_modulus_factor, scaling_json, duration_s,
                    predicted_mass_g, inserted_mass_g, retained_mass_g, particles, steps, threads,
                    wall_s, created_unix_s, software_version)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17,
                    ?18, ?19, ?20, ?21, ?22, ?23, ?24, ?25, ?26, ?27, ?28)",
                params![
                    new.campaign_id,
                    p.treatment,
                    engine_word(p.engine),
                    p.engine_version,
                    p.cache_key,
                    new.cached_from,
                    json(&new.parameters),
                    p.excitation.frequency_hz,
                    p.excitation.amplitude_mm,
                    d[0],
                    d[1],
                    d[2],
                    p.metering_rpm,
                    new.excitation_source,
                    new.measured.as_ref().map(json),
                    p.scaling.coarse_graining,
                    p.scaling.shear_modulus_factor,
                    scaling,
                    p.duration_s,
                    p.predicted_mass_g,
                    p.inserted_mass_g,
                    p.retained_mass_g,
                    p.particles as i64,
                    p.steps as i64,
                    p.threads as i64,
                    p.wall_s,
                    new.created_unix_s,
                    software_version(),
                ],
            )?;
            let id = tx.last_insert_rowid();
            let mut st = tx.prepare(
                "INSERT INTO twin_rate_curve (twin_run_id, t_s, rate_g_per_s) VALUES (?1, ?2, ?3)",
            )?;
            for r in &p.rate_curve {
                st.execute(params![id, r.t_s, r.rate_g_per_s])?;
            }
            Ok(id)
        })
    }

    /// The stored predictions, oldest first: a campaign's (`Some(id)`), or all of them.
    pub fn twin_runs(&self, campaign: Option<i64>) -> Result<Vec<TwinRunRow>, StoreError> {
        match campaign {
            Some(id) => self.rows("WHERE t.campaign_id = ?1 ORDER BY t.id", [id]),
            None => self.rows("ORDER BY t.id", []),
        }
    }

    /// The stored prediction a new one of `cache_key` on `engine` at `engine_version` can
    /// reuse: the oldest that was simulated (not itself reused), if any.
    pub fn cached_twin_run(
        &self,
        cache_key: &str,
        engine: Engine,
        engine_version: &str,
    ) -> Result<Option<TwinRunRow>, StoreError> {
        self.row(
            "WHERE t.cache_key = ?1 AND t.engine = ?2 AND t.engine_version = ?3
               AND t.cached_from IS NULL ORDER BY t.id LIMIT 1",
            params![cache_key, engine_word(engine), engine_version],
        )
    }

    /// Log a twin event of campaign `id` (e.g. `twin-failed`, with the one-line error).
    pub fn log_twin_event(&mut self, id: i64, event: &str, detail: &str) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.execute(
                "INSERT INTO campaign_events (campaign_id, t_unix_s, event, detail)
                 VALUES (?1, ?2, ?3, ?4)",
                params![id, crate::clock::unix_now_s(), event, detail],
            )?;
            Ok(())
        })
    }

    /// The details of campaign `id`'s events named `event`, oldest first.
    pub fn twin_events(&self, id: i64, event: &str) -> Result<Vec<String>, StoreError> {
        self.rows_with(
            "SELECT COALESCE(e.detail, '') FROM campaign_events e
             WHERE e.campaign_id = ?1 AND e.event = ?2 ORDER BY e.rowid",
            params![id, event],
            |r| r.get(0),
        )
    }

    /// A stored prediction's discharge-rate curve (bin middles from the start of metering).
    pub fn twin_rate_curve(&self, twin_run_id: i64) -> Result<Vec<StoredRatePoint>, StoreError> {
        self.rows_with(
            "SELECT k.t_s, k.rate_g_per_s FROM twin_rate_curve k WHERE k.twin_run_id = ?1
             ORDER BY k.t_s",
            [twin_run_id],
            StoredRatePoint::from_row,
        )
    }
}

#[cfg(test)]
mod tests {
    //! Predictions go in whole (row and curve in one transaction) and come back as stored;
    //! the cache look-up finds the simulated one by key, engine and version; a NaN or a
    //! missing campaign leaves nothing behind.
    use super::*;
    use crate::store::test_support::{store, stored_campaign};
    use sim_twin::twin::{Excitation, RatePoint, Scale, TwinCase};

    fn prediction(mass_g: f64) -> Prediction {
        let case = TwinCase::for_treatment_name("58.33Hz/1.2mm").unwrap();
        Prediction {
            engine: Engine::Rigd,
            engine_version: sim_twin::twin::engine_version(),
            cache_key: case.cache_key().to_string(),
            treatment: case.treatment.clone(),
            excitation: Excitation {
                frequency_hz: 58.25,
                amplitude_mm: 1.2,
                direction: [0.05, 0.0, 1.0],
            },
            metering_rpm: 30.0,
            duration_s: 30.0,
            predicted_mass_g: mass_g,
            rate_curve: vec![
                RatePoint {
                    t_s: 0.5,
                    rate_g_per_s: 10.0,
                },
                RatePoint {
                    t_s: 1.5,
                    rate_g_per_s: 19.5,
                },
            ],
            mass_curve: Vec::new(),
            inserted_mass_g: 1000.0,
            retained_mass_g: 1000.0 - mass_g,
            scaling: case.scaling().unwrap(),
            particles: 11752,
            steps: 270_000,
            settle_s: 0.6,
            wall_s: 812.5,
            threads: 2,
        }
    }

    #[test]
    fn a_prediction_round_trips_and_is_found_by_its_key() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let p = prediction(540.25);
        let new = NewTwinRun {
            campaign_id: Some(id),
            prediction: &p,
            parameters: serde_json::json!({"charge_g": 1000.0}),
            excitation_source: "measured in runs 1, 2".into(),
            measured: Some(serde_json::json!({"frequency_hz": 58.31, "runs": [1, 2]})),
            cached_from: None,
            created_unix_s: 1_796_900_000.0,
        };
        let first = store.insert_twin_run(&new).unwrap();
        let rows = store.twin_runs(Some(id)).unwrap();
        assert_eq!(rows.len(), 1);
        let r = &rows[0];
        assert_eq!(r.id, first);
        assert_eq!((r.campaign_id, r.engine), (Some(id), Engine::Rigd));
        assert_eq!(r.predicted_mass_g, 540.25);
        assert_eq!((r.frequency_hz, r.amplitude_mm), (58.25, 1.2));
        assert_eq!(r.direction, [0.05, 0.0, 1.0]);
        assert_eq!(r.coarse_graining, Scale::RIG.coarse_graining);
        assert_eq!(r.wall_s, 812.5);
        assert_eq!(r.cache_key, p.cache_key);
        assert_eq!(r.excitation_source, "measured in runs 1, 2");
        let measured: serde_json::Value =
            serde_json::from_str(r.measured_json.as_deref().unwrap()).unwrap();
        assert_eq!(measured["runs"], serde_json::json!([1, 2]));
        let scaling: sim_twin::twin::Scaling = serde_json::from_str(&r.scaling_json).unwrap();
        assert_eq!(scaling, p.scaling);
        let curve: Vec<(f64, f64)> = store
            .twin_rate_curve(first)
            .unwrap()
            .iter()
            .map(|k| (k.t_s, k.rate_g_per_s))
            .collect();
        assert_eq!(curve, [(0.5, 10.0), (1.5, 19.5)]);

        // A reuse (by hand, no campaign) points at it; the cache look-up still finds the
        // simulated one, and only for its engine and version.
        let again = NewTwinRun {
            campaign_id: None,
            cached_from: Some(first),
            measured: None,
            ..new.clone()
        };
        let second = store.insert_twin_run(&again).unwrap();
        assert_eq!(store.twin_runs(None).unwrap().len(), 2);
        assert_eq!(store.twin_runs(Some(id)).unwrap().len(), 1);
        let hit = store
            .cached_twin_run(&p.cache_key, Engine::Rigd, &p.engine_version)
            .unwrap()
            .unwrap();
        assert_eq!(hit.id, first);
        assert_ne!(hit.id, second);
        assert!(store
            .cached_twin_run(&p.cache_key, Engine::Liggghts, &p.engine_version)
            .unwrap()
            .is_none());
        assert!(store
            .cached_twin_run(&p.cache_key, Engine::Rigd, "sim-twin 0.0.0")
            .unwrap()
            .is_none());
        assert!(store
            .cached_twin_run("tw1-0000000000000000", Engine::Rigd, &p.engine_version)
            .unwrap()
            .is_none());
    }

    #[test]
    fn a_liggghts_run_read_back_goes_into_the_same_records() {
        // A CI-size deck and the outputs a finished LIGGGHTS run of it leaves (written here as
        // LIGGGHTS writes them: the deck's log tags and its discharge table).
        let dir = tempfile::tempdir().unwrap();
        let deck = dir.path().join("deck");
        let mut case = TwinCase::ci(&rig_config::treatment::study_treatments()[0]);
        case.duration_s = 0.2;
        let m = sim_twin::twin::liggghts::export_deck(
            &case,
            &sim_twin::twin::liggghts::DeckOptions::default(),
            &deck,
        )
        .unwrap();
        let out = deck.join("out");
        std::fs::create_dir_all(&out).unwrap();
        let (start, every) = (1000, m.sample_every_steps);
        let mut table = String::from("step t_s discharged_kg atoms mean_speed_m_per_s\n");
        for k in 1..=m.metering_steps / every {
            table.push_str(&format!(
                "{} {} {} {} 0.1\n",
                start + k * every,
                (k * every) as f64 * m.time_step_s,
                2e-4 * k as f64,
                m.particles
            ));
        }
        std::fs::write(out.join("discharge.txt"), table).unwrap();
        let end_kg = 2e-4 * (m.metering_steps / every) as f64;
        std::fs::write(
            out.join("log.liggghts"),
            format!(
                "LIGGGHTS (Version test)\nINSERTED_KG {} ATOMS {}\nMETERING_START {start}\nMETERING_END {} {} {end_kg} {} 0.1\n",
                1e-3 * m.inserted_mass_g,
                m.particles,
                start + m.metering_steps,
                m.metering_steps as f64 * m.time_step_s,
                m.particles
            ),
        )
        .unwrap();
        let p = sim_twin::twin::liggghts::read_run(&deck, 2, 40.0).unwrap();
        let (_d, mut store) = super::super::test_support::store();
        let id = store
            .insert_twin_run(&NewTwinRun {
                campaign_id: None,
                prediction: &p,
                parameters: case.parameters(),
                excitation_source: "the deck's".into(),
                measured: None,
                cached_from: None,
                created_unix_s: 1_796_900_000.0,
            })
            .unwrap();
        let r = &store.twin_runs(None).unwrap()[0];
        assert_eq!((r.id, r.engine, r.threads), (id, Engine::Liggghts, 2));
        assert!(
            (r.predicted_mass_g - 1e3 * end_kg).abs() < 1e-9,
            "{}",
            r.predicted_mass_g
        );
        assert_eq!(r.cache_key, case.cache_key().to_string());
        assert!(
            r.engine_version.contains("LIGGGHTS"),
            "{}",
            r.engine_version
        );
        assert_eq!(store.twin_rate_curve(id).unwrap().len(), p.rate_curve.len());
    }

    #[test]
    fn a_nan_or_an_unknown_campaign_writes_nothing() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let mut p = prediction(f64::NAN);
        fn new(p: &Prediction, c: Option<i64>) -> NewTwinRun<'_> {
            NewTwinRun {
                campaign_id: c,
                prediction: p,
                parameters: serde_json::json!({}),
                excitation_source: "nominal".into(),
                measured: None,
                cached_from: None,
                created_unix_s: 1_796_900_000.0,
            }
        }
        let e = store.insert_twin_run(&new(&p, Some(id))).unwrap_err();
        assert!(e.to_string().contains("predicted_mass_g"), "{e}");
        p.predicted_mass_g = 500.0;
        p.retained_mass_g = 500.0;
        p.rate_curve[1].rate_g_per_s = f64::INFINITY;
        let e = store.insert_twin_run(&new(&p, Some(id))).unwrap_err();
        assert!(e.to_string().contains("rate_curve"), "{e}");
        p.rate_curve[1].rate_g_per_s = 1.0;
        let e = store.insert_twin_run(&new(&p, Some(id + 1))).unwrap_err();
        assert!(matches!(e, StoreError::NoCampaign(_)), "{e}");
        assert!(store.twin_runs(None).unwrap().is_empty());
        let curve_rows: i64 = store
            .row_with("SELECT COUNT(*) FROM twin_rate_curve", [], |r| r.get(0))
            .unwrap()
            .unwrap();
        assert_eq!(curve_rows, 0);
    }
}
