//! Live data: the [`LiveEvent`] types the publisher sends, the [`LiveHub`] it sends them into,
//! the [`Decimator`] that thins 200 Hz acceleration to what a page can draw, and the per-client
//! stream behind `GET /api/live` ([`sse`]).

mod decimate;
mod event;
mod hub;
pub mod sse;

pub use decimate::{downsample_spectrum, Decimator, PAGE_ENVELOPES_PER_S};
pub use event::{
    AccelEnvelope, Alarm, AlarmSeverity, Displacement, Lagged, LiveBalance, LiveEvent, LiveRate,
    Prompt, StateChange,
};
pub use hub::LiveHub;
