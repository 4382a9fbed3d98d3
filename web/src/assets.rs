//! The files the pages load, embedded in the binary: the dashboard's own CSS and scripts, and
//! uPlot (vendored, pinned; `assets/vendor/uplot-<version>/README.md` says from where and how to
//! update). Nothing is fetched from anywhere else.

use std::sync::OnceLock;

use sha2::{Digest, Sha256};

/// The vendored uPlot's version (the folder and the served path carry it).
pub const UPLOT_VERSION: &str = "1.6.32";

/// An embedded file.
#[derive(Debug)]
pub(crate) struct Asset {
    /// Served at `/assets/{path}`.
    pub path: &'static str,
    pub content_type: &'static str,
    pub bytes: &'static [u8],
    /// Versioned in its path, so browsers may keep it for a year.
    pub immutable: bool,
}

macro_rules! own {
    ($path:literal, $type:expr) => {
        Asset {
            path: $path,
            content_type: $type,
            bytes: include_bytes!(concat!("../assets/", $path)),
            immutable: false,
        }
    };
}

macro_rules! vendor {
    ($file:literal, $type:expr) => {
        Asset {
            path: concat!("vendor/uplot-1.6.32/", $file),
            content_type: $type,
            bytes: include_bytes!(concat!("../assets/vendor/uplot-1.6.32/", $file)),
            immutable: true,
        }
    };
}

const JS: &str = "text/javascript; charset=utf-8";

pub(crate) static ASSETS: &[Asset] = &[
    own!("app.css", "text/css; charset=utf-8"),
    own!("app.js", JS),
    own!("live.js", JS),
    own!("campaigns.js", JS),
    own!("campaign.js", JS),
    own!("runs.js", JS),
    own!("run.js", JS),
    own!("favicon.svg", "image/svg+xml"),
    vendor!("uPlot.iife.min.js", JS),
    vendor!("uPlot.min.css", "text/css; charset=utf-8"),
    vendor!("LICENSE", "text/plain; charset=utf-8"),
];

/// The file served at `/assets/{path}`.
#[cfg(test)]
pub(crate) fn find(path: &str) -> Option<&'static Asset> {
    ASSETS.iter().find(|a| a.path == path)
}

/// The entity tag of an asset: the first 16 hex digits of its SHA-256, computed once.
pub(crate) fn etag(index: usize) -> &'static str {
    static TAGS: OnceLock<Vec<String>> = OnceLock::new();
    let tags = TAGS.get_or_init(|| {
        ASSETS
            .iter()
            .map(|a| {
                let d = Sha256::digest(a.bytes);
                let hex: String = d[..8].iter().map(|b| format!("{b:02x}")).collect();
                format!("\"{hex}\"")
            })
            .collect()
    });
    tags.get(index).map(String::as_str).unwrap_or("\"0\"")
}

/// `/assets/...` of a file, for the pages.
pub(crate) fn url(path: &str) -> String {
    format!("/assets/{path}")
}

/// The uPlot script's and stylesheet's URLs.
pub(crate) fn uplot_js() -> String {
    url(&format!("vendor/uplot-{UPLOT_VERSION}/uPlot.iife.min.js"))
}

/// See [`uplot_js`].
pub(crate) fn uplot_css() -> String {
    url(&format!("vendor/uplot-{UPLOT_VERSION}/uPlot.min.css"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SUMS: &str = include_str!("../assets/vendor/uplot-1.6.32/SHA256SUMS");

    #[test]
    fn the_embedded_vendor_files_are_the_ones_in_sha256sums() {
        let mut checked = 0;
        for line in SUMS.lines().filter(|l| !l.trim().is_empty()) {
            let (sum, name) = line
                .split_once("  ")
                .unwrap_or_else(|| panic!("bad SHA256SUMS line {line:?}"));
            let path = format!("vendor/uplot-{UPLOT_VERSION}/{}", name.trim());
            let asset = find(&path).unwrap_or_else(|| panic!("{path} is not embedded"));
            let got: String = Sha256::digest(asset.bytes)
                .iter()
                .map(|b| format!("{b:02x}"))
                .collect();
            assert_eq!(got, sum, "{path}");
            checked += 1;
        }
        // The script, the stylesheet and the licence.
        assert_eq!(checked, 3);
        assert_eq!(ASSETS.iter().filter(|a| a.immutable).count(), 3);
    }

    #[test]
    fn the_urls_the_pages_use_are_embedded() {
        for u in [uplot_js(), uplot_css()] {
            let path = u.trim_start_matches("/assets/");
            assert!(find(path).is_some(), "{u}");
        }
    }

    #[test]
    fn the_vendored_file_is_uplot_of_that_version() {
        let js = find(&format!("vendor/uplot-{UPLOT_VERSION}/uPlot.iife.min.js"))
            .map(|a| String::from_utf8_lossy(a.bytes).into_owned())
            .unwrap_or_default();
        // The minified file opens with its banner, naming the version.
        let banner = js.lines().next().unwrap_or_default();
        assert!(banner.contains("uPlot"), "{banner}");
        assert!(banner.contains(&format!("(v{UPLOT_VERSION})")), "{banner}");
        let licence = find(&format!("vendor/uplot-{UPLOT_VERSION}/LICENSE"))
            .map(|a| String::from_utf8_lossy(a.bytes).into_owned())
            .unwrap_or_default();
        assert!(licence.starts_with("The MIT License"));
    }
}
