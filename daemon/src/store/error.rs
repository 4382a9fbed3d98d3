//! What can go wrong with the database, and SQLite's errors mapped onto it with the path.

use crate::procedure::driver::SinkError;
use rusqlite::ErrorCode;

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

/// A failure inside a write transaction: SQLite's (mapped with the database path) or one of
/// ours (a busy campaign, a missing row).
#[derive(Debug)]
pub(super) enum TxError {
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

/// SQLite's error as ours, naming the database.
pub(super) fn map_err(path: &str, e: rusqlite::Error) -> StoreError {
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
