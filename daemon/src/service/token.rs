//! The API token file (`--token-file`, default `<database stem>.token` beside the database):
//! read at start, or made at the first start from 32 bytes of the operating system's random
//! source (64 hex digits), created with mode 0600 so that only rigd's user reads it. A token
//! file that others may read is refused. The token itself is never logged; logs name it by its
//! id ([`ApiToken::id`]).

use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use rig_web::ApiToken;

/// The default token file of a database: `<stem>.token` beside it.
pub fn default_path(db: &Path) -> PathBuf {
    let stem = db
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "rigd".into());
    db.with_file_name(format!("{stem}.token"))
}

/// The token of `path`, made first if the file does not exist; `true` when it was made now.
/// Errors are one line naming the file.
pub fn load_or_create(path: &Path) -> Result<(ApiToken, bool), String> {
    let shown = path.display();
    match std::fs::metadata(path) {
        Ok(meta) => {
            let mode = meta.permissions().mode() & 0o777;
            if mode & 0o077 != 0 {
                return Err(format!(
                    "token file {shown}: readable by others (mode {mode:04o}); make it private: chmod 600 {shown}"
                ));
            }
            let text =
                std::fs::read_to_string(path).map_err(|e| format!("token file {shown}: {e}"))?;
            let token = ApiToken::new(&text).map_err(|e| format!("token file {shown}: {e}"))?;
            Ok((token, false))
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            let text = generate().map_err(|e| format!("token file {shown}: {e}"))?;
            write_private(path, &text).map_err(|e| format!("token file {shown}: {e}"))?;
            let token = ApiToken::new(&text).map_err(|e| format!("token file {shown}: {e}"))?;
            Ok((token, true))
        }
        Err(e) => Err(format!("token file {shown}: {e}")),
    }
}

/// 32 random bytes as 64 lowercase hex digits.
fn generate() -> Result<String, String> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes).map_err(|e| format!("no random source: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

/// Create `path` (and its folder) with mode 0600 holding `text` and a newline, synced; never
/// over an existing file.
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir)?;
    }
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?;
    f.write_all(text.as_bytes())?;
    f.write_all(b"\n")?;
    f.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_start_makes_a_private_token_and_later_starts_read_it() {
        let dir = tempfile::tempdir().unwrap();
        let db = dir.path().join("lab").join("bench.sqlite");
        let path = default_path(&db);
        assert_eq!(path, dir.path().join("lab").join("bench.token"));
        let (made, created) = load_or_create(&path).unwrap();
        assert!(created);
        let meta = std::fs::metadata(&path).unwrap();
        assert_eq!(meta.permissions().mode() & 0o777, 0o600);
        let text = std::fs::read_to_string(&path).unwrap();
        let text = text.trim();
        assert_eq!(text.len(), 64);
        assert!(text.bytes().all(|b| b.is_ascii_hexdigit()));
        assert!(made.matches(text));
        let (again, created) = load_or_create(&path).unwrap();
        assert!(!created);
        assert_eq!(again.id(), made.id());
        // Two first starts never make the same token.
        let other = dir.path().join("other.token");
        let (second, _) = load_or_create(&other).unwrap();
        assert!(!second.matches(text));
    }

    #[test]
    fn a_token_file_others_can_read_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rigd.token");
        std::fs::write(&path, "0123456789abcdef0123\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
        let e = load_or_create(&path).unwrap_err();
        assert!(e.contains("chmod 600") && e.contains("0644"), "{e}");
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        assert!(load_or_create(&path).is_ok());
        std::fs::write(&path, "short\n").unwrap();
        let e = load_or_create(&path).unwrap_err();
        assert!(e.contains("at least 16"), "{e}");
    }
}
