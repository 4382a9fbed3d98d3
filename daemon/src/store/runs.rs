//! Runs and what each records as it goes: its state transitions, balance readings and
//! discharge-rate curve, and the final record; [`StoreRunSink`], the procedure driver's sink.

use super::{software_version, FromRow, Store, StoreError, VALID};
use crate::devices::BalanceSample;
use crate::procedure::driver::{RunRecord, RunSink, SinkError};
use crate::procedure::machine::Transition;
use rig_config::campaign::RunMetadata;
use rig_config::treatment::Treatment;
use rusqlite::params;
use serde::Serialize;

use super::campaigns::PlannedRow;

/// One run in a listing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Run id.
    pub id: i64,
    /// Campaign id.
    pub campaign_id: i64,
    /// Position in the run order, from 1 (as printed and exported everywhere; the planned
    /// run's stored position is from 0).
    pub position: u32,
    /// Treatment.
    pub treatment: String,
    /// Replicate.
    pub replicate: u32,
    /// Attempt at this planned run, from 1.
    pub attempt: u32,
    /// running / completed / aborted / interrupted.
    pub status: String,
    /// Last state.
    pub state: String,
    /// Excitation out of tolerance (completed runs).
    pub flagged: Option<bool>,
    /// Discharged mass, g.
    pub mass_g: Option<f64>,
    /// Start, Unix s.
    pub started_unix_s: f64,
}

impl FromRow for RunSummary {
    const FROM: &'static str = "runs r JOIN planned_runs p ON p.id = r.planned_run_id";
    const COLUMNS: &'static str = "r.id, r.campaign_id, p.position + 1, r.treatment, p.replicate,
        r.attempt, r.status, r.state, r.flagged, r.mass_g, r.started_unix_s";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(RunSummary {
            id: r.get(0)?,
            campaign_id: r.get(1)?,
            position: r.get(2)?,
            treatment: r.get(3)?,
            replicate: r.get(4)?,
            attempt: r.get(5)?,
            status: r.get(6)?,
            state: r.get(7)?,
            flagged: r.get(8)?,
            mass_g: r.get(9)?,
            started_unix_s: r.get(10)?,
        })
    }
}

/// A stored state change.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StoredTransition {
    /// Sequence number within the run.
    pub seq: u32,
    /// State left.
    pub from: String,
    /// State entered.
    pub to: String,
    /// When, Unix s.
    pub t_unix_s: f64,
    /// Why (aborts).
    pub reason: Option<String>,
}

impl FromRow for StoredTransition {
    const FROM: &'static str = "transitions t";
    const COLUMNS: &'static str = "t.seq, t.from_state, t.to_state, t.t_unix_s, t.reason";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(StoredTransition {
            seq: r.get(0)?,
            from: r.get(1)?,
            to: r.get(2)?,
            t_unix_s: r.get(3)?,
            reason: r.get(4)?,
        })
    }
}

impl FromRow for BalanceSample {
    const FROM: &'static str = "balance_samples b";
    const COLUMNS: &'static str = "b.t_unix_s, b.mass_g, b.stable";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(BalanceSample {
            t_unix_s: r.get(0)?,
            mass_g: r.get(1)?,
            stable: r.get(2)?,
        })
    }
}

/// One point of a stored discharge-rate curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StoredRatePoint {
    /// Window centre, s since the collection started.
    pub t_s: f64,
    /// Discharge rate, g/s.
    pub rate_g_per_s: f64,
}

impl FromRow for StoredRatePoint {
    const FROM: &'static str = "rate_curve k";
    const COLUMNS: &'static str = "k.t_s, k.rate_g_per_s";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(StoredRatePoint {
            t_s: r.get(0)?,
            rate_g_per_s: r.get(1)?,
        })
    }
}

/// What a new run starts with.
#[derive(Debug, Clone)]
pub struct RunStart<'a> {
    /// Campaign id.
    pub campaign_id: i64,
    /// The planned run.
    pub planned: &'a PlannedRow,
    /// Attempt number.
    pub attempt: u32,
    /// Its treatment.
    pub treatment: &'a Treatment,
    /// Entered metadata.
    pub metadata: &'a RunMetadata,
    /// Nominal charge, kg.
    pub charge_kg: f64,
    /// Settle time, s.
    pub settle_s: f64,
    /// Collection time, s.
    pub collect_s: f64,
    /// Rig description.
    pub rig: &'a str,
    /// Config version.
    pub config_version: &'a str,
    /// Start, Unix s (bench clock).
    pub t_unix_s: f64,
}

impl Store {
    /// Insert a new run in state `prepare`, status `running`; returns its id.
    pub fn begin_run(&mut self, s: &RunStart<'_>) -> Result<i64, StoreError> {
        let m = s.metadata;
        let source = |v: Option<f64>| v.map(|_| "entered");
        self.write(|tx| {
            tx.execute(
                "INSERT INTO runs (campaign_id, planned_run_id, attempt, status, state,
                    started_unix_s, treatment, hopper_charge_kg, operator, urea_lot, fresh_urea,
                    temperature_c, rh_percent, settle_s, collect_s, software_version,
                    config_version, rig, notes, temperature_source, rh_source)
                 VALUES (?1, ?2, ?3, 'running', 'prepare', ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11,
                    ?12, ?13, ?14, ?15, ?16, ?17, ?18, ?19)",
                params![
                    s.campaign_id,
                    s.planned.id,
                    s.attempt,
                    s.t_unix_s,
                    s.treatment.name,
                    s.charge_kg,
                    m.operator,
                    m.urea_lot,
                    m.fresh_urea,
                    m.temperature_c,
                    m.rh_percent,
                    s.settle_s,
                    s.collect_s,
                    software_version(),
                    s.config_version,
                    s.rig,
                    m.notes,
                    source(m.temperature_c),
                    source(m.rh_percent),
                ],
            )?;
            Ok(tx.last_insert_rowid())
        })
    }

    /// End a run as aborted.
    pub fn abort_run(
        &mut self,
        run_id: i64,
        reason: &str,
        fault: bool,
        t_unix_s: f64,
    ) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.execute(
                "UPDATE runs SET status = 'aborted', abort_reason = ?2, abort_is_fault = ?3,
                    ended_unix_s = ?4 WHERE id = ?1",
                params![run_id, reason, fault, t_unix_s],
            )?;
            Ok(())
        })
    }

    /// End a run as interrupted by a shutdown signal (`reason`: `signal: SIGINT`): not a fault,
    /// so its replicate is repeated on resume without counting an attempt.
    pub fn interrupt_run(
        &mut self,
        run_id: i64,
        reason: &str,
        t_unix_s: f64,
    ) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.execute(
                "UPDATE runs SET status = 'interrupted', abort_reason = ?2, abort_is_fault = 0,
                    ended_unix_s = ?3 WHERE id = ?1",
                params![run_id, reason, t_unix_s],
            )?;
            Ok(())
        })
    }

    /// A sink recording run `run_id`.
    pub fn run_sink(&mut self, run_id: i64) -> StoreRunSink<'_> {
        StoreRunSink {
            store: self,
            run_id,
        }
    }

    /// Runs, optionally of one campaign, in order.
    pub fn runs(&self, campaign: Option<i64>) -> Result<Vec<RunSummary>, StoreError> {
        self.rows(
            "WHERE ?1 IS NULL OR r.campaign_id = ?1 ORDER BY r.id",
            [campaign],
        )
    }

    /// Valid masses (completed, not flagged) as (treatment, g), in run order.
    pub fn valid_masses(&self, campaign: i64) -> Result<Vec<(String, f64)>, StoreError> {
        let runs: Vec<RunSummary> = self.rows(
            &format!("WHERE r.campaign_id = ?1 AND {VALID} AND r.mass_g IS NOT NULL ORDER BY r.id"),
            [campaign],
        )?;
        Ok(runs
            .into_iter()
            .filter_map(|r| Some((r.treatment, r.mass_g?)))
            .collect())
    }

    /// A run's transitions in order.
    pub fn transitions(&self, run_id: i64) -> Result<Vec<StoredTransition>, StoreError> {
        self.rows("WHERE t.run_id = ?1 ORDER BY t.seq", [run_id])
    }

    /// A run's balance series, in the order it was read.
    pub fn balance_series(&self, run_id: i64) -> Result<Vec<BalanceSample>, StoreError> {
        self.rows("WHERE b.run_id = ?1 ORDER BY b.rowid", [run_id])
    }

    /// A run's discharge-rate curve.
    pub fn rate_curve(&self, run_id: i64) -> Result<Vec<StoredRatePoint>, StoreError> {
        self.rows("WHERE k.run_id = ?1 ORDER BY k.t_s", [run_id])
    }

    /// Record a finished run: its capture files first, then its row, rate curve and the files'
    /// rows in one transaction; the files are removed again when that fails.
    fn record_run(&mut self, run_id: i64, record: &RunRecord) -> Result<(), StoreError> {
        let campaign_id: i64 = self
            .row_with(
                "SELECT campaign_id FROM runs WHERE id = ?1",
                [run_id],
                |r| r.get(0),
            )?
            .ok_or(StoreError::NoRun(run_id))?;
        let files = self.write_captures(run_id, campaign_id, &record.captures)?;
        let result = self.record_tx(run_id, record, &files);
        if result.is_err() {
            self.remove_captures(&files);
        }
        result
    }

    fn record_tx(
        &mut self,
        run_id: i64,
        rec: &RunRecord,
        files: &[super::captures::StoredCapture],
    ) -> Result<(), StoreError> {
        let m = &rec.measurements;
        let reasons = rec.flag_reasons();
        let x = &rec.excitation;
        let quality = serde_json::to_string(&x.quality_flags).unwrap_or_default();
        let conditions = serde_json::to_string(&x.conditions).unwrap_or_default();
        let env = &rec.environment;
        let sensor = |v: Option<f64>| v.map(|_| "sensor");
        self.write(|tx| {
            tx.execute(
                "UPDATE runs SET status = 'completed', ended_unix_s = ?2, flagged = ?3,
                    flag_reasons = ?4, achieved_speed_rpm = ?5, measured_frequency_hz = ?6,
                    measured_amplitude_mm = ?7, excitation_quality = ?8, speed_ok = ?9,
                    amplitude_ok = ?10, tare_g = ?11, final_g = ?12, mass_g = ?13,
                    discharge_cv_percent = ?14, collect_start_unix_s = ?15,
                    collect_end_unix_s = ?16,
                    hopper_charge_kg = COALESCE(?17, hopper_charge_kg),
                    metering_speed_rpm = ?18,
                    temperature_c = COALESCE(?19, temperature_c),
                    rh_percent = COALESCE(?20, rh_percent),
                    temperature_source = COALESCE(?21, temperature_source),
                    rh_source = COALESCE(?22, rh_source),
                    measured_speed_rpm = ?23, live_speed_rpm = ?24, live_amplitude_mm = ?25,
                    excitation_method = ?26, hopper_charge_source = ?27,
                    excitation_conditions = ?28, measured_frequency_hz_u = ?29,
                    measured_speed_rpm_u = ?30, measured_amplitude_mm_u = ?31
                 WHERE id = ?1",
                params![
                    run_id,
                    m.collect_end_s.or(m.collect_start_s),
                    rec.flagged(),
                    (!reasons.is_empty()).then(|| reasons.join("; ")),
                    rec.achieved_speed_rpm,
                    x.frequency_hz,
                    x.amplitude_mm,
                    quality,
                    rec.check.speed_ok,
                    rec.check.amplitude_ok,
                    m.tare_g,
                    m.final_g,
                    rec.mass_g,
                    rec.discharge_cv_percent,
                    m.collect_start_s,
                    m.collect_end_s,
                    m.hopper_charge_kg,
                    rec.metering_speed_rpm,
                    env.temperature_c,
                    env.rh_percent,
                    sensor(env.temperature_c),
                    sensor(env.rh_percent),
                    x.speed_rpm,
                    rec.live_speed_rpm,
                    x.live_amplitude_mm,
                    x.method,
                    if m.hopper_charge_kg.is_some() {
                        "load cell"
                    } else {
                        "nominal"
                    },
                    conditions,
                    x.frequency_hz_u,
                    x.speed_rpm_u,
                    x.amplitude_mm_u,
                ],
            )?;
            let mut st = tx.prepare(
                "INSERT INTO rate_curve (run_id, t_s, rate_g_per_s) VALUES (?1, ?2, ?3)",
            )?;
            for p in &rec.rate_curve {
                st.execute(params![run_id, p.t_s, p.rate_g_per_s])?;
            }
            super::captures::insert_captures(tx, run_id, files)?;
            Ok(())
        })
    }

    fn append_transition(&mut self, run_id: i64, t: &Transition) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.execute(
                "INSERT INTO transitions (run_id, seq, from_state, to_state, t_unix_s, reason)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![
                    run_id,
                    t.seq,
                    t.from.as_str(),
                    t.to.as_str(),
                    t.t_s,
                    t.reason
                ],
            )?;
            tx.execute(
                "UPDATE runs SET state = ?2 WHERE id = ?1",
                params![run_id, t.to.as_str()],
            )?;
            Ok(())
        })
    }

    fn append_balance(&mut self, run_id: i64, samples: &[BalanceSample]) -> Result<(), StoreError> {
        self.write(|tx| {
            let mut st = tx.prepare(
                "INSERT INTO balance_samples (run_id, t_unix_s, mass_g, stable)
                 VALUES (?1, ?2, ?3, ?4)",
            )?;
            for s in samples {
                st.execute(params![run_id, s.t_unix_s, s.mass_g, s.stable])?;
            }
            Ok(())
        })
    }
}

/// Records one run into the store: the driver's [`RunSink`].
#[derive(Debug)]
pub struct StoreRunSink<'a> {
    store: &'a mut Store,
    run_id: i64,
}

impl RunSink for StoreRunSink<'_> {
    fn transition(&mut self, t: &Transition) -> Result<(), SinkError> {
        Ok(self.store.append_transition(self.run_id, t)?)
    }

    fn balance_samples(&mut self, samples: &[BalanceSample]) -> Result<(), SinkError> {
        Ok(self.store.append_balance(self.run_id, samples)?)
    }

    fn record(&mut self, record: &RunRecord) -> Result<(), SinkError> {
        Ok(self.store.record_run(self.run_id, record)?)
    }
}

/// Builders of runs for the tests of the store's modules.
#[cfg(test)]
pub(super) mod test_support {
    use super::*;
    use crate::procedure::bench::CaptureFile;
    use crate::procedure::curve::RatePoint;

    /// Begin a run of the campaign's next planned run, with `metadata`; returns its id.
    pub fn begin(store: &mut Store, id: i64, metadata: &RunMetadata, t_unix_s: f64) -> i64 {
        let (planned, attempt) = store.next_planned(id, 3).unwrap().expect("a planned run");
        let treatment = store
            .treatments(id)
            .unwrap()
            .into_iter()
            .find(|t| t.name == planned.treatment)
            .expect("the planned run's treatment");
        store
            .begin_run(&RunStart {
                campaign_id: id,
                planned: &planned,
                attempt,
                treatment: &treatment,
                metadata,
                charge_kg: 1.0,
                settle_s: 5.0,
                collect_s: 30.0,
                rig: "test rig",
                config_version: "fnv1a:0",
                t_unix_s,
            })
            .unwrap()
    }

    /// A completed record: discharged `mass_g` (tare 100 g), excitation within tolerance.
    pub fn record(mass_g: f64, t0_unix_s: f64, captures: Vec<CaptureFile>) -> RunRecord {
        let mut r = RunRecord {
            measurements: Default::default(),
            mass_g: Some(mass_g),
            achieved_speed_rpm: Some(3500.0),
            live_speed_rpm: Some(3498.0),
            metering_speed_rpm: None,
            excitation: Default::default(),
            check: rig_config::treatment::ExcitationCheck {
                speed_ok: true,
                amplitude_ok: true,
                reasons: Vec::new(),
            },
            rate_curve: vec![
                RatePoint {
                    t_s: 2.5,
                    rate_g_per_s: 10.25,
                },
                RatePoint {
                    t_s: 7.5,
                    rate_g_per_s: 9.75,
                },
            ],
            discharge_cv_percent: Some(3.5),
            captures,
            environment: Default::default(),
            alarms: Vec::new(),
        };
        r.measurements.tare_g = Some(100.0);
        r.measurements.final_g = Some(100.0 + mass_g);
        r.measurements.collect_start_s = Some(t0_unix_s + 10.0);
        r.measurements.collect_end_s = Some(t0_unix_s + 40.0);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::machine::State;
    use crate::store::test_support::{begin, record};
    use crate::store::test_support::{store, stored_campaign};

    const T0: f64 = 1_796_900_000.0;

    #[test]
    fn run_summary_round_trips() {
        let (_dir, mut store) = store();
        let (_, plan, id) = stored_campaign(&mut store);
        let meta = RunMetadata::default();
        let run = begin(&mut store, id, &meta, T0);
        let first = plan.iter().min_by_key(|p| p.position).unwrap();
        let runs = store.runs(Some(id)).unwrap();
        assert_eq!(
            runs,
            vec![RunSummary {
                id: run,
                campaign_id: id,
                // Printed from 1; the plan counts from 0.
                position: first.position + 1,
                treatment: first.treatment.clone(),
                replicate: first.replicate,
                attempt: 1,
                status: "running".into(),
                state: "prepare".into(),
                flagged: None,
                mass_g: None,
                started_unix_s: T0,
            }]
        );
        assert_eq!(store.runs(None).unwrap(), runs);
        assert_eq!(store.runs(Some(id + 1)).unwrap(), vec![]);

        // Recorded: completed, unflagged, with its mass; it now counts.
        store
            .run_sink(run)
            .record(&record(123.5, T0, Vec::new()))
            .unwrap();
        let after = &store.runs(Some(id)).unwrap()[0];
        assert_eq!(after.status, "completed");
        assert_eq!(after.flagged, Some(false));
        assert_eq!(after.mass_g, Some(123.5));
        assert_eq!(
            store.valid_masses(id).unwrap(),
            vec![(first.treatment.clone(), 123.5)]
        );
        // The planned run is done: the next one is the second position, at its first attempt.
        let (next, attempt) = store.next_planned(id, 3).unwrap().unwrap();
        assert_eq!(next.position, first.position + 1);
        assert_eq!(attempt, 1);
    }

    #[test]
    fn aborted_and_interrupted_runs_keep_their_rows_and_count_attempts() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let meta = RunMetadata::default();
        let a = begin(&mut store, id, &meta, T0);
        store
            .abort_run(a, "balance: timeout", true, T0 + 3.0)
            .unwrap();
        let b = begin(&mut store, id, &meta, T0 + 10.0);
        // A crashed runner left run `b` running: the next claim marks it interrupted.
        assert_eq!(store.claim(id).unwrap(), 1);
        let runs = store.runs(Some(id)).unwrap();
        assert_eq!(
            runs.iter()
                .map(|r| (r.id, r.status.as_str(), r.attempt))
                .collect::<Vec<_>>(),
            vec![(a, "aborted", 1), (b, "interrupted", 2)]
        );
        assert_eq!(runs[0].position, runs[1].position);
        let p = store.progress(id).unwrap();
        assert_eq!((p.attempts, p.aborted, p.interrupted, p.done), (2, 1, 1, 0));
        // Same planned run again, third attempt.
        let (next, attempt) = store.next_planned(id, 3).unwrap().unwrap();
        assert_eq!((next.position + 1, attempt), (runs[0].position, 3));
        assert_eq!(store.valid_masses(id).unwrap(), vec![]);
    }

    #[test]
    fn transitions_round_trip() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let run = begin(&mut store, id, &RunMetadata::default(), T0);
        let written = [
            Transition {
                seq: 0,
                from: State::Prepare,
                to: State::AwaitLoad,
                t_s: T0 + 0.25,
                reason: None,
            },
            Transition {
                seq: 1,
                from: State::AwaitLoad,
                to: State::Aborted,
                t_s: T0 + 1.5,
                reason: Some("operator: \"stop\", now".into()),
            },
        ];
        let mut sink = store.run_sink(run);
        for t in &written {
            sink.transition(t).unwrap();
        }
        let read = store.transitions(run).unwrap();
        let expected: Vec<StoredTransition> = written
            .iter()
            .map(|t| StoredTransition {
                seq: t.seq,
                from: t.from.as_str().into(),
                to: t.to.as_str().into(),
                t_unix_s: t.t_s,
                reason: t.reason.clone(),
            })
            .collect();
        assert_eq!(read, expected);
        // The run's state follows its last transition.
        assert_eq!(store.runs(Some(id)).unwrap()[0].state, "aborted");
    }

    #[test]
    fn balance_readings_round_trip_in_read_order() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let run = begin(&mut store, id, &RunMetadata::default(), T0);
        // Not in time order: the series keeps the order the readings came in.
        let written = [
            BalanceSample {
                t_unix_s: T0 + 2.0,
                mass_g: 100.125,
                stable: true,
            },
            BalanceSample {
                t_unix_s: T0 + 1.0,
                mass_g: -0.5,
                stable: false,
            },
            BalanceSample {
                t_unix_s: T0 + 3.0,
                mass_g: 250.0,
                stable: true,
            },
        ];
        let mut sink = store.run_sink(run);
        sink.balance_samples(&written[..2]).unwrap();
        sink.balance_samples(&written[2..]).unwrap();
        let read = store.balance_series(run).unwrap();
        assert_eq!(read, written);
        assert_eq!(store.balance_series(run + 1).unwrap(), vec![]);
    }

    #[test]
    fn rate_curve_round_trips() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let run = begin(&mut store, id, &RunMetadata::default(), T0);
        let rec = record(50.0, T0, Vec::new());
        store.run_sink(run).record(&rec).unwrap();
        let read = store.rate_curve(run).unwrap();
        let expected: Vec<StoredRatePoint> = rec
            .rate_curve
            .iter()
            .map(|p| StoredRatePoint {
                t_s: p.t_s,
                rate_g_per_s: p.rate_g_per_s,
            })
            .collect();
        assert_eq!(read, expected);
    }

    #[test]
    fn recording_an_unknown_run_fails_and_writes_nothing() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let capture = crate::procedure::bench::CaptureFile {
            kind: "accel".into(),
            extension: "jsonl".into(),
            bytes: b"{}\n".to_vec(),
        };
        let err = store
            .run_sink(99)
            .record(&record(1.0, T0, vec![capture]))
            .unwrap_err();
        assert_eq!(err.0, StoreError::NoRun(99).to_string());
        assert!(!store.captures_dir().join(format!("campaign-{id}")).exists());
    }
}
