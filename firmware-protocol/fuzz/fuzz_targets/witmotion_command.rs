//! `FF AA` command decoder: never panics, split-invariant, every decoded command re-encodes to
//! the bytes it came from.
#![no_main]

use firmware_protocol::witmotion::{Command, CommandDecoder};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk % 16).max(1);
    let mut split = CommandDecoder::new();
    let mut a = Vec::new();
    for c in bytes.chunks(chunk) {
        split.push(c, |cmd| a.push(cmd));
    }
    let mut whole = CommandDecoder::new();
    let mut b = Vec::new();
    whole.push(bytes, |cmd| b.push(cmd));
    assert_eq!(a, b);
    assert_eq!(split.stats(), whole.stats());
    for cmd in &a {
        assert_eq!(Command::decode(&cmd.encode()), Some(*cmd));
    }
    if let Ok(five) = <[u8; 5]>::try_from(bytes.get(..5).unwrap_or(&[])) {
        if let Some(cmd) = Command::decode(&five) {
            assert_eq!(cmd.encode(), five);
        }
    }
});
