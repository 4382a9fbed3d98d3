//! The command line as a lab technician walks it (issue 17), on the simulated rig: what is
//! refused before anything moves or is written (hardware without a bench, speeds outside the
//! motor's range), what a campaign says when a treatment has no valid run (exit status 3), a
//! Ctrl-C and a resume (times never go backwards), taking the data into statistics (the verdict
//! line, an export with runs that do not count, a missing campaign or database), reading runs
//! (one 1-based numbering, figures with units), the run's analysis (`--run`, no vibration),
//! facts against warnings, and the vocabulary (`--rig-config`, `--campaign-file`, deprecated
//! `--config`, TOML errors naming file and key, one-line usage errors, a closed pipe).

use crate::support::rigd::{rigd, text, RIGD};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn write(dir: &Path, name: &str, content: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The one line of stderr (a refusal is one line).
fn one_line(o: &Output) -> String {
    let e = text(&o.stderr);
    assert_eq!(e.trim_end().lines().count(), 1, "not one line: {e}");
    e.trim_end().to_string()
}

fn query<T: rusqlite::types::FromSql>(db: &Path, sql: &str) -> Vec<T> {
    let conn =
        rusqlite::Connection::open_with_flags(db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .unwrap();
    let mut st = conn.prepare(sql).unwrap();
    st.query_map([], |r| r.get(0))
        .unwrap()
        .collect::<Result<_, _>>()
        .unwrap()
}

#[test]
fn hardware_without_a_bench_is_refused_and_a_capture_names_its_rig() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("hw.jsonl");
    let refused = rigd(&[
        "record",
        "--rig",
        "hardware",
        "--seconds",
        "2",
        "--out",
        s(&out),
    ]);
    assert_eq!(refused.status.code(), Some(1));
    assert!(
        one_line(&refused).contains("--rig hardware needs --rig-config RIG.toml"),
        "{refused:?}"
    );
    // A rig file without [devices], and one whose devices are all simulated.
    let twin_only = write(dir.path(), "twin.toml", "[twin]\nrayleigh_fraction = 0.2\n");
    let o = rigd(&[
        "record",
        "--rig",
        "hardware",
        "--rig-config",
        s(&twin_only),
        "--seconds",
        "2",
        "--out",
        s(&out),
    ]);
    assert!(one_line(&o).contains("no [devices] section"), "{o:?}");
    let all_sim = write(
        dir.path(),
        "sim.toml",
        "[devices.motor]\nbackend = \"sim\"\n[devices.accelerometer]\nbackend = \"sim\"\n",
    );
    let o = rigd(&[
        "record",
        "--rig",
        "hardware",
        "--rig-config",
        s(&all_sim),
        "--seconds",
        "2",
        "--out",
        s(&out),
    ]);
    assert!(
        one_line(&o).contains("every device in [devices] is simulated"),
        "{o:?}"
    );
    assert!(!out.exists(), "a refused recording wrote {}", out.display());
    // The simulated rig's capture says so.
    let o = rigd(&[
        "record",
        "--seconds",
        "2",
        "--rpm",
        "1750",
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{o:?}");
    assert!(text(&o.stderr).contains("motor stopped"));
    let header: serde_json::Value = serde_json::from_str(
        std::fs::read_to_string(&out)
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(header["rig"], "sim", "{header}");
    assert!(header.get("devices").is_none(), "{header}");
}

#[test]
fn speeds_outside_the_motors_range_are_refused_before_anything_moves() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.jsonl");
    // The stock table: 4000 r/min at full duty.
    for rpm in ["99999", "-5", "4001"] {
        let o = rigd(&["record", "--rpm", rpm, "--seconds", "2", "--out", s(&out)]);
        assert_eq!(o.status.code(), Some(2), "{rpm}: {o:?}");
        let line = one_line(&o);
        assert!(line.contains("0 (off) to 4000 r/min"), "{rpm}: {line}");
    }
    // duty_max 0.8875 on that table: 0.1 + 0.9 × 3500/4000, the 545's rated 3500 r/min.
    let capped = write(
        dir.path(),
        "rig.toml",
        "[devices.motor]\nbackend = \"sim\"\nduty_max = 0.8875\n",
    );
    let o = rigd(&[
        "record",
        "--rig-config",
        s(&capped),
        "--rpm",
        "3600",
        "--seconds",
        "2",
        "--out",
        s(&out),
    ]);
    assert!(one_line(&o).contains("0 (off) to 3500 r/min"), "{o:?}");
    assert!(!out.exists());
    // A campaign's treatment too, before a database exists.
    let design = write(
        dir.path(),
        "fast.toml",
        "treatments = [\"too-fast\", \"no-vibration\"]\nreplicates = 2\n\
         [[treatment]]\nname = \"too-fast\"\nspeed_rpm = 5000\namplitude_mm = 1.0\n",
    );
    let db = dir.path().join("lab.sqlite");
    let o = rigd(&["campaign", "--campaign-file", s(&design), "--db", s(&db)]);
    let line = one_line(&o);
    assert!(
        line.contains(
            "treatment too-fast: 5000 r/min is outside the motor's range: 0 (off) to 4000 r/min"
        ),
        "{line}"
    );
    assert!(!db.exists());
}

#[test]
fn a_treatment_without_valid_runs_is_named_and_exits_3() {
    let dir = tempfile::tempdir().unwrap();
    // The simulated rig's amplitude follows the motor: 3500 r/min gives 1.2 mm, never 0.2.
    let design = write(
        dir.path(),
        "fast-small.toml",
        "treatments = [\"fast-small\", \"58.33Hz/1.2mm\"]\nreplicates = 2\n\
         [[treatment]]\nname = \"fast-small\"\nspeed_rpm = 3500\namplitude_mm = 0.2\n\
         [procedure]\nsettle_s = 1\ncollect_s = 5\nmax_attempts = 3\n",
    );
    let db = dir.path().join("lab.sqlite");
    let o = rigd(&[
        "campaign",
        "--campaign-file",
        s(&design),
        "--seed",
        "3",
        "--db",
        s(&db),
    ]);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert_eq!(o.status.code(), Some(3), "{stdout}\n{stderr}");
    let why = "fast-small: 0 of 2 replicates valid, all 6 attempts flagged: amplitude 1.";
    let line = stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("NO VALID RUN: "))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        line.starts_with(why) && line.ends_with(" mm outside 0.200 ± 0.030 mm"),
        "{line}"
    );
    let last = stderr.trim_end().lines().last().unwrap();
    assert_eq!(
        last,
        format!("rigd: campaign 1 completed, but a treatment has no valid run: {line}")
    );
    // What is valid is still summarised.
    assert!(stdout.contains("58.33Hz/1.2mm: n 2, mean "), "{stdout}");
    // Named after its design, not as the study's replication; counted in the singular.
    assert_eq!(
        query::<String>(&db, "SELECT name FROM campaigns"),
        ["fast-small"]
    );
    assert!(
        stderr.contains("2 treatments × 2 replicates = 4 runs"),
        "{stderr}"
    );
    let one = rigd(&[
        "campaign",
        "--treatment",
        "no-vibration",
        "--treatment",
        "29.17Hz/0.2mm",
        "--replicates",
        "1",
        "--settle-s",
        "1",
        "--collect-s",
        "3",
        "--db",
        s(&db),
    ]);
    assert!(one.status.success(), "{one:?}");
    assert!(
        text(&one.stderr).contains("× 1 replicate = 2 runs"),
        "{one:?}"
    );
    assert!(
        text(&one.stdout).contains("1 replicate per treatment"),
        "{one:?}"
    );
    assert!(!text(&one.stdout).contains("1 replicates"));
}

#[test]
fn interrupt_resume_and_the_data_into_statistics() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lab.sqlite");
    let dbs = s(&db);
    let base = [
        "--replicates",
        "3",
        "--seed",
        "42",
        "--settle-s",
        "1",
        "--collect-s",
        "5",
        "--db",
        dbs,
    ];
    // Paced at 20 × real time, Ctrl-C in the first runs.
    let child = Command::new(RIGD)
        .arg("campaign")
        .args(base)
        .args(["--speed", "20"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let collecting = "SELECT COUNT(*) FROM runs WHERE status = 'running' AND state = 'collect'";
    let count = |sql: &str| -> i64 {
        rusqlite::Connection::open_with_flags(&db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .and_then(|c| c.query_row(sql, [], |r| r.get(0)))
            .unwrap_or(0)
    };
    while !(db.exists() && count(collecting) == 1) {
        assert!(start.elapsed() < Duration::from_secs(60), "never collected");
        std::thread::sleep(Duration::from_millis(20));
    }
    let pid = rustix::process::Pid::from_raw(child.id() as i32).unwrap();
    rustix::process::kill_process(pid, rustix::process::Signal::INT).unwrap();
    let o = child.wait_with_output().unwrap();
    let stderr = text(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "interrupted by Ctrl-C; motor stopped; go on with: rigd campaign resume --db {dbs}"
        )),
        "{stderr}"
    );
    assert_eq!(
        query::<String>(
            &db,
            "SELECT abort_reason FROM runs WHERE status = 'interrupted'"
        ),
        ["signal: SIGINT"]
    );
    assert_eq!(
        query::<String>(&db, "SELECT status FROM campaigns"),
        ["paused"]
    );
    // Resume as fast as the machine allows: the simulated clock runs far ahead of the wall
    // clock, yet no stored time goes back across the resume.
    let o = rigd(&["campaign", "resume", "--db", dbs]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let report = text(&o.stdout);
    let starts: Vec<f64> = query(&db, "SELECT started_unix_s FROM runs ORDER BY id");
    let valid = query::<i64>(
        &db,
        "SELECT COUNT(*) FROM runs WHERE status = 'completed' AND flagged = 0",
    );
    assert_eq!(valid, [9], "3 × 3 valid runs");
    let not_valid = starts.len() - 9;
    assert!(not_valid >= 1, "the interrupted run is kept");
    assert!(starts.windows(2).all(|w| w[0] <= w[1]), "{starts:?}");
    let times: Vec<f64> = query(&db, "SELECT t_unix_s FROM transitions ORDER BY run_id, seq");
    assert!(
        times.windows(2).all(|w| w[0] <= w[1]),
        "transitions go back"
    );
    // Pasteable hints: the valid export, and a run's analysis by id.
    assert!(
        report.contains(&format!(
            "rigd export --campaign 1 --csv --valid --db {dbs}"
        )),
        "{report}"
    );
    assert!(!report.contains("<raw captures>"), "{report}");
    assert!(report.contains("rigd analyze --run "), "{report}");

    // The verdict comes first and follows Levene.
    let st = rigd(&["stats", "--campaign", "1", "--db", dbs]);
    assert!(st.status.success(), "{st:?}");
    let st_text = text(&st.stdout);
    let verdict = st_text.lines().next().unwrap();
    let json = rigd(&["stats", "--campaign", "1", "--db", dbs, "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let levene_p = v["levene"]["p"].as_f64().unwrap();
    let anova_p = v["anova"]["p"].as_f64().unwrap();
    let expected_read = if levene_p < 0.05 {
        "read Games–Howell"
    } else {
        "read Tukey"
    };
    assert!(verdict.starts_with("Treatments "), "{verdict}");
    assert!(
        verdict.ends_with(expected_read),
        "{verdict} (Levene p {levene_p})"
    );
    if levene_p >= 0.05 {
        let differ = if anova_p < 0.05 {
            "differ"
        } else {
            "do not differ"
        };
        assert!(
            verdict.starts_with(&format!("Treatments {differ} (ANOVA p")),
            "{verdict}"
        );
    }
    assert_eq!(v["verdict"], verdict);

    // An export of every attempt: the interrupted run (no mass) is left out with a warning,
    // and the statistics are those of the valid runs.
    let all = dir.path().join("all.csv");
    let e = rigd(&[
        "export",
        "--campaign",
        "1",
        "--csv",
        "--db",
        dbs,
        "-o",
        s(&all),
    ]);
    assert!(e.status.success(), "{e:?}");
    let from_csv = rigd(&["stats", s(&all), "--json"]);
    let warn = text(&from_csv.stderr);
    assert!(from_csv.status.success(), "{warn}");
    assert!(
        warn.contains(&format!(
            "left out {not_valid} of {} rows that are not valid runs (",
            starts.len()
        )) && warn.contains("1 interrupted"),
        "{warn}"
    );
    let c: serde_json::Value = serde_json::from_slice(&from_csv.stdout).unwrap();
    let mean_of = |v: &serde_json::Value, name: &str| {
        v["groups"]
            .as_array()
            .unwrap()
            .iter()
            .find(|g| g["name"] == name)
            .map(|g| (g["n"].as_u64().unwrap(), g["mean"].as_f64().unwrap()))
    };
    for t in ["58.33Hz/1.2mm", "29.17Hz/0.2mm", "no-vibration"] {
        assert_eq!(mean_of(&c, t), mean_of(&v, t), "{t}");
        assert_eq!(mean_of(&c, t).unwrap().0, 3, "{t}");
    }

    // A campaign or database that is not there.
    let o = rigd(&["stats", "--campaign", "7", "--db", dbs]);
    assert_eq!(
        one_line(&o),
        format!("rigd: no campaign 7 in {dbs} (campaigns: 1)")
    );
    let missing = dir.path().join("nope.sqlite");
    let o = rigd(&["stats", "--campaign", "1", "--db", s(&missing)]);
    assert!(
        one_line(&o).starts_with(&format!(
            "rigd: database {} does not exist: check the path, or run `rigd campaign --db PATH` first",
            missing.display()
        )),
        "{o:?}"
    );
    assert!(!missing.exists());

    // One position numbering, from 1: the listing, the run in full and the export agree.
    let list = text(&rigd(&["runs", "--db", dbs, "--campaign", "1"]).stdout);
    // A completed run (columns: run, campaign, position, treatment, replicate, attempt, status).
    let cols: Vec<&str> = list
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .find(|c| c[6] == "completed")
        .unwrap_or_else(|| panic!("{list}"));
    let (run, pos) = (cols[0], cols[2]);
    let show = text(&rigd(&["runs", "show", run, "--db", dbs]).stdout);
    assert!(
        show.lines()
            .any(|l| l.split_whitespace().collect::<Vec<_>>() == ["position", pos]),
        "{show}"
    );
    let csv = std::fs::read_to_string(&all).unwrap();
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    let headers = reader.headers().unwrap().clone();
    let col = |n: &str| headers.iter().position(|h| h == n).unwrap();
    let row = reader
        .records()
        .map(Result::unwrap)
        .find(|r| &r[col("run_id")] == run)
        .unwrap();
    assert_eq!(&row[col("position")], pos);
    let positions: Vec<i64> = query(&db, "SELECT position FROM planned_runs");
    assert_eq!(
        pos.parse::<i64>().unwrap(),
        positions.iter().min().unwrap() + 1
    );
    // For people: units, yes/no, no Rust debug text.
    assert!(show.contains(" g\n") && show.contains(" s\n"), "{show}");
    assert!(
        show.lines()
            .any(|l| l.starts_with("flagged") && l.ends_with(" no")),
        "{show}"
    );
    assert!(!show.contains("Some(") && !show.contains(" { "), "{show}");

    // A run's analysis by id is the stored excitation; the control reads "no vibration".
    let rows: serde_json::Value =
        serde_json::from_slice(&rigd(&["export", "--campaign", "1", "--json", "--db", dbs]).stdout)
            .unwrap();
    let rows = rows.as_array().unwrap();
    let of = |t: &str| {
        rows.iter()
            .find(|r| r["treatment"] == t && r["status"] == "completed")
            .unwrap()
    };
    let fast = of("58.33Hz/1.2mm");
    let a = rigd(&[
        "analyze",
        "--run",
        &fast["run_id"].to_string(),
        "--db",
        dbs,
        "--json",
    ]);
    assert!(a.status.success(), "{a:?}");
    let report: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    assert_eq!(report["amplitude_mm"], fast["measured_amplitude_mm"]);
    let control = of("no-vibration");
    let id = control["run_id"].to_string();
    let a = rigd(&["analyze", "--run", &id, "--db", dbs, "--json"]);
    assert!(a.status.success(), "{a:?}");
    let report: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    assert_eq!(
        (report["vibration"].clone(), report["amplitude_mm"].as_f64()),
        (serde_json::Value::Bool(false), Some(0.0))
    );
    assert_eq!(control["measured_amplitude_mm"].as_f64(), Some(0.0));
    let a = rigd(&["analyze", "--run", &id, "--db", dbs, "--require-tone"]);
    assert_eq!(a.status.code(), Some(1));
    assert!(one_line(&a).contains("no clear vibration tone"));

    // Facts and warnings: what each treatment does by design is a condition of its runs.
    let list_of = |r: &serde_json::Value, col: &str| -> Vec<String> {
        serde_json::from_str(r[col].as_str().unwrap_or("[]")).unwrap()
    };
    for r in rows.iter().filter(|r| r["status"] == "completed") {
        let (warnings, facts) = (
            list_of(r, "excitation_quality"),
            list_of(r, "excitation_conditions"),
        );
        match r["treatment"].as_str().unwrap() {
            "58.33Hz/1.2mm" => {
                // 16.4 g crest: clipped by design.
                assert!(
                    facts.iter().any(|f| f.starts_with("clipped: ")),
                    "{facts:?}"
                );
                assert!(
                    !warnings.iter().any(|w| w.contains("clipp")),
                    "{warnings:?}"
                );
            }
            "29.17Hz/0.2mm" => {
                assert!(
                    !warnings.iter().any(|w| w.contains("aliasing")),
                    "{warnings:?}"
                )
            }
            _ => {
                assert!(
                    facts.iter().any(|f| f.starts_with("no vibration measured")),
                    "{facts:?}"
                );
                assert!(warnings.is_empty(), "{warnings:?}");
            }
        }
    }

    // A closed pipe (`rigd runs | head`) ends rigd quietly.
    for args in [
        vec!["runs", "--db", dbs],
        vec!["export", "--campaign", "1", "--csv", "--db", dbs],
    ] {
        let mut child = Command::new(RIGD)
            .args(&args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        assert_eq!(text(&o.stderr), "", "{args:?}");
        assert_ne!(o.status.code(), Some(101), "{args:?} panicked");
    }
}

#[test]
fn one_vocabulary_and_errors_that_name_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("lab.sqlite");
    // `rigd --help` opens with the two commands to start with.
    let help = text(&rigd(&["--help"]).stdout);
    let head: Vec<&str> = help.lines().take(5).collect();
    assert!(head[2].starts_with("Start with:"), "{help}");
    assert!(
        head[3].trim_start().starts_with("rigd campaign --rig sim"),
        "{help}"
    );
    assert!(
        head[4]
            .trim_start()
            .starts_with("rigd devices --rig-config"),
        "{help}"
    );
    // One line saying what is allowed.
    for bad in ["fast", "-5"] {
        let o = rigd(&["campaign", "--speed", bad, "--db", s(&db)]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        assert!(
            one_line(&o).contains("expected `max` or a positive factor"),
            "{o:?}"
        );
    }
    let o = rigd(&["runs", "--db", s(dir.path())]);
    assert!(one_line(&o).contains("is a folder"), "{o:?}");
    // A sim campaign reads its rig file's [twin]: a bad value is refused naming the key.
    let bad_twin = write(
        dir.path(),
        "twin.toml",
        "[twin.particle]\nshear_modulus_pa = -1.0\n",
    );
    let o = rigd(&["campaign", "--rig-config", s(&bad_twin), "--db", s(&db)]);
    assert!(
        one_line(&o).contains("twin.particle.shear_modulus_pa"),
        "{o:?}"
    );
    assert!(!db.exists());
    // `rigd devices` on a rig file without [devices] says so.
    let twin_only = write(dir.path(), "rig.toml", "[twin]\nrayleigh_fraction = 0.2\n");
    let o = rigd(&["devices", "--rig-config", s(&twin_only)]);
    assert!(o.status.success());
    assert!(
        text(&o.stdout).starts_with(&format!("{}: no [devices] section", twin_only.display())),
        "{o:?}"
    );
    assert!(!text(&o.stdout).contains("Sim"), "{o:?}");
    // The old spelling still works, with a warning naming the new one.
    let o = rigd(&["devices", "--config", s(&twin_only)]);
    assert!(o.status.success());
    assert!(
        text(&o.stderr)
            .contains("--config is deprecated and goes in the next release; use --rig-config"),
        "{o:?}"
    );
    // A duplicate key names the file, the key and both lines.
    let dup = write(
        dir.path(),
        "dup.toml",
        "[devices.motor]\nramp_s = 1.0\nduty_max = 0.9\nramp_s = 2.0\n",
    );
    let o = rigd(&["devices", "--rig-config", s(&dup)]);
    assert_eq!(
        one_line(&o),
        format!(
            "rigd: config {}: line 4, column 1: duplicate key `devices.motor.ramp_s` (first set on line 2)",
            dup.display()
        )
    );
    let design = write(
        dir.path(),
        "design.toml",
        "replicates = 2\nreplicates = 3\n",
    );
    let o = rigd(&["campaign", "--campaign-file", s(&design), "--db", s(&db)]);
    assert!(
        one_line(&o).contains(&format!(
            "{}: campaign TOML: line 2, column 1: duplicate key `replicates` (first set on line 1)",
            design.display()
        )),
        "{o:?}"
    );
    let o = rigd(&["campaign", "--config", s(&design), "--db", s(&db)]);
    assert!(
        text(&o.stderr)
            .contains("--config is deprecated and goes in the next release; use --campaign-file"),
        "{o:?}"
    );
    assert!(!db.exists());
}

#[test]
fn the_bandwidth_warning_names_the_measured_frequency() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("c.jsonl");
    let o = rigd(&[
        "synth",
        "--out",
        s(&cap),
        "--preset",
        "low",
        "--frequency-hz",
        "40",
        "--seconds",
        "5",
    ]);
    assert!(o.status.success(), "{o:?}");
    // The header without its bandwidth, as a capture from an older logger.
    let text_in = std::fs::read_to_string(&cap).unwrap();
    let mut lines: Vec<String> = text_in.lines().map(String::from).collect();
    let mut header: serde_json::Value = serde_json::from_str(&lines[0]).unwrap();
    header.as_object_mut().unwrap().remove("bandwidth_hz");
    lines[0] = header.to_string();
    std::fs::write(&cap, lines.join("\n") + "\n").unwrap();
    let o = rigd(&["analyze", s(&cap), "--json"]);
    assert!(o.status.success(), "{o:?}");
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let f = v["frequency_hz"].as_f64().unwrap();
    assert!((f - 40.0).abs() < 0.5, "{f}");
    let warning = v["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|w| w.as_str())
        .find(|w| w.starts_with("sensor bandwidth unknown"))
        .unwrap_or_else(|| panic!("{v}"))
        .to_string();
    assert!(
        warning.contains(&format!("the {f:.1} Hz vibration measured here")),
        "{warning}"
    );
    assert!(!warning.contains("58 Hz"), "{warning}");
}
