//! A synthetic capture written in the layout of each tool rigd reads: what `rigd synth --layout`
//! writes, and how the test fixtures of every layout are made from known truth.
//!
//! Every layout carries the same samples (the frames the synthetic sensor sent, their raw
//! counts printed as the tool prints them) with the tool's clocks: the host clock as each row
//! was written (the chunk's arrival time, to the millisecond) and, where the tool has one, the
//! sensor's own clock (when the sample was taken, to the millisecond), set near the host's date
//! or never set. Byte for byte as the tools write them:
//!
//! - [`Layout::PcCsvChinese`]: UTF-8 with BOM, CRLF, comma-separated; Chinese headers with
//!   units; a space before every value; a comma after the last one (one more field per row than
//!   the header names); GPS, pressure, quaternion and version columns always empty.
//! - [`Layout::AppTxt`]: tab-separated, CRLF; `time` as `2025-6-29 21:59:0.50` (nothing
//!   zero-padded, milliseconds included: that is 21:59:00.050); `null` where the app has no value
//!   (chip time, quaternion, version); `DeviceName` like `WT901BLE68(109FC1F26429)`.
//! - [`Layout::MiniImu`]: a `StartTime:` line, then 35 tab-separated columns `address Time(s)
//!   ChipTime ax(g) …`, CRLF; `Time(s)` holds the PC's clock time, `ChipTime` the sensor's.
//! - [`Layout::SerialClassic`]: an optional text line (`ADDR:,HighMode:`), then per sample a
//!   `55 50` time frame and `55 51`/`55 52`/`55 53` frames.
//! - [`Layout::SdCard`]: the same frames without time frames or text line.
//! - [`Layout::RigCapture`]: rig-capture/1, one line per chunk as received.
//!
//! With [`LayoutOptions::rows_per_s`], text layouts write rows at the software's own pace:
//! each row the next reading that has arrived, else the last one again (rows faster than
//! samples).

use super::describe::Layout;
use super::rig::{CaptureHeader, CaptureWriter, DEFAULT_IMU_DEV};
use firmware_protocol::witmotion::{
    ClassicFrame, ClassicKind, ClassicTime, Frame, StreamDecoder, StreamFrame, ACC_FULL_SCALE_G,
    ANGLE_FULL_SCALE_DEG, GYRO_FULL_SCALE_DPS,
};
use jiff::civil::DateTime;
use jiff::SignedDuration;
use rig_analysis::synth::SynthCapture;
use std::fmt::Write as _;

/// The layouts [`write()`] writes.
pub const WRITABLE: [Layout; 6] = [
    Layout::RigCapture,
    Layout::PcCsvChinese,
    Layout::AppTxt,
    Layout::MiniImu,
    Layout::SerialClassic,
    Layout::SdCard,
];

/// How to write a layout.
#[derive(Debug, Clone, PartialEq)]
pub struct LayoutOptions {
    /// The host clock at the capture's start.
    pub host_start: DateTime,
    /// The sensor clock at the capture's start (the sensor's clock reads this plus the sample
    /// times); `None`: never set, counting from 2000-01-01 00:00:00.
    pub sensor_start: Option<DateTime>,
    /// Rows written per second at the software's own pace (each the next reading that has
    /// arrived, else the last one again); `None`: one row per sample as it arrives.
    pub rows_per_s: Option<f64>,
    /// The device's name in text layouts.
    pub device: String,
    /// The text line a serial capture starts with (`None`: none).
    pub preamble: Option<String>,
}

impl Default for LayoutOptions {
    fn default() -> Self {
        Self {
            host_start: jiff::civil::datetime(2025, 6, 29, 21, 59, 0, 0),
            sensor_start: Some(jiff::civil::datetime(2025, 6, 29, 21, 58, 59, 980_000_000)),
            rows_per_s: None,
            device: "WT901BLE68(109FC1F26429)".into(),
            preamble: Some("ADDR:,HighMode:".into()),
        }
    }
}

/// One sample as the synthetic sensor sent it.
struct Sample {
    frame: StreamFrame,
    /// When the host received it, s since capture start.
    host_s: f64,
    /// When the sensor took it, s since capture start.
    taken_s: f64,
}

fn samples(cap: &SynthCapture) -> Vec<Sample> {
    let mut decoder = StreamDecoder::new();
    let mut out = Vec::with_capacity(cap.sample_times_s.len());
    for chunk in &cap.chunks {
        decoder.push(&chunk.bytes, |f| {
            if let Frame::Stream(frame) = f {
                out.push(Sample {
                    frame,
                    host_s: chunk.t_host_s,
                    taken_s: 0.0,
                });
            }
        });
    }
    for (s, &t) in out.iter_mut().zip(&cap.sample_times_s) {
        s.taken_s = t;
    }
    out
}

/// A clock reading `at_s` after `start`, to the millisecond (truncated, as clocks count).
fn clock(start: DateTime, at_s: f64) -> DateTime {
    let ms = (at_s * 1000.0).floor() as i64;
    start
        .checked_add(SignedDuration::from_millis(ms))
        .unwrap_or(start)
}

fn never_set() -> DateTime {
    jiff::civil::datetime(2000, 1, 1, 0, 0, 0, 0)
}

fn millis(t: DateTime) -> i32 {
    t.subsec_nanosecond() / 1_000_000
}

/// The rows a text layout writes: (sample index, host time s) per row.
fn rows(samples: &[Sample], rows_per_s: Option<f64>) -> Vec<(usize, f64)> {
    match rows_per_s.filter(|r| r.is_finite() && *r > 0.0) {
        None => samples
            .iter()
            .enumerate()
            .map(|(i, s)| (i, s.host_s))
            .collect(),
        Some(rate) => {
            let Some(first) = samples.first() else {
                return Vec::new();
            };
            let mut out = Vec::new();
            let mut written = 0;
            let mut k = 0u64;
            while written < samples.len() {
                let t = first.host_s + k as f64 / rate;
                // The next reading once it has arrived, else the last one again.
                if samples[written].host_s <= t {
                    written += 1;
                }
                out.push((written - 1, t));
                k += 1;
            }
            out
        }
    }
}

fn acc_g(f: &StreamFrame) -> [f64; 3] {
    f.acc_raw.map(|r| f64::from(r) / 32768.0 * ACC_FULL_SCALE_G)
}

fn gyro_dps(f: &StreamFrame) -> [f64; 3] {
    f.gyro_raw
        .map(|r| f64::from(r) / 32768.0 * GYRO_FULL_SCALE_DPS)
}

fn angle_deg(f: &StreamFrame) -> [f64; 3] {
    f.angle_raw
        .map(|r| f64::from(r) / 32768.0 * ANGLE_FULL_SCALE_DEG)
}

/// Write `cap` in `layout`. `header`: the rig-capture/1 header (others ignore it; `None`: a
/// minimal one with the nominal rate, bandwidth and truth).
pub fn write(
    layout: Layout,
    cap: &SynthCapture,
    options: &LayoutOptions,
    header: Option<&CaptureHeader>,
) -> Result<Vec<u8>, String> {
    let s = samples(cap);
    match layout {
        Layout::RigCapture => {
            let header = match header {
                Some(h) => h.clone(),
                None => {
                    let mut h = CaptureHeader::new(DEFAULT_IMU_DEV);
                    h.sensor = Some("WT9011DCL-BT50".into());
                    h.rate_hz = Some(cap.spec.nominal_rate_hz);
                    h.bandwidth_hz = cap.spec.bandwidth_hz;
                    h.extra
                        .insert("synthetic".into(), serde_json::Value::Bool(true));
                    h.extra.insert(
                        "truth".into(),
                        serde_json::to_value(&cap.truth).map_err(|e| e.to_string())?,
                    );
                    h
                }
            };
            let mut w = CaptureWriter::new(Vec::new(), &header).map_err(|e| e.to_string())?;
            for c in &cap.chunks {
                w.write_chunk(c.t_host_s, &c.bytes)
                    .map_err(|e| e.to_string())?;
            }
            Ok(w.into_inner())
        }
        Layout::PcCsvChinese => Ok(pc_csv_chinese(&s, options)),
        Layout::AppTxt => Ok(app_txt(&s, options)),
        Layout::MiniImu => Ok(miniimu(&s, options)),
        Layout::SerialClassic => Ok(classic(&s, options, true)),
        Layout::SdCard => Ok(classic(&s, options, false)),
        other => Err(format!(
            "cannot write the {other} layout (written: {})",
            WRITABLE.map(|l| l.name()).join(", ")
        )),
    }
}

/// Temperature the synthetic sensor reports, °C.
const TEMPERATURE_C: f64 = 27.5;
/// Magnetic field the synthetic sensor reports (raw counts as the tools print them).
const MAG: [i32; 3] = [-112, 351, -487];

fn pc_csv_chinese(samples: &[Sample], o: &LayoutOptions) -> Vec<u8> {
    const HEADER: &str = "时间,设备名称,片上时间(),加速度X(g),加速度Y(g),加速度Z(g),\
        角速度X(°/s),角速度Y(°/s),角速度Z(°/s),角度X(°),角度Y(°),角度Z(°),\
        磁场X(ʯt),磁场Y(ʯt),磁场Z(ʯt),温度(℃),气压(Pa),高度(m),经度(),纬度(),\
        四元数0(),四元数1(),四元数2(),四元数3(),版本号()";
    let chip_start = o.sensor_start.unwrap_or_else(never_set);
    let mut out = String::from("\u{feff}");
    out.push_str(HEADER);
    out.push_str("\r\n");
    for (i, host_s) in rows(samples, o.rows_per_s) {
        let s = &samples[i];
        let h = clock(o.host_start, host_s);
        let c = clock(chip_start, s.taken_s);
        let _ = write!(
            out,
            " {:02}:{:02}:{:02}.{:03}, {}, {}-{}-{} {:02}:{:02}:{:02}:{:03}",
            h.hour(),
            h.minute(),
            h.second(),
            millis(h),
            o.device,
            c.year(),
            c.month(),
            c.day(),
            c.hour(),
            c.minute(),
            c.second(),
            millis(c)
        );
        for v in acc_g(&s.frame) {
            let _ = write!(out, ", {v:.4}");
        }
        for v in gyro_dps(&s.frame).into_iter().chain(angle_deg(&s.frame)) {
            let _ = write!(out, ", {v:.3}");
        }
        for m in MAG {
            let _ = write!(out, ", {m}");
        }
        let _ = write!(out, ", {TEMPERATURE_C:.2}");
        // Pressure, altitude, longitude, latitude, quaternion, version: empty; then the comma
        // after the last value.
        out.push_str(",,,,,,,,,,");
        out.push_str("\r\n");
    }
    out.into_bytes()
}

fn app_txt(samples: &[Sample], o: &LayoutOptions) -> Vec<u8> {
    const HEADER: &str = "time\tDeviceName\tChipTime()\tAccX(g)\tAccY(g)\tAccZ(g)\tAsX(°/s)\t\
        AsY(°/s)\tAsZ(°/s)\tAngleX(°)\tAngleY(°)\tAngleZ(°)\tHX(uT)\tHY(uT)\tHZ(uT)\tQ0()\tQ1()\t\
        Q2()\tQ3()\tTemperature(°C)\tVersion()\tBattery level(%)";
    let mut out = String::from(HEADER);
    out.push_str("\r\n");
    for (i, host_s) in rows(samples, o.rows_per_s) {
        let s = &samples[i];
        let h = clock(o.host_start, host_s);
        // Nothing zero-padded, the milliseconds neither: 21:59:0.50 is 21:59:00.050.
        let _ = write!(
            out,
            "{}-{}-{} {}:{}:{}.{}\t{}\tnull",
            h.year(),
            h.month(),
            h.day(),
            h.hour(),
            h.minute(),
            h.second(),
            millis(h),
            o.device
        );
        for v in acc_g(&s.frame).into_iter().chain(gyro_dps(&s.frame)) {
            let _ = write!(out, "\t{v:.3}");
        }
        for v in angle_deg(&s.frame) {
            let _ = write!(out, "\t{v:.2}");
        }
        for m in MAG {
            let _ = write!(out, "\t{:.2}", f64::from(m) / 10.0);
        }
        let _ = write!(
            out,
            "\tnull\tnull\tnull\tnull\t{TEMPERATURE_C:.2}\tnull\t92"
        );
        out.push_str("\r\n");
    }
    out.into_bytes()
}

fn miniimu(samples: &[Sample], o: &LayoutOptions) -> Vec<u8> {
    const HEADER: [&str; 35] = [
        "address",
        "Time(s)",
        "ChipTime",
        "ax(g)",
        "ay(g)",
        "az(g)",
        "wx(deg/s)",
        "wy(deg/s)",
        "wz(deg/s)",
        "AngleX(deg)",
        "AngleY(deg)",
        "AngleZ(deg)",
        "T(°)",
        "hx",
        "hy",
        "hz",
        "D0",
        "D1",
        "D2",
        "D3",
        "Pressure(Pa)",
        "Altitude(m)",
        "Lon(deg)",
        "Lat(deg)",
        "GPSHeight(m)",
        "GPSYaw(deg)",
        "GPSV(km/h)",
        "q0",
        "q1",
        "q2",
        "q3",
        "SN",
        "PDOP",
        "HDOP",
        "VDOP",
    ];
    let chip_start = o.sensor_start.unwrap_or_else(never_set);
    let h0 = o.host_start;
    let mut out = format!(
        "StartTime:{}-{}-{} {:02}:{:02}:{:02}\r\n",
        h0.year(),
        h0.month(),
        h0.day(),
        h0.hour(),
        h0.minute(),
        h0.second()
    );
    out.push_str(&HEADER.join("\t"));
    out.push_str("\r\n");
    for (i, host_s) in rows(samples, o.rows_per_s) {
        let s = &samples[i];
        let h = clock(o.host_start, host_s);
        let c = clock(chip_start, s.taken_s);
        let _ = write!(
            out,
            "0x50\t{:02}:{:02}:{:02}.{:03}\t{}-{}-{} {:02}:{:02}:{:02}.{:03}",
            h.hour(),
            h.minute(),
            h.second(),
            millis(h),
            c.year(),
            c.month(),
            c.day(),
            c.hour(),
            c.minute(),
            c.second(),
            millis(c)
        );
        for v in acc_g(&s.frame) {
            let _ = write!(out, "\t{v:.4}");
        }
        for v in gyro_dps(&s.frame).into_iter().chain(angle_deg(&s.frame)) {
            let _ = write!(out, "\t{v:.3}");
        }
        let _ = write!(out, "\t{TEMPERATURE_C:.2}");
        for m in MAG {
            let _ = write!(out, "\t{m}");
        }
        // D0–D3, pressure, altitude, GPS, quaternion, satellites, dilution: zeros.
        out.push_str("\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t0\t1\t0\t0\t0\t0\t0\t0\t0");
        out.push_str("\r\n");
    }
    out.into_bytes()
}

fn classic(samples: &[Sample], o: &LayoutOptions, timed: bool) -> Vec<u8> {
    let chip_start = o.sensor_start.unwrap_or_else(never_set);
    let mut out = Vec::with_capacity(samples.len() * 44);
    if timed {
        if let Some(p) = &o.preamble {
            out.extend_from_slice(p.as_bytes());
            out.extend_from_slice(b"\r\n");
        }
    }
    let frame = |kind: ClassicKind, v: [i16; 3], w: i16| {
        ClassicFrame {
            kind,
            values: [v[0], v[1], v[2], w],
        }
        .encode()
    };
    for s in samples {
        if timed {
            let c = clock(chip_start, s.taken_s);
            let t = ClassicTime {
                year: u16::try_from(c.year()).unwrap_or(2000),
                month: u8::try_from(c.month()).unwrap_or(1),
                day: u8::try_from(c.day()).unwrap_or(1),
                hour: u8::try_from(c.hour()).unwrap_or(0),
                minute: u8::try_from(c.minute()).unwrap_or(0),
                second: u8::try_from(c.second()).unwrap_or(0),
                millisecond: u16::try_from(millis(c)).unwrap_or(0),
            };
            out.extend_from_slice(&ClassicFrame::from_time(t).encode());
        }
        let f = &s.frame;
        out.extend_from_slice(&frame(
            ClassicKind::Acceleration,
            f.acc_raw,
            (TEMPERATURE_C * 100.0) as i16,
        ));
        out.extend_from_slice(&frame(ClassicKind::AngularRate, f.gyro_raw, 330));
        out.extend_from_slice(&frame(ClassicKind::Angle, f.angle_raw, 0x4A));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rig_analysis::synth::{generate, SynthPreset, SynthSpec};

    #[test]
    fn rows_at_their_own_pace_repeat_the_latest_reading() {
        let cap = generate(&SynthSpec {
            duration_s: 1.0,
            nominal_rate_hz: 50.0,
            true_rate_hz: 50.0,
            ..SynthPreset::Low.spec()
        });
        let s = samples(&cap);
        assert_eq!(s.len(), cap.truth.samples);
        let r = rows(&s, Some(200.0));
        // About 200 rows in the second the samples span, each showing a sample that had
        // arrived, every sample once or more, in order.
        assert!((180..=230).contains(&r.len()), "{}", r.len());
        assert!(r
            .windows(2)
            .all(|w| w[1].0 == w[0].0 || w[1].0 == w[0].0 + 1));
        assert_eq!(r.last().map(|x| x.0), Some(s.len() - 1));
        assert!(r.iter().all(|&(i, t)| s[i].host_s <= t + 1e-12));
    }

    #[test]
    fn each_text_layout_starts_as_its_tool_writes_it() {
        let cap = generate(&SynthSpec {
            duration_s: 0.5,
            ..SynthPreset::Low.spec()
        });
        let o = LayoutOptions::default();
        let cn = write(Layout::PcCsvChinese, &cap, &o, None).unwrap();
        assert!(cn.starts_with(b"\xEF\xBB\xBF\xE6\x97\xB6\xE9\x97\xB4,")); // BOM, 时间
        let cn = String::from_utf8(cn).unwrap();
        let row = cn.lines().nth(1).unwrap();
        assert!(row.starts_with(" 21:59:00.") && row.ends_with(','), "{row}");
        assert!(cn.contains(",,,,,,,,,,\r\n"));
        let app = String::from_utf8(write(Layout::AppTxt, &cap, &o, None).unwrap()).unwrap();
        assert!(app.starts_with("time\tDeviceName\t"));
        assert!(app.contains("\r\n2025-6-29 21:59:0."));
        let mini = String::from_utf8(write(Layout::MiniImu, &cap, &o, None).unwrap()).unwrap();
        let header = mini.lines().nth(1).unwrap();
        assert_eq!(header.split('\t').count(), 35);
        assert!(mini.starts_with("StartTime:2025-6-29 21:59:00\r\naddress\tTime(s)\tChipTime"));
        let serial = write(Layout::SerialClassic, &cap, &o, None).unwrap();
        assert!(serial.starts_with(b"ADDR:,HighMode:\r\n\x55\x50"));
        let sd = write(Layout::SdCard, &cap, &o, None).unwrap();
        assert!(sd.starts_with(b"\x55\x51"));
        assert_eq!(sd.len(), 33 * cap.truth.samples);
        assert!(write(Layout::PcCsv, &cap, &o, None).is_err());
    }
}
