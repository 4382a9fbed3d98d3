//! Accelerometer samples as they came off the wire, before any analysis.
//!
//! Every source of accelerometer data — a recorded capture of any format, the synthetic capture
//! generator, the live acquisition — turns what it has into an [`AccelRecord`]: the samples in
//! stream order, which of them were clipped, when the host received each chunk, and, where the
//! source has one, the sensor's own clock reading for each sample. The analysis
//! ([`crate::analyze`]) only ever sees this type.

use firmware_protocol::witmotion::{
    ClassicTime, DecodeStats, Frame, StreamDecoder, ACC_FULL_SCALE_G,
};

/// One chunk of samples as the host received it (a BLE notification, a serial read, a CSV row).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    /// Index of the chunk's first sample in [`AccelRecord::acc_g`].
    pub first_sample: usize,
    /// Samples the chunk carried.
    pub samples: usize,
    /// Host clock at arrival, seconds since capture start.
    pub t_host_s: f64,
}

/// Accelerometer samples in stream order with their arrival times.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AccelRecord {
    /// Acceleration per sample, in g, sensor axes x, y, z.
    pub acc_g: Vec<[f64; 3]>,
    /// Per sample and axis: was the value at the converter's limit (±16 g)?
    pub clipped: Vec<[bool; 3]>,
    /// When each chunk arrived; empty when the source has no host times.
    pub arrivals: Vec<Arrival>,
    /// The sensor's own clock per sample, s (a chip-time column, `55 50` time frames): empty
    /// when the source has none, else one per sample, NaN where a sample's time is missing.
    /// Only differences are meaningful (a clock that was never set still counts intervals);
    /// where present it is the sample clock ([`crate::timing::from_sensor_clock`]).
    pub sensor_time_s: Vec<f64>,
    /// The rate the sensor was set to, if known (header, `--rate-hz`).
    pub nominal_rate_hz: Option<f64>,
    /// The sensor's low-pass bandwidth, if the capture says.
    pub bandwidth_hz: Option<f64>,
    /// Decoder counters (garbage, checksum errors) for byte-stream sources.
    pub decode: DecodeStats,
}

impl AccelRecord {
    /// An empty record with the given nominal rate.
    pub fn new(nominal_rate_hz: Option<f64>) -> Self {
        Self {
            nominal_rate_hz,
            ..Self::default()
        }
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.acc_g.len()
    }

    /// No samples at all?
    pub fn is_empty(&self) -> bool {
        self.acc_g.is_empty()
    }

    /// Append one sample from raw counts (32768 counts = 16 g).
    pub fn push_raw(&mut self, acc_raw: [i16; 3]) {
        self.acc_g
            .push(acc_raw.map(|r| f64::from(r) / 32768.0 * ACC_FULL_SCALE_G));
        self.clipped
            .push(acc_raw.map(firmware_protocol::witmotion::is_saturated));
    }

    /// Append one sample already in g; `clipped` says which axes were at the limit.
    pub fn push_g(&mut self, acc_g: [f64; 3], clipped: [bool; 3]) {
        self.acc_g.push(acc_g);
        self.clipped.push(clipped);
    }

    /// Does the record carry the sensor's own clock (at least two samples with a time)?
    pub fn has_sensor_clock(&self) -> bool {
        self.sensor_time_s.len() == self.acc_g.len()
            && self.sensor_time_s.iter().filter(|t| t.is_finite()).count() >= 2
    }

    /// Record that the samples pushed since the last call arrived at `t_host_s`.
    pub fn mark_arrival(&mut self, t_host_s: f64) {
        let first_sample = self
            .arrivals
            .last()
            .map(|a| a.first_sample + a.samples)
            .unwrap_or(0);
        let samples = self.acc_g.len() - first_sample;
        if samples > 0 {
            self.arrivals.push(Arrival {
                first_sample,
                samples,
                t_host_s,
            });
        }
    }
}

/// Builds an [`AccelRecord`] from a WitMotion byte stream received in chunks.
///
/// Classic streams may send a `55 50` time frame (the sensor's clock) with every sample group:
/// each acceleration frame takes the time frame that came since the previous one as its
/// [`AccelRecord::sensor_time_s`] (NaN where none came); a stream without time frames leaves it
/// empty.
#[derive(Debug, Clone, Default)]
pub struct ByteStreamRecorder {
    decoder: StreamDecoder,
    record: AccelRecord,
    /// The latest time frame not yet taken by a sample, s.
    pending_time_s: Option<f64>,
    /// Time frames seen.
    time_frames: u64,
}

impl ByteStreamRecorder {
    /// A recorder for a sensor set to `nominal_rate_hz`.
    pub fn new(nominal_rate_hz: Option<f64>) -> Self {
        Self {
            decoder: StreamDecoder::new(),
            record: AccelRecord::new(nominal_rate_hz),
            pending_time_s: None,
            time_frames: 0,
        }
    }

    /// Feed one received chunk; `t_host_s` is its arrival time, if known.
    pub fn push_chunk(&mut self, t_host_s: Option<f64>, bytes: &[u8]) {
        let record = &mut self.record;
        let pending = &mut self.pending_time_s;
        let time_frames = &mut self.time_frames;
        self.decoder.push(bytes, |frame| match frame {
            Frame::Stream(f) => {
                record.push_raw(f.acc_raw);
                if !record.sensor_time_s.is_empty() {
                    record.sensor_time_s.push(f64::NAN);
                }
            }
            Frame::Classic(c) => {
                if let Some(t) = c.time() {
                    *time_frames += 1;
                    *pending = Some(clock_seconds(t));
                } else if let Some(raw) = c.acc_raw() {
                    record.push_raw(raw);
                    match pending.take() {
                        Some(t) => {
                            // The first time: the samples before it had none.
                            let before = record.acc_g.len() - 1;
                            record.sensor_time_s.resize(before, f64::NAN);
                            record.sensor_time_s.push(t);
                        }
                        None if !record.sensor_time_s.is_empty() => {
                            record.sensor_time_s.push(f64::NAN)
                        }
                        None => {}
                    }
                }
            }
            Frame::Register(_) => {}
        });
        if let Some(t) = t_host_s {
            self.record.mark_arrival(t);
        }
    }

    /// Samples so far.
    pub fn record(&self) -> &AccelRecord {
        &self.record
    }

    /// `55 50` time frames seen so far.
    pub fn time_frames(&self) -> u64 {
        self.time_frames
    }

    /// Finish: the record with the decoder's counters; sensor times relative to the first one.
    pub fn finish(mut self) -> AccelRecord {
        self.record.decode = self.decoder.stats();
        let times = &mut self.record.sensor_time_s;
        match times.iter().copied().find(|t| t.is_finite()) {
            Some(t0) => times.iter_mut().for_each(|t| *t -= t0),
            None => times.clear(),
        }
        self.record
    }
}

/// A sensor clock reading as seconds on a continuous scale: days since 1970 of its date (day 0
/// when the date is not a real one, as on a clock that was never set) plus the time of day.
/// Only differences are used.
pub fn clock_seconds(t: ClassicTime) -> f64 {
    let day = jiff::civil::Date::new(
        i16::try_from(t.year).unwrap_or(i16::MAX),
        i8::try_from(t.month).unwrap_or(0),
        i8::try_from(t.day).unwrap_or(0),
    )
    .ok()
    .map(|d| {
        d.duration_since(jiff::civil::date(1970, 1, 1))
            .as_secs()
            .div_euclid(86_400)
    })
    .unwrap_or(0);
    day as f64 * 86_400.0
        + f64::from(t.hour) * 3600.0
        + f64::from(t.minute) * 60.0
        + f64::from(t.second)
        + f64::from(t.millisecond) / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use firmware_protocol::witmotion::StreamFrame;

    #[test]
    fn chunks_become_samples_with_arrivals() {
        let frame = StreamFrame::from_physical([0.0, 0.0, 1.0], [0.0; 3], [0.0; 3]).encode();
        let mut rec = ByteStreamRecorder::new(Some(200.0));
        let two: Vec<u8> = frame.iter().chain(frame.iter()).copied().collect();
        rec.push_chunk(Some(0.01), &two);
        rec.push_chunk(Some(0.02), &frame[..7]);
        rec.push_chunk(Some(0.03), &frame[7..]);
        let record = rec.finish();
        assert_eq!(record.len(), 3);
        assert_eq!(record.arrivals.len(), 2);
        assert_eq!(record.arrivals[1].first_sample, 2);
        assert_eq!(record.arrivals[1].t_host_s, 0.03);
        assert!((record.acc_g[0][2] - 1.0).abs() < 1e-3);
        assert_eq!(record.decode.stream_frames, 3);
        assert!(record.sensor_time_s.is_empty());
    }

    #[test]
    fn time_frames_give_each_classic_sample_its_sensor_time() {
        use firmware_protocol::witmotion::{ClassicFrame, ClassicKind};
        let acc = ClassicFrame {
            kind: ClassicKind::Acceleration,
            values: [0, 0, 2048, 0],
        }
        .encode();
        let time = |ms: u16| {
            ClassicFrame::from_time(ClassicTime {
                year: 2000,
                month: 1,
                day: 1,
                hour: 23,
                minute: 59,
                second: 59,
                millisecond: ms,
            })
            .encode()
        };
        let mut bytes = acc.to_vec(); // a sample before any time frame
        for ms in [990u16, 995] {
            bytes.extend_from_slice(&time(ms));
            bytes.extend_from_slice(&acc);
        }
        // Past midnight into 2000-01-02: the date carries the day over.
        bytes.extend_from_slice(
            &ClassicFrame::from_time(ClassicTime {
                year: 2000,
                month: 1,
                day: 2,
                hour: 0,
                minute: 0,
                second: 0,
                millisecond: 0,
            })
            .encode(),
        );
        bytes.extend_from_slice(&acc);
        let mut rec = ByteStreamRecorder::new(None);
        rec.push_chunk(None, &bytes);
        assert_eq!(rec.time_frames(), 3);
        let record = rec.finish();
        assert_eq!(record.len(), 4);
        assert!(record.sensor_time_s[0].is_nan());
        let got: Vec<f64> = record.sensor_time_s[1..].to_vec();
        for (g, want) in got.iter().zip([0.0, 0.005, 0.010]) {
            assert!((g - want).abs() < 1e-6, "{got:?}");
        }
        assert!(record.has_sensor_clock());
    }
}
