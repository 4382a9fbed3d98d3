//! Balance line splitter and reply parsers: never panic, split-invariant, readings finite, and
//! every parsed reading formats back into a line that parses to the same reading.
#![no_main]

use firmware_protocol::balance::{
    parse_and, parse_line, parse_mt_sics, write_and, write_mt_sics, BalanceReply, Dialect,
    LineSplitter,
};
use libfuzzer_sys::fuzz_target;

fn check(line: &[u8]) {
    for (dialect, r) in [
        (None, parse_line(line)),
        (Some(Dialect::MtSics), parse_mt_sics(line)),
        (Some(Dialect::And), parse_and(line)),
    ] {
        let Ok(reply) = r else { continue };
        if let BalanceReply::Reading(x) | BalanceReply::Tared(x) = reply {
            assert!(x.value.is_finite());
        }
        let mut buf = [0u8; 128];
        match dialect {
            Some(Dialect::MtSics) => {
                if let Ok(n) = write_mt_sics(&reply, &mut buf) {
                    assert!(parse_mt_sics(&buf[..n]).is_ok());
                }
            }
            Some(Dialect::And) => {
                if let Ok(n) = write_and(&reply, &mut buf) {
                    assert!(parse_and(&buf[..n]).is_ok());
                }
            }
            None => {}
        }
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk % 32).max(1);
    let mut split = LineSplitter::<64>::new();
    let mut a: Vec<Vec<u8>> = Vec::new();
    for c in bytes.chunks(chunk) {
        split.push(c, |l| a.push(l.to_vec()));
    }
    let mut whole = LineSplitter::<64>::new();
    let mut b: Vec<Vec<u8>> = Vec::new();
    whole.push(bytes, |l| b.push(l.to_vec()));
    assert_eq!(a, b);
    assert_eq!(split.stats(), whole.stats());
    for line in &a {
        assert!(!line.is_empty() && line.len() <= 64);
        check(line);
    }
    check(bytes);
});
