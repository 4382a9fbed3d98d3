//! The pages: server-rendered HTML shells (no data in them, so they are served without the
//! token); the scripts in `assets/` fill them from the API. Element ids and `data-` attributes
//! are stable for browser tests: the crate doc lists them.

use axum::extract::rejection::PathRejection;
use axum::extract::Path;
use axum::http::{header, HeaderValue};
use axum::response::{IntoResponse, Response};

use super::{no_such, parse_id};
use crate::assets::{uplot_css, uplot_js, url};
use crate::error::ApiError;

/// The pages' Content-Security-Policy: scripts, styles, data and images from this server only
/// (blob: for plots fetched with the token); no frames, no plugins.
pub(crate) const CSP: &str =
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; \
     img-src 'self' blob: data:; connect-src 'self'; object-src 'none'; base-uri 'none'; \
     frame-ancestors 'none'; form-action 'self'";

#[derive(Clone, Copy, PartialEq, Eq)]
enum Nav {
    Live,
    Campaigns,
    Runs,
}

struct Page<'a> {
    title: &'a str,
    nav: Nav,
    main: String,
    scripts: &'a [&'a str],
    uplot: bool,
}

fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

fn render(page: Page<'_>) -> Response {
    let link = |nav: Nav, href: &str, label: &str| {
        let current = if nav == page.nav {
            " aria-current=\"page\""
        } else {
            ""
        };
        format!("<a href=\"{href}\" data-nav=\"{label}\"{current}>{label}</a>")
    };
    let mut head = format!(
        "<link rel=\"icon\" href=\"{}\" type=\"image/svg+xml\">\n",
        url("favicon.svg")
    );
    if page.uplot {
        head.push_str(&format!(
            "<link rel=\"stylesheet\" href=\"{}\">\n",
            uplot_css()
        ));
    }
    head.push_str(&format!(
        "<link rel=\"stylesheet\" href=\"{}\">\n",
        url("app.css")
    ));
    let mut scripts = String::new();
    if page.uplot {
        scripts.push_str(&format!("<script src=\"{}\"></script>\n", uplot_js()));
    }
    scripts.push_str(&format!("<script src=\"{}\"></script>\n", url("app.js")));
    for s in page.scripts {
        scripts.push_str(&format!("<script src=\"{}\"></script>\n", url(s)));
    }
    let html = format!(
        r#"<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title} · rigd</title>
{head}</head>
<body>
<header class="top">
<span class="brand">rigd</span>
<nav id="nav">{live}{campaigns}{runs}</nav>
<span id="connection" data-state="unknown" title="live stream">●</span>
<details id="token-box">
<summary id="token-status" data-token="none">API token</summary>
<form id="token-form" autocomplete="off">
<label for="token-input">Token (from the daemon's token file; kept in this browser)</label>
<input id="token-input" type="password" spellcheck="false" autocomplete="off">
<button id="token-save" type="submit">save</button>
<button id="token-clear" type="button">forget</button>
</form>
</details>
</header>
<div id="message" role="status" aria-live="polite" data-kind=""></div>
{main}
<button id="stop" class="stop" type="button" data-action="stop" title="stop the motor now">STOP</button>
{scripts}</body>
</html>
"#,
        title = escape(page.title),
        live = link(Nav::Live, "/", "Live"),
        campaigns = link(Nav::Campaigns, "/campaigns", "Campaigns"),
        runs = link(Nav::Runs, "/runs", "Runs"),
        main = page.main,
    );
    (
        [
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("text/html; charset=utf-8"),
            ),
            (header::CACHE_CONTROL, HeaderValue::from_static("no-cache")),
            (
                header::CONTENT_SECURITY_POLICY,
                HeaderValue::from_static(CSP),
            ),
        ],
        html,
    )
        .into_response()
}

fn plot(id: &str, caption: &str) -> String {
    format!(
        "<figure class=\"card plot\" id=\"plot-{id}\" data-plot=\"{id}\" data-points=\"0\">\
         <figcaption>{caption}</figcaption><div class=\"plot-area\"></div></figure>\n"
    )
}

fn image_plot(id: &str, caption: &str, src: &str) -> String {
    format!(
        "<figure class=\"card plot\" id=\"plot-{id}\" data-plot=\"{id}\" data-src=\"{src}\" data-loaded=\"false\">\
         <figcaption>{caption}</figcaption><img alt=\"{caption}\"></figure>\n"
    )
}

/// `GET /`: the live page.
pub(crate) async fn live() -> Response {
    let mut main = String::from(
        r#"<main id="live-page" data-page="live">
<section id="run-panel" class="card wide">
<h2>Run</h2>
<p class="run-line"><span id="run-state" data-state="idle">idle</span>
<span id="run-countdown" data-remaining-s=""></span></p>
<p id="run-where"><a id="run-campaign" href="/campaigns"></a> <a id="run-run" href="/runs"></a> <span id="run-treatment"></span></p>
<div id="prompts"></div>
<div class="actions">
<button id="btn-pause" type="button" data-action="pause" disabled>pause after this run</button>
<button id="btn-pause-now" type="button" data-action="pause-now" disabled>pause now</button>
<button id="btn-abort" type="button" data-action="abort" class="danger" disabled>abort campaign</button>
</div>
</section>
<section id="motor" class="card">
<h2>Motor</h2>
<meter id="motor-gauge" min="0" max="4000" value="0" data-achieved-rpm=""></meter>
<dl class="figures">
<dt>target</dt><dd><span id="motor-target-rpm">–</span> r/min</dd>
<dt>achieved</dt><dd><span id="motor-achieved-rpm">–</span> r/min</dd>
<dt>duty</dt><dd><span id="motor-duty">–</span> %</dd>
</dl>
</section>
<section id="rig" class="card">
<h2>Rig</h2>
<p><span id="rig-name">–</span> · rigd <span id="rig-version">–</span></p>
<div id="devices" class="devices"></div>
</section>
<section id="plots" class="plots">
"#,
    );
    main.push_str(&plot("accel", "Acceleration, m/s² (min–max per 80 ms)"));
    main.push_str(&plot("spectrum", "Spectrum, m/s² against Hz"));
    main.push_str(&plot("displacement", "Displacement amplitude, mm"));
    main.push_str(&plot("balance", "Balance, g"));
    main.push_str(&plot("rate", "Discharge rate, g/s"));
    main.push_str(
        r#"</section>
<section id="alarms" class="card wide"><h2>Alarms</h2><ul id="alarm-list"></ul></section>
</main>"#,
    );
    render(Page {
        title: "Live",
        nav: Nav::Live,
        main,
        scripts: &["live.js"],
        uplot: true,
    })
}

/// `GET /campaigns`: the campaigns and a form to start one.
pub(crate) async fn campaigns() -> Response {
    let main = r#"<main id="campaigns-page" data-page="campaigns">
<section class="card wide">
<h2>Campaigns</h2>
<table id="campaigns-table" class="table">
<thead><tr><th>id</th><th>name</th><th>status</th><th>progress</th><th>valid</th><th>flagged</th><th>ETA</th></tr></thead>
<tbody></tbody>
</table>
</section>
<section class="card wide">
<h2>New campaign</h2>
<form id="new-campaign" autocomplete="off">
<div class="fields">
<label>name <input id="nc-name" name="name" placeholder="study"></label>
<label>treatments <input id="nc-treatments" name="treatments" placeholder="58.33Hz/1.2mm, 29.17Hz/0.2mm, no-vibration"></label>
<label>replicates <input id="nc-replicates" name="replicates" type="number" min="1" max="1000" placeholder="20"></label>
<label>order <select id="nc-order" name="order"><option value="">randomised (default)</option><option>randomised</option><option>blocked</option><option>listed</option></select></label>
<label>seed <input id="nc-seed" name="seed" type="number" min="0" step="1" placeholder="chosen and stored"></label>
<label class="check"><input id="nc-twin" name="twin" type="checkbox"> on the DEM twin</label>
</div>
<details><summary>or the campaign TOML</summary>
<textarea id="nc-toml" name="toml" rows="8" spellcheck="false" placeholder="replicates = 10&#10;order = &quot;blocked&quot;"></textarea>
</details>
<p class="hint">Empty fields take the study's design: three treatments × 20 replicates, randomised.</p>
<button id="nc-start" type="submit">start campaign</button>
</form>
</section>
</main>"#
        .to_string();
    render(Page {
        title: "Campaigns",
        nav: Nav::Campaigns,
        main,
        scripts: &["campaigns.js"],
        uplot: false,
    })
}

/// `GET /campaigns/{id}`: one campaign.
pub(crate) async fn campaign(
    path: Result<Path<String>, PathRejection>,
) -> Result<Response, ApiError> {
    let Path(raw) = path.map_err(|_| no_such("campaign"))?;
    let id = parse_id("campaign", &raw)?;
    let main = format!(
        r#"<main id="campaign" data-page="campaign" data-campaign-id="{id}">
<section class="card wide">
<h2>Campaign {id}: <span id="campaign-name">…</span></h2>
<p><span id="campaign-status" data-status="">…</span> ·
<progress id="campaign-progress" max="1" value="0"></progress>
<span id="campaign-counts"></span> · ETA <span id="campaign-eta" data-eta-s="">–</span></p>
<div class="actions">
<button type="button" data-action="pause" disabled>pause after this run</button>
<button type="button" data-action="pause-now" disabled>pause now</button>
<button type="button" data-action="resume" disabled>resume</button>
<button type="button" data-action="abort" class="danger" disabled>abort</button>
<button type="button" data-action="confirm-load" disabled>confirm load</button>
<a id="export-csv" class="button" href="/api/campaigns/{id}/export.csv" download="campaign-{id}.csv">export CSV</a>
</div>
</section>
<section class="card wide">
<h2>Statistics</h2>
<div id="stats" data-state="loading">
{masses}<table id="stats-groups" class="table"><thead><tr><th>treatment</th><th>n</th><th>mean, g</th><th>SD, g</th><th>95 % CI, g</th><th>CV, %</th><th>Tukey</th></tr></thead><tbody></tbody></table>
<h3>ANOVA</h3>
<table id="stats-anova" class="table"><thead><tr><th>source</th><th>SS</th><th>df</th><th>MS</th><th>F</th><th>p</th></tr></thead><tbody></tbody></table>
<h3>Tukey HSD</h3>
<table id="stats-tukey" class="table"><thead><tr><th>pair</th><th>difference, g</th><th>95 % interval, g</th><th>p</th></tr></thead><tbody></tbody></table>
<p id="stats-note"></p>
</div>
</section>
<section class="card wide">
<h2>Digital twin</h2>
<div id="twin" data-state="loading">
<p id="twin-status">…</p>
<table id="twin-table" class="table"><thead><tr><th>treatment</th><th>bench, g (n)</th><th>bench 95 % CI, g</th><th>twin, g</th><th>twin − bench</th><th>twin run</th></tr></thead><tbody></tbody></table>
</div>
</section>
<section class="card wide">
<h2>Runs</h2>
<table id="runs-table" class="table"><thead><tr><th>run</th><th>position</th><th>treatment</th><th>replicate</th><th>attempt</th><th>status</th><th>mass, g</th><th>flags</th></tr></thead><tbody></tbody></table>
</section>
<section class="card wide">
<h2>Plan</h2>
<table id="order-table" class="table"><thead><tr><th>position</th><th>treatment</th><th>replicate</th><th>done</th></tr></thead><tbody></tbody></table>
</section>
</main>"#,
        masses = image_plot(
            "masses",
            "Discharged mass per treatment, g: valid runs, mean and 95 % CI, Tukey letters",
            &format!("/plots/campaigns/{id}/masses.svg")
        ),
    );
    Ok(render(Page {
        title: &format!("Campaign {id}"),
        nav: Nav::Campaigns,
        main,
        scripts: &["campaign.js"],
        uplot: false,
    }))
}

/// `GET /runs`: the run history.
pub(crate) async fn runs() -> Response {
    let main = r#"<main id="runs-page" data-page="runs">
<section class="card wide">
<h2>Runs</h2>
<table id="runs-table" class="table">
<thead><tr><th>run</th><th>campaign</th><th>position</th><th>treatment</th><th>replicate</th><th>attempt</th><th>status</th><th>mass, g</th><th>started</th></tr></thead>
<tbody></tbody>
</table>
</section>
</main>"#
        .to_string();
    render(Page {
        title: "Runs",
        nav: Nav::Runs,
        main,
        scripts: &["runs.js"],
        uplot: false,
    })
}

/// `GET /runs/{id}`: one run with its plots.
pub(crate) async fn run(path: Result<Path<String>, PathRejection>) -> Result<Response, ApiError> {
    let Path(raw) = path.map_err(|_| no_such("run"))?;
    let id = parse_id("run", &raw)?;
    let mut main = format!(
        r#"<main id="run" data-page="run" data-run-id="{id}">
<section class="card wide">
<h2>Run {id}</h2>
<p id="run-head"><a id="run-campaign-link" href="/campaigns"></a> <span id="run-summary"></span></p>
<div class="actions">
<a id="capture-download" class="button" href="/api/runs/{id}/capture" download>download capture</a>
<a id="export-csv" class="button" href="/campaigns" download>export campaign CSV</a>
</div>
</section>
<section class="plots">
"#
    );
    for (name, caption) in [
        ("accel", "Acceleration excerpt, m/s²"),
        ("spectrum", "Spectrum, m/s² against Hz"),
        ("balance", "Balance, g"),
        ("rate", "Discharge rate, g/s"),
    ] {
        main.push_str(&image_plot(
            name,
            caption,
            &format!("/plots/runs/{id}/{name}.svg"),
        ));
    }
    main.push_str(
        r#"</section>
<section class="card wide"><h2>Record</h2><table id="run-meta" class="table"><tbody></tbody></table></section>
<section class="card wide"><h2>Transitions</h2><table id="run-transitions" class="table"><thead><tr><th>#</th><th>time (UTC)</th><th>+s</th><th>from</th><th>to</th><th>reason</th></tr></thead><tbody></tbody></table></section>
</main>"#,
    );
    Ok(render(Page {
        title: &format!("Run {id}"),
        nav: Nav::Runs,
        main,
        scripts: &["run.js"],
        uplot: false,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_covers_markup_and_quotes() {
        assert_eq!(
            escape("<a href=\"x\">'&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&#39;&amp;&#39;&lt;/a&gt;"
        );
    }
}
