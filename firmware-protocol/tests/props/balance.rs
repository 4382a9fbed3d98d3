//! Property tests for the balance line splitter, reply parsers and writers.

use firmware_protocol::balance::{
    parse_and, parse_line, parse_mt_sics, write_and, write_mt_sics, Answers, BalanceErrorKind,
    BalanceReply, BalanceStatus, LineSplitter, Unit, Weight,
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

fn split_lines<const N: usize>(chunks: &[&[u8]]) -> (Vec<Vec<u8>>, LineSplitter<N>) {
    let mut sp = LineSplitter::<N>::new();
    let mut lines = Vec::new();
    for c in chunks {
        sp.push(c, |l| lines.push(l.to_vec()));
    }
    (lines, sp)
}

fn arb_unit() -> impl Strategy<Value = Unit> {
    prop::sample::select(vec![
        Unit::Gram,
        Unit::Milligram,
        Unit::Kilogram,
        Unit::Carat,
        Unit::Pound,
        Unit::Ounce,
        Unit::TroyOunce,
        Unit::Pieces,
    ])
}

/// Readings whose value is exactly representable in `decimals` digits.
fn arb_reading() -> impl Strategy<Value = Weight> {
    (
        -99_999_999i64..=99_999_999,
        0u8..=4,
        arb_unit(),
        any::<bool>(),
    )
        .prop_map(|(counts, decimals, unit, stable)| Weight {
            value: counts as f64 / 10f64.powi(i32::from(decimals)),
            unit,
            stable,
            decimals,
        })
}

fn arb_mt_status() -> impl Strategy<Value = BalanceReply> {
    let answers = prop::sample::select(vec![Answers::Weight, Answers::Zero, Answers::Tare]);
    let status = prop::sample::select(vec![
        BalanceStatus::Overload,
        BalanceStatus::Underload,
        BalanceStatus::NotExecutable,
        BalanceStatus::Error(BalanceErrorKind::Logical),
    ]);
    prop_oneof![
        (answers, status).prop_map(|(answers, status)| BalanceReply::Status { answers, status }),
        prop::sample::select(vec![
            BalanceErrorKind::Syntax,
            BalanceErrorKind::Transmission,
            BalanceErrorKind::Logical
        ])
        .prop_map(|k| BalanceReply::Status {
            answers: Answers::Other,
            status: BalanceStatus::Error(k)
        }),
        Just(BalanceReply::Zeroed),
    ]
}

fn spaces() -> impl Strategy<Value = String> {
    "[ ]{0,6}"
}

fn number() -> impl Strategy<Value = String> {
    "[+\\-]?[0-9]{0,9}(\\.[0-9]{0,5})?"
}

fn unit_text() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(vec![
            "g", "mg", "kg", "ct", "lb", "oz", "ozt", "PC", "%", "dwt", "", "0.0", "-g", "a,b"
        ])
        .prop_map(String::from),
        "[!-~]{1,4}",
    ]
}

/// Lines shaped like MT-SICS replies, valid or nearly so.
fn reply_like_mt_sics() -> impl Strategy<Value = String> {
    (
        prop::sample::select(vec![
            "S", "SI", "SIR", "T", "TI", "Z", "ZI", "I4", "ES", "ET", "EL", "X",
        ]),
        prop::sample::select(vec!["S", "D", "A", "I", "L", "+", "-", "", "Q"]),
        number(),
        unit_text(),
        (spaces(), spaces(), spaces()),
    )
        .prop_map(|(id, st, v, u, (a, b, c))| {
            format!("{id} {a}{st} {b}{v} {c}{u}").trim_end().to_string()
        })
}

/// Lines shaped like A&D replies, valid or nearly so.
fn reply_like_and() -> impl Strategy<Value = String> {
    (
        prop::sample::select(vec!["ST", "US", "QT", "OL", "EC", "XX"]),
        spaces(),
        prop_oneof![number(), "E[0-9]{1,3}".prop_map(String::from)],
        spaces(),
        unit_text(),
    )
        .prop_map(|(h, a, v, b, u)| format!("{h}{a},{a}{v}{b}{u}"))
}

/// Treat -0.0 and 0.0 alike (a zero count has no sign on the wire).
fn same(a: &Weight, b: &Weight) -> bool {
    a.value == b.value && a.unit == b.unit && a.stable == b.stable && a.decimals == b.decimals
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn mt_sics_readings_round_trip(r in arb_reading(), tare in any::<bool>()) {
        let reply = if tare { BalanceReply::Tared(r) } else { BalanceReply::Reading(r) };
        let mut buf = [0u8; 64];
        let n = write_mt_sics(&reply, &mut buf).unwrap();
        let back = parse_mt_sics(&buf[..n]).unwrap();
        match (reply, back) {
            (BalanceReply::Reading(a), BalanceReply::Reading(b))
            | (BalanceReply::Tared(a), BalanceReply::Tared(b)) => prop_assert!(same(&a, &b), "{:?} vs {:?}", a, b),
            (a, b) => prop_assert!(false, "{:?} came back as {:?}", a, b),
        }
        prop_assert_eq!(parse_line(&buf[..n]), Ok(back));
    }

    #[test]
    fn and_readings_round_trip(r in arb_reading()) {
        let mut buf = [0u8; 64];
        let n = write_and(&BalanceReply::Reading(r), &mut buf).unwrap();
        let back = parse_and(&buf[..n]).unwrap();
        let b = back.reading().copied().unwrap();
        // A&D's QT header marks stable counts; unstable counts use US.
        prop_assert!(same(&r, &b), "{:?} vs {:?} from {:?}", r, b, String::from_utf8_lossy(&buf[..n]));
        prop_assert_eq!(parse_line(&buf[..n]), Ok(back));
    }

    #[test]
    fn mt_sics_statuses_round_trip(s in arb_mt_status()) {
        let mut buf = [0u8; 16];
        let n = write_mt_sics(&s, &mut buf).unwrap();
        prop_assert_eq!(parse_mt_sics(&buf[..n]), Ok(s));
    }

    #[test]
    fn and_statuses_round_trip(k in prop::sample::select(vec![
        BalanceErrorKind::Syntax, BalanceErrorKind::Transmission, BalanceErrorKind::NotReady,
        BalanceErrorKind::Timeout, BalanceErrorKind::TooManyCharacters, BalanceErrorKind::Format,
        BalanceErrorKind::OutOfRange, BalanceErrorKind::Stability, BalanceErrorKind::Other(42)]),
        over in any::<bool>()) {
        let mut buf = [0u8; 32];
        let err = BalanceReply::Status { answers: Answers::Other, status: BalanceStatus::Error(k) };
        let n = write_and(&err, &mut buf).unwrap();
        prop_assert_eq!(parse_and(&buf[..n]), Ok(err));
        let status = if over { BalanceStatus::Overload } else { BalanceStatus::Underload };
        let ol = BalanceReply::Status { answers: Answers::Weight, status };
        let n = write_and(&ol, &mut buf).unwrap();
        prop_assert_eq!(parse_and(&buf[..n]), Ok(ol));
    }

    #[test]
    fn parsers_are_total(bytes in prop::collection::vec(any::<u8>(), 0..80)) {
        // Never panics; any reading it yields is finite.
        for r in [parse_line(&bytes), parse_mt_sics(&bytes), parse_and(&bytes)].into_iter().flatten() {
            if let BalanceReply::Reading(x) | BalanceReply::Tared(x) = r {
                prop_assert!(x.value.is_finite());
            }
        }
    }

    #[test]
    fn parsers_are_total_on_reply_like_text(text in "[ SDITZAEL+\\-,.0-9gkPCSTUOQ\"]{0,30}") {
        for r in [parse_line(text.as_bytes()), parse_mt_sics(text.as_bytes()), parse_and(text.as_bytes())].into_iter().flatten() {
            if let BalanceReply::Reading(x) | BalanceReply::Tared(x) = r {
                prop_assert!(x.value.is_finite());
            }
        }
    }

    #[test]
    fn whatever_parses_writes_back_to_the_same_reply(mt in reply_like_mt_sics(), and in reply_like_and()) {
        let mut buf = [0u8; 128];
        if let Ok(reply) = parse_mt_sics(mt.as_bytes()) {
            if let Ok(n) = write_mt_sics(&reply, &mut buf) {
                prop_assert_eq!(parse_mt_sics(&buf[..n]), Ok(reply), "{:?} -> {:?}", mt, String::from_utf8_lossy(&buf[..n]));
            }
        }
        if let Ok(reply) = parse_and(and.as_bytes()) {
            if let Ok(n) = write_and(&reply, &mut buf) {
                prop_assert_eq!(parse_and(&buf[..n]), Ok(reply), "{:?} -> {:?}", and, String::from_utf8_lossy(&buf[..n]));
            }
        }
    }

    #[test]
    fn splitter_is_split_invariant_and_accounts_for_every_byte(
        bytes in prop::collection::vec(prop_oneof![Just(b'\r'), Just(b'\n'), Just(b'S'), any::<u8>()], 0..400),
        sizes in prop::collection::vec(1usize..40, 1..8)) {
        let (whole, sp_whole) = split_lines::<24>(&[&bytes]);
        let (split, sp_split) = split_lines::<24>(&chunks(&bytes, &sizes));
        prop_assert_eq!(&whole, &split);
        prop_assert_eq!(sp_whole.stats(), sp_split.stats());
        let st = sp_whole.stats();
        prop_assert_eq!(st.bytes_in, bytes.len() as u64);
        prop_assert_eq!(st.lines, whole.len() as u64);
        prop_assert!(whole.iter().all(|l| !l.is_empty() && l.len() <= 24 && !l.contains(&b'\r') && !l.contains(&b'\n')));
        let terminators = bytes.iter().filter(|b| **b == b'\r' || **b == b'\n').count() as u64;
        let in_lines: u64 = whole.iter().map(|l| l.len() as u64).sum();
        // Every byte is in a line, a terminator, an overlong line, or the pending tail.
        let accounted = in_lines + terminators + st.discarded_bytes + sp_whole.pending().len() as u64;
        prop_assert_eq!(accounted, st.bytes_in);
        prop_assert!(sp_whole.pending().len() <= 24);
    }

    #[test]
    fn splitter_yields_exactly_the_lines_written(lines in prop::collection::vec("[A-Z0-9 .,+-]{1,30}", 0..20),
                                                 crlf in any::<bool>(),
                                                 sizes in prop::collection::vec(1usize..20, 1..6)) {
        let term: &[u8] = if crlf { b"\r\n" } else { b"\n" };
        let mut bytes = Vec::new();
        for l in &lines { bytes.extend_from_slice(l.as_bytes()); bytes.extend_from_slice(term); }
        let (got, sp) = split_lines::<24>(&chunks(&bytes, &sizes));
        let expect: Vec<Vec<u8>> = lines.iter().filter(|l| l.len() <= 24)
            .map(|l| l.as_bytes().to_vec()).collect();
        prop_assert_eq!(got, expect);
        prop_assert_eq!(sp.stats().overlong_lines, lines.iter().filter(|l| l.len() > 24).count() as u64);
    }
}
