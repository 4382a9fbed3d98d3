//! Who may do what on a real `rigd serve`: the token file is made at the first start (64 hex
//! digits, mode 0600, at `--token-file` or `<db stem>.token` beside the database) and read,
//! unchanged, at the next; one that others may read is refused with a one-line error naming it
//! and no listening line; reads are open on loopback, need the token with `--read-token` and
//! always on a wildcard listen address (the pages stay open: they hold no data); STOP needs no
//! token anywhere and is logged with who asked; the token itself never reaches the log.

use std::os::unix::fs::PermissionsExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::rigd::{temp_dir, text, RIGD};
use crate::support::serve::Server;

/// `rigd ARGS`, which must exit by itself within 60 s: its status, stdout and stderr.
fn rigd_exits(args: &[&str]) -> (Option<i32>, String, String) {
    let mut child = Command::new(RIGD)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{RIGD} does not start: {e}"));
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("rigd {args:?} did not exit within 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    (out.status.code(), text(&out.stdout), text(&out.stderr))
}

fn mode(path: &std::path::Path) -> u32 {
    std::fs::metadata(path).unwrap().permissions().mode() & 0o777
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_token_file_is_made_private_read_again_and_refused_when_others_may_read_it() {
    // The default: `rigd.token` beside `rigd.sqlite`.
    let plain = Server::start("token-default", "max", &[]);
    assert_eq!(plain.token_file, plain.dir.join("rigd.token"));
    assert_eq!(mode(&plain.token_file), 0o600);
    drop(plain);

    // --token-file, in a folder that does not exist yet.
    let keys = temp_dir("serve-keys");
    let path = keys.path().join("etc").join("rigd").join("api.token");
    let path_s = path.to_str().unwrap().to_string();
    let mut first = Server::start("token-file", "max", &["--token-file", &path_s]);
    first.keep();
    assert_eq!(mode(&path), 0o600, "{}", path.display());
    assert_eq!(first.token.len(), 64, "{}", first.token);
    assert!(
        first.token.bytes().all(|b| b.is_ascii_hexdigit()),
        "{}",
        first.token
    );
    assert!(
        !first.dir.join("rigd.token").exists(),
        "no second token beside the database"
    );
    let made = first.log_lines();
    assert!(
        made.iter()
            .any(|l| l["fields"]["message"] == "API token made"
                && l["fields"]["token_id"].is_string()),
        "{}",
        first.log_text()
    );
    // The token opens the writes; it is never logged.
    let (status, v) = first
        .post("/api/campaigns", r#"{"replicates": 1}"#, true)
        .await;
    assert_eq!(status, 201, "{v}");
    assert!(
        !first.log_text().contains(&first.token),
        "the token is in the log"
    );
    let token = first.token.clone();
    first.kill();
    let dir = first.dir.clone();
    drop(first);

    // The next start reads the same token.
    let second = Server::start_in(&dir, "max", &["--token-file", &path_s]);
    assert_eq!(second.token, token);
    assert!(second
        .log_lines()
        .iter()
        .any(|l| l["fields"]["message"] == "API token read"));
    assert_eq!(second.get_with_token("/api/campaigns").await.0, 200);
    drop(second);

    // A token file others may read: refused, in one line naming it, before anything listens.
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644)).unwrap();
    let db = dir.join("rigd.sqlite");
    let (code, stdout, stderr) = rigd_exits(&[
        "serve",
        "--rig",
        "sim",
        "--db",
        db.to_str().unwrap(),
        "--listen",
        "127.0.0.1:0",
        "--token-file",
        &path_s,
    ]);
    assert_ne!(code, Some(0), "{stderr}");
    assert!(stdout.is_empty(), "nothing listens: {stdout}");
    let last = stderr.lines().last().unwrap_or_default();
    assert!(
        last.contains(&path_s) && last.contains("chmod 600") && last.contains("0644"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reads_are_open_on_loopback_and_need_the_token_with_read_token_or_off_loopback() {
    // Loopback, the default: reads open, writes need the token.
    let open = Server::start("reads-open", "max", &[]);
    assert_eq!(open.get("/api/status").await.0, 200);
    assert_eq!(open.get("/api/campaigns").await.0, 200);
    assert_eq!(open.post("/api/campaigns", "{}", false).await.0, 401);
    drop(open);

    let read_token = Server::start("reads-token", "max", &["--read-token"]);
    let wildcard = Server::start("reads-wildcard", "max", &["--listen", "0.0.0.0:0"]);
    assert!(
        wildcard.listening.starts_with("http://0.0.0.0:"),
        "{}",
        wildcard.listening
    );
    for server in [&read_token, &wildcard] {
        let name = &server.listening;
        for path in [
            "/api/status",
            "/api/campaigns",
            "/api/runs",
            "/api/live",
            "/plots/campaigns/1/masses.svg",
        ] {
            let (status, v) = server.get(path).await;
            assert_eq!(status, 401, "{name} {path} without the token: {v}");
        }
        let (status, v) = server.get_with_token("/api/status").await;
        assert_eq!(status, 200, "{name}: {v}");
        assert!(v["version"].is_string(), "{name}: {v}");
        // The pages hold no data: they load without the token.
        for page in ["/", "/campaigns", "/runs"] {
            let r = server.http().get(server.url(page)).send().await.unwrap();
            assert_eq!(r.status().as_u16(), 200, "{name} {page}");
        }
        // STOP needs no token, and is logged with who asked.
        let (status, v) = server.post("/api/motor/stop", "", false).await;
        assert_eq!(status, 200, "{name}: {v}");
        let logged = server.log_lines().into_iter().any(|l| {
            l["fields"]["action"] == "stop"
                && l["fields"]["who"]
                    .as_str()
                    .is_some_and(|w| w.starts_with("loopback 127.0.0.1:"))
        });
        assert!(logged, "{name}: {}", server.log_text());
        assert!(!server.log_text().contains(&server.token));
    }
}
