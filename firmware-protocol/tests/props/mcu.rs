//! Property tests for the rig-MCU framing: round trips, totality, split invariance.

use firmware_protocol::mcu::{
    decode_frame, encode, FaultKind, FirmwareVersion, FrameDecoder, FrameError, HostToMcu,
    McuModel, McuToHost, FRAME_BUFFER_LEN, HEARTBEAT_TIMEOUT_MS, MAX_DUTY_PERMILLE, MAX_FRAME_LEN,
    PROTOCOL_VERSION,
};
use proptest::prelude::*;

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

fn arb_host() -> impl Strategy<Value = HostToMcu> {
    prop_oneof![
        any::<u16>().prop_map(|v| HostToMcu::Hello {
            protocol_version: v
        }),
        Just(HostToMcu::GetVersion),
        (any::<u32>(), any::<u16>())
            .prop_map(|(seq, duty_permille)| HostToMcu::SetDuty { seq, duty_permille }),
        any::<u32>().prop_map(|seq| HostToMcu::Heartbeat { seq }),
        any::<u32>().prop_map(|seq| HostToMcu::Stop { seq }),
        Just(HostToMcu::GetStatus),
    ]
}

fn arb_fault() -> impl Strategy<Value = FaultKind> {
    prop_oneof![
        Just(FaultKind::WatchdogExpired),
        Just(FaultKind::DutyOutOfRange),
        Just(FaultKind::ProtocolMismatch),
        Just(FaultKind::LoadCellTimeout),
        Just(FaultKind::Overcurrent),
        any::<u16>().prop_map(FaultKind::BadFrames),
        any::<u8>().prop_map(FaultKind::Other),
    ]
}

fn arb_mcu() -> impl Strategy<Value = McuToHost> {
    prop_oneof![
        any::<u32>().prop_map(|seq| McuToHost::Ack { seq }),
        (any::<u32>(), any::<i32>(), any::<u64>()).prop_map(|(seq, raw_counts, t_us)| {
            McuToHost::LoadCellSample {
                seq,
                raw_counts,
                t_us,
            }
        }),
        (arb_fault(), any::<Option<u32>>()).prop_map(|(kind, seq)| McuToHost::Fault { kind, seq }),
        (any::<u16>(), any::<bool>()).prop_map(|(duty_permille, watchdog_tripped)| {
            McuToHost::Status {
                duty_permille,
                watchdog_tripped,
            }
        }),
        (any::<u16>(), any::<u8>(), any::<u8>(), any::<u8>()).prop_map(
            |(protocol_version, a, b, c)| McuToHost::Version {
                protocol_version,
                firmware_major: a,
                firmware_minor: b,
                firmware_patch: c
            }
        ),
    ]
}

fn decode_all<T: serde::de::DeserializeOwned>(
    chunks: &[&[u8]],
) -> (Vec<Result<T, FrameError>>, FrameDecoder<T>) {
    let mut dec = FrameDecoder::<T>::new();
    let mut out = Vec::new();
    for c in chunks {
        dec.push(c, |r| out.push(r));
    }
    (out, dec)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn host_messages_round_trip(msgs in prop::collection::vec(arb_host(), 0..20),
                                sizes in prop::collection::vec(1usize..30, 1..8)) {
        let mut bytes = Vec::new();
        for m in &msgs {
            let f = encode(m).unwrap();
            prop_assert!(f.as_bytes().len() <= MAX_FRAME_LEN);
            let body_len = f.as_bytes().len() - 1;
            prop_assert!(!f.as_bytes()[..body_len].contains(&0));
            let mut body = f.as_bytes()[..body_len].to_vec();
            prop_assert_eq!(decode_frame::<HostToMcu>(&mut body), Ok(*m));
            bytes.extend_from_slice(f.as_bytes());
        }
        let (got, dec) = decode_all::<HostToMcu>(&chunks(&bytes, &sizes));
        let got: Vec<HostToMcu> = got.into_iter().map(|r| r.unwrap()).collect();
        prop_assert_eq!(got, msgs);
        prop_assert_eq!(dec.stats().dropped(), 0);
        prop_assert_eq!(dec.pending_len(), 0);
    }

    #[test]
    fn mcu_messages_round_trip(msgs in prop::collection::vec(arb_mcu(), 0..20),
                               sizes in prop::collection::vec(1usize..30, 1..8)) {
        let bytes: Vec<u8> = msgs.iter().flat_map(|m| encode(m).unwrap().as_bytes().to_vec()).collect();
        let (got, _) = decode_all::<McuToHost>(&chunks(&bytes, &sizes));
        let got: Vec<McuToHost> = got.into_iter().map(|r| r.unwrap()).collect();
        prop_assert_eq!(got, msgs);
    }

    #[test]
    fn arbitrary_bytes_never_panic_and_stay_bounded(bytes in prop::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 0..500),
                                                    sizes in prop::collection::vec(1usize..70, 1..8)) {
        let (whole, dec_whole) = decode_all::<McuToHost>(&[&bytes]);
        let (split, dec_split) = decode_all::<McuToHost>(&chunks(&bytes, &sizes));
        prop_assert_eq!(&whole, &split);
        prop_assert_eq!(dec_whole.stats(), dec_split.stats());
        let st = dec_whole.stats();
        prop_assert_eq!(st.bytes_in, bytes.len() as u64);
        prop_assert!(dec_whole.pending_len() <= FRAME_BUFFER_LEN);
        let delimiters = bytes.iter().filter(|b| **b == 0).count() as u64;
        prop_assert_eq!(st.frames + st.dropped() + st.empty, delimiters);
        prop_assert_eq!(st.frames + st.dropped(), whole.len() as u64);
    }

    #[test]
    fn corrupted_streams_resync_on_the_next_frame(msgs in prop::collection::vec(arb_mcu(), 1..10),
                                                   garbage in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..80), 10),
                                                   sizes in prop::collection::vec(1usize..30, 1..8)) {
        // Garbage between frames, always followed by a delimiter (a flush): every frame survives.
        let mut bytes = Vec::new();
        for (k, m) in msgs.iter().enumerate() {
            bytes.extend_from_slice(&garbage[k]);
            bytes.push(0);
            bytes.extend_from_slice(encode(m).unwrap().as_bytes());
        }
        let (got, _) = decode_all::<McuToHost>(&chunks(&bytes, &sizes));
        let ok: Vec<McuToHost> = got.into_iter().filter_map(Result::ok).collect();
        // Garbage could by chance contain a valid frame; ours must all be there, in order, at the end of each segment.
        let mut it = ok.iter();
        for m in &msgs {
            prop_assert!(it.any(|x| x == m), "lost {:?}", m);
        }
    }

    #[test]
    fn a_flipped_bit_is_never_silently_accepted(m in arb_mcu(), bit in 0usize..(8 * 40)) {
        let f = encode(&m).unwrap();
        let body_len = f.as_bytes().len() - 1;
        let mut body = f.as_bytes()[..body_len].to_vec();
        let bit = bit % (8 * body_len);
        body[bit / 8] ^= 1 << (bit % 8);
        // CRC-16 detects every single-bit error; a flip to 0x00 splits the frame instead.
        if !body.contains(&0) {
            prop_assert!(decode_frame::<McuToHost>(&mut body).is_err());
        }
    }
}

/// One step of a random host/MCU timeline.
#[derive(Debug, Clone)]
enum Step {
    Tick,
    Message(HostToMcu),
}

fn arb_step() -> impl Strategy<Value = (u64, Step)> {
    let msg = prop_oneof![
        3 => any::<u32>().prop_map(|seq| HostToMcu::Heartbeat { seq }),
        3 => (any::<u32>(), prop_oneof![0u16..=1000, any::<u16>()])
            .prop_map(|(seq, duty_permille)| HostToMcu::SetDuty { seq, duty_permille }),
        1 => any::<u32>().prop_map(|seq| HostToMcu::Stop { seq }),
        1 => prop_oneof![Just(PROTOCOL_VERSION), any::<u16>()]
            .prop_map(|v| HostToMcu::Hello { protocol_version: v }),
        1 => Just(HostToMcu::GetStatus),
    ];
    (
        0u64..300_000,
        prop_oneof![1 => Just(Step::Tick), 3 => msg.prop_map(Step::Message)],
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// Safety: the reference MCU never drives the motor with a heartbeat older than 500 ms (as
    /// of its last tick or message), never above full duty, and answers every seq-carrying
    /// message with exactly one Ack or Fault for that seq.
    #[test]
    fn mcu_model_never_runs_on_a_stale_heartbeat(steps in prop::collection::vec(arb_step(), 1..80)) {
        let mut mcu = McuModel::new(FirmwareVersion::default());
        let mut now = 0u64;
        let mut last_hb: Option<u64> = None;
        for (dt, step) in steps {
            now += dt;
            let mut replies = Vec::new();
            match &step {
                Step::Tick => mcu.tick(now, |m| replies.push(m)),
                Step::Message(m) => {
                    if let HostToMcu::Heartbeat { .. } = m { last_hb = Some(now); }
                    mcu.handle(m, now, |r| replies.push(r));
                }
            }
            prop_assert!(mcu.duty_permille() <= MAX_DUTY_PERMILLE);
            if mcu.duty_permille() > 0 {
                let age_us = last_hb.map(|t| now - t);
                prop_assert!(age_us.is_some_and(|a| a <= u64::from(HEARTBEAT_TIMEOUT_MS) * 1000),
                    "duty {} with heartbeat age {:?} us", mcu.duty_permille(), age_us);
            }
            if let Step::Message(HostToMcu::SetDuty { seq, .. } | HostToMcu::Stop { seq } | HostToMcu::Heartbeat { seq }) = step {
                let answers = replies.iter().filter(|r| matches!(r,
                    McuToHost::Ack { seq: s } | McuToHost::Fault { seq: Some(s), .. } if *s == seq)).count();
                prop_assert_eq!(answers, 1, "replies {:?}", replies);
            }
        }
    }
}
