//! Accelerometer samples as they came off the wire, before any analysis.
//!
//! Every source of accelerometer data — a recorded capture of any format, the synthetic capture
//! generator, the live acquisition — turns what it has into an [`AccelRecord`]: the samples in
//! stream order, which of them were clipped, and when the host received each chunk. The analysis
//! ([`crate::analyze`]) only ever sees this type.

use firmware_protocol::witmotion::{DecodeStats, Frame, StreamDecoder, ACC_FULL_SCALE_G};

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
    /// The rate the sensor was set to, if known (header, `--rate`).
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
#[derive(Debug, Clone, Default)]
pub struct ByteStreamRecorder {
    decoder: StreamDecoder,
    record: AccelRecord,
}

impl ByteStreamRecorder {
    /// A recorder for a sensor set to `nominal_rate_hz`.
    pub fn new(nominal_rate_hz: Option<f64>) -> Self {
        Self {
            decoder: StreamDecoder::new(),
            record: AccelRecord::new(nominal_rate_hz),
        }
    }

    /// Feed one received chunk; `t_host_s` is its arrival time, if known.
    pub fn push_chunk(&mut self, t_host_s: Option<f64>, bytes: &[u8]) {
        let record = &mut self.record;
        self.decoder.push(bytes, |frame| match frame {
            Frame::Stream(f) => record.push_raw(f.acc_raw),
            Frame::Classic(c) => {
                if let Some(raw) = c.acc_raw() {
                    record.push_raw(raw);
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

    /// Finish: the record with the decoder's counters.
    pub fn finish(mut self) -> AccelRecord {
        self.record.decode = self.decoder.stats();
        self.record
    }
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
    }
}
