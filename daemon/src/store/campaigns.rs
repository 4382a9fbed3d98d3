//! Campaigns, their treatments and planned runs, and the campaign log: creating a campaign,
//! claiming it for a runner (refused while another live process runs it), its status and its
//! progress.

use super::{
    config_version, now_unix_s, software_version, unknown_word, FromRow, Store, StoreError,
};
use rig_config::campaign::{Campaign, PlannedRun};
use rig_config::treatment::Treatment;
use rusqlite::types::Type;
use rusqlite::{params, OptionalExtension};
use serde::Serialize;

/// Status of a campaign: the API's type (the lower crate's), stored as its word.
pub use rig_web::CampaignStatus;

/// A stored campaign.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CampaignRow {
    /// Id.
    pub id: i64,
    /// Name.
    pub name: String,
    /// Created, Unix s.
    pub created_unix_s: f64,
    /// Status.
    pub status: CampaignStatus,
    /// Why paused or aborted.
    pub status_note: Option<String>,
    /// Run order kind.
    pub run_order: String,
    /// Randomisation seed.
    pub seed: u64,
    /// Replicates per treatment.
    pub replicates: u32,
    /// The resolved campaign TOML.
    pub spec_toml: String,
    /// Hash of the TOML.
    pub config_version: String,
    /// rigd version that created it.
    pub software_version: String,
    /// Rig description.
    pub rig: String,
    /// Rig kind (`sim`, ...).
    pub rig_kind: String,
}

impl FromRow for CampaignRow {
    const FROM: &'static str = "campaigns c";
    const COLUMNS: &'static str = "c.id, c.name, c.created_unix_s, c.status, c.status_note,
        c.run_order, c.seed, c.replicates, c.spec_toml, c.config_version, c.software_version,
        c.rig, c.rig_kind";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        let status: String = r.get(3)?;
        Ok(CampaignRow {
            id: r.get(0)?,
            name: r.get(1)?,
            created_unix_s: r.get(2)?,
            status: CampaignStatus::from_word(&status)
                .ok_or_else(|| unknown_word(3, "campaign status", &status))?,
            status_note: r.get(4)?,
            run_order: r.get(5)?,
            // Stored as the i64 of the same 64 bits (SQLite integers are signed).
            seed: r.get::<_, i64>(6)? as u64,
            replicates: r.get(7)?,
            spec_toml: r.get(8)?,
            config_version: r.get(9)?,
            software_version: r.get(10)?,
            rig: r.get(11)?,
            rig_kind: r.get(12)?,
        })
    }
}

impl FromRow for Treatment {
    const FROM: &'static str = "treatments t";
    const COLUMNS: &'static str =
        "t.name, t.frequency_hz, t.speed_rpm, t.amplitude_mm, t.tolerance_json";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        let tolerance: String = r.get(4)?;
        Ok(Treatment {
            name: r.get(0)?,
            frequency_hz: r.get(1)?,
            speed_rpm: r.get(2)?,
            amplitude_mm: r.get(3)?,
            tolerance: serde_json::from_str(&tolerance)
                .map_err(|e| rusqlite::Error::FromSqlConversionFailure(4, Type::Text, e.into()))?,
        })
    }
}

/// A planned run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlannedRow {
    /// Id.
    pub id: i64,
    /// Position in the run order, from 0.
    pub position: u32,
    /// Treatment name.
    pub treatment: String,
    /// Replicate, from 1.
    pub replicate: u32,
    /// Block (0 unless blocked).
    pub block: u32,
}

impl FromRow for PlannedRow {
    const FROM: &'static str = "planned_runs p";
    const COLUMNS: &'static str = "p.id, p.position, p.treatment, p.replicate, p.block";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(PlannedRow {
            id: r.get(0)?,
            position: r.get(1)?,
            treatment: r.get(2)?,
            replicate: r.get(3)?,
            block: r.get(4)?,
        })
    }
}

/// Counts of a campaign's progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Progress {
    /// Planned runs.
    pub planned: u32,
    /// Planned runs with a valid (completed, unflagged) run.
    pub done: u32,
    /// Run attempts of any status.
    pub attempts: u32,
    /// Flagged runs.
    pub flagged: u32,
    /// Aborted runs.
    pub aborted: u32,
    /// Interrupted runs.
    pub interrupted: u32,
}

/// How one run attempt ended.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
#[non_exhaustive]
pub enum Attempt {
    /// Completed and not flagged.
    Valid,
    /// Completed and flagged, with the flag reasons.
    Flagged(String),
    /// Aborted, with the reason.
    Aborted(String),
    /// Interrupted (a crash or a shutdown signal), with the reason if one was stored.
    Interrupted(String),
    /// Still running.
    Running,
}

/// One treatment's account in a campaign ([`Store::treatment_tallies`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct TreatmentTally {
    /// The treatment.
    pub treatment: String,
    /// Planned replicates.
    pub planned: u32,
    /// Replicates with a valid run.
    pub valid: u32,
    /// Every attempt, in order.
    pub attempts: Vec<Attempt>,
}

/// The counts of [`Progress`], in its field order, of campaign `?1`.
const PROGRESS: &str = "SELECT
    (SELECT COUNT(*) FROM planned_runs WHERE campaign_id = ?1),
    (SELECT COUNT(DISTINCT planned_run_id) FROM runs
       WHERE campaign_id = ?1 AND status = 'completed' AND flagged = 0),
    (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1),
    (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND flagged = 1),
    (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND status = 'aborted'),
    (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND status = 'interrupted')";

/// Is process `pid` alive? `kill(pid, 0)`: delivered (ours) or refused for permission (another
/// user's) both mean it exists; no such process (or a pid no process can have) means it is not.
/// A process that has exited but is not yet reaped by its parent still counts as alive.
fn process_alive(pid: i64) -> bool {
    let Some(pid) = i32::try_from(pid)
        .ok()
        .filter(|p| *p > 0)
        .and_then(rustix::process::Pid::from_raw)
    else {
        return false;
    };
    match rustix::process::test_kill_process(pid) {
        Ok(()) => true,
        Err(e) => e == rustix::io::Errno::PERM,
    }
}

/// Log a campaign event inside a transaction.
fn event(
    tx: &rusqlite::Transaction<'_>,
    id: i64,
    what: &str,
    detail: Option<&str>,
) -> rusqlite::Result<usize> {
    tx.execute(
        "INSERT INTO campaign_events (campaign_id, t_unix_s, event, detail)
         VALUES (?1, ?2, ?3, ?4)",
        params![id, now_unix_s(), what, detail],
    )
}

impl Store {
    /// Store a new campaign with its treatments and plan; returns its id.
    pub fn create_campaign(
        &mut self,
        campaign: &Campaign,
        spec_toml: &str,
        seed: u64,
        rig: &str,
        rig_kind: &str,
        plan: &[PlannedRun],
    ) -> Result<i64, StoreError> {
        self.write(|tx| {
            tx.execute(
                "INSERT INTO campaigns (name, created_unix_s, status, run_order, seed, replicates,
                    spec_toml, config_version, software_version, rig, rig_kind, runner_pid)
                 VALUES (?1, ?2, 'running', ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
                params![
                    campaign.name,
                    now_unix_s(),
                    campaign.order.as_str(),
                    seed as i64,
                    campaign.replicates,
                    spec_toml,
                    config_version(spec_toml),
                    software_version(),
                    rig,
                    rig_kind,
                    i64::from(std::process::id()),
                ],
            )?;
            let id = tx.last_insert_rowid();
            let mut st = tx.prepare(
                "INSERT INTO treatments (campaign_id, name, list_index, frequency_hz, speed_rpm,
                    amplitude_mm, tolerance_json) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            )?;
            for (i, t) in campaign.treatments.iter().enumerate() {
                let tol = serde_json::to_string(&t.tolerance).unwrap_or_default();
                st.execute(params![
                    id,
                    t.name,
                    i as i64,
                    t.frequency_hz,
                    t.speed_rpm,
                    t.amplitude_mm,
                    tol
                ])?;
            }
            let mut st = tx.prepare(
                "INSERT INTO planned_runs (campaign_id, position, treatment, replicate, block)
                 VALUES (?1, ?2, ?3, ?4, ?5)",
            )?;
            for p in plan {
                st.execute(params![id, p.position, p.treatment, p.replicate, p.block])?;
            }
            event(tx, id, "created", None)?;
            Ok(id)
        })
    }

    /// A campaign by id.
    pub fn campaign(&self, id: i64) -> Result<CampaignRow, StoreError> {
        self.row("WHERE c.id = ?1", [id])?
            .ok_or(StoreError::NoCampaign(id))
    }

    /// All campaigns, newest first.
    pub fn campaigns(&self) -> Result<Vec<CampaignRow>, StoreError> {
        self.rows("ORDER BY c.id DESC", [])
    }

    /// The newest campaign that is not completed or aborted.
    pub fn latest_unfinished(&self) -> Result<Option<i64>, StoreError> {
        self.row_with(
            "SELECT id FROM campaigns WHERE status IN ('running', 'paused', 'interrupted')
             ORDER BY id DESC LIMIT 1",
            [],
            |r| r.get(0),
        )
    }

    /// Take a campaign over for running: refuses when another live process runs it; marks runs
    /// left `running` by a crashed process `interrupted`. Returns how many were interrupted.
    pub fn claim(&mut self, id: i64) -> Result<usize, StoreError> {
        self.write(|tx| {
            let pid: Option<Option<i64>> = tx
                .query_row(
                    "SELECT runner_pid FROM campaigns WHERE id = ?1",
                    [id],
                    |r| r.get(0),
                )
                .optional()?;
            let Some(pid) = pid else {
                return Err(StoreError::NoCampaign(id).into());
            };
            let me = i64::from(std::process::id());
            if let Some(pid) = pid.filter(|p| *p != me && process_alive(*p)) {
                return Err(StoreError::CampaignBusy { id, pid }.into());
            }
            let n = tx.execute(
                "UPDATE runs SET status = 'interrupted', ended_unix_s = NULL
                 WHERE campaign_id = ?1 AND status = 'running'",
                [id],
            )?;
            tx.execute(
                "UPDATE campaigns SET status = 'running', status_note = NULL, runner_pid = ?2
                 WHERE id = ?1",
                params![id, me],
            )?;
            tx.execute(
                "UPDATE control_requests SET handled = 1 WHERE campaign_id = ?1",
                [id],
            )?;
            let detail = (n > 0).then(|| format!("{n} interrupted run(s) to repeat"));
            event(tx, id, "claimed", detail.as_deref())?;
            Ok(n)
        })
    }

    /// Set a campaign's status and release it.
    pub fn set_status(
        &mut self,
        id: i64,
        status: CampaignStatus,
        note: Option<&str>,
    ) -> Result<(), StoreError> {
        self.write(|tx| {
            let release = status != CampaignStatus::Running;
            tx.execute(
                "UPDATE campaigns SET status = ?2, status_note = ?3,
                    runner_pid = CASE WHEN ?4 THEN NULL ELSE runner_pid END WHERE id = ?1",
                params![id, status.as_str(), note, release],
            )?;
            event(tx, id, status.as_str(), note)?;
            Ok(())
        })
    }

    /// The campaign's treatments in listed order.
    pub fn treatments(&self, id: i64) -> Result<Vec<Treatment>, StoreError> {
        self.rows("WHERE t.campaign_id = ?1 ORDER BY t.list_index", [id])
    }

    /// The campaign's planned runs, in run order.
    pub fn planned(&self, id: i64) -> Result<Vec<PlannedRow>, StoreError> {
        self.rows("WHERE p.campaign_id = ?1 ORDER BY p.position", [id])
    }

    /// The next planned run still needing a valid run, with the attempt number it would get;
    /// planned runs whose counted attempts (flagged, or aborted by a fault) reached
    /// `max_attempts` are skipped.
    pub fn next_planned(
        &self,
        id: i64,
        max_attempts: u32,
    ) -> Result<Option<(PlannedRow, u32)>, StoreError> {
        let next: Option<PlannedRow> = self.row(
            "WHERE p.campaign_id = ?1
               AND NOT EXISTS (SELECT 1 FROM runs r WHERE r.planned_run_id = p.id
                               AND r.status = 'completed' AND r.flagged = 0)
               AND (SELECT COUNT(*) FROM runs r WHERE r.planned_run_id = p.id
                    AND ((r.status = 'completed' AND r.flagged = 1)
                         OR (r.status = 'aborted' AND r.abort_is_fault = 1))) < ?2
             ORDER BY p.position LIMIT 1",
            params![id, max_attempts],
        )?;
        let Some(planned) = next else {
            return Ok(None);
        };
        let earlier: u32 = self
            .row_with(
                "SELECT COUNT(*) FROM runs WHERE planned_run_id = ?1",
                [planned.id],
                |r| r.get(0),
            )?
            .unwrap_or(0);
        Ok(Some((planned, earlier + 1)))
    }

    /// The planned runs of campaign `id` that are done: with a valid run, or whose counted
    /// attempts reached `max_attempts` (the ones [`Store::next_planned`] no longer offers).
    pub fn planned_done(&self, id: i64, max_attempts: u32) -> Result<u32, StoreError> {
        Ok(self
            .row_with(
                "SELECT COUNT(*) FROM planned_runs p WHERE p.campaign_id = ?1
                   AND (EXISTS (SELECT 1 FROM runs r WHERE r.planned_run_id = p.id
                                AND r.status = 'completed' AND r.flagged = 0)
                        OR (SELECT COUNT(*) FROM runs r WHERE r.planned_run_id = p.id
                            AND ((r.status = 'completed' AND r.flagged = 1)
                                 OR (r.status = 'aborted' AND r.abort_is_fault = 1))) >= ?2)",
                params![id, max_attempts],
                |r| r.get(0),
            )?
            .unwrap_or(0))
    }

    /// The campaigns of this database that another live process is running now (status
    /// `running`, runner alive), with the runner's pid.
    pub fn live_runners(&self) -> Result<Vec<(CampaignRow, i64)>, StoreError> {
        let me = i64::from(std::process::id());
        let running: Vec<CampaignRow> =
            self.rows("WHERE c.status = 'running' ORDER BY c.id", [])?;
        let mut live = Vec::new();
        for c in running {
            let pid: Option<i64> = self
                .row_with(
                    "SELECT runner_pid FROM campaigns WHERE id = ?1",
                    [c.id],
                    |r| r.get(0),
                )?
                .flatten();
            if let Some(pid) = pid.filter(|p| *p != me && process_alive(*p)) {
                live.push((c, pid));
            }
        }
        Ok(live)
    }

    /// One treatment's account in campaign `id`, per treatment in listed order: planned
    /// replicates, those with a valid run, and every attempt's outcome.
    pub fn treatment_tallies(&self, id: i64) -> Result<Vec<TreatmentTally>, StoreError> {
        let mut out = Vec::new();
        for t in self.treatments(id)? {
            let planned: u32 = self
                .row_with(
                    "SELECT COUNT(*) FROM planned_runs WHERE campaign_id = ?1 AND treatment = ?2",
                    params![id, t.name],
                    |r| r.get(0),
                )?
                .unwrap_or(0);
            let valid: u32 = self
                .row_with(
                    "SELECT COUNT(DISTINCT planned_run_id) FROM runs
                     WHERE campaign_id = ?1 AND treatment = ?2 AND status = 'completed'
                       AND flagged = 0",
                    params![id, t.name],
                    |r| r.get(0),
                )?
                .unwrap_or(0);
            let attempts = self.rows_with(
                "SELECT status, flagged, flag_reasons, abort_reason FROM runs
                 WHERE campaign_id = ?1 AND treatment = ?2 ORDER BY id",
                params![id, t.name],
                |r| {
                    let status: String = r.get(0)?;
                    let flagged: Option<bool> = r.get(1)?;
                    let flags: Option<String> = r.get(2)?;
                    let abort: Option<String> = r.get(3)?;
                    Ok(match (status.as_str(), flagged) {
                        ("completed", Some(true)) => Attempt::Flagged(flags.unwrap_or_default()),
                        ("completed", _) => Attempt::Valid,
                        ("aborted", _) => Attempt::Aborted(abort.unwrap_or_default()),
                        ("interrupted", _) => Attempt::Interrupted(abort.unwrap_or_default()),
                        _ => Attempt::Running,
                    })
                },
            )?;
            out.push(TreatmentTally {
                treatment: t.name,
                planned,
                valid,
                attempts,
            });
        }
        Ok(out)
    }

    /// The latest bench time stored for campaign `id` (its runs' starts and ends, their
    /// transitions and balance readings), Unix s; `None` before its first run.
    pub fn latest_bench_time(&self, id: i64) -> Result<Option<f64>, StoreError> {
        Ok(self
            .row_with(
                "SELECT MAX(t) FROM (
                    SELECT MAX(started_unix_s) AS t FROM runs WHERE campaign_id = ?1
                    UNION ALL SELECT MAX(ended_unix_s) FROM runs WHERE campaign_id = ?1
                    UNION ALL SELECT MAX(x.t_unix_s) FROM transitions x
                        JOIN runs r ON r.id = x.run_id WHERE r.campaign_id = ?1
                    UNION ALL SELECT MAX(b.t_unix_s) FROM balance_samples b
                        JOIN runs r ON r.id = b.run_id WHERE r.campaign_id = ?1)",
                [id],
                |r| r.get::<_, Option<f64>>(0),
            )?
            .flatten())
    }

    /// Progress counts of a campaign.
    pub fn progress(&self, id: i64) -> Result<Progress, StoreError> {
        let counts = self.row_with(PROGRESS, [id], |r| {
            Ok(Progress {
                planned: r.get(0)?,
                done: r.get(1)?,
                attempts: r.get(2)?,
                flagged: r.get(3)?,
                aborted: r.get(4)?,
                interrupted: r.get(5)?,
            })
        })?;
        Ok(counts.unwrap_or(Progress {
            planned: 0,
            done: 0,
            attempts: 0,
            flagged: 0,
            aborted: 0,
            interrupted: 0,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::store::test_support::{campaign, store, stored_campaign};

    #[test]
    fn campaign_row_round_trips() {
        let (_dir, mut store) = store();
        let (c, text) = campaign("name = \"seeds, \\\"quoted\\\"\"\nreplicates = 3\n");
        let before = now_unix_s();
        // A seed above i64::MAX: stored as the same 64 bits.
        let seed = u64::MAX - 6;
        let plan = c.plan(seed);
        let id = store
            .create_campaign(&c, &text, seed, "rig, one", "sim", &plan)
            .unwrap();
        let row = store.campaign(id).unwrap();
        assert_eq!(row.id, id);
        assert_eq!(row.name, "seeds, \"quoted\"");
        assert!(row.created_unix_s >= before && row.created_unix_s <= now_unix_s());
        assert_eq!(row.status, CampaignStatus::Running);
        assert_eq!(row.status_note, None);
        assert_eq!(row.run_order, c.order.as_str());
        assert_eq!(row.seed, seed);
        assert_eq!(row.replicates, 3);
        assert_eq!(row.spec_toml, text);
        assert_eq!(row.config_version, config_version(&text));
        assert_eq!(row.software_version, software_version());
        assert_eq!(row.rig, "rig, one");
        assert_eq!(row.rig_kind, "sim");
        assert_eq!(store.campaigns().unwrap(), vec![row]);

        store
            .set_status(id, CampaignStatus::Paused, Some("operator, at lunch"))
            .unwrap();
        let row = store.campaign(id).unwrap();
        assert_eq!(row.status, CampaignStatus::Paused);
        assert_eq!(row.status_note.as_deref(), Some("operator, at lunch"));
        assert!(matches!(
            store.campaign(id + 1),
            Err(StoreError::NoCampaign(n)) if n == id + 1
        ));
    }

    #[test]
    fn every_status_round_trips() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        for status in CampaignStatus::ALL {
            store.set_status(id, status, None).unwrap();
            assert_eq!(store.campaign(id).unwrap().status, status);
        }
    }

    #[test]
    fn treatments_round_trip_in_listed_order() {
        let (_dir, mut store) = store();
        let (c, _, id) = stored_campaign(&mut store);
        assert_eq!(c.treatments.len(), 2);
        assert_eq!(store.treatments(id).unwrap(), c.treatments);
    }

    #[test]
    fn planned_rows_round_trip_in_position_order() {
        let (_dir, mut store) = store();
        let (_, plan, id) = stored_campaign(&mut store);
        let rows: Vec<PlannedRow> = store.planned(id).unwrap();
        let read: Vec<PlannedRun> = rows
            .iter()
            .map(|p| PlannedRun {
                position: p.position,
                treatment: p.treatment.clone(),
                replicate: p.replicate,
                block: p.block,
            })
            .collect();
        let mut plan = plan;
        plan.sort_by_key(|p| p.position);
        assert_eq!(read, plan);
        // The next planned run of a fresh campaign is the first one, at its first attempt.
        let (next, attempt) = store.next_planned(id, 3).unwrap().unwrap();
        assert_eq!(next, rows[0]);
        assert_eq!(attempt, 1);
    }

    #[test]
    fn progress_of_a_fresh_campaign() {
        let (_dir, mut store) = store();
        let (_, plan, id) = stored_campaign(&mut store);
        let p = store.progress(id).unwrap();
        assert_eq!(p.planned as usize, plan.len());
        assert_eq!(
            (p.done, p.attempts, p.flagged, p.aborted, p.interrupted),
            (0, 0, 0, 0, 0)
        );
    }

    #[test]
    fn own_process_is_alive_and_a_reaped_child_is_not() {
        assert!(process_alive(i64::from(std::process::id())));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = i64::from(child.id());
        child.wait().unwrap();
        assert!(!process_alive(pid));
        // Ids no process can have.
        assert!(!process_alive(0));
        assert!(!process_alive(-1));
        assert!(!process_alive(i64::from(i32::MAX) + 1));
    }

    #[test]
    fn init_is_alive_whoever_asks() {
        // pid 1 exists on every Unix (in a container too); unless the tests run as root,
        // signalling it is refused for permission (EPERM), which still means alive.
        assert!(process_alive(1));
    }

    /// Make `pid` the campaign's runner, as a process that created or claimed it would.
    fn set_runner(store: &Store, id: i64, pid: i64) {
        store
            .conn
            .execute(
                "UPDATE campaigns SET runner_pid = ?2 WHERE id = ?1",
                params![id, pid],
            )
            .unwrap();
    }

    #[test]
    fn claim_refuses_a_live_runner_and_takes_over_from_a_dead_one() {
        let (_dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let mut runner = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .unwrap();
        let pid = i64::from(runner.id());
        set_runner(&store, id, pid);
        let busy = store.claim(id);
        runner.kill().unwrap();
        runner.wait().unwrap();
        assert!(
            matches!(busy, Err(StoreError::CampaignBusy { id: i, pid: p }) if i == id && p == pid),
            "{busy:?}"
        );
        // The runner is gone (reaped): the claim goes through and the campaign is ours.
        assert_eq!(store.claim(id).unwrap(), 0);
        let me = i64::from(std::process::id());
        let runner_pid: Option<i64> = store
            .conn
            .query_row(
                "SELECT runner_pid FROM campaigns WHERE id = ?1",
                [id],
                |r| r.get(0),
            )
            .unwrap();
        assert_eq!(runner_pid, Some(me));
        // Our own pid never blocks us.
        assert_eq!(store.claim(id).unwrap(), 0);
        assert!(matches!(
            store.claim(id + 1),
            Err(StoreError::NoCampaign(_))
        ));
    }
}
