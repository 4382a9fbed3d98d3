//! Raw captures: files in `<db stem>-captures/campaign-N/` beside the database, one row each in
//! `captures` with the path relative to the database's folder.

use super::{FromRow, Store, StoreError};
use crate::procedure::bench::CaptureFile;
use rusqlite::params;
use std::path::{Path, PathBuf};

/// One stored capture file.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct StoredCapture {
    /// What it is: `accel`, `balance`, ...
    pub kind: String,
    /// Path relative to the database's folder.
    pub path: String,
    /// Size, bytes.
    pub bytes: i64,
}

impl FromRow for StoredCapture {
    const FROM: &'static str = "captures k";
    const COLUMNS: &'static str = "k.kind, k.path, k.bytes";
    fn from_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Self> {
        Ok(StoredCapture {
            kind: r.get(0)?,
            path: r.get(1)?,
            bytes: r.get(2)?,
        })
    }
}

/// Insert the rows of a run's written capture files, inside its record transaction.
pub(super) fn insert_captures(
    tx: &rusqlite::Transaction<'_>,
    run_id: i64,
    files: &[StoredCapture],
) -> rusqlite::Result<()> {
    let mut st =
        tx.prepare("INSERT INTO captures (run_id, kind, path, bytes) VALUES (?1, ?2, ?3, ?4)")?;
    for f in files {
        st.execute(params![run_id, f.kind, f.path, f.bytes])?;
    }
    Ok(())
}

impl Store {
    /// Where raw captures go: `<db stem>-captures/` beside the database.
    pub fn captures_dir(&self) -> PathBuf {
        let stem = self
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "rigd".into());
        self.db_dir().join(format!("{stem}-captures"))
    }

    /// A run's stored files as (kind, absolute path).
    pub fn captures(&self, run_id: i64) -> Result<Vec<(String, PathBuf)>, StoreError> {
        let dir = self.db_dir();
        let rows: Vec<StoredCapture> = self.rows("WHERE k.run_id = ?1 ORDER BY k.id", [run_id])?;
        Ok(rows
            .into_iter()
            .map(|c| (c.kind, dir.join(c.path)))
            .collect())
    }

    /// Write a run's capture files (each synced to disk); on a failure, remove what was
    /// written and say which file failed.
    pub(super) fn write_captures(
        &self,
        run_id: i64,
        campaign_id: i64,
        captures: &[CaptureFile],
    ) -> Result<Vec<StoredCapture>, StoreError> {
        use std::io::Write;
        let mut written = Vec::new();
        if captures.is_empty() {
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
        for c in captures {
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
                self.remove_captures(&written);
                return Err(io(&abs, e));
            }
            written.push(StoredCapture {
                kind: c.kind.clone(),
                path: rel_dir.join(&name).display().to_string(),
                bytes: c.bytes.len() as i64,
            });
        }
        Ok(written)
    }

    /// Remove written capture files (their record failed).
    pub(super) fn remove_captures(&self, files: &[StoredCapture]) {
        for f in files {
            let _ = std::fs::remove_file(self.db_dir().join(&f.path));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedure::driver::RunSink;
    use crate::store::test_support::{begin, record};
    use crate::store::test_support::{store, stored_campaign};
    use rig_config::campaign::RunMetadata;

    #[test]
    fn capture_rows_round_trip_and_name_the_written_files() {
        let (dir, mut store) = store();
        let (_, _, id) = stored_campaign(&mut store);
        let run = begin(&mut store, id, &RunMetadata::default(), 1_000.0);
        let files = vec![
            CaptureFile {
                kind: "accel".into(),
                extension: "jsonl".into(),
                bytes: b"{\"format\":\"rig-capture/1\"}\n".to_vec(),
            },
            CaptureFile {
                kind: "balance raw/2".into(),
                extension: "bin".into(),
                bytes: vec![0, 1, 2, 255],
            },
        ];
        store
            .run_sink(run)
            .record(&record(10.0, 1_000.0, files.clone()))
            .unwrap();
        // Relative to the database's folder: `rigd-captures/campaign-N/run-M-KIND.EXT`, unsafe
        // characters of the kind replaced.
        let rows: Vec<StoredCapture> = store
            .rows("WHERE k.run_id = ?1 ORDER BY k.id", [run])
            .unwrap();
        let rel = |name: &str| {
            Path::new("rigd-captures")
                .join(format!("campaign-{id}"))
                .join(name)
                .display()
                .to_string()
        };
        assert_eq!(
            rows,
            vec![
                StoredCapture {
                    kind: "accel".into(),
                    path: rel(&format!("run-{run}-accel.jsonl")),
                    bytes: files[0].bytes.len() as i64,
                },
                StoredCapture {
                    kind: "balance raw/2".into(),
                    path: rel(&format!("run-{run}-balance_raw_2.bin")),
                    bytes: 4,
                },
            ]
        );
        let listed = store.captures(run).unwrap();
        assert_eq!(listed.len(), 2);
        for ((kind, path), file) in listed.iter().zip(&files) {
            assert_eq!(kind, &file.kind);
            assert!(path.starts_with(dir.path()), "{}", path.display());
            assert_eq!(std::fs::read(path).unwrap(), file.bytes);
        }
    }
}
