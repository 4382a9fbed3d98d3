//! Property tests and test vectors for the WitMotion frame decoder and the `FF AA` commands.

use firmware_protocol::witmotion::{
    reg, Bandwidth, ClassicFrame, ClassicKind, Command, CommandDecoder, Frame, Rate, RegisterReply,
    StreamDecoder, StreamFrame, CLASSIC_FRAME_LEN, LONG_FRAME_LEN,
};
use proptest::prelude::*;

/// FACTS.md: a real frame at rest, 1 g on z.
const REAL_REST_FRAME_HEX: &str = "5561fcffefff110800000000000098ff0d00f831";

fn unhex(s: &str) -> Vec<u8> {
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

/// Split `bytes` into chunks whose sizes cycle through `sizes` (each at least 1).
fn chunks<'a>(bytes: &'a [u8], sizes: &[usize]) -> Vec<&'a [u8]> {
    let mut out = Vec::new();
    let mut at = 0;
    let mut k = 0;
    while at < bytes.len() {
        let n = sizes[k % sizes.len()].max(1).min(bytes.len() - at);
        out.push(&bytes[at..at + n]);
        at += n;
        k += 1;
    }
    out
}

fn decode_in(chunks: &[&[u8]]) -> (Vec<Frame>, StreamDecoder) {
    let mut dec = StreamDecoder::new();
    let mut frames = Vec::new();
    for c in chunks {
        dec.push(c, |f| frames.push(f));
    }
    (frames, dec)
}

fn frame_bytes(f: &Frame) -> Vec<u8> {
    match f {
        Frame::Stream(s) => s.encode().to_vec(),
        Frame::Register(r) => r.encode().to_vec(),
        Frame::Classic(c) => c.encode().to_vec(),
    }
}

fn arb_stream_frame() -> impl Strategy<Value = StreamFrame> {
    (any::<[i16; 3]>(), any::<[i16; 3]>(), any::<[i16; 3]>()).prop_map(|(a, g, r)| StreamFrame {
        acc_raw: a,
        gyro_raw: g,
        angle_raw: r,
    })
}

fn arb_frame() -> impl Strategy<Value = Frame> {
    prop_oneof![
        4 => arb_stream_frame().prop_map(Frame::Stream),
        1 => (any::<u16>(), any::<[i16; 4]>()).prop_map(|(s, v)| Frame::Register(RegisterReply {
            start_register: s,
            values: v
        })),
        2 => (0x50u8..=0x5A, any::<[i16; 4]>()).prop_map(|(k, v)| Frame::Classic(ClassicFrame {
            kind: ClassicKind::from_byte(k).unwrap(),
            values: v
        })),
    ]
}

fn arb_rate() -> impl Strategy<Value = Rate> {
    prop::sample::select(Rate::ALL.to_vec())
}

fn arb_bandwidth() -> impl Strategy<Value = Bandwidth> {
    prop::sample::select(Bandwidth::ALL.to_vec())
}

fn arb_command() -> impl Strategy<Value = Command> {
    prop_oneof![
        Just(Command::Unlock),
        Just(Command::Save),
        any::<u8>().prop_map(Command::ReadRegister),
        arb_rate().prop_map(Command::SetRate),
        arb_bandwidth().prop_map(Command::SetBandwidth),
        Just(Command::AccelCalibrationStart),
        Just(Command::MagCalibrationStart),
        Just(Command::CalibrationStop),
        (any::<u8>(), any::<u16>())
            .prop_map(|(register, value)| Command::Write { register, value }),
    ]
}

#[test]
fn facts_real_frame_vector() {
    let bytes = unhex(REAL_REST_FRAME_HEX);
    let (frames, dec) = decode_in(&[&bytes]);
    assert_eq!(frames.len(), 1);
    let Frame::Stream(f) = frames[0] else {
        panic!("not a stream frame: {:?}", frames[0]);
    };
    assert_eq!(f.acc_raw, [-4, -17, 2065]);
    assert_eq!(f.gyro_raw, [0, 0, 0]);
    assert_eq!(f.angle_raw, [-104, 13, 12792]);
    assert_eq!(dec.stats().discarded_bytes, 0);
    // Angles: yaw 12792/32768*180 = 70.27 degrees.
    assert!((f.angle_deg()[2] - 70.268).abs() < 1e-3);
}

#[test]
fn datasheet_built_frames() {
    // 1 g on z is 2048 counts (32768 = 16 g); 1000 deg/s is 16384; 90 deg is 16384.
    let f =
        StreamFrame::from_physical([0.0, -1.0, 1.0], [1000.0, 0.0, -2000.0], [90.0, -90.0, 0.0]);
    assert_eq!(f.acc_raw, [0, -2048, 2048]);
    assert_eq!(f.gyro_raw, [16384, 0, i16::MIN]);
    assert_eq!(f.angle_raw, [16384, -16384, 0]);
    let bytes = f.encode();
    assert_eq!(
        bytes,
        [
            0x55, 0x61, 0x00, 0x00, 0x00, 0xF8, 0x00, 0x08, 0x00, 0x40, 0x00, 0x00, 0x00, 0x80,
            0x00, 0x40, 0x00, 0xC0, 0x00, 0x00
        ]
    );
    // A BLE notification at 200 Hz carries 4 frames (80 bytes).
    let note: Vec<u8> = (0..4).flat_map(|_| bytes).collect();
    let (frames, dec) = decode_in(&[&note]);
    assert_eq!(frames.len(), 4);
    assert_eq!(dec.stats().stream_frames, 4);
    // Temperature reply 55 71 40 00 then 23.45 C = 2345 = 0x0929.
    let reply = [
        0x55, 0x71, 0x40, 0x00, 0x29, 0x09, 0, 0, 0, 0, 0, 0, 0xAB, 0xCD, 0, 0, 0, 0, 0, 0,
    ];
    let (frames, _) = decode_in(&[&reply]);
    let Frame::Register(r) = frames[0] else {
        panic!("not a register reply");
    };
    assert_eq!(r.temperature_c(), Some(23.45));
    // Classic acceleration frame: 55 51, az = 2048 (1 g), temperature 2500, checksum.
    let classic = [0x55, 0x51, 0, 0, 0, 0, 0x00, 0x08, 0xC4, 0x09, 0];
    let mut classic = classic;
    classic[10] = classic[..10].iter().fold(0u8, |a, b| a.wrapping_add(*b));
    let (frames, _) = decode_in(&[&classic]);
    let Frame::Classic(c) = frames[0] else {
        panic!("not classic");
    };
    assert_eq!(c.acc_g(), Some([0.0, 0.0, 1.0]));
    // Commands of the datasheet.
    assert_eq!(
        Command::ReadRegister(reg::BATTERY).encode(),
        [0xFF, 0xAA, 0x27, 0x64, 0x00]
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn frames_round_trip_through_the_decoder(frames in prop::collection::vec(arb_frame(), 0..20),
                                            sizes in prop::collection::vec(1usize..50, 1..8)) {
        let bytes: Vec<u8> = frames.iter().flat_map(frame_bytes).collect();
        let (got, dec) = decode_in(&chunks(&bytes, &sizes));
        prop_assert_eq!(&got, &frames);
        prop_assert_eq!(dec.stats().discarded_bytes, 0);
        prop_assert!(dec.pending().is_empty());
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_always_progress(bytes in prop::collection::vec(any::<u8>(), 0..600),
                                                       sizes in prop::collection::vec(1usize..64, 1..8)) {
        let (frames, dec) = decode_in(&chunks(&bytes, &sizes));
        let st = dec.stats();
        prop_assert_eq!(st.bytes_in, bytes.len() as u64);
        prop_assert!(dec.pending().len() < LONG_FRAME_LEN);
        prop_assert_eq!(st.frames(), frames.len() as u64);
        // Every byte is accounted for: in a frame, discarded, or pending.
        let in_frames = (st.stream_frames + st.register_frames) * LONG_FRAME_LEN as u64
            + st.classic_frames * CLASSIC_FRAME_LEN as u64;
        prop_assert_eq!(in_frames + st.discarded_bytes + dec.pending().len() as u64, st.bytes_in);
    }

    #[test]
    fn decoding_is_split_invariant(frames in prop::collection::vec(arb_frame(), 0..10),
                                   garbage in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..12), 0..10),
                                   sizes in prop::collection::vec(1usize..40, 1..8)) {
        // Frames with garbage (often containing 0x55) between them.
        let mut bytes = Vec::new();
        for (k, f) in frames.iter().enumerate() {
            if let Some(g) = garbage.get(k) { bytes.extend_from_slice(g); }
            bytes.extend(frame_bytes(f));
        }
        let (whole, dec_whole) = decode_in(&[&bytes]);
        let (split, dec_split) = decode_in(&chunks(&bytes, &sizes));
        prop_assert_eq!(&whole, &split);
        prop_assert_eq!(dec_whole.stats(), dec_split.stats());
        prop_assert_eq!(dec_whole.pending(), dec_split.pending());
    }

    #[test]
    fn garbage_free_of_headers_never_hides_a_frame(frames in prop::collection::vec(arb_frame(), 1..10),
                                                 garbage in prop::collection::vec(prop::collection::vec(any::<u8>().prop_filter("no 0x55", |b| *b != 0x55), 0..12), 10)) {
        let mut bytes = Vec::new();
        let mut garbage_len = 0;
        for (k, f) in frames.iter().enumerate() {
            bytes.extend_from_slice(&garbage[k]);
            garbage_len += garbage[k].len();
            bytes.extend(frame_bytes(f));
        }
        let (got, dec) = decode_in(&[&bytes]);
        prop_assert_eq!(&got, &frames);
        prop_assert_eq!(dec.stats().discarded_bytes, garbage_len as u64);
    }

    #[test]
    fn command_encode_decode_round_trip(c in arb_command()) {
        let bytes = c.encode();
        prop_assert_eq!(Command::decode(&bytes), Some(c.canonical()));
        prop_assert_eq!(c.canonical().encode(), bytes);
    }

    #[test]
    fn any_ff_aa_bytes_decode_and_reencode(reg_addr in any::<u8>(), lo in any::<u8>(), hi in any::<u8>()) {
        let bytes = [0xFF, 0xAA, reg_addr, lo, hi];
        let c = Command::decode(&bytes).unwrap();
        prop_assert_eq!(c.encode(), bytes);
        prop_assert_eq!(c.canonical(), c);
    }

    #[test]
    fn command_stream_round_trips_in_any_split(cmds in prop::collection::vec(arb_command(), 0..20),
                                               garbage in prop::collection::vec(prop::collection::vec(any::<u8>().prop_filter("no 0xFF", |b| *b != 0xFF), 0..8), 20),
                                               sizes in prop::collection::vec(1usize..16, 1..8)) {
        let mut bytes = Vec::new();
        let mut garbage_len = 0;
        for (k, c) in cmds.iter().enumerate() {
            bytes.extend_from_slice(&garbage[k]);
            garbage_len += garbage[k].len();
            bytes.extend_from_slice(&c.encode());
        }
        let mut dec = CommandDecoder::new();
        let mut got = Vec::new();
        for ch in chunks(&bytes, &sizes) {
            dec.push(ch, |c| got.push(c));
        }
        let expect: Vec<Command> = cmds.iter().map(Command::canonical).collect();
        prop_assert_eq!(got, expect);
        prop_assert_eq!(dec.stats().discarded_bytes, garbage_len as u64);
        prop_assert!(dec.pending().is_empty());
    }

    #[test]
    fn command_decoder_total_and_split_invariant(bytes in prop::collection::vec(prop_oneof![Just(0xFFu8), Just(0xAA), any::<u8>()], 0..300),
                                                 sizes in prop::collection::vec(1usize..16, 1..8)) {
        let mut whole = CommandDecoder::new();
        let mut a = Vec::new();
        whole.push(&bytes, |c| a.push(c));
        let mut split = CommandDecoder::new();
        let mut b = Vec::new();
        for ch in chunks(&bytes, &sizes) {
            split.push(ch, |c| b.push(c));
        }
        prop_assert_eq!(&a, &b);
        prop_assert_eq!(whole.stats(), split.stats());
        let st = whole.stats();
        prop_assert_eq!(st.bytes_in, bytes.len() as u64);
        prop_assert!(whole.pending().len() < 5);
        prop_assert_eq!(st.commands * 5 + st.discarded_bytes + whole.pending().len() as u64, st.bytes_in);
    }
}
