//! The pages: each is 200 HTML with a Content-Security-Policy of its own origin, names only
//! embedded assets (every `src` and stylesheet `href` is under /assets/ and served), holds no
//! `http://` or `https://` URL at all, and carries the stable ids the browser tests use; the
//! assets come with their cache headers and entity tags.

use crate::support::*;

const PAGES: [&str; 5] = ["/", "/campaigns", "/campaigns/1", "/runs", "/runs/11"];

/// The values of `attr="..."` in `html` (the attribute itself, not `data-attr`).
fn attr_values(html: &str, attr: &str) -> Vec<String> {
    let needle = format!(" {attr}=\"");
    html.match_indices(&needle)
        .filter_map(|(i, _)| {
            let rest = &html[i + needle.len()..];
            rest.find('"').map(|end| rest[..end].to_string())
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pages_are_html_that_names_only_embedded_assets() {
    let server = serve().await;
    let http = client();
    for page in PAGES {
        let r = http
            .get(server.url(page))
            .send()
            .await
            .unwrap_or_else(|e| panic!("{page}: {e}"));
        assert_eq!(r.status(), 200, "{page}");
        let h = r.headers().clone();
        assert!(h
            .get("content-type")
            .is_some_and(|v| v.as_bytes().starts_with(b"text/html")));
        let csp = h
            .get("content-security-policy")
            .and_then(|v| v.to_str().ok())
            .unwrap_or_default()
            .to_string();
        assert!(
            csp.contains("script-src 'self'") && csp.contains("default-src 'self'"),
            "{csp}"
        );
        assert_eq!(
            h.get("x-content-type-options").map(|v| v.as_bytes()),
            Some(&b"nosniff"[..])
        );
        let html = r.text().await.unwrap_or_default();
        assert!(html.starts_with("<!doctype html>"), "{page}");
        assert!(
            !html.contains("http://") && !html.contains("https://"),
            "{page}"
        );
        assert!(!html.contains("<script>"), "{page}: inline script");
        let srcs = attr_values(&html, "src");
        assert!(!srcs.is_empty(), "{page}");
        let styles: Vec<String> = html
            .match_indices("<link ")
            .filter_map(|(i, _)| {
                let tag = &html[i..i + html[i..].find('>').unwrap_or(0)];
                attr_values(tag, "href").into_iter().next()
            })
            .collect();
        assert!(!styles.is_empty(), "{page}");
        for url in srcs.iter().chain(&styles) {
            assert!(url.starts_with("/assets/"), "{page}: {url}");
            let a = http
                .get(server.url(url))
                .send()
                .await
                .unwrap_or_else(|e| panic!("{url}: {e}"));
            assert_eq!(a.status(), 200, "{url}");
            let ct = a
                .headers()
                .get("content-type")
                .and_then(|v| v.to_str().ok())
                .unwrap_or_default()
                .to_string();
            let want = match url.rsplit('.').next() {
                Some("js") => "text/javascript",
                Some("svg") => "image/svg+xml",
                _ => "text/css",
            };
            assert!(ct.starts_with(want), "{url}: {ct}");
        }
        // Every page: STOP, the message line, the token field, the navigation.
        for id in [
            "stop",
            "message",
            "token-input",
            "token-save",
            "token-status",
            "connection",
            "nav",
        ] {
            assert!(html.contains(&format!("id=\"{id}\"")), "{page} lacks #{id}");
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_live_page_has_its_plots_controls_and_uplot() {
    let server = serve().await;
    let html = client()
        .get(server.url("/"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .text()
        .await
        .unwrap_or_default();
    for id in [
        "run-state",
        "run-countdown",
        "prompts",
        "btn-pause",
        "btn-pause-now",
        "btn-abort",
        "motor-gauge",
        "motor-target-rpm",
        "devices",
        "plot-accel",
        "plot-spectrum",
        "plot-displacement",
        "plot-balance",
        "plot-rate",
        "alarm-list",
    ] {
        assert!(
            html.contains(&format!("id=\"{id}\"")),
            "live page lacks #{id}"
        );
    }
    assert!(html.contains(&format!(
        "/assets/vendor/uplot-{}/uPlot.iife.min.js",
        rig_web::UPLOT_VERSION
    )));
    let campaign = client()
        .get(server.url("/campaigns/1"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .text()
        .await
        .unwrap_or_default();
    for needle in [
        "data-campaign-id=\"1\"",
        "id=\"plot-masses\"",
        "id=\"stats-anova\"",
        "id=\"twin-table\"",
        "id=\"runs-table\"",
        "data-action=\"resume\"",
        "href=\"/api/campaigns/1/export.csv\"",
    ] {
        assert!(campaign.contains(needle), "campaign page lacks {needle}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn assets_are_cached_as_their_paths_allow() {
    let server = serve().await;
    let http = client();
    let vendor = format!(
        "/assets/vendor/uplot-{}/uPlot.iife.min.js",
        rig_web::UPLOT_VERSION
    );
    let r = http
        .get(server.url(&vendor))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        r.headers().get("cache-control").map(|v| v.as_bytes()),
        Some(&b"public, max-age=31536000, immutable"[..])
    );
    let r = http
        .get(server.url("/assets/app.js"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(
        r.headers().get("cache-control").map(|v| v.as_bytes()),
        Some(&b"no-cache"[..])
    );
    let tag = r
        .headers()
        .get("etag")
        .cloned()
        .unwrap_or_else(|| panic!("no etag"));
    let r = http
        .get(server.url("/assets/app.js"))
        .header("if-none-match", tag)
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 304);
    let r = http
        .get(server.url("/assets/nothing.js"))
        .send()
        .await
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.status(), 404);
}
