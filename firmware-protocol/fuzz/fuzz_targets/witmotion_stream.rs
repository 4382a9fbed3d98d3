//! WitMotion stream decoder: arbitrary bytes in chunks chosen by the input; never panics, every
//! byte accounted for, and the same frames as one contiguous push.
#![no_main]

use firmware_protocol::witmotion::{StreamDecoder, CLASSIC_FRAME_LEN, LONG_FRAME_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk).max(1);
    let mut split = StreamDecoder::new();
    let mut a = Vec::new();
    for c in bytes.chunks(chunk) {
        split.push(c, |f| a.push(f));
    }
    let mut whole = StreamDecoder::new();
    let mut b = Vec::new();
    whole.push(bytes, |f| b.push(f));
    assert_eq!(a, b);
    assert_eq!(split.stats(), whole.stats());
    let st = whole.stats();
    assert!(whole.pending().len() < LONG_FRAME_LEN);
    let in_frames = (st.stream_frames + st.register_frames) * LONG_FRAME_LEN as u64
        + st.classic_frames * CLASSIC_FRAME_LEN as u64;
    assert_eq!(
        in_frames + st.discarded_bytes + whole.pending().len() as u64,
        bytes.len() as u64
    );
});
