//! The events of `GET /api/live`. Each is one SSE event type (its [`LiveEvent::name`]) whose
//! `data:` is the JSON of the inner struct, always with `t_s`: seconds on the publisher's clock
//! (rigd publishes Unix seconds), so every stream shares one time axis.

use serde::{Deserialize, Serialize};

use crate::api::{ControlAction, Spectrum};

/// One live event. Serialised on its own as `{"event": "accel", "data": {...}}`; on the wire
/// as the SSE event `accel` with the data alone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", content = "data", rename_all = "lowercase")]
#[non_exhaustive]
pub enum LiveEvent {
    /// Decimated acceleration (a [`Decimator`](crate::Decimator) envelope).
    Accel(AccelEnvelope),
    /// An amplitude spectrum of the latest window.
    Spectrum(Spectrum),
    /// The closed loop's displacement estimate.
    Displacement(Displacement),
    /// A balance reading.
    Balance(LiveBalance),
    /// The discharge rate.
    Rate(LiveRate),
    /// The replicate procedure changed state.
    State(StateChange),
    /// The operator is asked for something (or no longer asked).
    Prompt(Prompt),
    /// Something is wrong.
    Alarm(Alarm),
}

impl LiveEvent {
    /// Every SSE event type the stream can carry, with `lagged` (the stream's own last word).
    pub const NAMES: [&'static str; 9] = [
        "accel",
        "spectrum",
        "displacement",
        "balance",
        "rate",
        "state",
        "prompt",
        "alarm",
        Lagged::NAME,
    ];

    /// The SSE event type.
    pub fn name(&self) -> &'static str {
        match self {
            LiveEvent::Accel(_) => "accel",
            LiveEvent::Spectrum(_) => "spectrum",
            LiveEvent::Displacement(_) => "displacement",
            LiveEvent::Balance(_) => "balance",
            LiveEvent::Rate(_) => "rate",
            LiveEvent::State(_) => "state",
            LiveEvent::Prompt(_) => "prompt",
            LiveEvent::Alarm(_) => "alarm",
        }
    }

    /// The event's time, s on the publisher's clock.
    pub fn t_s(&self) -> f64 {
        match self {
            LiveEvent::Accel(e) => e.t_s,
            LiveEvent::Spectrum(e) => e.t_s,
            LiveEvent::Displacement(e) => e.t_s,
            LiveEvent::Balance(e) => e.t_s,
            LiveEvent::Rate(e) => e.t_s,
            LiveEvent::State(e) => e.t_s,
            LiveEvent::Prompt(e) => e.t_s,
            LiveEvent::Alarm(e) => e.t_s,
        }
    }

    /// The `data:` of the SSE event: the inner struct as JSON. Non-finite numbers become
    /// `null` (serde_json's rule), so the data always parses.
    pub fn data_json(&self) -> String {
        let r = match self {
            LiveEvent::Accel(e) => serde_json::to_string(e),
            LiveEvent::Spectrum(e) => serde_json::to_string(e),
            LiveEvent::Displacement(e) => serde_json::to_string(e),
            LiveEvent::Balance(e) => serde_json::to_string(e),
            LiveEvent::Rate(e) => serde_json::to_string(e),
            LiveEvent::State(e) => serde_json::to_string(e),
            LiveEvent::Prompt(e) => serde_json::to_string(e),
            LiveEvent::Alarm(e) => serde_json::to_string(e),
        };
        // These structs hold only numbers, strings, options and lists: serialising them
        // cannot fail. Keep the stream well-formed all the same.
        r.unwrap_or_else(|_| format!("{{\"t_s\":{}}}", finite_or_zero(self.t_s())))
    }
}

fn finite_or_zero(x: f64) -> f64 {
    if x.is_finite() {
        x
    } else {
        0.0
    }
}

/// Acceleration thinned for a page: the minimum and maximum of every sample in the window
/// `[t_s, t_s + dt_s)`, per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AccelEnvelope {
    /// Start of the window, s.
    pub t_s: f64,
    /// Width of the window, s.
    pub dt_s: f64,
    /// Samples in the window.
    pub n: u32,
    /// Smallest acceleration on x, y, z, m/s².
    pub min_m_s2: [f64; 3],
    /// Largest acceleration on x, y, z, m/s².
    pub max_m_s2: [f64; 3],
}

/// The closed loop's estimate of the vibration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Displacement {
    /// End of the estimate's window, s.
    pub t_s: f64,
    /// Peak displacement A of x = A sin(2πft), mm.
    pub amplitude_mm: f64,
    /// Measured vibration frequency, Hz, where found.
    pub frequency_hz: Option<f64>,
}

/// A balance reading.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LiveBalance {
    /// When, s.
    pub t_s: f64,
    /// Reading, g.
    pub mass_g: f64,
    /// Whether the balance called it stable.
    pub stable: bool,
}

/// The discharge rate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LiveRate {
    /// Centre of the rate's window, s.
    pub t_s: f64,
    /// Discharge rate, g/s.
    pub rate_g_per_s: f64,
}

/// The replicate procedure entered a state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateChange {
    /// When, s.
    pub t_s: f64,
    /// The campaign; `null` for a recording.
    pub campaign_id: Option<i64>,
    /// The run; `null` between runs.
    pub run_id: Option<i64>,
    /// The treatment being run.
    pub treatment: Option<String>,
    /// The state left (`null` for the first).
    pub from: Option<String>,
    /// The state entered (`await-load`, `settle`, `collect`, `done`, `aborted` …; `idle` when
    /// nothing runs any more).
    pub state: String,
    /// How long the state lasts, s, for timed states (settle, collect); the page counts down.
    pub remaining_s: Option<f64>,
    /// Why (aborts, timeouts).
    pub reason: Option<String>,
}

/// A question to the operator, with the action that answers it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Prompt {
    /// When, s.
    pub t_s: f64,
    /// The campaign the answer goes to.
    pub campaign_id: i64,
    /// The run waiting.
    pub run_id: Option<i64>,
    /// What to do, in words (`Load 1.0 kg of urea into the hopper`).
    pub message: String,
    /// The action that answers it (`confirm-load`).
    pub action: ControlAction,
    /// The button's label (`load 1.0 kg — confirm`).
    pub label: String,
    /// `true` while waiting; `false` once answered or withdrawn (the page removes it).
    pub open: bool,
}

/// How bad an alarm is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
#[non_exhaustive]
pub enum AlarmSeverity {
    /// Worth a look (a stale device, a flagged run).
    Warning,
    /// The run was stopped (a device fault, the motor guard).
    Fault,
}

/// Something is wrong.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    /// When, s.
    pub t_s: f64,
    /// How bad.
    pub severity: AlarmSeverity,
    /// Which device or part (`accelerometer`, `motor`, `balance`, `procedure`).
    pub source: String,
    /// What happened, in one line.
    pub message: String,
}

/// The last event of a client that fell behind: the server dropped it after this. Not
/// published; the stream adds it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Lagged {
    /// The newest event's time the server had for this client when it dropped it, s.
    pub t_s: f64,
    /// Events it missed before being dropped (it gets none after).
    pub missed: u64,
}

impl Lagged {
    /// Its SSE event type.
    pub const NAME: &'static str = "lagged";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn data_is_the_inner_json_with_t_s_and_names_are_the_documented_ones() {
        let events = [
            LiveEvent::Accel(AccelEnvelope {
                t_s: 1.0,
                dt_s: 0.08,
                n: 16,
                min_m_s2: [-1.0, -2.0, 9.0],
                max_m_s2: [1.0, 2.0, 10.0],
            }),
            LiveEvent::Spectrum(Spectrum {
                t_s: 2.0,
                resolution_hz: 0.5,
                amplitude_m_s2: vec![0.0, 1.0],
                peak_hz: Some(0.5),
            }),
            LiveEvent::Displacement(Displacement {
                t_s: 3.0,
                amplitude_mm: 1.2,
                frequency_hz: Some(58.33),
            }),
            LiveEvent::Balance(LiveBalance {
                t_s: 4.0,
                mass_g: 12.5,
                stable: false,
            }),
            LiveEvent::Rate(LiveRate {
                t_s: 5.0,
                rate_g_per_s: 18.9,
            }),
            LiveEvent::State(StateChange {
                t_s: 6.0,
                campaign_id: Some(1),
                run_id: Some(2),
                treatment: Some("no-vibration".into()),
                from: Some("settle".into()),
                state: "tare".into(),
                remaining_s: None,
                reason: None,
            }),
            LiveEvent::Prompt(Prompt {
                t_s: 7.0,
                campaign_id: 1,
                run_id: Some(2),
                message: "Load 1.0 kg of urea into the hopper".into(),
                action: ControlAction::ConfirmLoad,
                label: "load 1.0 kg — confirm".into(),
                open: true,
            }),
            LiveEvent::Alarm(Alarm {
                t_s: 8.0,
                severity: AlarmSeverity::Fault,
                source: "motor".into(),
                message: "guard tripped".into(),
            }),
        ];
        let names: Vec<&str> = events.iter().map(LiveEvent::name).collect();
        assert_eq!(names, LiveEvent::NAMES[..8]);
        for (i, e) in events.iter().enumerate() {
            let v: serde_json::Value =
                serde_json::from_str(&e.data_json()).unwrap_or_else(|err| panic!("{err}"));
            assert_eq!(v["t_s"], (i + 1) as f64, "{}", e.name());
            assert!(v.get("event").is_none());
            // The tagged form reads back to the same event.
            let tagged = serde_json::to_string(e).unwrap_or_default();
            let back: LiveEvent =
                serde_json::from_str(&tagged).unwrap_or_else(|err| panic!("{err}"));
            assert_eq!(&back, e);
        }
        let prompt: serde_json::Value =
            serde_json::from_str(&events[6].data_json()).unwrap_or_default();
        assert_eq!(prompt["action"], "confirm-load");
    }

    #[test]
    fn non_finite_numbers_become_null_not_nan() {
        let e = LiveEvent::Rate(LiveRate {
            t_s: 1.0,
            rate_g_per_s: f64::NAN,
        });
        let text = e.data_json();
        assert!(!text.contains("NaN"), "{text}");
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        assert!(v["rate_g_per_s"].is_null());
    }
}
