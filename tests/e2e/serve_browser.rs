//! The dashboard in a real browser: headless Chromium (Debian's `chromium` and
//! `chromium-driver`) through WebDriver against a real `rigd serve --rig sim` (with a CI-size
//! twin in its rig file). The token pasted once; a campaign started from the campaigns page,
//! with the twin alongside; the live page shows acceleration with data
//! within 5 s of a run starting; the campaign paused and resumed from its page; STOP stops the
//! motor and pauses it (the run stored aborted); resumed, it completes and shows its statistics
//! and the twin's prediction of each treatment against the bench;
//! the CSV export is downloaded and is the server's; at a tablet's 768 px every page fits the
//! width; no console error on any page. Screenshots of each page are kept in
//! `target/browser-screenshots/`. Without Chromium the test prints a
//! SKIPPED line, unless `CI` is set (then it fails).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::support::rigd::{temp_dir, CI_TWIN_RIG};
use crate::support::serve::Server;
use fantoccini::{Client, ClientBuilder, Locator};
use serde_json::{json, Value};

const CHROMIUM: &str = "/usr/bin/chromium";
const CHROMEDRIVER: &str = "/usr/bin/chromedriver";

/// chromedriver on a free port; killed when dropped.
struct Driver {
    child: Child,
    url: String,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

async fn start_driver() -> Driver {
    let port = free_port();
    let child = Command::new(CHROMEDRIVER)
        .arg(format!("--port={port}"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("chromedriver starts");
    let driver = Driver {
        child,
        url: format!("http://127.0.0.1:{port}"),
    };
    let http = reqwest::Client::new();
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(30) {
        if let Ok(r) = http.get(format!("{}/status", driver.url)).send().await {
            if r.status().is_success() {
                return driver;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("chromedriver did not answer on port {port}");
}

/// The browser's log since the last call (chromedriver's `goog:loggingPrefs`).
#[derive(Debug)]
struct BrowserLog;

impl fantoccini::wd::WebDriverCompatibleCommand for BrowserLog {
    fn endpoint(
        &self,
        base: &url::Url,
        session: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base.join(&format!("session/{}/se/log", session.unwrap_or_default()))
    }

    fn method_and_body(&self, _url: &url::Url) -> (http::Method, Option<String>) {
        (http::Method::POST, Some(r#"{"type": "browser"}"#.into()))
    }
}

/// A Chrome DevTools command through chromedriver (`goog/cdp/execute`).
#[derive(Debug)]
struct Cdp {
    cmd: &'static str,
    params: Value,
}

impl fantoccini::wd::WebDriverCompatibleCommand for Cdp {
    fn endpoint(
        &self,
        base: &url::Url,
        session: Option<&str>,
    ) -> Result<url::Url, url::ParseError> {
        base.join(&format!(
            "session/{}/goog/cdp/execute",
            session.unwrap_or_default()
        ))
    }

    fn method_and_body(&self, _url: &url::Url) -> (http::Method, Option<String>) {
        let body = json!({"cmd": self.cmd, "params": self.params});
        (http::Method::POST, Some(body.to_string()))
    }
}

/// Every SEVERE entry of the browser's log (console errors, uncaught exceptions, failed loads).
async fn console_errors(c: &Client) -> Vec<Value> {
    let log = c.issue_cmd(BrowserLog).await.unwrap_or(Value::Null);
    log.as_array()
        .map(|a| {
            a.iter()
                .filter(|e| e["level"] == "SEVERE")
                .cloned()
                .collect()
        })
        .unwrap_or_default()
}

/// `target/browser-screenshots/`.
fn shots_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .parent()
        .unwrap_or(Path::new(env!("CARGO_TARGET_TMPDIR")))
        .join("browser-screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

async fn shot(c: &Client, name: &str) {
    let png = c.screenshot().await.unwrap();
    std::fs::write(shots_dir().join(format!("{name}.png")), png).unwrap();
}

async fn attr(c: &Client, css: &str, name: &str) -> Option<String> {
    match c.find(Locator::Css(css)).await {
        Ok(e) => e.attr(name).await.ok().flatten(),
        Err(_) => None,
    }
}

/// Wait until the element `css` has attribute `name` for which `ok` holds.
async fn wait_attr(
    c: &Client,
    css: &str,
    name: &str,
    timeout: Duration,
    ok: impl Fn(&str) -> bool,
) -> String {
    let start = Instant::now();
    let mut last = None;
    while start.elapsed() < timeout {
        last = attr(c, css, name).await;
        if last.as_deref().is_some_and(&ok) {
            return last.unwrap_or_default();
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    shot(c, "failure").await;
    panic!("{css}[{name}]: last {last:?} after {timeout:?}");
}

/// Wait until the button `css` is enabled.
async fn wait_enabled(c: &Client, css: &str) {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(10) {
        if let Ok(e) = c.find(Locator::Css(css)).await {
            if e.attr("disabled").await.ok().flatten().is_none() {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{css} stayed disabled");
}

async fn click(c: &Client, css: &str) {
    wait_enabled(c, css).await;
    c.find(Locator::Css(css))
        .await
        .unwrap()
        .click()
        .await
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_in_chromium_starts_watches_pauses_stops_and_exports_a_campaign() {
    if !(Path::new(CHROMIUM).exists() && Path::new(CHROMEDRIVER).exists()) {
        if std::env::var_os("CI").is_some() {
            panic!("CI: {CHROMIUM} and {CHROMEDRIVER} are needed (apt-get install chromium chromium-driver)");
        }
        println!("SKIPPED: browser tests need {CHROMIUM} and {CHROMEDRIVER} (apt-get install chromium chromium-driver)");
        return;
    }
    // This run's screenshots only.
    if let Ok(old) = std::fs::read_dir(shots_dir()) {
        for f in old.filter_map(Result::ok) {
            let _ = std::fs::remove_file(f.path());
        }
    }
    let files = temp_dir("browser-rig");
    let rig = files.path().join("rig.toml");
    std::fs::write(&rig, CI_TWIN_RIG).unwrap();
    let server = Server::start("browser", "20", &["--rig-config", rig.to_str().unwrap()]);
    let driver = start_driver().await;
    let profile = server.dir.join("chromium-profile");
    let downloads = server.dir.join("downloads");
    std::fs::create_dir_all(&downloads).unwrap();
    let caps = json!({
        "browserName": "chrome",
        "goog:loggingPrefs": {"browser": "ALL"},
        "goog:chromeOptions": {
            "binary": CHROMIUM,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--no-first-run", "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--window-size=1280,1400",
                format!("--user-data-dir={}", profile.display()),
            ],
            "prefs": {
                "download.default_directory": downloads.display().to_string(),
                "download.prompt_for_download": false,
            },
        },
    });
    let Value::Object(caps) = caps else {
        unreachable!()
    };
    let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
        .capabilities(caps)
        .connect(&driver.url)
        .await
        .expect("a WebDriver session");
    // Headless Chromium refuses downloads unless told where to put them.
    c.issue_cmd(Cdp {
        cmd: "Browser.setDownloadBehavior",
        params: json!({"behavior": "allow", "downloadPath": downloads.display().to_string()}),
    })
    .await
    .expect("downloads allowed");
    let mut errors = Vec::new();

    // The live page, idle; the token pasted once.
    c.goto(&server.url("/")).await.unwrap();
    wait_attr(
        &c,
        "#run-state",
        "data-state",
        Duration::from_secs(10),
        |s| s == "idle",
    )
    .await;
    click(&c, "#token-status").await;
    c.find(Locator::Css("#token-input"))
        .await
        .unwrap()
        .send_keys(&server.token)
        .await
        .unwrap();
    click(&c, "#token-save").await;
    wait_attr(
        &c,
        "#token-status",
        "data-token",
        Duration::from_secs(5),
        |s| s == "set",
    )
    .await;
    shot(&c, "live-idle").await;
    errors.extend(console_errors(&c).await);

    // Start a campaign from the campaigns page (its TOML: 3 treatments × 2, short settle).
    c.goto(&server.url("/campaigns")).await.unwrap();
    click(&c, "#new-campaign details > summary").await;
    c.find(Locator::Css("#nc-toml"))
        .await
        .unwrap()
        .send_keys("name = \"browser\"\nreplicates = 2\nseed = 4\n[procedure]\nsettle_s = 2\n")
        .await
        .unwrap();
    click(&c, "#nc-twin").await;
    shot(&c, "campaigns-form").await;
    click(&c, "#nc-start").await;
    let id = wait_attr(
        &c,
        "main#campaign",
        "data-campaign-id",
        Duration::from_secs(20),
        |s| !s.is_empty(),
    )
    .await;
    let id: i64 = id.parse().unwrap();
    errors.extend(console_errors(&c).await);

    // The live page: a plot with data within 5 s of a run starting.
    c.goto(&server.url("/")).await.unwrap();
    let run_started = {
        let start = Instant::now();
        loop {
            let (_, s) = server.get("/api/status").await;
            if s["running"]["run_id"].is_i64() {
                break Instant::now();
            }
            assert!(
                start.elapsed() < Duration::from_secs(30),
                "no run started: {s}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    wait_attr(
        &c,
        "#plot-accel",
        "data-points",
        Duration::from_secs(5),
        |n| n.parse::<u32>().is_ok_and(|n| n > 0),
    )
    .await;
    assert!(run_started.elapsed() <= Duration::from_secs(5) + Duration::from_millis(500));
    wait_attr(
        &c,
        "#run-state",
        "data-state",
        Duration::from_secs(10),
        |s| s == "collect",
    )
    .await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    shot(&c, "live-collect").await;
    errors.extend(console_errors(&c).await);

    // Pause and resume from the campaign's page.
    c.goto(&server.url(&format!("/campaigns/{id}")))
        .await
        .unwrap();
    wait_attr(
        &c,
        "#campaign-status",
        "data-status",
        Duration::from_secs(10),
        |s| s == "running",
    )
    .await;
    wait_enabled(&c, "button[data-action=\"pause\"]").await;
    click(&c, "button[data-action=\"pause\"]").await;
    wait_attr(
        &c,
        "#campaign-status",
        "data-status",
        Duration::from_secs(60),
        |s| s == "paused",
    )
    .await;
    shot(&c, "campaign-paused").await;
    click(&c, "button[data-action=\"resume\"]").await;
    wait_attr(
        &c,
        "#campaign-status",
        "data-status",
        Duration::from_secs(20),
        |s| s == "running",
    )
    .await;
    errors.extend(console_errors(&c).await);

    // STOP: motor stopped, run aborted, campaign paused.
    server
        .wait_json(
            "/api/status",
            Duration::from_secs(60),
            "a run collecting",
            |v| v["running"]["state"] == "collect",
        )
        .await;
    click(&c, "#stop").await;
    // The page says what the STOP did (the last message was the resume's).
    let start = Instant::now();
    let message = loop {
        let m = c
            .find(Locator::Css("#message"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        if m.starts_with("STOP") || start.elapsed() > Duration::from_secs(10) {
            break m;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert!(message.starts_with("STOP"), "{message}");
    assert_eq!(
        attr(&c, "#message", "data-kind").await.as_deref(),
        Some("ok"),
        "{message}"
    );
    wait_attr(
        &c,
        "#campaign-status",
        "data-status",
        Duration::from_secs(20),
        |s| s == "paused",
    )
    .await;
    let (_, status) = server.get("/api/status").await;
    assert_eq!(status["motor"]["duty"], 0.0, "{status}");
    let stopped: i64 = server.sql(&format!(
        "SELECT COUNT(*) FROM runs WHERE campaign_id = {id} AND status = 'aborted' AND abort_reason = 'operator stop'"
    ));
    assert_eq!(stopped, 1);

    // Resumed, it completes; its statistics and plot are shown.
    click(&c, "button[data-action=\"resume\"]").await;
    wait_attr(
        &c,
        "#campaign-status",
        "data-status",
        Duration::from_secs(300),
        |s| s == "completed",
    )
    .await;
    wait_attr(&c, "#stats", "data-state", Duration::from_secs(20), |s| {
        s == "ready"
    })
    .await;
    wait_attr(
        &c,
        "#plot-masses",
        "data-loaded",
        Duration::from_secs(20),
        |s| s == "true",
    )
    .await;
    let rows = c
        .find_all(Locator::Css("#stats-groups tr[data-treatment]"))
        .await
        .unwrap();
    assert_eq!(rows.len(), 3);
    // The twin's predictions, each treatment's against the bench.
    wait_attr(&c, "#twin", "data-state", Duration::from_secs(120), |s| {
        s == "ready"
    })
    .await;
    let predicted = c
        .find_all(Locator::Css(
            "#twin-table tr[data-treatment] td.twin-predicted",
        ))
        .await
        .unwrap();
    assert_eq!(predicted.len(), 3);
    for cell in predicted {
        let g = cell.text().await.unwrap();
        assert!(g.parse::<f64>().is_ok(), "a predicted mass, not {g:?}");
    }
    // The CI-size twin meters 0.2 s of the 30 s collection: no mass difference is claimed.
    for cell in c
        .find_all(Locator::Css(
            "#twin-table tr[data-treatment] td.twin-difference",
        ))
        .await
        .unwrap()
    {
        let d = cell.text().await.unwrap();
        assert!(
            d.starts_with("not over the same time (0.2 s against 30.0 s)"),
            "{d}"
        );
    }
    c.execute(
        "document.getElementById('twin').scrollIntoView()",
        Vec::new(),
    )
    .await
    .unwrap();
    shot(&c, "campaign-twin").await;
    c.execute("window.scrollTo(0, 0)", Vec::new())
        .await
        .unwrap();
    shot(&c, "campaign-completed").await;

    // The export, downloaded with the token: the server's CSV.
    click(&c, "#export-csv").await;
    let file = downloads.join(format!("campaign-{id}.csv"));
    let start = Instant::now();
    while !file.exists() && start.elapsed() < Duration::from_secs(20) {
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    if !file.exists() {
        shot(&c, "failure").await;
        let message = c
            .find(Locator::Css("#message"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        let listed: Vec<_> = std::fs::read_dir(&downloads)
            .map(|d| d.filter_map(Result::ok).map(|e| e.file_name()).collect())
            .unwrap_or_default();
        panic!(
            "{} not downloaded (the folder holds {listed:?}; the page says {message:?}; console {:?})",
            file.display(),
            console_errors(&c).await
        );
    }
    let got = std::fs::read(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    let (_, want) = server
        .get_bytes(&format!("/api/campaigns/{id}/export.csv"))
        .await;
    assert_eq!(got, want);
    errors.extend(console_errors(&c).await);

    // The runs, and one run with its plots.
    c.goto(&server.url("/runs")).await.unwrap();
    wait_attr(
        &c,
        "#runs-table tr[data-run-id]",
        "data-status",
        Duration::from_secs(10),
        |_| true,
    )
    .await;
    shot(&c, "runs").await;
    let run_id: i64 = server.sql(&format!(
        "SELECT id FROM runs WHERE campaign_id = {id} AND status = 'completed' AND treatment = '58.33Hz/1.2mm' LIMIT 1"
    ));
    c.goto(&server.url(&format!("/runs/{run_id}")))
        .await
        .unwrap();
    for plot in ["accel", "spectrum", "balance", "rate"] {
        wait_attr(
            &c,
            &format!("#plot-{plot}"),
            "data-loaded",
            Duration::from_secs(20),
            |s| s == "true",
        )
        .await;
    }
    shot(&c, "run").await;
    errors.extend(console_errors(&c).await);

    // On a tablet (768 × 1024, portrait): every page fits the width, nothing to scroll sideways.
    c.set_window_size(768, 1024).await.unwrap();
    for (page, name) in [
        ("/".to_string(), "tablet-live"),
        (format!("/campaigns/{id}"), "tablet-campaign"),
        (format!("/runs/{run_id}"), "tablet-run"),
    ] {
        c.goto(&server.url(&page)).await.unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let widths = c
            .execute(
                "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];",
                vec![],
            )
            .await
            .unwrap();
        let (scroll, client) = (widths[0].as_f64().unwrap(), widths[1].as_f64().unwrap());
        shot(&c, name).await;
        assert!(
            scroll <= client,
            "{page} on a tablet: {scroll} px wide in {client} px"
        );
    }
    errors.extend(console_errors(&c).await);

    assert!(errors.is_empty(), "console errors: {errors:#?}");
    let _ = c.close().await;
    drop(driver);
}
