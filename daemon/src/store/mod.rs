//! SQLite storage of campaigns, runs, state transitions, balance series and raw captures.
//!
//! One database file (`--db PATH`; default [`default_db_path`]), opened in WAL mode with foreign
//! keys on and `synchronous = FULL`, so a committed transaction survives a crash or power cut.
//! The schema is versioned by `PRAGMA user_version` ([`schema::MIGRATIONS`]); a database of a
//! newer schema is refused. Raw captures are files in `<db stem>-captures/` beside the database,
//! referenced by relative path. Every write is one transaction: a locked or read-only database
//! gives a clear error and leaves nothing half-written.
//!
//! # Layout
//! [`Store`] is one type whose methods are split by concern, one `impl Store` block per file:
//! - `mod.rs`: opening (read-write, read-only, immutable), migrating, the write transaction and
//!   the row helpers every query goes through; run-wide helpers ([`iso_utc`],
//!   [`config_version`], [`software_version`], [`default_db_path`]).
//! - [`schema`]: the tables and their migrations, the one place the schema is written.
//! - `error.rs`: [`StoreError`] and the mapping of SQLite's errors onto it.
//! - `campaigns.rs`: campaigns, their treatments and planned runs, the campaign log; claiming a
//!   campaign (with the runner's liveness check), its status and progress.
//! - `runs.rs`: runs, their transitions, balance readings and rate curves; [`StoreRunSink`],
//!   the procedure driver's sink.
//! - `captures.rs`: the raw capture files beside the database.
//! - `control.rs`: [`ControlRequest`]s to a running campaign (pause, abort, load confirmed).
//! - `export.rs`: the tidy [`Table`]s of `rigd export` and `rigd runs show`.
//!
//! Each table has one row mapping, a `FromRow` impl in the file of its concern: the table (with
//! the joins its rows need), its column list and the reader of one row. Every query that reads
//! rows of that table selects that column list and reads it with that reader; only scalar
//! look-ups (an id, a count) and the export's self-describing tables are written out.

pub mod schema;

mod campaigns;
mod captures;
mod control;
mod error;
mod export;
mod runs;

pub use campaigns::{Attempt, CampaignRow, CampaignStatus, PlannedRow, Progress, TreatmentTally};
pub use control::ControlRequest;
pub use error::StoreError;
pub use export::{Series, Table};
pub use runs::{RunStart, RunSummary, StoreRunSink, StoredRatePoint, StoredTransition};

use crate::clock::unix_now_s as now_unix_s;
use error::{map_err, TxError};
use rusqlite::{Connection, OpenFlags, OptionalExtension};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How long a write waits for another process's lock before giving up.
const BUSY_TIMEOUT: Duration = Duration::from_secs(3);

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

/// Unix seconds as ISO 8601 UTC with milliseconds (`2026-12-10T10:53:20.000Z`); empty for a
/// time that is not finite or lies outside the years -9999 to 9999.
pub fn iso_utc(unix_s: f64) -> String {
    if !unix_s.is_finite() {
        return String::new();
    }
    // Saturating: far outside the calendar either way, and refused just below.
    let ms = (unix_s * 1000.0).round() as i64;
    match jiff::Timestamp::from_millisecond(ms) {
        Ok(t) => format!("{t:.3}"),
        Err(_) => String::new(),
    }
}

/// One table's row mapping: where its rows come from, which columns a query selects, and how
/// one row of them is read.
trait FromRow: Sized {
    /// The table, with its alias and the joins its rows need (`runs r JOIN ...`).
    const FROM: &'static str;
    /// The columns, qualified by the aliases of [`FromRow::FROM`], in the order
    /// [`FromRow::from_row`] reads them.
    const COLUMNS: &'static str;
    /// Read one row that starts with [`FromRow::COLUMNS`].
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self>;
}

/// A text column holding a word the schema does not allow, as SQLite's conversion error.
fn unknown_word(column: usize, what: &str, value: &str) -> rusqlite::Error {
    rusqlite::Error::FromSqlConversionFailure(
        column,
        rusqlite::types::Type::Text,
        format!("{what} {value:?} is not one this rigd knows").into(),
    )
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

    /// All rows of `SELECT {T::COLUMNS} FROM {T::FROM} {rest}`.
    fn rows<T: FromRow>(
        &self,
        rest: &str,
        params: impl rusqlite::Params,
    ) -> Result<Vec<T>, StoreError> {
        self.rows_with(&select::<T>(rest), params, T::from_row)
    }

    /// The first row of `SELECT {T::COLUMNS} FROM {T::FROM} {rest}`, if any.
    fn row<T: FromRow>(
        &self,
        rest: &str,
        params: impl rusqlite::Params,
    ) -> Result<Option<T>, StoreError> {
        self.row_with(&select::<T>(rest), params, T::from_row)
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

    /// The folder the database is in.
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
}

/// `SELECT {T::COLUMNS} FROM {T::FROM} {rest}`.
fn select<T: FromRow>(rest: &str) -> String {
    format!("SELECT {} FROM {} {rest}", T::COLUMNS, T::FROM)
}

/// Runs that count: completed and not flagged (a condition on the runs alias `r`).
const VALID: &str = "r.status = 'completed' AND r.flagged = 0";

/// Builders shared by the store's tests (and the export command's): a fresh database in a
/// temporary folder, a small campaign stored in it, runs of it.
#[cfg(test)]
pub(crate) mod test_support {
    pub use super::runs::test_support::{begin, record};
    use super::Store;
    use rig_config::campaign::{Campaign, CampaignSpec, PlannedRun};

    /// An open store in a fresh temporary folder (kept alive by the returned guard).
    pub fn store() -> (tempfile::TempDir, Store) {
        let dir = tempfile::tempdir().expect("temporary folder");
        let store = Store::open(&dir.path().join("rigd.sqlite")).expect("open a fresh database");
        (dir, store)
    }

    /// A validated campaign from TOML.
    pub fn campaign(toml: &str) -> (Campaign, String) {
        let spec = CampaignSpec::from_toml(toml).expect("test TOML parses");
        let c = spec.validate().expect("test campaign validates");
        let text = spec.to_toml().expect("test campaign serialises");
        (c, text)
    }

    /// Two treatments (one defined here, with a comma and a quote in its name), two replicates,
    /// stored with their plan: (campaign, plan, id).
    pub fn stored_campaign(store: &mut Store) -> (Campaign, Vec<PlannedRun>, i64) {
        let (c, text) = campaign(
            r#"
            name = "round trip"
            replicates = 2
            treatments = ["no-vibration", "fast, \"odd\""]
            [[treatment]]
            name = "fast, \"odd\""
            speed_rpm = 3500
            amplitude_mm = 1.2
            tolerance = { speed_percent = 5, amplitude_percent = 20, amplitude_floor_mm = 0.05, speed_floor_rpm = 40 }
            "#,
        );
        let plan = c.plan(7);
        let id = store
            .create_campaign(&c, &text, 7, "test rig", "sim", &plan)
            .expect("store the campaign");
        (c, plan, id)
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
        // Before the epoch, and the rounding to milliseconds (one day and 1 ms before it).
        assert_eq!(iso_utc(-86_400.001_1), "1969-12-30T23:59:59.999Z");
        assert_eq!(iso_utc(0.0004), "1970-01-01T00:00:00.000Z");
        // Outside the calendar's years: nothing rather than a wrong date.
        assert_eq!(iso_utc(1e15), "");
        assert_eq!(iso_utc(f64::INFINITY), "");
    }

    #[test]
    fn config_version_is_stable() {
        assert_eq!(config_version(""), "fnv1a:cbf29ce484222325");
        assert_ne!(config_version("a"), config_version("b"));
    }

    #[test]
    fn schema_version_is_the_last_migration() {
        let (_dir, store) = test_support::store();
        assert_eq!(
            store.schema_version().unwrap(),
            schema::MIGRATIONS.len() as i64
        );
    }
}
