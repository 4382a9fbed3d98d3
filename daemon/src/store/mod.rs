//! SQLite storage of campaigns, runs, state transitions, balance series and raw captures.
//!
//! One database file (`--db PATH`; default [`default_db_path`]), opened in WAL mode with foreign
//! keys on and `synchronous = FULL`, so a committed transaction survives a crash or power cut.
//! The schema is versioned by `PRAGMA user_version` ([`schema::MIGRATIONS`]); a database of a
//! newer schema is refused. Raw captures are files in `<db stem>-captures/` beside the database,
//! referenced by relative path. Every write is one transaction: a locked or read-only database
//! gives a clear error and leaves nothing half-written.

pub mod schema;

use crate::devices::BalanceSample;
use crate::procedure::driver::{RunRecord, RunSink, SinkError};
use crate::procedure::machine::Transition;
use rig_config::campaign::{Campaign, PlannedRun, RunMetadata};
use rig_config::treatment::Treatment;
use rusqlite::{params, Connection, ErrorCode, OpenFlags, OptionalExtension};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long a write waits for another process's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(3);

/// What went wrong with the database.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// Another process holds the write lock.
    #[error("database {path}: locked by another process (nothing was written)")]
    Locked {
        /// Database path.
        path: String,
    },
    /// The file or its folder is read-only.
    #[error("database {path}: read-only ({detail}); nothing was written")]
    ReadOnly {
        /// Database path.
        path: String,
        /// SQLite's words.
        detail: String,
    },
    /// The schema is newer than this rigd knows.
    #[error("database {path}: schema version {found} is newer than this rigd supports (version {supported}); use a newer rigd")]
    NewerSchema {
        /// Database path.
        path: String,
        /// Version found.
        found: i64,
        /// Newest known version.
        supported: i64,
    },
    /// The database does not exist (read commands never create one).
    #[error("database {path} does not exist")]
    Missing {
        /// Database path.
        path: String,
    },
    /// Any other SQLite failure.
    #[error("database {path}: {message}")]
    Sqlite {
        /// Database path.
        path: String,
        /// SQLite's words.
        message: String,
    },
    /// A capture file could not be written.
    #[error("capture file {path}: {message}")]
    Io {
        /// File path.
        path: String,
        /// What happened.
        message: String,
    },
    /// No such campaign.
    #[error("no campaign {0} in the database")]
    NoCampaign(i64),
    /// No such run.
    #[error("no run {0} in the database")]
    NoRun(i64),
    /// Another live process is running the campaign.
    #[error("campaign {id} is being run by process {pid}")]
    CampaignBusy {
        /// Campaign id.
        id: i64,
        /// Process id.
        pid: i64,
    },
    /// No default location for the database.
    #[error("no data directory: set XDG_DATA_HOME or HOME, or pass --db PATH")]
    NoDataDir,
}

impl From<StoreError> for SinkError {
    fn from(e: StoreError) -> Self {
        SinkError(e.to_string())
    }
}

/// The default database: `$XDG_DATA_HOME/rigd/rigd.sqlite`, else `~/.local/share/rigd/rigd.sqlite`.
pub fn default_db_path() -> Result<PathBuf, StoreError> {
    if let Some(x) = std::env::var_os("XDG_DATA_HOME").filter(|x| !x.is_empty()) {
        return Ok(PathBuf::from(x).join("rigd").join("rigd.sqlite"));
    }
    match std::env::var_os("HOME").filter(|h| !h.is_empty()) {
        Some(h) => Ok(PathBuf::from(h)
            .join(".local")
            .join("share")
            .join("rigd")
            .join("rigd.sqlite")),
        None => Err(StoreError::NoDataDir),
    }
}

/// Status of a campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum CampaignStatus {
    /// A runner is (or was, before a crash) running it.
    Running,
    /// Paused; `rigd campaign resume` goes on.
    Paused,
    /// Aborted for good.
    Aborted,
    /// All planned runs done.
    Completed,
    /// Found running after a crash.
    Interrupted,
}

impl CampaignStatus {
    /// Stored word.
    pub fn as_str(self) -> &'static str {
        match self {
            CampaignStatus::Running => "running",
            CampaignStatus::Paused => "paused",
            CampaignStatus::Aborted => "aborted",
            CampaignStatus::Completed => "completed",
            CampaignStatus::Interrupted => "interrupted",
        }
    }

    fn parse(s: &str) -> Self {
        match s {
            "paused" => Self::Paused,
            "aborted" => Self::Aborted,
            "completed" => Self::Completed,
            "interrupted" => Self::Interrupted,
            _ => Self::Running,
        }
    }
}

/// A control request to a running campaign.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ControlRequest {
    /// Pause after the current run.
    PauseAfterRun,
    /// Pause now: the current run is aborted and repeated on resume.
    PauseNow,
    /// Abort the campaign: the current run is aborted.
    Abort,
    /// The operator has loaded the hopper (answers the load prompt of the current run; taken
    /// only by [`Store::take_load_confirmation`], never by [`Store::take_request`]).
    ConfirmLoad,
}

impl ControlRequest {
    /// Stored word.
    pub fn as_str(self) -> &'static str {
        match self {
            ControlRequest::PauseAfterRun => "pause-after-run",
            ControlRequest::PauseNow => "pause-now",
            ControlRequest::Abort => "abort",
            ControlRequest::ConfirmLoad => "confirm-load",
        }
    }

    fn parse(s: &str) -> Option<Self> {
        match s {
            "pause-after-run" => Some(Self::PauseAfterRun),
            "pause-now" => Some(Self::PauseNow),
            "abort" => Some(Self::Abort),
            "confirm-load" => Some(Self::ConfirmLoad),
            _ => None,
        }
    }
}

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

/// One run in a listing.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Run id.
    pub id: i64,
    /// Campaign id.
    pub campaign_id: i64,
    /// Position in the run order.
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

/// A table of rows for export: column names and JSON values.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Table {
    /// Column names.
    pub columns: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<serde_json::Value>>,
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

/// The rigd version recorded with every run.
pub fn software_version() -> String {
    format!("rigd {}", env!("CARGO_PKG_VERSION"))
}

/// A short stable hash of a campaign's TOML (FNV-1a 64), its config version.
pub fn config_version(spec_toml: &str) -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in spec_toml.bytes() {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    format!("fnv1a:{h:016x}")
}

/// Unix seconds as ISO 8601 UTC with milliseconds.
pub fn iso_utc(unix_s: f64) -> String {
    if !unix_s.is_finite() {
        return String::new();
    }
    let ms_total = (unix_s * 1000.0).round() as i64;
    let secs = ms_total.div_euclid(1000);
    let ms = ms_total.rem_euclid(1000);
    let days = secs.div_euclid(86_400);
    let sod = secs.rem_euclid(86_400);
    // Civil from days (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        sod / 3600,
        (sod % 3600) / 60,
        sod % 60
    )
}

use crate::clock::unix_now_s as now_unix_s;

/// Is process `pid` alive (Linux: /proc)? Elsewhere assume not.
fn process_alive(pid: i64) -> bool {
    pid > 0 && Path::new(&format!("/proc/{pid}")).exists()
}

/// A failure inside a write transaction: SQLite's (mapped with the database path) or one of
/// ours (a busy campaign, a missing row).
#[derive(Debug)]
enum TxError {
    Sql(rusqlite::Error),
    Store(StoreError),
}

impl From<rusqlite::Error> for TxError {
    fn from(e: rusqlite::Error) -> Self {
        TxError::Sql(e)
    }
}

impl From<StoreError> for TxError {
    fn from(e: StoreError) -> Self {
        TxError::Store(e)
    }
}

/// A row type read by one `SELECT` column list.
trait FromRow: Sized {
    /// The columns, in the order [`FromRow::from_row`] reads them.
    const COLUMNS: &'static str;
    /// Read one row.
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self>;
}

impl FromRow for CampaignRow {
    const COLUMNS: &'static str = "id, name, created_unix_s, status, status_note, run_order, seed,
        replicates, spec_toml, config_version, software_version, rig, rig_kind";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(CampaignRow {
            id: r.get(0)?,
            name: r.get(1)?,
            created_unix_s: r.get(2)?,
            status: CampaignStatus::parse(&r.get::<_, String>(3)?),
            status_note: r.get(4)?,
            run_order: r.get(5)?,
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

impl FromRow for RunSummary {
    const COLUMNS: &'static str = "r.id, r.campaign_id, p.position, r.treatment, p.replicate,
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

impl FromRow for StoredTransition {
    const COLUMNS: &'static str = "seq, from_state, to_state, t_unix_s, reason";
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

/// A planned run with the attempt number its next run would get.
impl FromRow for (PlannedRow, u32) {
    const COLUMNS: &'static str = "p.id, p.position, p.treatment, p.replicate, p.block,
        (SELECT COUNT(*) FROM runs r WHERE r.planned_run_id = p.id) + 1";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok((
            PlannedRow {
                id: r.get(0)?,
                position: r.get(1)?,
                treatment: r.get(2)?,
                replicate: r.get(3)?,
                block: r.get(4)?,
            },
            r.get(5)?,
        ))
    }
}

impl FromRow for Progress {
    const COLUMNS: &'static str = "
        (SELECT COUNT(*) FROM planned_runs WHERE campaign_id = ?1),
        (SELECT COUNT(DISTINCT planned_run_id) FROM runs
           WHERE campaign_id = ?1 AND status = 'completed' AND flagged = 0),
        (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1),
        (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND flagged = 1),
        (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND status = 'aborted'),
        (SELECT COUNT(*) FROM runs WHERE campaign_id = ?1 AND status = 'interrupted')";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(Progress {
            planned: r.get(0)?,
            done: r.get(1)?,
            attempts: r.get(2)?,
            flagged: r.get(3)?,
            aborted: r.get(4)?,
            interrupted: r.get(5)?,
        })
    }
}

/// One balance reading of a stored series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StoredReading {
    /// When, Unix s.
    pub t_unix_s: f64,
    /// Reading, g.
    pub mass_g: f64,
    /// Did the balance call it stable?
    pub stable: bool,
}

/// One point of a stored discharge-rate curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StoredRatePoint {
    /// Window centre, s since the collection started.
    pub t_s: f64,
    /// Discharge rate, g/s.
    pub rate_g_per_s: f64,
}

/// The time series a campaign export can hold, one row per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Series {
    /// Every balance reading of every run.
    Balance,
    /// The discharge-rate curve of every completed run.
    RateCurve,
}

/// The open database.
#[derive(Debug)]
pub struct Store {
    conn: Connection,
    path: PathBuf,
}

impl Store {
    /// Open (creating it and its folder if needed) for writing, migrating to the current schema.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| StoreError::Io {
                path: dir.display().to_string(),
                message: e.to_string(),
            })?;
        }
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE
            | OpenFlags::SQLITE_OPEN_CREATE
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        Self::open_with(path, flags, true)
    }

    /// Open an existing database for reading only (never creates or migrates it).
    pub fn open_read(path: &Path) -> Result<Self, StoreError> {
        if !path.exists() {
            return Err(StoreError::Missing {
                path: path.display().to_string(),
            });
        }
        let flags = OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        match Self::open_with(path, flags, false) {
            Err(StoreError::ReadOnly { .. }) => {
                let read_only = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
                match Self::open_with(path, read_only, false) {
                    Err(e) => Self::open_immutable(path).map_err(|_| e),
                    ok => ok,
                }
            }
            other => other,
        }
    }

    /// Read a WAL database we may not write and whose folder we may not write either (so
    /// SQLite cannot make its `-shm` file): as immutable, which is exact only when no `-wal`
    /// file holds data beside it (a cleanly closed database has none).
    fn open_immutable(path: &Path) -> Result<Self, StoreError> {
        let mut wal = path.as_os_str().to_owned();
        wal.push("-wal");
        if std::fs::metadata(&wal).is_ok_and(|m| m.len() > 0) {
            return Err(StoreError::Sqlite {
                path: path.display().to_string(),
                message: "read-only, with a write-ahead log that cannot be read".into(),
            });
        }
        let uri = format!(
            "file:{}?immutable=1",
            path.display()
                .to_string()
                .replace('%', "%25")
                .replace('?', "%3f")
                .replace('#', "%23")
        );
        let flags = OpenFlags::SQLITE_OPEN_READ_ONLY
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let mut store = Self::open_with(Path::new(&uri), flags, false)?;
        store.path = path.to_path_buf();
        Ok(store)
    }

    fn open_with(path: &Path, flags: OpenFlags, write: bool) -> Result<Self, StoreError> {
        let p = path.display().to_string();
        let conn = Connection::open_with_flags(path, flags).map_err(|e| map_err(&p, e))?;
        let mut store = Self {
            conn,
            path: path.to_path_buf(),
        };
        store
            .conn
            .busy_timeout(BUSY_TIMEOUT)
            .map_err(|e| store.err(e))?;
        let read_only = flags.contains(OpenFlags::SQLITE_OPEN_READ_ONLY)
            || store
                .conn
                .is_readonly(rusqlite::MAIN_DB)
                .map_err(|e| store.err(e))?;
        if read_only && !flags.contains(OpenFlags::SQLITE_OPEN_READ_ONLY) {
            return Err(StoreError::ReadOnly {
                path: p,
                detail: "the file is not writable".into(),
            });
        }
        store
            .conn
            .pragma_update(None, "foreign_keys", true)
            .map_err(|e| store.err(e))?;
        if !read_only {
            let mode: String = store
                .conn
                .query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))
                .map_err(|e| store.err(e))?;
            if !mode.eq_ignore_ascii_case("wal") {
                return Err(StoreError::Sqlite {
                    path: p,
                    message: format!("could not switch to WAL (journal mode {mode})"),
                });
            }
            store
                .conn
                .pragma_update(None, "synchronous", "FULL")
                .map_err(|e| store.err(e))?;
        }
        store.migrate(write && !read_only)?;
        Ok(store)
    }

    fn err(&self, e: rusqlite::Error) -> StoreError {
        map_err(&self.path.display().to_string(), e)
    }

    /// Run `f` in one write transaction (`BEGIN IMMEDIATE`: the write lock is taken first, so a
    /// locked database fails before anything is done) and commit it; nothing is kept unless
    /// all of it is.
    fn write<T>(
        &mut self,
        f: impl FnOnce(&rusqlite::Transaction<'_>) -> Result<T, TxError>,
    ) -> Result<T, StoreError> {
        let path = self.path.display().to_string();
        let run = || -> Result<T, TxError> {
            let tx = self
                .conn
                .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)?;
            let value = f(&tx)?;
            tx.commit()?;
            Ok(value)
        };
        run().map_err(|e| match e {
            TxError::Sql(e) => map_err(&path, e),
            TxError::Store(e) => e,
        })
    }

    /// All rows of `SELECT {T::COLUMNS} {rest}`.
    fn rows<T: FromRow>(
        &self,
        rest: &str,
        params: impl rusqlite::Params,
    ) -> Result<Vec<T>, StoreError> {
        self.rows_with(
            &format!("SELECT {} {rest}", T::COLUMNS),
            params,
            T::from_row,
        )
    }

    /// The first row of `SELECT {T::COLUMNS} {rest}`, if any.
    fn row<T: FromRow>(
        &self,
        rest: &str,
        params: impl rusqlite::Params,
    ) -> Result<Option<T>, StoreError> {
        self.row_with(
            &format!("SELECT {} {rest}", T::COLUMNS),
            params,
            T::from_row,
        )
    }

    /// All rows of `sql`, each read by `map`.
    fn rows_with<T>(
        &self,
        sql: &str,
        params: impl rusqlite::Params,
        map: impl FnMut(&rusqlite::Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, StoreError> {
        let mut st = self.conn.prepare(sql).map_err(|e| self.err(e))?;
        let rows = st.query_map(params, map).map_err(|e| self.err(e))?;
        rows.collect::<Result<_, _>>().map_err(|e| self.err(e))
    }

    /// The first row of `sql`, if any, read by `map`.
    fn row_with<T>(
        &self,
        sql: &str,
        params: impl rusqlite::Params,
        map: impl FnOnce(&rusqlite::Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Option<T>, StoreError> {
        self.conn
            .query_row(sql, params, map)
            .optional()
            .map_err(|e| self.err(e))
    }

    /// The database's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Where raw captures go: `<db stem>-captures/` beside the database.
    pub fn captures_dir(&self) -> PathBuf {
        let stem = self
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rigd".into());
        self.db_dir().join(format!("{stem}-captures"))
    }

    fn db_dir(&self) -> PathBuf {
        self.path
            .parent()
            .map(Path::to_path_buf)
            .filter(|d| !d.as_os_str().is_empty())
            .unwrap_or_else(|| PathBuf::from("."))
    }

    /// The schema version of the open database.
    pub fn schema_version(&self) -> Result<i64, StoreError> {
        self.row_with("PRAGMA user_version", [], |r| r.get(0))
            .map(|v| v.unwrap_or(0))
    }

    fn migrate(&mut self, write: bool) -> Result<(), StoreError> {
        let found = self.schema_version()?;
        let supported = schema::MIGRATIONS.len() as i64;
        if found > supported {
            return Err(StoreError::NewerSchema {
                path: self.path.display().to_string(),
                found,
                supported,
            });
        }
        if found == supported {
            return Ok(());
        }
        if !write {
            return Err(StoreError::Sqlite {
                path: self.path.display().to_string(),
                message: format!(
                    "schema version {found} is older than {supported}; open it for writing (e.g. rigd campaign) to migrate"
                ),
            });
        }
        self.write(|tx| {
            // Re-read under the write lock: another process may have migrated meanwhile.
            let found: i64 = tx.query_row("PRAGMA user_version", [], |r| r.get(0))?;
            for (i, sql) in schema::MIGRATIONS.iter().enumerate().skip(found as usize) {
                tx.execute_batch(sql)?;
                tx.pragma_update(None, "user_version", (i + 1) as i64)?;
            }
            Ok(())
        })
    }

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
        self.row("FROM campaigns WHERE id = ?1", [id])?
            .ok_or(StoreError::NoCampaign(id))
    }

    /// All campaigns, newest first.
    pub fn campaigns(&self) -> Result<Vec<CampaignRow>, StoreError> {
        self.rows("FROM campaigns ORDER BY id DESC", [])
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
        self.rows_with(
            "SELECT name, frequency_hz, speed_rpm, amplitude_mm, tolerance_json
             FROM treatments WHERE campaign_id = ?1 ORDER BY list_index",
            [id],
            |r| {
                let tol: String = r.get(4)?;
                Ok(Treatment {
                    name: r.get(0)?,
                    frequency_hz: r.get(1)?,
                    speed_rpm: r.get(2)?,
                    amplitude_mm: r.get(3)?,
                    tolerance: serde_json::from_str(&tol).unwrap_or_default(),
                })
            },
        )
    }

    /// The next planned run still needing a valid run, with the attempt number it would get;
    /// planned runs whose counted attempts (flagged, or aborted by a fault) reached
    /// `max_attempts` are skipped.
    pub fn next_planned(
        &self,
        id: i64,
        max_attempts: u32,
    ) -> Result<Option<(PlannedRow, u32)>, StoreError> {
        self.row(
            "FROM planned_runs p
             WHERE p.campaign_id = ?1
               AND NOT EXISTS (SELECT 1 FROM runs r WHERE r.planned_run_id = p.id
                               AND r.status = 'completed' AND r.flagged = 0)
               AND (SELECT COUNT(*) FROM runs r WHERE r.planned_run_id = p.id
                    AND ((r.status = 'completed' AND r.flagged = 1)
                         OR (r.status = 'aborted' AND r.abort_is_fault = 1))) < ?2
             ORDER BY p.position LIMIT 1",
            params![id, max_attempts],
        )
    }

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

    /// A sink recording run `run_id`.
    pub fn run_sink(&mut self, run_id: i64) -> StoreRunSink<'_> {
        StoreRunSink {
            store: self,
            run_id,
        }
    }

    /// Ask the runner of a campaign to pause or abort.
    pub fn request(&mut self, id: i64, request: ControlRequest) -> Result<(), StoreError> {
        self.campaign(id)?;
        self.write(|tx| {
            tx.execute(
                "INSERT INTO control_requests (campaign_id, request, created_unix_s)
                 VALUES (?1, ?2, ?3)",
                params![id, request.as_str(), now_unix_s()],
            )?;
            Ok(())
        })
    }

    /// The oldest unhandled pause or abort request of a campaign: (id, request).
    fn oldest_request(&self, id: i64) -> Result<Option<(i64, String)>, StoreError> {
        self.row_with(
            "SELECT id, request FROM control_requests
             WHERE campaign_id = ?1 AND handled = 0 AND request != 'confirm-load'
             ORDER BY id LIMIT 1",
            [id],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
    }

    /// Take the oldest unhandled control request of a campaign (marks it handled).
    pub fn take_request(&mut self, id: i64) -> Result<Option<ControlRequest>, StoreError> {
        let Some((rid, req)) = self.oldest_request(id)? else {
            return Ok(None);
        };
        self.write(|tx| {
            tx.execute(
                "UPDATE control_requests SET handled = 1 WHERE id = ?1",
                [rid],
            )?;
            Ok(())
        })?;
        Ok(ControlRequest::parse(&req))
    }

    /// The oldest unhandled pause or abort request of a campaign, left unhandled (the load
    /// prompt looks, and the runner takes it between runs).
    pub fn pending_request(&self, id: i64) -> Result<Option<ControlRequest>, StoreError> {
        Ok(self
            .oldest_request(id)?
            .and_then(|(_, req)| ControlRequest::parse(&req)))
    }

    /// Take the load confirmations of a campaign: marks every unhandled one handled and says
    /// whether one was made at or after `since_unix_s` (older ones, made before the prompt,
    /// are stale and discarded).
    pub fn take_load_confirmation(
        &mut self,
        id: i64,
        since_unix_s: f64,
    ) -> Result<bool, StoreError> {
        let newest: Option<f64> = self
            .row_with(
                "SELECT MAX(created_unix_s) FROM control_requests
                 WHERE campaign_id = ?1 AND handled = 0 AND request = 'confirm-load'",
                [id],
                |r| r.get(0),
            )?
            .flatten();
        let Some(newest) = newest else {
            return Ok(false);
        };
        self.write(|tx| {
            tx.execute(
                "UPDATE control_requests SET handled = 1
                 WHERE campaign_id = ?1 AND handled = 0 AND request = 'confirm-load'",
                [id],
            )?;
            Ok(())
        })?;
        Ok(newest >= since_unix_s)
    }

    /// Progress counts of a campaign.
    pub fn progress(&self, id: i64) -> Result<Progress, StoreError> {
        Ok(self.row("", [id])?.unwrap_or(Progress {
            planned: 0,
            done: 0,
            attempts: 0,
            flagged: 0,
            aborted: 0,
            interrupted: 0,
        }))
    }

    /// Runs, optionally of one campaign, in order.
    pub fn runs(&self, campaign: Option<i64>) -> Result<Vec<RunSummary>, StoreError> {
        self.rows(
            "FROM runs r JOIN planned_runs p ON p.id = r.planned_run_id
             WHERE ?1 IS NULL OR r.campaign_id = ?1 ORDER BY r.id",
            [campaign],
        )
    }

    /// Valid masses (completed, not flagged) as (treatment, g), in run order.
    pub fn valid_masses(&self, campaign: i64) -> Result<Vec<(String, f64)>, StoreError> {
        self.rows_with(
            "SELECT treatment, mass_g FROM runs WHERE campaign_id = ?1 AND status = 'completed'
             AND flagged = 0 AND mass_g IS NOT NULL ORDER BY id",
            [campaign],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
    }

    /// The tidy export: one row per run with all its metadata; `valid_only` keeps the runs
    /// that count (completed, not flagged).
    pub fn export(&self, campaign: i64, valid_only: bool) -> Result<Table, StoreError> {
        self.campaign(campaign)?;
        let sql = format!(
            "{EXPORT_SELECT} WHERE r.campaign_id = ?1 {} ORDER BY r.id",
            if valid_only { VALID } else { "" }
        );
        self.table(&sql, rusqlite::params![campaign])
    }

    /// A tidy export of a campaign's time series, one row per sample with the run's identity
    /// (campaign, run, treatment, replicate, attempt, status, flagged) in front; `valid_only`
    /// keeps the runs that count.
    pub fn export_series(
        &self,
        campaign: i64,
        series: Series,
        valid_only: bool,
    ) -> Result<Table, StoreError> {
        self.campaign(campaign)?;
        let (columns, from) = match series {
            Series::Balance => (
                "b.t_unix_s, b.t_unix_s - r.collect_start_unix_s AS t_s, b.mass_g,
                 b.mass_g - r.tare_g AS discharged_g, b.stable",
                "JOIN balance_samples b ON b.run_id = r.id",
            ),
            Series::RateCurve => (
                "k.t_s, k.rate_g_per_s",
                "JOIN rate_curve k ON k.run_id = r.id",
            ),
        };
        let order = match series {
            Series::Balance => "r.id, b.rowid",
            Series::RateCurve => "r.id, k.t_s",
        };
        let sql = format!(
            "SELECT r.campaign_id, r.id AS run_id, r.treatment, p.replicate, r.attempt,
                r.status, r.flagged, {columns}
             FROM runs r JOIN planned_runs p ON p.id = r.planned_run_id {from}
             WHERE r.campaign_id = ?1 {} ORDER BY {order}",
            if valid_only { VALID } else { "" }
        );
        self.table(&sql, rusqlite::params![campaign])
    }

    /// One run's full row (the export's columns).
    pub fn run_row(&self, run_id: i64) -> Result<Table, StoreError> {
        let t = self.table(
            &format!("{EXPORT_SELECT} WHERE r.id = ?1"),
            rusqlite::params![run_id],
        )?;
        if t.rows.is_empty() {
            return Err(StoreError::NoRun(run_id));
        }
        Ok(t)
    }

    fn table(&self, sql: &str, params: &[&dyn rusqlite::ToSql]) -> Result<Table, StoreError> {
        let mut st = self.conn.prepare(sql).map_err(|e| self.err(e))?;
        let columns: Vec<String> = st.column_names().map(|c| c.to_string()).collect();
        let n = columns.len();
        let dir = self.db_dir();
        let rows = st
            .query_map(params, |r| {
                (0..n)
                    .map(|i| Ok(json_value(r.get_ref(i)?)))
                    .collect::<rusqlite::Result<Vec<_>>>()
            })
            .map_err(|e| self.err(e))?;
        let mut rows: Vec<Vec<serde_json::Value>> =
            rows.collect::<Result<_, _>>().map_err(|e| self.err(e))?;
        // Derived columns: ISO times and absolute capture paths.
        let mut out_cols = columns.clone();
        let time_cols: Vec<usize> = columns
            .iter()
            .enumerate()
            .filter(|(_, c)| c.ends_with("_unix_s"))
            .map(|(i, _)| i)
            .collect();
        for &i in &time_cols {
            out_cols.push(columns[i].replace("_unix_s", "_utc"));
        }
        let cap = columns.iter().position(|c| c == "captures");
        for row in &mut rows {
            for &i in &time_cols {
                let iso = row[i].as_f64().map(iso_utc).unwrap_or_default();
                row.push(serde_json::Value::from(iso));
            }
            if let Some(c) = cap {
                if let Some(s) = row[c].as_str() {
                    let abs: Vec<String> = s
                        .split(';')
                        .filter(|p| !p.is_empty())
                        .map(|p| dir.join(p).display().to_string())
                        .collect();
                    row[c] = serde_json::Value::from(abs.join(";"));
                }
            }
        }
        Ok(Table {
            columns: out_cols,
            rows,
        })
    }

    /// A run's transitions in order.
    pub fn transitions(&self, run_id: i64) -> Result<Vec<StoredTransition>, StoreError> {
        self.rows("FROM transitions WHERE run_id = ?1 ORDER BY seq", [run_id])
    }

    /// A run's balance series.
    pub fn balance_series(&self, run_id: i64) -> Result<Vec<StoredReading>, StoreError> {
        self.rows_with(
            "SELECT t_unix_s, mass_g, stable FROM balance_samples WHERE run_id = ?1
             ORDER BY rowid",
            [run_id],
            |r| {
                Ok(StoredReading {
                    t_unix_s: r.get(0)?,
                    mass_g: r.get(1)?,
                    stable: r.get(2)?,
                })
            },
        )
    }

    /// A run's discharge-rate curve.
    pub fn rate_curve(&self, run_id: i64) -> Result<Vec<StoredRatePoint>, StoreError> {
        self.rows_with(
            "SELECT t_s, rate_g_per_s FROM rate_curve WHERE run_id = ?1 ORDER BY t_s",
            [run_id],
            |r| {
                Ok(StoredRatePoint {
                    t_s: r.get(0)?,
                    rate_g_per_s: r.get(1)?,
                })
            },
        )
    }

    /// A run's stored files as (kind, absolute path).
    pub fn captures(&self, run_id: i64) -> Result<Vec<(String, PathBuf)>, StoreError> {
        let dir = self.db_dir();
        self.rows_with(
            "SELECT kind, path FROM captures WHERE run_id = ?1 ORDER BY id",
            [run_id],
            |r| Ok((r.get(0)?, dir.join(r.get::<_, String>(1)?))),
        )
    }

    fn write_captures(
        &self,
        run_id: i64,
        campaign_id: i64,
        record: &RunRecord,
    ) -> Result<Vec<(String, String, usize)>, StoreError> {
        use std::io::Write;
        let mut written = Vec::new();
        if record.captures.is_empty() {
            return Ok(written);
        }
        let rel_dir = PathBuf::from(
            self.captures_dir()
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default(),
        )
        .join(format!("campaign-{campaign_id}"));
        let abs_dir = self.db_dir().join(&rel_dir);
        let io = |p: &Path, e: std::io::Error| StoreError::Io {
            path: p.display().to_string(),
            message: e.to_string(),
        };
        std::fs::create_dir_all(&abs_dir).map_err(|e| io(&abs_dir, e))?;
        for c in &record.captures {
            let safe: String = c
                .kind
                .chars()
                .map(|ch| {
                    if ch.is_ascii_alphanumeric() || ch == '-' {
                        ch
                    } else {
                        '_'
                    }
                })
                .collect();
            let name = format!("run-{run_id}-{safe}.{}", c.extension);
            let abs = abs_dir.join(&name);
            let result = std::fs::File::create(&abs).and_then(|mut f| {
                f.write_all(&c.bytes)?;
                f.sync_all()
            });
            if let Err(e) = result {
                let _ = std::fs::remove_file(&abs);
                for (_, p, _) in &written {
                    let _ = std::fs::remove_file(self.db_dir().join(p));
                }
                return Err(io(&abs, e));
            }
            written.push((
                c.kind.clone(),
                rel_dir.join(&name).display().to_string(),
                c.bytes.len(),
            ));
        }
        Ok(written)
    }

    fn record_run(&mut self, run_id: i64, record: &RunRecord) -> Result<(), StoreError> {
        let campaign_id: i64 = self
            .row_with(
                "SELECT campaign_id FROM runs WHERE id = ?1",
                [run_id],
                |r| r.get(0),
            )?
            .ok_or(StoreError::NoRun(run_id))?;
        let files = self.write_captures(run_id, campaign_id, record)?;
        let result = self.record_tx(run_id, record, &files);
        if result.is_err() {
            for (_, p, _) in &files {
                let _ = std::fs::remove_file(self.db_dir().join(p));
            }
        }
        result
    }

    fn record_tx(
        &mut self,
        run_id: i64,
        rec: &RunRecord,
        files: &[(String, String, usize)],
    ) -> Result<(), StoreError> {
        let m = &rec.measurements;
        let mut reasons = rec.check.reasons.clone();
        if rec.mass_g.is_none() {
            reasons.push("no discharged mass".into());
        }
        let x = &rec.excitation;
        let quality = serde_json::to_string(&x.quality_flags).unwrap_or_default();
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
                    excitation_method = ?26, hopper_charge_source = ?27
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
                ],
            )?;
            let mut st = tx.prepare(
                "INSERT INTO rate_curve (run_id, t_s, rate_g_per_s) VALUES (?1, ?2, ?3)",
            )?;
            for p in &rec.rate_curve {
                st.execute(params![run_id, p.t_s, p.rate_g_per_s])?;
            }
            let mut st = tx.prepare(
                "INSERT INTO captures (run_id, kind, path, bytes) VALUES (?1, ?2, ?3, ?4)",
            )?;
            for (kind, p, bytes) in files {
                st.execute(params![run_id, kind, p, *bytes as i64])?;
            }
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

/// Runs that count: completed and not flagged.
const VALID: &str = "AND r.status = 'completed' AND r.flagged = 0";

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

/// A column value as JSON (blobs as null, non-finite reals as null).
fn json_value(v: rusqlite::types::ValueRef<'_>) -> serde_json::Value {
    use rusqlite::types::ValueRef;
    match v {
        ValueRef::Null | ValueRef::Blob(_) => serde_json::Value::Null,
        ValueRef::Integer(x) => serde_json::Value::from(x),
        ValueRef::Real(x) => serde_json::Number::from_f64(x)
            .map(serde_json::Value::Number)
            .unwrap_or(serde_json::Value::Null),
        ValueRef::Text(t) => serde_json::Value::from(String::from_utf8_lossy(t).into_owned()),
    }
}

/// The export's columns, one row per run.
const EXPORT_SELECT: &str = "SELECT
    r.campaign_id, c.name AS campaign, r.id AS run_id, p.position, r.treatment, p.replicate,
    p.block, r.attempt, r.status, r.state, r.flagged, r.flag_reasons, r.abort_reason,
    t.frequency_hz AS nominal_frequency_hz, t.speed_rpm AS nominal_speed_rpm,
    t.amplitude_mm AS nominal_amplitude_mm,
    r.achieved_speed_rpm, r.measured_speed_rpm, r.measured_frequency_hz,
    r.measured_amplitude_mm, r.excitation_method, r.live_speed_rpm, r.live_amplitude_mm,
    r.speed_ok, r.amplitude_ok, r.excitation_quality, r.tare_g, r.final_g, r.mass_g,
    r.discharge_cv_percent,
    (SELECT COUNT(*) FROM balance_samples b WHERE b.run_id = r.id) AS balance_readings,
    (SELECT COUNT(*) FROM rate_curve k WHERE k.run_id = r.id) AS rate_curve_points,
    r.hopper_charge_kg, r.hopper_charge_source, r.metering_speed_rpm, r.settle_s, r.collect_s,
    r.operator, r.urea_lot, r.fresh_urea, r.temperature_c, r.temperature_source, r.rh_percent,
    r.rh_source, r.started_unix_s, r.collect_start_unix_s, r.collect_end_unix_s,
    r.ended_unix_s, r.software_version, r.config_version, r.rig, c.seed, c.run_order, r.notes,
    (SELECT group_concat(path, ';') FROM captures k WHERE k.run_id = r.id) AS captures
  FROM runs r
  JOIN campaigns c ON c.id = r.campaign_id
  JOIN planned_runs p ON p.id = r.planned_run_id
  JOIN treatments t ON t.campaign_id = r.campaign_id AND t.name = r.treatment";

fn map_err(path: &str, e: rusqlite::Error) -> StoreError {
    let path = path.to_string();
    if let rusqlite::Error::SqliteFailure(f, ref msg) = e {
        match f.code {
            ErrorCode::DatabaseBusy | ErrorCode::DatabaseLocked => {
                return StoreError::Locked { path }
            }
            ErrorCode::ReadOnly => {
                return StoreError::ReadOnly {
                    path,
                    detail: msg.clone().unwrap_or_else(|| f.to_string()),
                }
            }
            ErrorCode::CannotOpen => {
                return StoreError::Sqlite {
                    path,
                    message: format!(
                        "cannot open ({})",
                        msg.clone().unwrap_or_else(|| f.to_string())
                    ),
                }
            }
            ErrorCode::NotADatabase => {
                return StoreError::Sqlite {
                    path,
                    message: "not an SQLite database".into(),
                }
            }
            _ => {}
        }
    }
    StoreError::Sqlite {
        path,
        message: e.to_string(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iso_dates() {
        assert_eq!(iso_utc(0.0), "1970-01-01T00:00:00.000Z");
        assert_eq!(iso_utc(951_782_400.5), "2000-02-29T00:00:00.500Z");
        assert_eq!(iso_utc(1_796_900_000.0), "2026-12-10T10:53:20.000Z");
        assert_eq!(iso_utc(f64::NAN), "");
    }

    #[test]
    fn config_version_is_stable() {
        assert_eq!(config_version(""), "fnv1a:cbf29ce484222325");
        assert_ne!(config_version("a"), config_version("b"));
    }
}
