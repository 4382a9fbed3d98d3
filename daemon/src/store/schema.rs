//! The database schema as versioned migrations: migration `i` (from 0) takes `user_version` from
//! `i` to `i + 1`. Append new migrations; never edit an old one.

/// The migrations, in order.
pub const MIGRATIONS: &[&str] = &[V1, V2, V3, V4];

/// Schema version 1.
const V1: &str = r#"
CREATE TABLE campaigns (
    id               INTEGER PRIMARY KEY,
    name             TEXT    NOT NULL,
    created_unix_s   REAL    NOT NULL,
    status           TEXT    NOT NULL CHECK (status IN
                        ('running', 'paused', 'aborted', 'completed', 'interrupted')),
    status_note      TEXT,
    run_order        TEXT    NOT NULL,
    seed             INTEGER NOT NULL,
    replicates       INTEGER NOT NULL CHECK (replicates > 0),
    spec_toml        TEXT    NOT NULL,
    config_version   TEXT    NOT NULL,
    software_version TEXT    NOT NULL,
    rig              TEXT    NOT NULL,
    rig_kind         TEXT    NOT NULL,
    runner_pid       INTEGER
);

CREATE TABLE treatments (
    campaign_id        INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    name               TEXT    NOT NULL,
    list_index         INTEGER NOT NULL,
    frequency_hz       REAL    NOT NULL,
    speed_rpm          REAL    NOT NULL,
    amplitude_mm       REAL    NOT NULL,
    tolerance_json     TEXT    NOT NULL,
    PRIMARY KEY (campaign_id, name)
);

CREATE TABLE planned_runs (
    id           INTEGER PRIMARY KEY,
    campaign_id  INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    position     INTEGER NOT NULL,
    treatment    TEXT    NOT NULL,
    replicate    INTEGER NOT NULL,
    block        INTEGER NOT NULL,
    UNIQUE (campaign_id, position),
    FOREIGN KEY (campaign_id, treatment) REFERENCES treatments(campaign_id, name)
);

CREATE TABLE runs (
    id                    INTEGER PRIMARY KEY,
    campaign_id           INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    planned_run_id        INTEGER NOT NULL REFERENCES planned_runs(id),
    attempt               INTEGER NOT NULL,
    status                TEXT    NOT NULL CHECK (status IN
                             ('running', 'completed', 'aborted', 'interrupted')),
    state                 TEXT    NOT NULL,
    abort_reason          TEXT,
    abort_is_fault        INTEGER,
    started_unix_s        REAL    NOT NULL,
    ended_unix_s          REAL,
    treatment             TEXT    NOT NULL,
    flagged               INTEGER,
    flag_reasons          TEXT,
    achieved_speed_rpm    REAL,
    measured_frequency_hz REAL,
    measured_amplitude_mm REAL,
    excitation_quality    TEXT,
    speed_ok              INTEGER,
    amplitude_ok          INTEGER,
    tare_g                REAL,
    final_g               REAL,
    mass_g                REAL,
    discharge_cv_percent  REAL,
    collect_start_unix_s  REAL,
    collect_end_unix_s    REAL,
    hopper_charge_kg      REAL,
    metering_speed_rpm    REAL,
    operator              TEXT,
    urea_lot              TEXT,
    fresh_urea            INTEGER,
    temperature_c         REAL,
    rh_percent            REAL,
    settle_s              REAL    NOT NULL,
    collect_s             REAL    NOT NULL,
    software_version      TEXT    NOT NULL,
    config_version        TEXT    NOT NULL,
    rig                   TEXT    NOT NULL,
    notes                 TEXT
);
CREATE INDEX runs_by_campaign ON runs(campaign_id, planned_run_id);

CREATE TABLE transitions (
    run_id     INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    seq        INTEGER NOT NULL,
    from_state TEXT    NOT NULL,
    to_state   TEXT    NOT NULL,
    t_unix_s   REAL    NOT NULL,
    reason     TEXT,
    PRIMARY KEY (run_id, seq)
);

CREATE TABLE balance_samples (
    run_id   INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    t_unix_s REAL    NOT NULL,
    mass_g   REAL    NOT NULL,
    stable   INTEGER NOT NULL
);
CREATE INDEX balance_by_run ON balance_samples(run_id);

CREATE TABLE rate_curve (
    run_id        INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    t_s           REAL    NOT NULL,
    rate_g_per_s  REAL    NOT NULL
);
CREATE INDEX rate_by_run ON rate_curve(run_id);

CREATE TABLE captures (
    id       INTEGER PRIMARY KEY,
    run_id   INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
    kind     TEXT    NOT NULL,
    path     TEXT    NOT NULL,
    bytes    INTEGER NOT NULL
);

CREATE TABLE control_requests (
    id             INTEGER PRIMARY KEY,
    campaign_id    INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    request        TEXT    NOT NULL CHECK (request IN ('pause-after-run', 'pause-now', 'abort')),
    created_unix_s REAL    NOT NULL,
    handled        INTEGER NOT NULL DEFAULT 0
);

CREATE TABLE campaign_events (
    campaign_id INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    t_unix_s    REAL    NOT NULL,
    event       TEXT    NOT NULL,
    detail      TEXT
);
"#;

/// Schema version 2: control requests may also be `confirm-load` (the operator loaded the
/// hopper; `rigd campaign confirm-load`). SQLite cannot alter a CHECK, so the table is rebuilt
/// with its rows.
const V2: &str = r#"
CREATE TABLE control_requests_v2 (
    id             INTEGER PRIMARY KEY,
    campaign_id    INTEGER NOT NULL REFERENCES campaigns(id) ON DELETE CASCADE,
    request        TEXT    NOT NULL
        CHECK (request IN ('pause-after-run', 'pause-now', 'abort', 'confirm-load')),
    created_unix_s REAL    NOT NULL,
    handled        INTEGER NOT NULL DEFAULT 0
);
INSERT INTO control_requests_v2 (id, campaign_id, request, created_unix_s, handled)
    SELECT id, campaign_id, request, created_unix_s, handled FROM control_requests;
DROP TABLE control_requests;
ALTER TABLE control_requests_v2 RENAME TO control_requests;
"#;

/// Schema version 3: how each run's excitation was measured (the full analysis of its capture,
/// `measured_speed_rpm`, `excitation_method`) beside the closed loop's live estimates
/// (`live_speed_rpm`, `live_amplitude_mm`), and where the lab conditions and the hopper charge
/// came from (`entered` / `sensor`; `load cell` / `nominal`). Older runs keep NULL there.
const V3: &str = r#"
ALTER TABLE runs ADD COLUMN measured_speed_rpm REAL;
ALTER TABLE runs ADD COLUMN excitation_method TEXT;
ALTER TABLE runs ADD COLUMN live_speed_rpm REAL;
ALTER TABLE runs ADD COLUMN live_amplitude_mm REAL;
ALTER TABLE runs ADD COLUMN temperature_source TEXT;
ALTER TABLE runs ADD COLUMN rh_source TEXT;
ALTER TABLE runs ADD COLUMN hopper_charge_source TEXT;
"#;

/// Schema version 4: the conditions a run's treatment has by design, recorded as facts apart
/// from the warnings of `excitation_quality` (a JSON list of plain-word lines, as that one is).
/// Older runs keep NULL there (their facts are among their warnings).
const V4: &str = r#"
ALTER TABLE runs ADD COLUMN excitation_conditions TEXT;
"#;
